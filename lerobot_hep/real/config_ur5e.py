"""``--robot.type=ur5e``: UR5e + Robotiq 2F-85 + RealSense D455s (``backend="rtde"``) or their MuJoCo stand-ins
(``backend="sim"``). Pure config: importing it loads no device SDK, no mujoco and nothing from ``lerobot_hep.sim``
(the simulator's default limits are looked up only when ``backend="sim"``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras.configs import CameraConfig
from lerobot.cameras.realsense.configuration_realsense import RealSenseCameraConfig  # noqa: F401  (registers type)
from lerobot.robots.config import RobotConfig

from lerobot_hep.pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN

BACKENDS = ("rtde", "sim")
SIM_FAULTS = ("", "connection_lost", "protective_stop", "emergency_stop", "stale_camera")
LIMIT_EXAMPLES = {"workspace_min": "'[0.25,-0.3,0.03]'", "workspace_max": "'[0.7,0.3,0.4]'",
                  "max_linear_speed": "0.2", "max_angular_speed": "0.8"}


def sim_default_limits() -> dict:
    """``backend="sim"`` only: the MuJoCo scene's TCP box (``lerobot_hep.sim.constants.SAFE_MIN/MAX``, chosen for
    the simulated table) and the sim's speed limits, 0.25 m/s and 1 rad/s."""
    from lerobot_hep.sim.constants import SAFE_MAX, SAFE_MIN

    return {"workspace_min": SAFE_MIN, "workspace_max": SAFE_MAX, "max_linear_speed": 0.25, "max_angular_speed": 1.0}


def missing_limits_message(backend: str, missing: list[str]) -> str:
    """The refusal for a robot without user-chosen limits: what is missing and the two ways to give it."""
    example = " ".join(f"--robot.{n}={LIMIT_EXAMPLES[n]}" for n in missing)
    return (f"robot.backend={backend!r} moves a real arm, so it needs a workspace box and speed limits chosen for "
            f"this robot cell; missing: {', '.join('robot.' + n for n in missing)}. Either give them, e.g. {example} "
            "(TCP box in the robot base frame in metres, speeds in m/s and rad/s), or write a robot-cell file and "
            "pass --robot.cell_path=cell.json (docs/hardware.md, section 6). The simulator's box is not used on "
            "hardware.")


def _validate_field(name: str, value):
    """One explicitly given limit field, checked and normalized (errors name ``robot.<name>``)."""
    from .cell import as_point, as_speed

    return as_point(value, f"robot.{name}") if name.startswith("workspace") else as_speed(value, f"robot.{name}")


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

    Limits (validated here, so ``lerobot-record`` fails before touching hardware): with ``backend="rtde"`` the box
    and both speeds must be chosen by the user, as the four fields or a robot-cell file ``cell_path``
    (``lerobot_hep.real.cell``); a field given next to a cell file may only tighten the file's value. With
    ``backend="sim"`` unset limits default to the MuJoCo scene's (:func:`sim_default_limits`). ``connect()`` refuses
    while the measured TCP is outside the box.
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
    # safety limits (HEP base frame, metres): required for rtde (here or in cell_path); sim: the scene's if unset
    cell_path: str | None = None  # robot-cell JSON with the four limits below (+ optional calibration_path)
    workspace_min: tuple[float, float, float] | None = None  # TCP box, lower corner (x, y, z)
    workspace_max: tuple[float, float, float] | None = None  # TCP box, upper corner (x, y, z)
    max_linear_speed: float | None = None  # m/s, TCP step per control period <= this * period
    max_angular_speed: float | None = None  # rad/s, TCP rotation per control period <= this * period
    max_frame_age_s: float = 0.5  # older camera frames stop the arm
    # servo streaming (rtde)
    servo_time_s: float | None = None
    servo_lookahead_s: float = 0.1
    servo_gain: float = 300.0
    rtde_frequency: float = 500.0
    watchdog_min_hz: float = 2.0  # controller stops the arm if commands stop for > 1/2 s (0 = off)
    base_yaw_deg: float = 0.0  # rotation about z from the controller's base frame to the HEP base frame
    # depth / point clouds
    max_depth_m: float = 3.0  # deeper pixels are invalid (0) in the depth observation
    calibration_path: str | None = None  # camera extrinsics JSON (lerobot_hep.real.calibration); or the cell's
    point_cloud_points: int = 0  # > 0: get_observation also returns "point_cloud" (N, 6) (deployment)
    point_cloud_min: tuple[float, float, float] = UR5E_WORKSPACE_MIN  # crop box of the live cloud, lower corner
    point_cloud_max: tuple[float, float, float] = UR5E_WORKSPACE_MAX  # upper corner (keep = the policy's box)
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
        self._resolve_limits()
        if self.point_cloud_points > 0 and not self.calibration_path and self.backend != "sim":
            raise ValueError("robot.point_cloud_points > 0 needs robot.calibration_path (camera extrinsics)")
        for name, cam in self.cameras.items():
            if self.backend == "rtde" and not hasattr(cam, "serial_number_or_name"):
                raise ValueError(f"camera {name!r}: the rtde backend supports RealSense cameras only "
                                 "(type: intelrealsense)")

    def _resolve_limits(self) -> None:
        """Fill the box and speed limits from the cell file (if any), then (sim only) the scene's defaults; refuse
        when any is still unset or invalid. Idempotent (``__post_init__`` may run again on a resolved config)."""
        # imported here, not at module level, so that `python -m lerobot_hep.real.cell` runs its module cleanly
        from .cell import LIMIT_FIELDS, check_within_cell, load_cell, validate_limits

        given = {n: _validate_field(n, getattr(self, n)) for n in LIMIT_FIELDS if getattr(self, n) is not None}
        if self.cell_path:
            cell = load_cell(self.cell_path)
            for name in LIMIT_FIELDS:
                if name in given:
                    check_within_cell(name, given[name], cell)
                else:
                    setattr(self, name, getattr(cell, name))
            if not self.calibration_path and cell.calibration_path:
                self.calibration_path = cell.calibration_path
        if self.backend == "sim":
            for name, value in sim_default_limits().items():
                if getattr(self, name) is None:
                    setattr(self, name, value)
        missing = [n for n in LIMIT_FIELDS if getattr(self, n) is None]
        if missing:
            raise ValueError(missing_limits_message(self.backend, missing))
        for name, value in validate_limits({n: getattr(self, n) for n in LIMIT_FIELDS}, "robot.").items():
            setattr(self, name, value)

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.fps
