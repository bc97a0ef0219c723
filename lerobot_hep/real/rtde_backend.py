"""UR5e over RTDE (``ur_rtde``) and the Robotiq 2F-85 through the UR controller's gripper socket (port 63352).

``ur_rtde`` is imported inside :meth:`RTDEArm.connect` only. RTDE poses are ``[x, y, z, rx, ry, rz]`` (axis-angle)
in the controller's base frame; ``base_yaw`` rotates them about z into the HEP base frame (the controller's
"base" frame and the URDF ``base_link`` differ by 180 degrees: pick the one your calibration uses and keep it).

Servo streaming: every control period one ``servoL(pose, speed, accel, time, lookahead_time, gain)`` call.
``time`` = the control period (0.1 s at 10 Hz): the controller interpolates to the target over that time;
``lookahead_time`` (0.03-0.2 s) smooths the trajectory by predicting ahead (larger = smoother, more lag);
``gain`` (100-2000) is the proportional gain of the position servo (higher = stiffer tracking, more jerk).
``speed``/``accel`` are ignored by servoL in current firmware but must be passed.
"""

from __future__ import annotations

import logging
import socket
import threading

import numpy as np
from scipy.spatial.transform import Rotation

from .devices import ArmBackend, ArmStatus, GripperBackend
from .errors import ConnectionLostError

logger = logging.getLogger(__name__)


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class RTDEArm(ArmBackend):
    def __init__(self, robot_ip: str, frequency: float = 500.0, servo_time: float = 0.1,
                 lookahead_time: float = 0.1, gain: float = 300.0, speed: float = 0.25, accel: float = 0.5,
                 base_yaw: float = 0.0, watchdog_min_hz: float = 0.0):
        self.robot_ip = robot_ip
        self.frequency = frequency
        self.servo_time, self.lookahead_time, self.gain = servo_time, lookahead_time, gain
        self.speed, self.accel = speed, accel
        self._to_hep = _rz(base_yaw)  # controller base -> HEP base
        self.watchdog_min_hz = watchdog_min_hz
        self._c = self._r = None

    def connect(self) -> None:
        try:
            import rtde_control
            import rtde_receive
        except ImportError as e:
            raise ImportError("the 'rtde' backend needs ur_rtde: pip install ur-rtde") from e
        self._r = rtde_receive.RTDEReceiveInterface(self.robot_ip, self.frequency)
        self._c = rtde_control.RTDEControlInterface(self.robot_ip, self.frequency)
        if self.watchdog_min_hz > 0 and hasattr(self._c, "setWatchdog"):
            # the controller protective-stops the arm if our commands stop arriving (process hang)
            self._c.setWatchdog(self.watchdog_min_hz)

    def disconnect(self) -> None:
        for iface in (self._c, self._r):
            if iface is None:
                continue
            try:
                if iface is self._c:
                    iface.stopScript()
                iface.disconnect()
            except Exception as e:  # noqa: BLE001  best effort on the way out
                logger.warning("RTDE disconnect: %s", e)
        self._c = self._r = None

    @property
    def is_connected(self) -> bool:
        try:
            return bool(self._r is not None and self._c is not None and self._r.isConnected() and self._c.isConnected())
        except Exception:  # noqa: BLE001
            return False

    def _receive(self):
        if self._r is None:
            raise ConnectionLostError("RTDE receive interface not connected")
        return self._r

    def tcp_pose(self):
        try:
            p = np.asarray(self._receive().getActualTCPPose(), dtype=np.float64)
        except ConnectionLostError:
            raise
        except Exception as e:  # noqa: BLE001
            raise ConnectionLostError(f"RTDE getActualTCPPose failed: {e!r}") from e
        rot = self._to_hep @ Rotation.from_rotvec(p[3:6]).as_matrix()
        return self._to_hep @ p[:3], rot

    def joint_positions(self):
        return np.asarray(self._receive().getActualQ(), dtype=np.float64)

    def servo_pose(self, pos, rot) -> None:
        if self._c is None:
            raise ConnectionLostError("RTDE control interface not connected")
        back = self._to_hep.T
        pose = np.concatenate([back @ np.asarray(pos), Rotation.from_matrix(back @ np.asarray(rot)).as_rotvec()])
        ok = self._c.servoL(pose.tolist(), self.speed, self.accel, self.servo_time, self.lookahead_time, self.gain)
        if ok is False:
            raise ConnectionLostError("servoL was rejected (control script not running?)")
        if self.watchdog_min_hz > 0 and hasattr(self._c, "kickWatchdog"):
            self._c.kickWatchdog()

    def stop(self) -> None:
        if self._c is None:
            return
        try:
            self._c.servoStop(2.0)
        except Exception:  # noqa: BLE001  older ur_rtde: no servoStop
            try:
                self._c.stopL(2.0)
            except Exception as e:  # noqa: BLE001
                logger.error("RTDE stop failed: %s", e)

    def status(self) -> ArmStatus:
        r = self._receive()
        return ArmStatus(self.is_connected, bool(r.isProtectiveStopped()), bool(r.isEmergencyStopped()))


class RobotiqSocketGripper(GripperBackend):
    """Robotiq 2F-85 via the Robotiq URCap's socket server on the UR controller (``SET``/``GET`` ASCII protocol).

    Closing ``c`` in [0, 1] maps to ``POS = round(255 c)`` (0 = fully open, 255 = fully closed).
    """

    def __init__(self, host: str, port: int = 63352, speed: int = 255, force: int = 100, timeout: float = 2.0):
        self.host, self.port, self.speed, self.force, self.timeout = host, port, speed, force, timeout
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    def _cmd(self, line: str) -> str:
        if self._sock is None:
            raise ConnectionLostError("gripper socket not connected")
        with self._lock:
            try:
                self._sock.sendall((line + "\n").encode())
                return self._sock.recv(1024).decode().strip()
            except OSError as e:
                raise ConnectionLostError(f"gripper socket {self.host}:{self.port}: {e}") from e

    def connect(self) -> None:
        self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        if self._cmd("GET ACT") != "ACT 1":  # activate once after power-up (the gripper opens and closes fully)
            self._cmd("SET ACT 1")
        self._cmd("SET GTO 1")
        self._cmd(f"SET SPE {int(self.speed)}")
        self._cmd(f"SET FOR {int(self.force)}")

    def disconnect(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    @property
    def is_connected(self) -> bool:
        return self._sock is not None

    def position(self) -> float:
        reply = self._cmd("GET POS")
        try:
            return int(reply.split()[-1]) / 255.0
        except (ValueError, IndexError) as e:
            raise ConnectionLostError(f"unexpected gripper reply {reply!r}") from e

    def move(self, closing: float) -> None:
        self._cmd(f"SET POS {int(round(255 * min(max(float(closing), 0.0), 1.0)))}")
