"""Device boundaries: what the UR5e robot and the SpaceMouse teleoperator need from their hardware.

Each boundary is a small ABC with a real implementation (``rtde_backend``, ``realsense_backend``,
``spacemouse_hid``; their SDKs are imported only inside ``connect``) and a MuJoCo stand-in (``sim_backends``).
Frames: poses in the robot-base frame (metres, z up), camera images row 0 = top.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


class Device(abc.ABC):
    """What every device boundary has: an explicit connection."""

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the connection (must not raise when already disconnected)."""

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...


class ConnectionFlag:
    """Mixin for devices whose connection is just a flag (sim stand-ins, no-op devices); subclasses extend
    ``connect`` with their own set-up."""

    _connected = False

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected


@dataclass
class ArmStatus:
    """Controller state read each control period."""

    connected: bool
    protective_stop: bool = False
    emergency_stop: bool = False


class ArmBackend(Device):
    """An RTDE-like arm: TCP pose in, servo targets out."""

    @abc.abstractmethod
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured TCP pose ``(pos (3,), rot (3, 3))`` in the base frame. Raises ConnectionLostError."""

    @abc.abstractmethod
    def joint_positions(self) -> np.ndarray:
        """(6,) radians, base .. wrist 3."""

    @abc.abstractmethod
    def servo_pose(self, pos: np.ndarray, rot: np.ndarray) -> None:
        """Stream one absolute TCP target (non-blocking, reached within about one control period)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate and hold (servoStop / stopL). Must be safe to call at any time, also when disconnected."""

    @abc.abstractmethod
    def status(self) -> ArmStatus: ...


class GripperBackend(Device):
    """A parallel gripper with a normalized closing command (0 open .. 1 closed)."""

    @abc.abstractmethod
    def position(self) -> float:
        """Measured closing in [0, 1]."""

    @abc.abstractmethod
    def move(self, closing: float) -> None:
        """Command a closing in [0, 1] (non-blocking)."""


@dataclass
class SpaceMouseState:
    """One HID reading: ``axes`` (6,) ``[x, y, z, roll, pitch, yaw]`` in about [-1, 1] (device frame), buttons
    pressed (1) or not (0), host timestamp (s)."""

    axes: np.ndarray
    buttons: tuple[int, ...] = ()
    t: float = 0.0


class SpaceMouseBackend(Device):
    @abc.abstractmethod
    def read(self) -> SpaceMouseState:
        """Latest state. Raises TeleopDisconnectedError when the device is gone."""


@dataclass
class CameraFrame:
    """``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres aligned to colour (0 = invalid),
    ``timestamp`` host ``time.monotonic()`` seconds when the frame arrived."""

    rgb: np.ndarray
    depth: np.ndarray
    timestamp: float
    meta: dict = field(default_factory=dict)


class RGBDCameraBackend(Device):
    """Colour + depth aligned to colour, with the colour stream's pinhole intrinsics read from the device."""

    serial: str
    height: int
    width: int

    @abc.abstractmethod
    def read(self) -> CameraFrame:
        """Latest frame (not necessarily a new one: its timestamp tells the age)."""

    @property
    @abc.abstractmethod
    def intrinsics(self) -> np.ndarray:
        """(3, 3) ``K`` of the (aligned) colour image."""
