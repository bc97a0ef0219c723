"""Build the device backends for a :class:`UR5eConfig` (nothing is connected or imported from an SDK here)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config_ur5e import UR5eConfig
from .devices import ArmBackend, ConnectionFlag, GripperBackend, RGBDCameraBackend


class NoGripper(ConnectionFlag, GripperBackend):
    """For arms without a gripper: position 0, commands ignored."""

    def position(self):
        return 0.0

    def move(self, closing):
        pass


@dataclass
class Backends:
    arm: ArmBackend
    gripper: GripperBackend
    cameras: dict[str, RGBDCameraBackend]
    world: object | None = None  # the SimWorld for backend="sim"


def make_backends(cfg: UR5eConfig) -> Backends:
    if cfg.backend == "sim":
        from .sim_backends import SimArm, SimGripper, SimRGBDCamera, SimWorld

        size = (cfg.sim_image_height, cfg.sim_image_width)
        world = SimWorld(cfg.sim_task, size, cfg.sim_seed)
        arm_fault = cfg.sim_fault if cfg.sim_fault != "stale_camera" else ""
        arm = SimArm(world, arm_fault, cfg.sim_fault_after)
        gripper = SimGripper(world) if cfg.gripper != "none" else NoGripper()
        if cfg.cameras:
            cams = {n: SimRGBDCamera(world, n, (c.height, c.width), getattr(c, "serial_number_or_name", None),
                                     cfg.sim_depth_noise, cfg.sim_seed) for n, c in cfg.cameras.items()}
        else:
            from lerobot_hep.sim.constants import CAMERAS

            cams = {n: SimRGBDCamera(world, n, size, None, cfg.sim_depth_noise, cfg.sim_seed) for n in CAMERAS}
        return Backends(arm, gripper, cams, world)
    from .realsense_backend import RealSenseRGBD
    from .rtde_backend import RobotiqSocketGripper, RTDEArm

    arm = RTDEArm(cfg.robot_ip, cfg.rtde_frequency, cfg.servo_time_s or cfg.control_period_s, cfg.servo_lookahead_s,
                  cfg.servo_gain, cfg.max_linear_speed, 4 * cfg.max_linear_speed, math.radians(cfg.base_yaw_deg),
                  cfg.watchdog_min_hz)
    gripper = (RobotiqSocketGripper(cfg.robot_ip, cfg.gripper_port, cfg.gripper_speed, cfg.gripper_force)
               if cfg.gripper == "robotiq" else NoGripper())
    cams = {n: RealSenseRGBD(c.serial_number_or_name, c.width, c.height, c.fps) for n, c in cfg.cameras.items()}
    return Backends(arm, gripper, cams)
