"""Safety layer between any command source (SpaceMouse, policy) and the arm.

``clamp_command`` bounds every target: into the workspace box, then at most ``max_linear_speed * period`` metres
and ``max_angular_speed * period`` radians away from the *measured* TCP pose (not the previous target, so a
lagging arm can never be commanded further ahead, whatever the call rate, and the first command after connect
starts from where the arm really is: a far target becomes a ramp of bounded steps, never a jump).
``check_tcp_in_workspace`` refuses a connect while the measured TCP is outside the box, naming axis and distance.
``SafetyMonitor`` turns controller status and camera frame ages into faults: it stops the arm first, latches the
fault (every later command is refused until reconnect) and raises an error that names it.

Where the box and the speed limits come from: ``UR5eConfig`` (explicit ``--robot.workspace_min/max``,
``--robot.max_linear/angular_speed`` or a robot-cell file, ``lerobot_hep.real.cell``; the MuJoCo scene's box only
with ``backend="sim"``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_hep.policy.geometry import project_to_so3

from .devices import ArmBackend, CameraFrame
from .errors import (
    ConnectionLostError,
    EmergencyStopError,
    InvalidCommandError,
    OutsideWorkspaceError,
    ProtectiveStopError,
    SafetyFault,
    StaleFrameError,
)

logger = logging.getLogger(__name__)
AXES = ("x", "y", "z")
# At connect the measured TCP may be this far outside the box (servo tracking error after stopping on a face); the
# first command pulls it back inside.
CONNECT_TOLERANCE_M = 0.005


@dataclass(frozen=True)
class SafetyLimits:
    """Workspace box (base frame, metres) for the TCP, speed limits and the camera frame age limit."""

    workspace_min: tuple[float, float, float]
    workspace_max: tuple[float, float, float]
    max_linear_speed: float = 0.25  # m/s
    max_angular_speed: float = 1.0  # rad/s
    control_period_s: float = 0.1
    max_frame_age_s: float = 0.5

    def __post_init__(self):
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (lo < hi).all():
            raise ValueError(f"workspace box must satisfy min < max per axis, got {self.workspace_min} .. "
                             f"{self.workspace_max}")
        if self.max_linear_speed <= 0 or self.max_angular_speed <= 0 or self.control_period_s <= 0:
            raise ValueError("speed limits and control period must be positive")


@dataclass
class ClampResult:
    pos: np.ndarray
    rot: np.ndarray
    gripper: float
    clamped_workspace: bool
    clamped_linear: bool
    clamped_angular: bool


def clamp_command(pos, rot, gripper, ref_pos, ref_rot, limits: SafetyLimits) -> ClampResult:
    """Bound a TCP target ``(pos (3,), rot (3, 3), gripper)`` relative to the measured pose ``(ref_pos, ref_rot)``.

    Raises InvalidCommandError for non-finite input. The rotation is projected to SO(3) first; the angular step is
    limited along the geodesic (slerp), the linear step along the straight line. The position returned is always
    inside the box.
    """
    pos = np.asarray(pos, dtype=np.float64).reshape(3)
    rot = np.asarray(rot, dtype=np.float64).reshape(3, 3)
    if not (np.isfinite(pos).all() and np.isfinite(rot).all() and np.isfinite(gripper)):
        raise InvalidCommandError(f"non-finite command: pos={pos.tolist()}, gripper={gripper}")
    ref_pos = np.asarray(ref_pos, dtype=np.float64).reshape(3)
    ref_rot = np.asarray(ref_rot, dtype=np.float64).reshape(3, 3)
    boxed = np.clip(pos, limits.workspace_min, limits.workspace_max)
    clamped_ws = bool(np.any(boxed != pos))
    # The step starts from the measured pose; one measured just outside the box (servo tracking error at a face, at
    # most CONNECT_TOLERANCE_M at connect) starts from its projection into the box, and that distance is taken from
    # the step, so the target is inside the box and within the step limit of the measured pose (the box wins only
    # if the arm is measured further outside than one step).
    start = np.clip(ref_pos, limits.workspace_min, limits.workspace_max)
    max_step = limits.max_linear_speed * limits.control_period_s
    budget = max(max_step - float(np.linalg.norm(start - ref_pos)), 0.0)
    step = boxed - start
    dist = float(np.linalg.norm(step))
    clamped_lin = dist > budget
    out_pos = start + step * (budget / dist) if clamped_lin else boxed
    rot = project_to_so3(rot)
    delta = Rotation.from_matrix(rot @ ref_rot.T).as_rotvec()
    angle = float(np.linalg.norm(delta))
    max_angle = limits.max_angular_speed * limits.control_period_s
    clamped_ang = angle > max_angle
    out_rot = Rotation.from_rotvec(delta * (max_angle / angle)).as_matrix() @ ref_rot if clamped_ang else rot
    return ClampResult(out_pos, out_rot, float(np.clip(gripper, 0.0, 1.0)), clamped_ws, clamped_lin, clamped_ang)


def workspace_violations(pos, workspace_min, workspace_max, tolerance: float = 0.0) -> list[str]:
    """One sentence per axis on which the TCP position ``pos`` is more than ``tolerance`` metres outside the box,
    e.g. ``"TCP z=0.512 m is 0.112 m above the workspace box's max z=0.400 m"``; empty when inside."""
    out = []
    for axis, p, lo, hi in zip(AXES, np.asarray(pos, float).reshape(3), workspace_min, workspace_max, strict=True):
        if p < lo - tolerance:
            out.append(f"TCP {axis}={p:.3f} m is {lo - p:.3f} m below the workspace box's min {axis}={lo:.3f} m")
        elif p > hi + tolerance:
            out.append(f"TCP {axis}={p:.3f} m is {p - hi:.3f} m above the workspace box's max {axis}={hi:.3f} m")
    return out


def check_tcp_in_workspace(pos, limits: SafetyLimits, tolerance: float = CONNECT_TOLERANCE_M) -> None:
    """Raise OutsideWorkspaceError naming every axis and distance when the measured TCP ``pos`` is outside the box
    (by more than ``tolerance``). Called on connect, before anything can move."""
    bad = workspace_violations(pos, limits.workspace_min, limits.workspace_max, tolerance)
    if bad:
        raise OutsideWorkspaceError(
            "; ".join(bad) + ". Jog the arm inside the box (pendant or freedrive) before connecting; if the box is "
            "wrong, fix robot.workspace_min/max or the robot cell file (docs/hardware.md, section 6)")


class SafetyMonitor:
    """Latches faults and stops the arm.

    Args:
        limits: the :class:`SafetyLimits`.
        arm: the arm to stop on any fault.
        clock: time source for frame ages (``time.monotonic``, the cameras' clock).
    """

    def __init__(self, limits: SafetyLimits, arm: ArmBackend, clock: Callable[[], float] = time.monotonic):
        self.limits = limits
        self.arm = arm
        self.clock = clock
        self.fault: SafetyFault | None = None

    def halt(self) -> None:
        """Stop the arm, never raising (used on every error path)."""
        try:
            self.arm.stop()
        except Exception as e:  # noqa: BLE001  stopping must not mask the original fault
            logger.error("arm.stop() failed while handling a fault: %s", e)

    def trip(self, fault: SafetyFault) -> None:
        """Stop, latch and raise ``fault``."""
        self.halt()
        if self.fault is None:
            self.fault = fault
        logger.error("SAFETY STOP: %s", fault)
        raise fault

    def raise_if_faulted(self) -> None:
        if self.fault is not None:
            raise type(self.fault)(f"{self.fault} (latched: reconnect the robot to clear)")

    def check_arm(self) -> None:
        """Raise ConnectionLostError / EmergencyStopError / ProtectiveStopError from the controller status."""
        self.raise_if_faulted()
        try:
            st = self.arm.status()
        except ConnectionLostError as e:
            self.trip(e)
        except Exception as e:  # noqa: BLE001  any RTDE read failure means we lost the controller
            self.trip(ConnectionLostError(f"reading the arm status failed: {e!r}"))
        if not st.connected:
            self.trip(ConnectionLostError("RTDE connection to the arm lost"))
        if st.emergency_stop:
            self.trip(EmergencyStopError("emergency stop is active"))
        if st.protective_stop:
            self.trip(ProtectiveStopError("protective stop reported by the controller"))

    def check_frames(self, frames: Mapping[str, CameraFrame]) -> None:
        """Raise StaleFrameError naming every camera whose latest frame is older than ``max_frame_age_s``."""
        now = self.clock()
        age = {name: now - f.timestamp for name, f in frames.items()}
        stale = {name: a for name, a in age.items() if a > self.limits.max_frame_age_s}
        if stale:
            ages = ", ".join(f"{n}: {a:.2f} s" for n, a in stale.items())
            self.trip(StaleFrameError(f"stale camera frames ({ages} > {self.limits.max_frame_age_s} s)"))

    def reset(self) -> None:
        self.fault = None
