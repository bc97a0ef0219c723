"""MuJoCo stand-ins behind the device boundaries, all looking at one shared :class:`SimWorld` (one UR5eScene).

Only ``UR5eScene``'s public API and its task hooks are used (:class:`HeldBoard`, the calibration board in the
gripper, is a scene add-on through those hooks). Commands are collected (arm target + gripper) and the physics
advances one control period the next time anything reads the world, so the robot code is the same for hardware
(which runs in real time between commands) and for the sim. Faults can be injected to test the safety layer.
mujoco is imported only when the world is first used.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .devices import (
    ArmBackend,
    ArmStatus,
    CameraFrame,
    ConnectionFlag,
    GripperBackend,
    RGBDCameraBackend,
    SpaceMouseBackend,
    SpaceMouseState,
)
from .errors import ConnectionLostError, TeleopDisconnectedError

if TYPE_CHECKING:
    from .board import CharucoBoardSpec
    from .calibration import Calibration

_HALF = math.sqrt(0.5)
# The simulated board mount, board frame -> TCP frame: board centre 10 cm ahead of the TCP along tool x and 6 cm
# beyond it along tool z, board x = -tool y. With the tool pointing down (the scene's home pose) that puts the
# board in front of the fingers, its printed face tilted 45 degrees up towards +x (the front camera); yawing the
# tool by +-90 degrees turns it towards the left / right camera.
SIM_TCP_T_BOARD = np.array([[0.0, _HALF, -_HALF, 0.10],
                            [-1.0, 0.0, 0.0, 0.0],
                            [0.0, _HALF, _HALF, 0.06],
                            [0.0, 0.0, 0.0, 1.0]])
# The board's MuJoCo body frame -> board frame (its own inverse): the texture lies on the body's +z face, its rows
# (board y) along body -y.
_BOARD_T_BODY = np.diag([1.0, -1.0, -1.0, 1.0])


class HeldBoard:
    """A ChArUco board rigidly held by the gripper, added to a ``UR5eScene`` through the task hooks
    (``objects_xml``, ``extra_xml``, ``reset``, ``after_step``): a mocap body without collisions, textured with the
    board image (a temporary PNG that MuJoCo reads when the scene is compiled), placed at
    ``base_T_tcp @ tcp_T_board`` after every control step.

    ``tcp_T_board`` (4, 4): board frame (``lerobot_hep.real.board``) -> TCP frame. ``pixels_per_square``: texture
    resolution. The texture has a white margin of half a square around the chessboard, like a print, and a grey
    backing plate behind it.
    """

    body = "calibration_board"
    thickness_m = 0.002  # of the printed sheet and of its backing plate

    def __init__(self, board: CharucoBoardSpec, tcp_T_board=SIM_TCP_T_BOARD, pixels_per_square: int = 64):  # noqa: N803
        import cv2

        from .calibration import validate_transform

        self.board = board
        self.tcp_T_board = validate_transform(tcp_T_board, "tcp_T_board")
        self._texture_dir = tempfile.TemporaryDirectory(prefix="hep_board_")  # removed with this object
        texture = Path(self._texture_dir.name) / "board.png"
        margin_px = pixels_per_square // 2
        cv2.imwrite(str(texture), cv2.cvtColor(board.image(pixels_per_square, margin_px), cv2.COLOR_GRAY2BGR))
        width, height = board.size_m
        margin_m = board.square_length_m * margin_px / pixels_per_square
        half = (width / 2 + margin_m, height / 2 + margin_m, self.thickness_m / 2)
        self.objects_xml = (  # the printed sheet, and a grey backing plate that hides its mirrored back face
            f'<body name="{self.body}" mocap="true">'
            f'<geom name="{self.body}" type="box" size="{half[0]} {half[1]} {half[2]}" pos="0 0 {-half[2]}" '
            f'material="{self.body}" contype="0" conaffinity="0"/>'
            f'<geom name="{self.body}_backing" type="box" size="{half[0]} {half[1]} {half[2]}" '
            f'pos="0 0 {-3 * half[2]}" rgba="0.5 0.5 0.5 1" contype="0" conaffinity="0"/></body>')
        self.extra_xml = (
            f'<asset><texture name="{self.body}" type="2d" file="{texture}"/>'
            f'<material name="{self.body}" texture="{self.body}" texuniform="false" texrepeat="1 1" '
            'specular="0" shininess="0"/></asset>')

    def base_T_board(self, scene) -> np.ndarray:  # noqa: N802
        """(4, 4) board frame -> base frame in the scene's current state."""
        from .calibration import pose_matrix

        return pose_matrix(*scene.ee_pose()) @ self.tcp_T_board

    def reset(self, scene, rng: np.random.Generator) -> None:
        """Nothing to randomize (the scene calls ``after_step`` at the end of its reset, which places the board)."""

    def after_step(self, scene) -> None:
        """Move the board to the TCP and recompute the scene's kinematics, so the next render shows it there."""
        from lerobot_hep.envs.headless_mujoco import mujoco  # already imported by the scene

        base_t_body = self.base_T_board(scene) @ _BOARD_T_BODY
        mocap = scene.model.body(self.body).mocapid[0]
        scene.data.mocap_pos[mocap] = base_t_body[:3, 3]
        mujoco.mju_mat2Quat(scene.data.mocap_quat[mocap], base_t_body[:3, :3].ravel())
        mujoco.mj_forward(scene.model, scene.data)


