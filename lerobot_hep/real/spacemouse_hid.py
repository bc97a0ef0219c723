"""3Dconnexion SpaceMouse over HID via ``pyspacemouse`` (imported in ``connect``).

pyspacemouse < 2 exposes module functions (``open()`` -> bool, ``read()``); newer versions return a device object
from ``open()``: both are handled. Axis values are in [-1, 1]: x right, y forward, z up, roll, pitch, yaw.
"""

from __future__ import annotations

import time

import numpy as np

from .devices import SpaceMouseBackend, SpaceMouseState
from .errors import TeleopDisconnectedError


class PySpaceMouse(SpaceMouseBackend):
    def __init__(self, device: str | None = None):
        self.device = device
        self._dev = None
        self._mod = None

    def connect(self) -> None:
        try:
            import pyspacemouse
        except ImportError as e:
            raise ImportError("the 'hid' SpaceMouse backend needs pyspacemouse: pip install pyspacemouse") from e
        self._mod = pyspacemouse
        dev = pyspacemouse.open(device=self.device) if self.device else pyspacemouse.open()
        if not dev:
            raise TeleopDisconnectedError("no SpaceMouse found (check the udev rule in docs/hardware.md)")
        self._dev = dev if dev is not True else pyspacemouse

    def disconnect(self) -> None:
        if self._dev is not None:
            try:
                close = getattr(self._dev, "close", None)
                if close is not None:
                    close()
            finally:
                self._dev = None

    @property
    def is_connected(self) -> bool:
        return self._dev is not None

    def read(self) -> SpaceMouseState:
        if self._dev is None:
            raise TeleopDisconnectedError("SpaceMouse not connected")
        try:
            s = self._dev.read()
        except Exception as e:  # noqa: BLE001  HID errors mean the device is gone
            self._dev = None
            raise TeleopDisconnectedError(f"SpaceMouse read failed: {e!r}") from e
        if s is None:
            raise TeleopDisconnectedError("SpaceMouse returned no state")
        axes = np.array([s.x, s.y, s.z, s.roll, s.pitch, s.yaw], dtype=np.float64)
        return SpaceMouseState(axes, tuple(int(b) for b in getattr(s, "buttons", ())), time.monotonic())
