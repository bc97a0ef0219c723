"""Meta-World's own scripted policies (``metaworld.policies``) behind the project's expert interface.

:func:`lerobot_hep.envs.demos.run_expert_episode` drives any :class:`lerobot_hep.envs.expert.Expert`: ``act()``
(the next absolute action), ``len(expert)`` (the step budget), ``keyframe_steps`` and, optionally, ``done`` (stop
early). Meta-World's policies are closed loop: each ``act()`` reads the env's current 39-D Meta-World state, asks
the policy for its delta action and turns it into the absolute ``[x, y, z, gripper]`` target that the wrapper maps
back to exactly that delta.
"""

from __future__ import annotations

import numpy as np


class MetaWorldExpert:
    """Scripted expert of ``env.task`` for the episode that ``env`` (a :class:`HEPMetaWorldEnv`) is in.

    Args:
        env: the wrapper, right after ``reset``.
        hold_steps: once Meta-World reports success, keep acting for this many steps (success must hold all
            along), then ``done`` becomes True (a demo ends shortly after the task is solved).
        gripper_change: a change of the gripper command larger than this marks a keyframe.

    ``keyframe_steps``: indices of the actions at which the gripper command changed, plus the last action once
    ``done`` (for the record in ``meta/hep_generation.json``; HEP discovers its own keyframes from the data).
    """

    def __init__(self, env, hold_steps: int = 5, gripper_change: float = 0.5):
        from metaworld.policies import ENV_POLICY_MAP

        self.env = env
        self.policy = ENV_POLICY_MAP[env.task]()
        self.hold_steps = int(hold_steps)
        self.gripper_change = float(gripper_change)
        self.t = 0
        self.keyframe_steps: list[int] = []
        self._since_success = 0
        self._last_gripper: float | None = None

    def __len__(self) -> int:
        return self.env._max_episode_steps

    @property
    def done(self) -> bool:
        return self._since_success > self.hold_steps

    def act(self) -> np.ndarray:
        """Next action (4,) float32 ``[x, y, z, gripper]``, absolute, in Meta-World's world frame."""
        self._since_success = self._since_success + 1 if self.env.success else 0
        action = self.env.delta_to_absolute(self.policy.get_action(self.env.raw_observation))
        grip = float(action[3])
        if self._last_gripper is not None and abs(grip - self._last_gripper) > self.gripper_change:
            self.keyframe_steps.append(self.t)
        self._last_gripper = grip
        if self.done:
            self.keyframe_steps.append(self.t)
        self.t += 1
        return action

