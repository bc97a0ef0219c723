"""Camera extrinsics from images: the sim ur5e holds a ChArUco board (a mocap body in the MuJoCo scene), the collect
command moves it through poses, finds the board in every camera's render and recovers the scene's camera poses."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hep.real.board import CharucoBoardSpec
from lerobot_hep.real.calibrate import calibrate_from_images, robot_config_from_flags, sweep_poses
from lerobot_hep.real.calibrate import main as calibrate_main
from lerobot_hep.real.calibration import load_calibration, pose_matrix
from lerobot_hep.real.config_ur5e import UR5eConfig
from lerobot_hep.real.errors import CalibrationError
from lerobot_hep.real.sim_backends import SIM_TCP_T_BOARD, SimWorld, ground_truth_calibration

BIG = dict(sim_image_height=480, sim_image_width=640)  # what `collect --robot.backend=sim` renders
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def pose_error(estimate, truth) -> tuple[float, float]:
    """Position error (mm) and rotation error (degrees) of a (4, 4) transform."""
    angle = Rotation.from_matrix(estimate[:3, :3] @ truth[:3, :3].T).magnitude()
    return 1000 * float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), float(np.degrees(angle))


def test_collect_command_recovers_the_scene_camera_extrinsics(tmp_path, make_robot):
    out, samples_out = tmp_path / "extrinsics.json", tmp_path / "samples.json"
    offset = [str(v) for v in SIM_TCP_T_BOARD[:3, 3]]  # the board centre in the TCP frame (Kabsch below)
    calibrate_main(["collect", "--out", str(out), "--samples_out", str(samples_out), "--num_poses", "16",
                    "--board_offset", *offset, "--robot.backend=sim"])
    truth = ground_truth_calibration(make_robot(**BIG).cameras)
    calib = load_calibration(out)
    assert set(calib.cameras) == set(truth.cameras) == {"sim-front", "sim-left", "sim-right"}
    for serial, cam in calib.cameras.items():
        true = truth.by_serial(serial)
        mm, deg = pose_error(cam.cam_to_base, true.cam_to_base)
        assert mm <= 5.0 and deg <= 0.5, (cam.name, mm, deg)
        np.testing.assert_allclose(cam.intrinsics, true.intrinsics)
        assert cam.image_size == (480, 640) and cam.name == true.name
        assert cam.meta["method"] == "hand_eye" and cam.meta["num_samples"] >= 6
        assert cam.meta["rms_error_m"] < 0.002 and cam.meta["reprojection_error_px"] < 0.3
        mount_mm, mount_deg = pose_error(np.array(cam.meta["tcp_T_marker"]), SIM_TCP_T_BOARD)
        assert mount_mm <= 5.0 and mount_deg <= 0.5  # hand-eye also finds how the gripper holds the board
    samples = json.loads(samples_out.read_text())
    assert samples["num_poses"] == 16 and samples["board"] == CharucoBoardSpec().to_dict()
    for cam in samples["cameras"].values():  # at every pose each camera has a detection or a miss
        assert sorted([s["pose_index"] for s in cam["samples"]] + cam["missed_poses"]) == list(range(16))
    # the same samples solved by Kabsch on the board centres, with the known board offset
    calibrate_main(["solve", "--samples", str(samples_out), "--out", str(tmp_path / "kabsch.json"),
                    "--method", "kabsch"])
    for serial, cam in load_calibration(tmp_path / "kabsch.json").cameras.items():
        mm, deg = pose_error(cam.cam_to_base, truth.by_serial(serial).cam_to_base)
        assert mm <= 5.0 and deg <= 0.5, (cam.name, mm, deg)


def test_a_camera_that_never_sees_the_board_is_named(tmp_path):
    # the board's printed face turned towards the right camera: the left one only ever sees its backing plate
    facing_right = pose_matrix([0.45, 0.0, 0.30], Rotation.from_euler("z", -90, degrees=True).as_matrix() @ TOOL_DOWN)
    limits = UR5eConfig(backend="sim")
    poses = sweep_poses(facing_right, 4, limits.workspace_min, limits.workspace_max, yaw_range_deg=0.0)
    (tmp_path / "poses.json").write_text(json.dumps(poses.tolist()))
    with pytest.raises(CalibrationError) as error:
        calibrate_main(["collect", "--out", str(tmp_path / "c.json"), "--poses", str(tmp_path / "poses.json"),
                        "--samples_out", str(tmp_path / "s.json"), "--min_detections", "4", "--robot.backend=sim"])
    message = str(error.value)
    assert "camera 'left' (serial sim-left) found the board at 0 of 4 poses (missed poses [0, 1, 2, 3])" in message
    assert "'right'" not in message and "needs the board at >= 4 poses" in message
    assert not (tmp_path / "c.json").exists()
    samples = json.loads((tmp_path / "s.json").read_text())  # what was collected is kept
    assert len(samples["cameras"]["sim-right"]["samples"]) == 4 and samples["cameras"]["sim-left"]["samples"] == []


def test_too_few_detections_are_refused(make_robot):
    board = CharucoBoardSpec()
    robot = make_robot(**BIG)
    robot.world.hold_board(board)
    robot.connect()
    limits = robot.limits
    poses = sweep_poses(pose_matrix(*robot.arm.tcp_pose()), 6, limits.workspace_min, limits.workspace_max)
    with pytest.raises(CalibrationError) as error:  # the +-90 degree sweep shows each side camera half the poses
        calibrate_from_images(robot, board, poses, min_detections=4, progress=False)
    message = str(error.value)
    assert "camera 'left' (serial sim-left) found the board at 3 of 6 poses (missed poses [0, 1, 2])" in message
    assert "camera 'right' (serial sim-right) found the board at 3 of 6 poses (missed poses [3, 4, 5])" in message
    assert "'front'" not in message


def test_bad_requests_are_refused_before_anything_moves(make_robot):
    board = CharucoBoardSpec()
    with pytest.raises(ValueError, match="bare scene"):
        SimWorld("pick_lift").hold_board(board)
    robot = make_robot()
    robot.world.hold_board(board)
    robot.connect()
    with pytest.raises(RuntimeError, match="before the scene is built"):
        robot.world.hold_board(board)
    poses = np.repeat(pose_matrix(*robot.arm.tcp_pose())[None], 6, axis=0)
    steps = robot.world.steps
    with pytest.raises(CalibrationError, match="needs the board centre in the TCP frame"):
        calibrate_from_images(robot, board, poses, method="kabsch", progress=False)
    with pytest.raises(CalibrationError, match="6 poses cannot give a camera 8 detections"):
        calibrate_from_images(robot, board, poses, min_detections=8, progress=False)
    with pytest.raises(CalibrationError, match="min_detections must be >= 4"):
        calibrate_from_images(robot, board, poses, min_detections=3, progress=False)
    poses[2, 2, 3] = 0.9
    with pytest.raises(CalibrationError, match=r"pose 2: TCP z=0.900 m is 0.450 m above the workspace box"):
        calibrate_from_images(robot, board, poses, progress=False)
    assert robot.world.steps == steps  # nothing was commanded


def test_sweep_poses_turn_about_z_tilt_and_stay_in_the_box():
    start = pose_matrix([0.45, 0.0, 0.30], TOOL_DOWN)
    lo, hi = np.array([0.3, -0.1, 0.25]), np.array([0.6, 0.1, 0.4])
    poses = sweep_poses(start, 9, lo, hi, radius_m=0.08, max_tilt_deg=10.0, yaw_range_deg=60.0, seed=1)
    positions = poses[:, :3, 3]
    assert np.all(positions >= lo + 0.02 - 1e-12) and np.all(positions <= hi - 0.02 + 1e-12)
    assert np.all(np.abs(positions - start[:3, 3]) <= 0.08 + 1e-12)
    tilts = [(Rotation.from_euler("z", -yaw, degrees=True) * Rotation.from_matrix(p[:3, :3] @ start[:3, :3].T))
             for p, yaw in zip(poses, np.linspace(-60.0, 60.0, 9), strict=True)]
    angles = np.degrees([t.magnitude() for t in tilts])
    assert np.all(angles <= 10.0 + 1e-9) and angles.max() > 5.0  # yaw sweep + a random tilt of at most 10 deg
    axes = np.array([t.as_rotvec() / t.magnitude() for t in tilts])
    assert np.linalg.matrix_rank(axes, tol=0.1) == 3  # tilt axes in all directions


def test_robot_flags_are_the_ur5e_config_fields():
    cfg = robot_config_from_flags(["--robot.type=ur5e", "--robot.backend", "sim", "--robot.max_linear_speed=0.1"])
    assert cfg.backend == "sim" and cfg.max_linear_speed == 0.1 and cfg.sim_task == ""
    assert (cfg.sim_image_height, cfg.sim_image_width) == (480, 640)
    assert robot_config_from_flags(["--robot.backend=sim", "--robot.sim_image_height=240"]).sim_image_height == 240
    with pytest.raises(CalibrationError, match="unrecognized argument 'sim'"):
        robot_config_from_flags(["sim"])
