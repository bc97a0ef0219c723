"""Intel RealSense (D455) colour + depth aligned to colour via ``pyrealsense2`` (imported in ``connect``).

LeRobot's own RealSense camera reads depth but exposes no intrinsics or alignment, so this uses the SDK directly.
``read`` polls without blocking and returns the latest frame with its arrival time: a hung camera shows up as a
growing frame age, which the safety layer turns into a StaleFrameError.
"""

from __future__ import annotations

import time

import numpy as np

from .devices import CameraFrame, RGBDCameraBackend


class RealSenseRGBD(RGBDCameraBackend):
    def __init__(self, serial: str, width: int = 640, height: int = 480, fps: int = 30, timeout_ms: int = 2000):
        self.serial, self.width, self.height, self.fps, self.timeout_ms = str(serial), width, height, fps, timeout_ms
        self._pipe = self._align = None
        self._k: np.ndarray | None = None
        self._depth_scale = 0.001
        self._last: CameraFrame | None = None

    def connect(self) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as e:
            raise ImportError("RealSense cameras need pyrealsense2: pip install pyrealsense2") from e
        cfg = rs.config()
        cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        cfg.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        self._pipe = rs.pipeline()
        profile = self._pipe.start(cfg)
        self._depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._k = np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]])
        self._align = rs.align(rs.stream.color)
        self._store(self._pipe.wait_for_frames(self.timeout_ms))

    def _store(self, frames) -> None:
        frames = self._align.process(frames)
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            return
        d = np.asanyarray(depth.get_data()).astype(np.float32) * self._depth_scale
        self._last = CameraFrame(np.asanyarray(color.get_data()).copy(), d, time.monotonic(),
                                 {"device_timestamp_ms": color.get_timestamp()})

    def disconnect(self) -> None:
        if self._pipe is not None:
            try:
                self._pipe.stop()
            finally:
                self._pipe = None

    @property
    def is_connected(self) -> bool:
        return self._pipe is not None

    @property
    def intrinsics(self) -> np.ndarray:
        if self._k is None:
            raise RuntimeError(f"RealSense {self.serial} not connected: intrinsics unknown")
        return self._k

    def read(self) -> CameraFrame:
        frames = self._pipe.poll_for_frames()  # non-blocking: an empty frameset is falsy
        if frames:
            self._store(frames)
        if self._last is None:
            raise RuntimeError(f"RealSense {self.serial}: no frame received yet")
        return self._last