class SimWorld:
    """The shared scene. ``task``: a ``lerobot_hep.sim.tasks`` name or "" for the bare robot."""

    def __init__(self, task: str = "pick_lift", image_size: tuple[int, int] = (96, 128), seed: int = 0,
                 depth_noise: bool = False):
        self.task_name = task
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.seed = seed
        self.depth_noise = depth_noise
        self._scene = None
        self._held_board: HeldBoard | None = None
        self._pending_arm: tuple[np.ndarray, np.ndarray] | None = None
        self._pending_gripper: float | None = None
        self.steps = 0
        # injected faults
        self.connection_lost = False
        self.protective_stop = False
        self.emergency_stop = False

    @property
    def scene(self):
        if self._scene is None:
            from lerobot_hep.sim.scene import UR5eScene
            from lerobot_hep.sim.tasks import make_task

            task = self._held_board or (make_task(self.task_name) if self.task_name else None)
            self._scene = UR5eScene(task, self.image_size)
            self._scene.reset(self.seed)
            self._hold_target = self._scene.ee_pose()
            self._gripper_target = 0.0
        return self._scene

    def hold_board(self, board: CharucoBoardSpec, tcp_T_board=SIM_TCP_T_BOARD) -> HeldBoard:  # noqa: N803
        """Put ``board`` in the gripper at ``tcp_T_board`` (4, 4, board frame -> TCP frame), as for a camera
        calibration. Only in the bare scene (``task=""``) and before the scene is built (before ``connect``)."""
        if self.task_name:
            raise ValueError(f"hold_board needs the bare scene (task=''), not task {self.task_name!r}")
        if self._scene is not None:
            raise RuntimeError("hold_board must be called before the scene is built (before the robot connects)")
        self._held_board = HeldBoard(board, tcp_T_board)
        return self._held_board

    def reset(self, seed: int | None = None) -> None:
        self.scene.reset(self.seed if seed is None else seed)
        self._pending_arm = self._pending_gripper = None
        self._hold_target = self.scene.ee_pose()
        self._gripper_target = 0.0

    def command_arm(self, pos, rot) -> None:
        self._pending_arm = (np.asarray(pos, float).copy(), np.asarray(rot, float).copy())

    def command_gripper(self, closing: float) -> None:
        self._pending_gripper = float(closing)

    def hold(self) -> None:
        """Drop any pending command and keep the current pose (what servoStop does on the real arm)."""
        self._pending_arm = None
        self._pending_gripper = None
        if self._scene is not None:
            self._hold_target = self._scene.ee_pose()

    def sync(self) -> None:
        """Advance one control period if a command is pending."""
        if self._pending_arm is None and self._pending_gripper is None:
            return
        scene = self.scene
        if self._pending_arm is not None:
            self._hold_target = self._pending_arm
        if self._pending_gripper is not None:
            self._gripper_target = self._pending_gripper
        pos, rot = self._hold_target
        scene.set_ee_target(pos, rot, self._gripper_target)
        scene.step_control()
        self._pending_arm = self._pending_gripper = None
        self.steps += 1

    def camera_names(self) -> tuple[str, ...]:
        from lerobot_hep.sim.constants import CAMERAS

        return tuple(CAMERAS)

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()


class SimArm(ConnectionFlag, ArmBackend):
    """The scene's UR5e behind the RTDE-like interface; ``fault_after`` steps an injected fault becomes active."""

    def __init__(self, world: SimWorld, fault: str = "", fault_after: int = -1):
        self.world = world
        self.fault, self.fault_after = fault, fault_after
        self.stop_calls = 0

    def connect(self) -> None:
        self.world.scene  # noqa: B018  build the scene now (slow part), not in the control loop
        self.world.connection_lost = False
        super().connect()

    @property
    def is_connected(self) -> bool:
        return self._connected and not self.world.connection_lost

    def _apply_scripted_fault(self) -> None:
        if self.fault and 0 <= self.fault_after <= self.world.steps:
            if self.fault == "connection_lost":
                self.world.connection_lost = True
            elif self.fault == "protective_stop":
                self.world.protective_stop = True
            elif self.fault == "emergency_stop":
                self.world.emergency_stop = True

    def _check(self) -> None:
        self._apply_scripted_fault()
        if not self.is_connected:
            raise ConnectionLostError("simulated RTDE connection lost")

    def tcp_pose(self):
        self._check()
        self.world.sync()
        return self.world.scene.ee_pose()

    def joint_positions(self):
        self._check()
        self.world.sync()
        return self.world.scene.joint_positions()

    def servo_pose(self, pos, rot) -> None:
        self._check()
        if self.world.protective_stop or self.world.emergency_stop:
            return  # a stopped controller ignores motion commands
        self.world.command_arm(pos, rot)

    def stop(self) -> None:
        self.stop_calls += 1
        self.world.hold()

    def status(self) -> ArmStatus:
        self._apply_scripted_fault()
        return ArmStatus(self.is_connected, self.world.protective_stop, self.world.emergency_stop)

    # fault injection for tests
    def inject(self, fault: str) -> None:
        """``"connection_lost"``, ``"protective_stop"`` or ``"emergency_stop"`` now."""
        setattr(self.world, fault, True)


