"""MuJoCo UR5e tabletop suite (scene, tasks, scripted experts, gymnasium env, demo generation).

Importing this package only registers the suite (``SUITE``, in ``lerobot_hep.envs.suites``) and its gymnasium ids
``hep_sim/<task>-v0`` (no mujoco import); mujoco is imported by ``lerobot_hep.sim.scene`` / ``env`` (with
``MUJOCO_GL=egl`` when unset). The LeRobot env type ``hep_sim`` lives in ``lerobot_hep.sim.config``; what the suite
shares with Meta-World (the base env and config, demo generation) lives in ``lerobot_hep.envs``.
"""

from lerobot_hep.sim.constants import CAMERAS, SPAWN_MAX, SPAWN_MIN, WORKSPACE_MAX, WORKSPACE_MIN
from lerobot_hep.sim.registration import SUITE, TASK_NAMES

__all__ = ["CAMERAS", "SPAWN_MAX", "SPAWN_MIN", "SUITE", "TASK_NAMES", "WORKSPACE_MAX", "WORKSPACE_MIN"]
