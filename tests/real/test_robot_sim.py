"""The ur5e robot on the MuJoCo backend: observations, clamping, faults, clean disconnect, live point clouds."""

import numpy as np
import pytest

from lerobot_hep.policy.geometry import from_pose10, to_pose10
from lerobot_hep.real.errors import (
    ConnectionLostError,
    InvalidCommandError,
    ProtectiveStopError,
    StaleFrameError,
)
from lerobot_hep.real.pose import POSE10_KEYS, dict_to_pose10, pose10_to_dict


def pose_of(obs):
    return from_pose10(dict_to_pose10(obs))


def step(robot, pos, rot, g=0.0):
    sent = robot.send_action(pose10_to_dict(to_pose10(pos, rot, g)))
    return robot.get_observation(), sent


def test_observation_matches_features(make_robot):
    robot = make_robot()
    robot.connect()
    obs = robot.get_observation()
    assert set(obs) == set(robot.observation_features)
    pos, rot, g = pose_of(obs)
    np.testing.assert_allclose(pos, [0.45, 0.0, 0.30], atol=2e-3)  # the scene's home pose
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-5)
    assert obs["front"].shape == (48, 64, 3) and obs["front"].dtype == np.uint8
    d = obs["front_depth"]
    assert d.shape == (48, 64, 1) and d.dtype == np.uint16
    assert 500 < np.median(d[d > 0]) < 3000  # table / robot 0.5-3 m from the camera, in mm


def test_out_of_workspace_and_speed_clamped(make_robot):
    robot = make_robot(max_linear_speed=0.3)
    robot.connect()
    pos0, rot0, _ = pose_of(robot.get_observation())
    prev = pos0
    for _ in range(25):  # ask for a point far below the table and outside the box
        obs, sent = step(robot, [1.2, -0.9, -0.5], rot0)
        sent_pos = dict_to_pose10(sent)[:3]
        lo, hi = np.array(robot.config.workspace_min), np.array(robot.config.workspace_max)
        assert np.all(sent_pos >= lo - 1e-9) and np.all(sent_pos <= hi + 1e-9)
        assert np.linalg.norm(sent_pos - prev) <= 0.3 * 0.1 + 5e-3  # from the measured pose, at most v dt
        prev = pose_of(obs)[0]
    final = pose_of(robot.get_observation())[0]
    np.testing.assert_allclose(final, [0.78, -0.32, 0.02], atol=0.02)  # settles on the box corner
    assert robot.last_clamp.clamped_workspace


def test_protective_stop_stops_and_latches(make_robot):
    robot = make_robot()
    robot.connect()
    pos, rot, _ = pose_of(robot.get_observation())
    step(robot, pos + [0.02, 0, 0], rot)
    robot.arm.inject("protective_stop")
    stops = robot.arm.stop_calls
    with pytest.raises(ProtectiveStopError, match="protective stop"):
        robot.send_action(pose10_to_dict(to_pose10(pos + [0.05, 0, 0], rot, 0.0)))
    assert robot.arm.stop_calls == stops + 1
    robot.world.protective_stop = False  # operator unlocks on the pendant: still latched until reconnect
    with pytest.raises(ProtectiveStopError, match="latched"):
        robot.get_observation()
    robot.disconnect()
    assert not robot.is_connected
    robot.connect()
    robot.get_observation()


def test_rtde_drop_raises_and_disconnect_is_clean(make_robot):
    robot = make_robot()
    robot.connect()
    obs = robot.get_observation()
    robot.arm.inject("connection_lost")
    with pytest.raises(ConnectionLostError):
        robot.send_action({k: obs[k] for k in POSE10_KEYS})
    robot.disconnect()  # must not raise
    assert not robot.is_connected and not robot.arm.is_connected


def test_scripted_fault_after_steps(make_robot):
    robot = make_robot(sim_fault="protective_stop", sim_fault_after=3)
    robot.connect()
    obs = robot.get_observation()
    with pytest.raises(ProtectiveStopError):
        for _ in range(10):
            robot.send_action({k: obs[k] for k in POSE10_KEYS})
            obs = robot.get_observation()
    assert robot.world.steps == 3


def test_stale_frames_stop_motion(make_robot):
    robot = make_robot(max_frame_age_s=0.05)
    robot.connect()
    pos, rot, _ = pose_of(robot.get_observation())
    robot.send_action(pose10_to_dict(to_pose10(pos + [0.02, 0, 0], rot, 0.0)))  # a command is pending
    for cam in robot.cameras.values():
        cam.freeze()
    import time

    time.sleep(0.1)
    with pytest.raises(StaleFrameError, match="stale camera frames"):
        robot.get_observation()
    assert robot.arm.stop_calls >= 1
    steps, held = robot.world.steps, robot.world.scene.ee_pose()[0]
    with pytest.raises(StaleFrameError):
        robot.send_action(pose10_to_dict(to_pose10(pos + [0.04, 0, 0], rot, 0.0)))
    robot.world.sync()
    assert robot.world.steps == steps  # no command reached the arm after the fault
    np.testing.assert_array_equal(robot.world.scene.ee_pose()[0], held)


def test_invalid_action_rejected(make_robot):
    robot = make_robot()
    robot.connect()
    obs = robot.get_observation()
    bad = {k: obs[k] for k in POSE10_KEYS}
    bad["x.pos"] = float("nan")
    with pytest.raises(InvalidCommandError):
        robot.send_action(bad)
    robot.disconnect()
    robot.connect()
    with pytest.raises(InvalidCommandError, match="missing keys"):
        robot.send_action({"x.pos": 0.5})


def test_keyboard_interrupt_in_context_manager_disconnects(make_robot):
    robot = make_robot()
    with pytest.raises(KeyboardInterrupt):
        with robot:
            robot.get_observation()
            raise KeyboardInterrupt
    assert not robot.is_connected and robot.arm.stop_calls >= 1


def test_live_point_cloud_matches_the_sim_code_path(make_robot):
    import torch

    robot = make_robot(point_cloud_points=512, sim_task="pick_lift", sim_image_height=96, sim_image_width=128)
    robot.connect()
    obs = robot.get_observation()
    cloud = torch.as_tensor(obs["point_cloud"])
    assert cloud.shape == (512, 6) and cloud.dtype == torch.float32
    lo, hi = torch.tensor(robot.config.point_cloud_min), torch.tensor(robot.config.point_cloud_max)
    assert bool(((cloud[:, :3] >= lo) & (cloud[:, :3] <= hi)).all())
    ref = torch.as_tensor(robot.world.scene.point_cloud(2048, torch.Generator().manual_seed(0)))
    d = torch.cdist(cloud[:, :3], ref[:, :3])
    # same geometry (clouds are different random subsets; mm depth rounding): symmetric mean NN distance < 1 cm
    assert float(d.min(1).values.mean()) < 0.01 and float(d.min(0).values.mean()) < 0.015
