"""SpaceMouse teleoperator: twist integration, deadzone, gripper toggle, NaN handling, disconnect, robot link."""

from pathlib import Path

import numpy as np
import pytest

from lerobot_hep.policy.geometry import from_pose10, to_pose10
from lerobot_hep.real.config_spacemouse import SpaceMouseConfig
from lerobot_hep.real.devices import ConnectionFlag, SpaceMouseBackend, SpaceMouseState
from lerobot_hep.real.errors import InvalidTeleopInputError, TeleopDisconnectedError
from lerobot_hep.real.pose import dict_to_pose10
from lerobot_hep.real.spacemouse import SpaceMouse, apply_deadzone

DOWN = np.diag([1.0, -1.0, -1.0])
START = to_pose10([0.5, 0.0, 0.3], DOWN, 0.0).tolist()


class Scripted(ConnectionFlag, SpaceMouseBackend):
    def __init__(self, readings):
        self.readings = list(readings)

    def read(self):
        axes, buttons = self.readings.pop(0)
        return SpaceMouseState(np.asarray(axes, float), buttons)


def teleop(tmp_path, readings=None, **kw):
    cfg = SpaceMouseConfig(backend="sim", calibration_dir=Path(tmp_path), initial_pose=START, deadzone=0.1,
                           translation_scale=0.1, rotation_scale=0.5, axis_map=(0, 1, 2, 3, 4, 5),
                           axis_signs=(1, 1, 1, 1, 1, 1), **kw)
    t = SpaceMouse(cfg)
    if readings is not None:
        t.backend = Scripted(readings)
    t.connect()
    return t


def test_deadzone():
    out = apply_deadzone(np.array([0.05, -0.1, 0.55, -1.0, 1.3, 0.0]), 0.1)
    np.testing.assert_allclose(out, [0.0, 0.0, 0.5, -1.0, 1.0, 0.0])


def test_twist_integrates_position_and_yaw(tmp_path):
    t = teleop(tmp_path, [([1.0, 0, 0, 0, 0, 0], (0,))] * 5 + [([0, 0, 0, 0, 0, 1.0], (0,))] * 4)
    for _ in range(5):
        a = t.get_action()
    pos, rot, g = from_pose10(dict_to_pose10(a))
    np.testing.assert_allclose(pos, [0.5 + 5 * 0.1 * 0.1, 0.0, 0.3], atol=1e-12)  # 0.1 m/s for 0.5 s
    for _ in range(4):
        a = t.get_action()
    pos2, rot2, _ = from_pose10(dict_to_pose10(a))
    np.testing.assert_allclose(pos2, pos, atol=1e-12)
    yaw = np.arctan2((rot2 @ rot.T)[1, 0], (rot2 @ rot.T)[0, 0])
    assert abs(yaw - 4 * 0.5 * 0.1) < 1e-9  # world-z rotation at 0.5 rad/s for 0.4 s
    assert g == 0.0


def test_button_toggles_gripper_on_press(tmp_path):
    seq = [((0,) * 6, (1,)), ((0,) * 6, (1,)), ((0,) * 6, (0,)), ((0,) * 6, (1,))]
    t = teleop(tmp_path, seq)
    grips = [t.get_action()["gripper.pos"] for _ in seq]
    assert grips == [1.0, 1.0, 1.0, 0.0]


def test_nan_twist_holds_then_raises(tmp_path):
    nan = [float("nan")] * 6
    t = teleop(tmp_path, [([1.0, 0, 0, 0, 0, 0], ())] + [(nan, ())] * 3, max_invalid_reads=3)
    a0 = dict_to_pose10(t.get_action())
    for _ in range(2):
        np.testing.assert_array_equal(dict_to_pose10(t.get_action()), a0)  # held, finite
    with pytest.raises(InvalidTeleopInputError):
        t.get_action()


def test_sim_disconnect_raises(tmp_path):
    t = teleop(tmp_path, sim_disconnect_after=3)
    for _ in range(3):
        assert np.isfinite(dict_to_pose10(t.get_action())).all()
    with pytest.raises(TeleopDisconnectedError):
        t.get_action()
    assert not t.is_connected


def test_needs_a_start_pose(tmp_path):
    t = SpaceMouse(SpaceMouseConfig(backend="sim", calibration_dir=Path(tmp_path)))
    t.connect()
    with pytest.raises(RuntimeError, match="start pose"):
        t.get_action()


def test_follows_the_robot_and_cannot_wind_up(make_robot, tmp_path):
    robot = make_robot()
    robot.connect()
    t = SpaceMouse(SpaceMouseConfig(backend="sim", calibration_dir=Path(tmp_path), sim_script="still"))
    t.backend = Scripted([([0, 0, -1.0, 0, 0, 0], ())] * 40)  # push down hard, into the table
    t.connect()
    start = dict_to_pose10(robot.get_observation())
    first = dict_to_pose10(t.get_action())
    np.testing.assert_allclose(first[:2], start[:2], atol=1e-6)  # started from the robot's pose
    robot.send_action(t.get_action())
    for _ in range(38):
        robot.get_observation()
        a = dict_to_pose10(t.get_action())
        robot.send_action(dict(zip(robot.action_features, a, strict=True)))
    zmin = robot.config.workspace_min[2]
    assert zmin - 0.1 * 0.1 - 1e-9 <= a[2] < zmin  # the target leads the clamped one by one step only
    robot.get_observation()
    assert abs(robot.get_observation()["z.pos"] - zmin) < 0.01
