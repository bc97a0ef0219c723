"""``--teleop.type=spacemouse``: a 3Dconnexion SpaceMouse (``backend="hid"``) or scripted twists
(``backend="sim"``). Pure config: importing it loads no device SDK."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("spacemouse")
@dataclass(kw_only=True)
class SpaceMouseConfig(TeleoperatorConfig):
    """6-DoF twist -> absolute TCP target (pose10 action keys of ``ur5e``), integrated at ``fps``.

    Base-frame twist component ``i`` (vx, vy, vz, wx, wy, wz) = ``axis_signs[i] * device_axis[axis_map[i]]`` after
    the per-axis ``deadzone`` (and rescaled so motion starts smoothly at the deadzone edge), times
    ``translation_scale`` (m/s at full deflection) or ``rotation_scale`` (rad/s). The defaults suit an operator
    facing the robot across the table (device forward = towards the robot = base -x): adjust to your layout.
    Button ``gripper_button`` toggles the gripper (0 open / 1 closed) on press.

    Start pose: taken from the ``ur5e`` robot in the same process (lerobot-record / -teleoperate / -rollout create
    both), else ``initial_pose`` (pose10). With ``follow_robot_target`` every step integrates from the target the
    robot actually sent after its safety clamp, so the target cannot wind up outside the workspace.
    """

    backend: str = "hid"
    device: str | None = None  # pyspacemouse device name (None: first found)
    fps: int = 10
    translation_scale: float = 0.10
    rotation_scale: float = 0.6
    deadzone: float = 0.08
    axis_map: tuple[int, int, int, int, int, int] = (1, 0, 2, 4, 3, 5)
    axis_signs: tuple[float, float, float, float, float, float] = (-1.0, 1.0, 1.0, -1.0, 1.0, 1.0)
    enable_rotation: bool = True
    gripper_button: int = 0
    follow_robot_target: bool = True
    initial_pose: list[float] | None = None
    max_invalid_reads: int = 3  # consecutive NaN/inf readings tolerated (target held) before raising
    # simulation backend (tests)
    sim_script: str = "sweep"
    sim_disconnect_after: int = -1
    sim_nan_after: int = -1
    sim_nan_count: int = 1

    def __post_init__(self):
        if self.backend not in ("hid", "sim"):
            raise ValueError(f"teleop.backend must be 'hid' or 'sim', got {self.backend!r}")
        if sorted(self.axis_map) != [0, 1, 2, 3, 4, 5]:
            raise ValueError(f"teleop.axis_map must be a permutation of 0..5, got {self.axis_map}")
        if not 0 <= self.deadzone < 1:
            raise ValueError("teleop.deadzone must be in [0, 1)")
        if self.initial_pose is not None and len(self.initial_pose) != 10:
            raise ValueError("teleop.initial_pose must be a pose10 vector (10 numbers)")
