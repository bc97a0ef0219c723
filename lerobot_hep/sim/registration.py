"""Gymnasium ids ``hep_sim/<task>-v0`` for every task; importing this module registers them (no mujoco import).

``gym.make("hep_sim/pick_lift-v0", num_points=1024)`` builds :class:`lerobot_hep.sim.env.HEPSimEnv` lazily.
"""

from __future__ import annotations

import gymnasium as gym

TASK_NAMES = ("reach_target", "pick_lift", "push_button", "slide_block", "stack_blocks", "open_drawer")
ENV_NAMESPACE = "hep_sim"


def gym_id(task: str) -> str:
    return f"{ENV_NAMESPACE}/{task}-v0"


def register_envs() -> None:
    for task in TASK_NAMES:
        if gym_id(task) not in gym.registry:
            # No max_episode_steps here: the env truncates itself at the task's limit (or ``episode_length``)
            # and exposes ``_max_episode_steps``; lerobot-eval passes ``max_episode_steps`` to gym.make as well.
            gym.register(id=gym_id(task), entry_point="lerobot_hep.sim.env:HEPSimEnv", kwargs={"task": task})


register_envs()
