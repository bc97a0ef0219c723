"""Gymnasium ids ``hep_metaworld/<task>-v0``; importing this module registers them (no metaworld / mujoco import).

``gym.make("hep_metaworld/reach-v3-v0", num_points=1024)`` builds :class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`.
"""

from __future__ import annotations

import gymnasium as gym

from lerobot_hep.metaworld.constants import TASK_NAMES

ENV_NAMESPACE = "hep_metaworld"


def gym_id(task: str) -> str:
    return f"{ENV_NAMESPACE}/{task}-v0"


def register_envs() -> None:
    for task in TASK_NAMES:
        if gym_id(task) not in gym.registry:
            # The env truncates itself (``episode_length``, default 500) and exposes ``_max_episode_steps``.
            gym.register(id=gym_id(task), entry_point="lerobot_hep.metaworld.env:HEPMetaWorldEnv",
                         kwargs={"task": task})


register_envs()
