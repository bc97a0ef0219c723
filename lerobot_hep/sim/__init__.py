"""MuJoCo UR5e tabletop suite (scene, tasks, scripted experts, gymnasium env, demo generation).

Importing this package only registers the gymnasium ids ``hep_sim/<task>-v0`` (no mujoco import); mujoco is
imported by ``lerobot_hep.sim.scene`` / ``env`` (with ``MUJOCO_GL=egl`` when unset). The LeRobot env type
``hep_sim`` lives in ``lerobot_hep.sim.config``.
"""

from lerobot_hep.sim.constants import CAMERAS, SPAWN_MAX, SPAWN_MIN, WORKSPACE_MAX, WORKSPACE_MIN
from lerobot_hep.sim.registration import TASK_NAMES, gym_id

__all__ = ["CAMERAS", "SPAWN_MAX", "SPAWN_MIN", "TASK_NAMES", "WORKSPACE_MAX", "WORKSPACE_MIN", "gym_id"]
