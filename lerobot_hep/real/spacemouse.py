"""The ``spacemouse`` LeRobot teleoperator: a 6-DoF twist integrated into an absolute pose10 target.

Output keys are exactly ``ur5e``'s action keys (``lerobot_hep.real.pose.POSE10_KEYS``). Each ``get_action``:
read the device -> deadzone / axis map / scale -> ``p += v dt``, ``R = exp([w] dt) R`` (angular velocity in the
base frame, so yaw spins about world z) -> gripper toggled on a button press. ``dt = 1 / fps`` (the record rate),
not wall-clock time, so a recorded action is a deterministic function of the readings.
NaN/inf readings hold the target; ``max_invalid_reads`` in a row raise InvalidTeleopInputError. A lost device
raises TeleopDisconnectedError, which ends lerobot-record cleanly (saved episodes stay intact, the robot stops).
"""

from __future__ import annotations

import logging

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError
from scipy.spatial.transform import Rotation

from lerobot_hep.policy.geometry import from_pose10, to_pose10

from . import link
from .config_spacemouse import SpaceMouseConfig
from .devices import SpaceMouseBackend
from .errors import InvalidTeleopInputError, TeleopDisconnectedError
from .pose import POSE10_KEYS, pose10_to_dict

logger = logging.getLogger(__name__)


def apply_deadzone(axes: np.ndarray, deadzone: float) -> np.ndarray:
    """Zero ``|a| <= deadzone`` and rescale the rest so the output is continuous and reaches 1 at full deflection."""
    mag = np.clip((np.abs(axes) - deadzone) / (1.0 - deadzone), 0.0, None)
    return np.sign(axes) * np.minimum(mag, 1.0)


def make_spacemouse_backend(cfg: SpaceMouseConfig) -> SpaceMouseBackend:
    if cfg.backend == "sim":
        from .sim_backends import SimSpaceMouse

        return SimSpaceMouse(cfg.sim_script, cfg.sim_disconnect_after, cfg.sim_nan_after, cfg.sim_nan_count)
    from .spacemouse_hid import PySpaceMouse

    return PySpaceMouse(cfg.device)


class SpaceMouse(Teleoperator):
    config_class = SpaceMouseConfig
    name = "spacemouse"

    def __init__(self, config: SpaceMouseConfig):
        super().__init__(config)
        self.config = config
        self.backend = make_spacemouse_backend(config)
        self.dt = 1.0 / config.fps
        self._target: np.ndarray | None = None
        self._gripper = 0.0
        self._prev_buttons: tuple[int, ...] = ()
        self._invalid = 0

    @property
    def action_features(self) -> dict:
        return {k: float for k in POSE10_KEYS}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self.backend.is_connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def connect(self, calibrate: bool = True) -> None:
        if self.backend.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} already connected")
        self.backend.connect()
        self._target = None
        self._invalid = 0

    def disconnect(self) -> None:
        try:
            self.backend.disconnect()
        except Exception as e:  # noqa: BLE001
            logger.error("SpaceMouse disconnect: %s", e)

    def send_feedback(self, feedback: dict) -> None:
        pass

    def _start_pose(self) -> np.ndarray:
        robot_target = link.current_target()
        if robot_target is not None:
            return robot_target
        if self.config.initial_pose is not None:
            return np.asarray(self.config.initial_pose, dtype=np.float64)
        raise RuntimeError(
            "SpaceMouse needs a start pose: connect a ur5e robot in the same process (lerobot-record / "
            "-teleoperate do) or set --teleop.initial_pose=[x,y,z,r00,r10,r01,r11,r02,r12,gripper]"
        )

    def twist(self, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Device axes (6,) -> base-frame ``(v (3,) m/s, w (3,) rad/s)``."""
        cfg = self.config
        a = apply_deadzone(np.asarray(axes, dtype=np.float64), cfg.deadzone)
        mapped = a[list(cfg.axis_map)] * np.asarray(cfg.axis_signs, dtype=np.float64)
        w = mapped[3:] * cfg.rotation_scale if cfg.enable_rotation else np.zeros(3)
        return mapped[:3] * cfg.translation_scale, w

    def get_action(self) -> dict[str, float]:
        if not self.backend.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            state = self.backend.read()
        except TeleopDisconnectedError:
            raise
        except Exception as e:  # noqa: BLE001  any HID failure = device lost
            raise TeleopDisconnectedError(f"SpaceMouse read failed: {e!r}") from e
        if self._target is None:
            self._target = self._start_pose()
            self._gripper = 1.0 if self._target[9] >= 0.5 else 0.0  # a measured closing -> open/closed command
        elif self.config.follow_robot_target:
            robot_target = link.current_target()
            if robot_target is not None:
                self._target = robot_target
        axes = np.asarray(state.axes, dtype=np.float64)
        if axes.shape != (6,) or not np.isfinite(axes).all():
            self._invalid += 1
            logger.warning("SpaceMouse reading %s is invalid (%d in a row): holding the target", axes, self._invalid)
            if self._invalid >= self.config.max_invalid_reads:
                raise InvalidTeleopInputError(f"SpaceMouse sent {self._invalid} invalid readings in a row")
            return pose10_to_dict(np.concatenate([self._target[:9], [self._gripper]]))
        self._invalid = 0
        v, w = self.twist(axes)
        pos, rot, _ = from_pose10(self._target)
        pos = pos + v * self.dt
        rot = Rotation.from_rotvec(w * self.dt).as_matrix() @ rot
        b = self.config.gripper_button
        pressed = len(state.buttons) > b and state.buttons[b]
        was = len(self._prev_buttons) > b and self._prev_buttons[b]
        if pressed and not was:
            self._gripper = 0.0 if self._gripper >= 0.5 else 1.0
        self._prev_buttons = tuple(state.buttons)
        self._target = to_pose10(pos, rot, self._gripper)
        return pose10_to_dict(self._target)
