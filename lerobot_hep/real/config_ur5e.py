"""``--robot.type=ur5e``: UR5e + Robotiq 2F-85 + RealSense D455s (``backend="rtde"``) or their MuJoCo stand-ins
(``backend="sim"``). Pure config: importing it loads no device SDK and no mujoco."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras.configs import CameraConfig
from lerobot.cameras.realsense.configuration_realsense import RealSenseCameraConfig  # noqa: F401  (registers type)
from lerobot.robots.config import RobotConfig

from lerobot_hep.sim.constants import SAFE_MAX, SAFE_MIN, WORKSPACE_MAX, WORKSPACE_MIN

BACKENDS = ("rtde", "sim")
SIM_FAULTS = ("", "connection_lost", "protective_stop", "emergency_stop", "stale_camera")


@RobotConfig.register_subclass("ur5e")
@dataclass(kw_only=True)
class UR5eConfig(RobotConfig):
    """UR5e end-effector robot streaming absolute TCP targets servo-style.

    Cameras: ``{name: {type: intelrealsense, serial_number_or_name: "<serial>", width, height, fps}}``; the name is
    the observation key (``<name>`` RGB, ``<name>_depth`` depth in mm) and the serial selects the extrinsics in
    ``calibration_path``. With ``backend="sim"`` names must be scene cameras (front, left, right); an empty dict
    means all three at ``sim_image_height x sim_image_width``.

    Servo streaming (rtde): one ``servoL`` per control period with ``servo_time_s`` (default: the period) to reach
    the target, ``servo_lookahead_s`` in [0.03, 0.2] (trajectory smoothing; more = smoother but laggier) and
    ``servo_gain`` in [100, 2000] (servo stiffness). Every target first passes the safety layer: clamped to
    ``workspace_min/max`` and to ``max_linear_speed`` m/s / ``max_angular_speed`` rad/s from the measured TCP pose.
    """

    backend: str = "rtde"
    robot_ip: str = "192.168.1.102"
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    fps: int = 10  # control (and recording) rate
    # gripper: Robotiq 2F-85 through the UR controller's socket (Robotiq URCap), or none
    gripper: str = "robotiq"
    gripper_port: int = 63352
    gripper_speed: int = 255
    gripper_force: int = 100
    # safety (base frame, metres)
    workspace_min: tuple[float, float, float] = SAFE_MIN
    workspace_max: tuple[float, float, float] = SAFE_MAX
    max_linear_speed: float = 0.25  # m/s
    max_angular_speed: float = 1.0  # rad/s
    max_frame_age_s: float = 0.5
    # servo streaming (rtde)
    servo_time_s: float | None = None
    servo_lookahead_s: float = 0.1
    servo_gain: float = 300.0
    rtde_frequency: float = 500.0
    watchdog_min_hz: float = 2.0  # controller stops the arm if commands stop for > 1/2 s (0 = off)
    base_yaw_deg: float = 0.0  # rotation about z from the controller's base frame to the HEP base frame
    # depth / point clouds
    max_depth_m: float = 3.0  # deeper pixels are invalid (0) in the depth observation
    calibration_path: str | None = None  # camera extrinsics JSON (lerobot_hep.real.calibration)
    point_cloud_points: int = 0  # > 0: get_observation also returns "point_cloud" (N, 6) (deployment)
    point_cloud_min: tuple[float, float, float] = WORKSPACE_MIN
    point_cloud_max: tuple[float, float, float] = WORKSPACE_MAX
    # simulation backend
    sim_task: str = "pick_lift"
    sim_seed: int = 0
    sim_image_height: int = 96
    sim_image_width: int = 128
    sim_depth_noise: bool = False
    sim_fault: str = ""  # inject one of SIM_FAULTS after sim_fault_after control steps (tests)
    sim_fault_after: int = -1

    def __post_init__(self):
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(f"robot.backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.gripper not in ("robotiq", "none"):
            raise ValueError(f"robot.gripper must be 'robotiq' or 'none', got {self.gripper!r}")
        if self.sim_fault not in SIM_FAULTS:
            raise ValueError(f"robot.sim_fault must be one of {SIM_FAULTS}, got {self.sim_fault!r}")
        if self.fps <= 0:
            raise ValueError("robot.fps must be positive")
        if self.point_cloud_points > 0 and not self.calibration_path and self.backend != "sim":
            raise ValueError("robot.point_cloud_points > 0 needs robot.calibration_path (camera extrinsics)")
        for name, cam in self.cameras.items():
            if self.backend == "rtde" and not hasattr(cam, "serial_number_or_name"):
                raise ValueError(f"camera {name!r}: the rtde backend supports RealSense cameras only "
                                 "(type: intelrealsense)")

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.fps