class SimGripper(ConnectionFlag, GripperBackend):
    def __init__(self, world: SimWorld):
        self.world = world

    def position(self) -> float:
        self.world.sync()
        return self.world.scene.gripper_position()

    def move(self, closing: float) -> None:
        self.world.command_gripper(closing)


class SimRGBDCamera(ConnectionFlag, RGBDCameraBackend):
    """``UR5eScene.render_rgbd`` of camera ``name``; optional D455-like depth noise (pointcloud.add_depth_noise).

    ``freeze()`` makes every later read return the last frame with its old timestamp (a hung camera).
    """

    def __init__(self, world: SimWorld, name: str, image_size: tuple[int, int] | None = None,
                 serial: str | None = None, depth_noise: bool = False, seed: int = 0):
        self.world = world
        self.name = name
        self.serial = serial or f"sim-{name}"
        self.height, self.width = image_size or world.image_size
        self.depth_noise = depth_noise
        self._seed = seed
        self._frozen = False
        self._last: CameraFrame | None = None
        self._generator = None

    def connect(self) -> None:
        import torch

        self.world.scene.model.camera(self.name)  # KeyError early for a wrong camera name
        self._generator = torch.Generator().manual_seed(self._seed)
        super().connect()
        # as a RealSense's connect waits for its first frameset: the first render (the renderer's set-up) happens
        # here, not inside the first recorded episode's clock
        self.read()

    @property
    def intrinsics(self) -> np.ndarray:
        return self.world.scene.camera_intrinsics(self.name, (self.height, self.width))

    def cam_to_base(self) -> np.ndarray:
        """Ground-truth extrinsics (what calibration should recover)."""
        return self.world.scene.camera_to_base(self.name)

    def freeze(self) -> None:
        self._frozen = True

    def read(self) -> CameraFrame:
        if self._frozen and self._last is not None:
            return self._last
        self.world.sync()
        rgb, depth = self.world.scene.render_rgbd(self.name, (self.height, self.width))
        if self.depth_noise:
            from lerobot_hep.pointcloud import add_depth_noise

            depth = add_depth_noise(depth, self._generator).nan_to_num(0.0).numpy()
        self._last = CameraFrame(rgb, depth.astype(np.float32), time.monotonic(), {"step": self.world.steps})
        return self._last


class SimSpaceMouse(ConnectionFlag, SpaceMouseBackend):
    """Scripted twists (deterministic in the read index), with injectable faults.

    ``script="sweep"``: a slow horizontal circle with a small vertical bob and yaw wiggle; the gripper button is
    pressed for one read every ``button_period`` reads. ``"still"``: zero axes.
    ``disconnect_after``: the ``n``-th read (0-based) and all later raise TeleopDisconnectedError.
    ``nan_after`` / ``nan_count``: that many reads starting there return NaN axes.
    """

    def __init__(self, script: str = "sweep", disconnect_after: int = -1, nan_after: int = -1, nan_count: int = 1,
                 button_period: int = 12, period: int = 40):
        if script not in ("sweep", "still"):
            raise ValueError(f"unknown SpaceMouse script {script!r} (use 'sweep' or 'still')")
        self.script = script
        self.disconnect_after, self.nan_after, self.nan_count = disconnect_after, nan_after, nan_count
        self.button_period, self.period = button_period, period
        self.reads = 0

    def axes_at(self, i: int) -> np.ndarray:
        if self.script == "still":
            return np.zeros(6)
        a = 2 * math.pi * i / self.period
        return np.array([0.6 * math.cos(a), 0.6 * math.sin(a), 0.4 * math.sin(2 * a), 0.0, 0.0, 0.3 * math.sin(a)])

    def read(self) -> SpaceMouseState:
        i = self.reads
        self.reads += 1
        if not self._connected or (0 <= self.disconnect_after <= i):
            self._connected = False
            raise TeleopDisconnectedError(f"simulated SpaceMouse disconnected at read {i}")
        axes = self.axes_at(i)
        if 0 <= self.nan_after <= i < self.nan_after + self.nan_count:
            axes = np.full(6, np.nan)
        pressed = int(self.script == "sweep" and i % self.button_period == self.button_period - 1)
        return SpaceMouseState(axes, (pressed, 0), time.monotonic())


def ground_truth_calibration(cameras: dict) -> Calibration:
    """The exact extrinsics + intrinsics of connected :class:`SimRGBDCamera`s, as a calibration file would hold."""
    from .calibration import Calibration, CameraCalibration

    cams = {c.serial: CameraCalibration(c.serial, name, c.cam_to_base(), c.intrinsics, (c.height, c.width),
                                        {"method": "sim_ground_truth"}) for name, c in cameras.items()}
    return Calibration(cams, base_frame="sim_base")
