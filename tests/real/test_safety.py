"""clamp_command and SafetyMonitor on synthetic inputs."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hep.real.devices import ArmBackend, ArmStatus, CameraFrame
from lerobot_hep.real.errors import (
    ConnectionLostError,
    EmergencyStopError,
    InvalidCommandError,
    ProtectiveStopError,
    StaleFrameError,
)
from lerobot_hep.real.safety import SafetyLimits, SafetyMonitor, clamp_command

LIM = SafetyLimits((0.2, -0.3, 0.02), (0.8, 0.3, 0.45), max_linear_speed=0.2, max_angular_speed=1.0,
                   control_period_s=0.1, max_frame_age_s=0.2)
DOWN = np.diag([1.0, -1.0, -1.0])
HOME = np.array([0.5, 0.0, 0.3])


def test_inside_small_step_passes_unchanged():
    res = clamp_command(HOME + [0.01, 0, 0], DOWN, 0.7, HOME, DOWN, LIM)
    np.testing.assert_allclose(res.pos, HOME + [0.01, 0, 0])
    np.testing.assert_allclose(res.rot, DOWN, atol=1e-12)
    assert not (res.clamped_workspace or res.clamped_linear or res.clamped_angular) and res.gripper == 0.7


def test_out_of_workspace_is_clamped_to_the_box():
    ref = np.array([0.79, 0.29, 0.03])
    res = clamp_command([1.5, 0.9, -0.4], DOWN, 2.0, ref, DOWN, LIM)
    assert res.clamped_workspace and res.gripper == 1.0
    np.testing.assert_allclose(res.pos, [0.8, 0.3, 0.02])


def test_linear_step_limited_to_speed_times_period():
    res = clamp_command(HOME + [0.0, 0.25, 0.0], DOWN, 0.0, HOME, DOWN, LIM)
    assert res.clamped_linear
    np.testing.assert_allclose(res.pos, HOME + [0.0, 0.02, 0.0], atol=1e-12)


def test_angular_step_limited_along_the_geodesic():
    target = Rotation.from_euler("z", 90, degrees=True).as_matrix() @ DOWN
    res = clamp_command(HOME, target, 0.0, HOME, DOWN, LIM)
    assert res.clamped_angular
    rel = Rotation.from_matrix(res.rot @ DOWN.T).as_rotvec()
    np.testing.assert_allclose(rel, [0.0, 0.0, 0.1], atol=1e-9)  # 1 rad/s * 0.1 s about +z


@pytest.mark.parametrize("bad", [[math.nan, 0, 0.3], [0.5, math.inf, 0.3]])
def test_non_finite_command_rejected(bad):
    with pytest.raises(InvalidCommandError):
        clamp_command(bad, DOWN, 0.0, HOME, DOWN, LIM)


def test_invalid_limits_rejected():
    with pytest.raises(ValueError):
        SafetyLimits((0.5, 0, 0), (0.4, 1, 1))


class FakeArm(ArmBackend):
    def __init__(self):
        self.st = ArmStatus(True)
        self.stops = 0

    def connect(self): ...
    def disconnect(self): ...
    @property
    def is_connected(self):
        return self.st.connected
    def tcp_pose(self):
        return HOME, DOWN
    def joint_positions(self):
        return np.zeros(6)
    def servo_pose(self, pos, rot): ...
    def stop(self):
        self.stops += 1
    def status(self):
        return self.st


@pytest.mark.parametrize("status,err", [(ArmStatus(False), ConnectionLostError),
                                        (ArmStatus(True, protective_stop=True), ProtectiveStopError),
                                        (ArmStatus(True, emergency_stop=True), EmergencyStopError)])
def test_monitor_stops_latches_and_names_the_fault(status, err):
    arm = FakeArm()
    mon = SafetyMonitor(LIM, arm)
    mon.check_arm()
    assert arm.stops == 0
    arm.st = status
    with pytest.raises(err):
        mon.check_arm()
    assert arm.stops == 1
    arm.st = ArmStatus(True)
    with pytest.raises(err, match="latched"):  # stays faulted until reset (reconnect)
        mon.check_arm()
    mon.reset()
    mon.check_arm()


def test_monitor_stale_frames():
    arm = FakeArm()
    now = [100.0]
    mon = SafetyMonitor(LIM, arm, clock=lambda: now[0])
    img, depth = np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32)
    frames = {"front": CameraFrame(img, depth, 99.9), "left": CameraFrame(img, depth, 99.95)}
    mon.check_frames(frames)
    now[0] = 100.16  # front is 0.26 s old > 0.2 s
    with pytest.raises(StaleFrameError, match="front: 0.26 s"):
        mon.check_frames(frames)
    assert arm.stops == 1 and isinstance(mon.fault, StaleFrameError)
