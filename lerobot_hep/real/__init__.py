"""Real-robot path: ``ur5e`` robot and ``spacemouse`` teleoperator LeRobot plugins, safety layer, camera
calibration and point-cloud conversion (docs/hardware.md).

Importing this package only registers the two configs (``--robot.type=ur5e``, ``--teleop.type=spacemouse``) and the
processor step that fuses point clouds from recorded RGB-D frames while training (``hep_rgbd_point_cloud_processor``,
``point_cloud_step.py``; saved pipelines name it); the device SDKs (ur_rtde, pyrealsense2, pyspacemouse) and mujoco
are imported when a device connects. LeRobot finds the classes by convention:
``lerobot_hep.real.config_ur5e.UR5eConfig`` -> ``lerobot_hep.real.ur5e.UR5e``,
``config_spacemouse.SpaceMouseConfig`` -> ``spacemouse.SpaceMouse``.
"""

from .config_spacemouse import SpaceMouseConfig
from .config_ur5e import UR5eConfig
from .point_cloud_step import RGBDPointCloudProcessorStep

__all__ = ["RGBDPointCloudProcessorStep", "SpaceMouseConfig", "UR5eConfig"]
