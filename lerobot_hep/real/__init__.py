"""Real-robot path: ``ur5e`` robot and ``spacemouse`` teleoperator LeRobot plugins, safety layer, camera
calibration and point-cloud conversion (docs/hardware.md).

Importing this package only registers the two configs (``--robot.type=ur5e``, ``--teleop.type=spacemouse``); the
device SDKs (ur_rtde, pyrealsense2, pyspacemouse) and mujoco are imported when a device connects. LeRobot finds
the classes by convention: ``lerobot_hep.real.config_ur5e.UR5eConfig`` -> ``lerobot_hep.real.ur5e.UR5e``,
``config_spacemouse.SpaceMouseConfig`` -> ``spacemouse.SpaceMouse``.
"""

from .config_spacemouse import SpaceMouseConfig
from .config_ur5e import UR5eConfig

__all__ = ["SpaceMouseConfig", "UR5eConfig"]
