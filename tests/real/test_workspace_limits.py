"""User-chosen workspace box and speed limits: refused without them on rtde, robot-cell files, the connect-time TCP
check, the ramp from the measured pose after connect, and the sim's default box."""

import json
import math
from dataclasses import dataclass

import draccus
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hep.policy.geometry import to_pose10
from lerobot_hep.real.cell import load_cell
from lerobot_hep.real.cell import main as cell_main
from lerobot_hep.real.config_ur5e import UR5eConfig
from lerobot_hep.real.errors import OutsideWorkspaceError, RobotCellError
from lerobot_hep.real.pose import pose10_to_dict

LIMITS = ("workspace_min", "workspace_max", "max_linear_speed", "max_angular_speed")
CELL = {"format": "lerobot_hep.robot_cell", "version": 1, "description": "test cell",
        "workspace_min": [0.3, -0.25, 0.05], "workspace_max": [0.7, 0.25, 0.4],
        "max_linear_speed": 0.15, "max_angular_speed": 0.6}
EXPLICIT = dict(workspace_min=(0.3, -0.2, 0.05), workspace_max=(0.6, 0.2, 0.4), max_linear_speed=0.1,
                max_angular_speed=0.5)


def write_cell(tmp_path, name="cell.json", **changes):
    data = {**CELL, **changes}
    data = {k: v for k, v in data.items() if v is not None}
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def record_arm(robot):
    """Wrap the arm backend so every measured pose and every command that reaches it are recorded (real values).

    Returns ``(measured, sent)``: ``measured`` [(pos, rot)], ``sent`` [(pos, rot, pose measured just before)]."""
    measured, sent = [], []
    tcp_pose, servo_pose = robot.arm.tcp_pose, robot.arm.servo_pose

    def recording_tcp_pose():
        pos, rot = tcp_pose()
        measured.append((np.array(pos, float), np.array(rot, float)))
        return pos, rot

    def recording_servo_pose(pos, rot):
        sent.append((np.array(pos, float), np.array(rot, float), measured[-1]))
        servo_pose(pos, rot)

    robot.arm.tcp_pose, robot.arm.servo_pose = recording_tcp_pose, recording_servo_pose
    return measured, sent


def angle_between(a, b) -> float:
    return float(Rotation.from_matrix(a @ b.T).magnitude())


def assert_commands_within_limits(robot, sent):
    lo, hi = np.array(robot.config.workspace_min), np.array(robot.config.workspace_max)
    step = robot.config.max_linear_speed / robot.config.fps
    turn = robot.config.max_angular_speed / robot.config.fps
    for i, (pos, rot, (ref_pos, ref_rot)) in enumerate(sent):
        assert np.all(pos >= lo - 1e-12) and np.all(pos <= hi + 1e-12), (i, pos)
        assert np.linalg.norm(pos - ref_pos) <= step + 1e-9, (i, np.linalg.norm(pos - ref_pos))
        assert angle_between(rot, ref_rot) <= turn + 1e-9, (i, angle_between(rot, ref_rot))


# ------------------------------------------------------------------------------------------------ (1) rtde refused
@pytest.mark.parametrize("given", [(), ("workspace_min", "workspace_max"), ("max_linear_speed",),
                                   ("workspace_min", "workspace_max", "max_linear_speed")])
def test_rtde_without_limits_is_refused_naming_what_is_missing(given):
    with pytest.raises(ValueError) as err:
        UR5eConfig(backend="rtde", **{k: EXPLICIT[k] for k in given})
    msg = str(err.value)
    missing = [k for k in LIMITS if k not in given]
    assert f"missing: {', '.join('robot.' + k for k in missing)}." in msg
    for k in given:
        assert f"robot.{k}" not in msg
    assert "--robot.cell_path=cell.json" in msg and "docs/hardware.md" in msg


def test_rtde_refused_at_config_parsing_before_any_hardware():
    from lerobot.robots.config import RobotConfig

    @dataclass
    class Cli:
        robot: RobotConfig

    with pytest.raises(draccus.utils.ParsingError) as err:  # what lerobot-record's parser runs first
        draccus.parse(Cli, args=["--robot.type=ur5e", "--robot.backend=rtde", "--robot.max_linear_speed=0.2"])
    cause = err.value.__cause__
    assert isinstance(cause, ValueError) and "missing: robot.workspace_min, robot.workspace_max, " \
                                                  "robot.max_angular_speed." in str(cause)
    ok = draccus.parse(Cli, args=["--robot.type=ur5e", "--robot.backend=rtde", "--robot.workspace_min=[0.25,-0.3,0.03]",
                                  "--robot.workspace_max=[0.7,0.3,0.4]", "--robot.max_linear_speed=0.2",
                                  "--robot.max_angular_speed=0.8"])  # the syntax docs/hardware.md shows
    assert ok.robot.workspace_min == (0.25, -0.3, 0.03) and ok.robot.max_angular_speed == 0.8


def test_rtde_with_explicit_limits_uses_them():
    from lerobot_hep.real.ur5e import UR5e

    cfg = UR5eConfig(backend="rtde", gripper="none", **{**EXPLICIT, "workspace_min": [0.3, -0.2, 0.05]})
    assert cfg.workspace_min == (0.3, -0.2, 0.05) and isinstance(cfg.workspace_min, tuple)
    robot = UR5e(cfg)  # builds the RTDE backends without connecting
    assert robot.limits.workspace_max == (0.6, 0.2, 0.4) and robot.limits.max_linear_speed == 0.1
    assert robot.arm.speed == 0.1


@pytest.mark.parametrize("field,value,match", [
    ("workspace_max", (0.6, 0.2, 400.0), r"robot.workspace_max z=400 is beyond the UR5e's reach .* not millimetres"),
    ("workspace_min", (0.6, 0.3, 0.05), r"robot.workspace_min must be below robot.workspace_max on every axis "
                                        r"\(x: 0.6 >= 0.6; y: 0.3 >= 0.2\)"),
    ("max_linear_speed", 0.0, r"robot.max_linear_speed must be positive \(m/s\)"),
    ("max_angular_speed", 30.0, r"robot.max_angular_speed=30 rad/s is above 3.14159 rad/s"),
])
def test_rtde_explicit_limits_are_validated(field, value, match):
    with pytest.raises(ValueError, match=match):
        UR5eConfig(backend="rtde", **{**EXPLICIT, field: value})


# ------------------------------------------------------------------------------------------------ (2) cell files
def test_cell_file_is_loaded_and_its_values_used(tmp_path):
    (tmp_path / "extrinsics.json").write_text("{}")
    path = write_cell(tmp_path, calibration_path="extrinsics.json")
    cfg = UR5eConfig(backend="rtde", cell_path=str(path))
    assert cfg.workspace_min == (0.3, -0.25, 0.05) and cfg.workspace_max == (0.7, 0.25, 0.4)
    assert cfg.max_linear_speed == 0.15 and cfg.max_angular_speed == 0.6
    assert cfg.calibration_path == str(tmp_path / "extrinsics.json")  # relative to the cell file's folder
    cell = load_cell(path)
    assert cell.description == "test cell" and cell.path == str(path)
    # the command line may tighten the cell (e.g. half speed for a new policy), and an explicit calibration wins
    half = UR5eConfig(backend="rtde", cell_path=str(path), max_linear_speed=0.075, workspace_max=(0.6, 0.2, 0.3),
                      calibration_path="other.json")
    assert half.max_linear_speed == 0.075 and half.max_angular_speed == 0.6
    assert half.workspace_max == (0.6, 0.2, 0.3) and half.workspace_min == (0.3, -0.25, 0.05)
    assert half.calibration_path == "other.json"


@pytest.mark.parametrize("override,match", [
    (dict(max_linear_speed=0.3), r"robot.max_linear_speed=0.3 m/s exceeds max_linear_speed=0.15 m/s of the robot "
                                 r"cell file .*may only tighten"),
    (dict(workspace_max=(0.7, 0.25, 0.5)), r"robot.workspace_max reaches outside the box .*\(z=0.5 above 0.4\)"),
    (dict(workspace_min=(0.2, -0.25, 0.0)), r"robot.workspace_min reaches outside .*\(x=0.2 below 0.3, z=0 below "
                                            r"0.05\)"),
])
def test_command_line_cannot_widen_the_cell(tmp_path, override, match):
    with pytest.raises(ValueError, match=match):
        UR5eConfig(backend="rtde", cell_path=str(write_cell(tmp_path)), **override)


@pytest.mark.parametrize("changes,match", [
    (dict(max_angular_speed=None), r"lacks 'max_angular_speed': a cell file needs all of workspace_min, "
                                   r"workspace_max, max_linear_speed, max_angular_speed"),
    (dict(workspace_min=None, workspace_max=None), r"lacks 'workspace_min', 'workspace_max'"),
    (dict(workspace_min=[0.3, -0.25, 0.45]), r"workspace_min must be below workspace_max on every axis "
                                             r"\(z: 0.45 >= 0.4\)"),
    (dict(workspace_max=[0.3, 0.25, 0.4]), r"\(x: 0.3 >= 0.3\)"),
    (dict(max_linear_speed=0), r"max_linear_speed must be positive \(m/s\), got 0"),
    (dict(max_angular_speed=-0.5), r"max_angular_speed must be positive \(rad/s\), got -0.5"),
    (dict(max_linear_speed=250), r"max_linear_speed=250 m/s is above 1 m/s.*not mm/s"),
    (dict(max_linear_speed="0.2"), r"max_linear_speed must be a number in m/s, got '0.2'"),
    (dict(workspace_max=[700, 250, 400]), r"workspace_max x=700 is beyond the UR5e's reach .*not millimetres"),
    (dict(workspace_min=[0.3, -0.25]), r"workspace_min must be 3 numbers \[x, y, z\] in metres"),
    (dict(max_linar_speed=0.2), r"unknown key\(s\) 'max_linar_speed'.*check the spelling"),
    (dict(format="lerobot_hep.camera_extrinsics"), r"format is 'lerobot_hep.camera_extrinsics', expected "
                                                   r"'lerobot_hep.robot_cell'"),
    (dict(version=2), r"version 2 is not supported"),
    (dict(calibration_path="missing.json"), r"calibration_path 'missing.json' \(resolved to .*missing.json'\) does "
                                            r"not exist"),
])
def test_bad_cell_files_give_clear_errors(tmp_path, changes, match):
    path = write_cell(tmp_path, **changes)
    with pytest.raises(RobotCellError, match=match) as err:
        UR5eConfig(backend="rtde", cell_path=str(path))
    assert str(path) in str(err.value)  # names the file


def test_unreadable_cell_files(tmp_path):
    with pytest.raises(RobotCellError, match=r"robot cell file .*nope.json' not found: write one"):
        UR5eConfig(backend="rtde", cell_path=str(tmp_path / "nope.json"))
    bad = tmp_path / "bad.json"
    bad.write_text('{"workspace_min": [0.3, -0.25, 0.05],}')
    with pytest.raises(RobotCellError, match="is not valid JSON"):
        load_cell(bad)
    bad.write_text("[0.3, 0.4]")
    with pytest.raises(RobotCellError, match="must hold a JSON object"):
        load_cell(bad)


def test_cell_file_drives_the_sim_robot(make_robot, tmp_path):
    robot = make_robot(cell_path=str(write_cell(tmp_path)))
    assert robot.limits.workspace_min == (0.3, -0.25, 0.05) and robot.limits.max_linear_speed == 0.15
    robot.connect()
    _, sent = record_arm(robot)
    rot0 = robot.arm.tcp_pose()[1]
    for _ in range(60):  # 0.37 m at <= 0.015 m per step (the arm lags a little)
        robot.send_action(pose10_to_dict(to_pose10([0.9, 0.5, 0.6], rot0, 0.0)))
    assert_commands_within_limits(robot, sent)
    np.testing.assert_allclose(sent[-1][0], [0.7, 0.25, 0.4], atol=1e-9)  # the cell's corner, not the sim's
    # the check command agrees: the home TCP is inside the cell's box
    assert cell_main(["check", str(write_cell(tmp_path)), "--tcp", "0.45", "0.0", "0.3"]) == 0


def test_cell_check_command(tmp_path, capsys):
    path = str(write_cell(tmp_path))
    assert cell_main(["check", path]) == 0
    assert "box x 0.300..0.700, y -0.250..0.250, z 0.050..0.400 m; max 0.15 m/s, 0.6 rad/s" in capsys.readouterr().out
    assert cell_main(["check", path, "--tcp", "0.5", "0.0", "0.512"]) == 1
    assert ("OUTSIDE: TCP z=0.512 m is 0.112 m above the workspace box's max z=0.400 m"
            in capsys.readouterr().err)
    assert cell_main(["check", str(write_cell(tmp_path, max_linear_speed=-1))]) == 1
    assert "INVALID" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ (3) connect check
@pytest.mark.parametrize("source", ["explicit", "cell"])
def test_connect_refused_while_the_tcp_is_outside_the_box(make_robot, tmp_path, source):
    box = dict(workspace_min=(0.5, -0.3, 0.05), workspace_max=(0.7, 0.3, 0.25))  # home TCP (0.45, 0, 0.30)
    if source == "cell":
        robot = make_robot(cell_path=str(write_cell(tmp_path, **{k: list(v) for k, v in box.items()})))
    else:
        robot = make_robot(**box)
    gripper_connects = []
    connect = robot.gripper.connect
    robot.gripper.connect = lambda: (gripper_connects.append(1), connect())
    with pytest.raises(OutsideWorkspaceError) as err:
        robot.connect()
    msg = str(err.value)
    x, z = robot.world.scene.ee_pose()[0][[0, 2]]
    assert f"TCP x={x:.3f} m is {0.5 - x:.3f} m below the workspace box's min x=0.500 m" in msg
    assert f"TCP z={z:.3f} m is {z - 0.25:.3f} m above the workspace box's max z=0.250 m" in msg
    assert " y=" not in msg  # y is inside
    assert "Jog the arm inside the box" in msg and "cell file" in msg
    assert not robot.is_connected and not robot.arm.is_connected
    assert gripper_connects == [] and robot.world.steps == 0  # nothing moved, the gripper was never activated


def test_connect_tolerates_a_tcp_just_outside_and_pulls_it_in(make_robot):
    from lerobot_hep.real.safety import CONNECT_TOLERANCE_M

    probe = make_robot()
    probe.connect()
    z = float(probe.arm.tcp_pose()[0][2])
    probe.disconnect()
    robot = make_robot(workspace_max=(0.78, 0.32, z - CONNECT_TOLERANCE_M / 2))  # TCP 2.5 mm above the box
    robot.connect()
    _, sent = record_arm(robot)
    rot0 = robot.arm.tcp_pose()[1]
    robot.send_action(pose10_to_dict(to_pose10([0.45, 0.0, 0.5], rot0, 0.0)))
    assert sent[0][0][2] <= z - CONNECT_TOLERANCE_M / 2 + 1e-12  # the first command is inside the box


# ------------------------------------------------------------------------------------------------ (4) ramp
def test_far_first_target_is_ramped_from_the_measured_pose(make_robot):
    robot = make_robot(max_linear_speed=0.2, max_angular_speed=0.5)
    measured, sent = record_arm(robot)  # before connect: the pose measured at connect is recorded too
    robot.connect()
    pos0, rot0 = measured[-1]
    np.testing.assert_allclose(robot.last_target()[:3], pos0)  # the teleop link starts from the measured pose
    target_rot = Rotation.from_euler("z", 90, degrees=True).as_matrix() @ rot0
    target = np.array([0.9, 0.45, -0.2])  # 0.7 m away and outside the box on every axis
    for _ in range(45):
        robot.send_action(pose10_to_dict(to_pose10(target, target_rot, 0.0)))
    assert len(sent) == 45
    assert np.linalg.norm(sent[0][0] - pos0) <= 0.2 / 10 + 1e-9  # the first command: one step from the measured TCP
    assert angle_between(sent[0][1], rot0) <= 0.5 / 10 + 1e-9
    assert_commands_within_limits(robot, sent)
    corner = np.array([0.78, 0.32, 0.02])
    np.testing.assert_allclose(sent[-1][0], corner, atol=1e-9)  # it got there, inside the box
    assert angle_between(sent[-1][1], target_rot) < 1e-6
    moved = np.linalg.norm(np.diff([m[0] for m in measured], axis=0), axis=1)
    assert moved.max() <= 0.2 / 10 + 5e-3  # the measured TCP never jumped either


def test_reconnect_ramps_from_the_new_measured_pose_not_the_stale_target(make_robot):
    robot = make_robot(max_linear_speed=0.2)
    robot.connect()
    rot0 = robot.arm.tcp_pose()[1]
    for _ in range(5):
        robot.send_action(pose10_to_dict(to_pose10([0.7, 0.0, 0.3], rot0, 0.0)))
    stale = robot.last_target()[:3].copy()
    robot.disconnect()
    for _ in range(30):  # someone jogs the arm on the pendant while the robot is disconnected
        robot.world.command_arm(np.array([0.4, -0.2, 0.2]), rot0)
        robot.world.sync()
    measured, sent = record_arm(robot)
    robot.connect()
    jogged = measured[-1][0]
    assert np.linalg.norm(jogged - stale) > 0.2  # far from the last target before the disconnect
    np.testing.assert_allclose(robot.last_target()[:3], jogged)
    robot.send_action(pose10_to_dict(to_pose10([0.7, 0.3, 0.4], rot0, 0.0)))
    assert np.linalg.norm(sent[0][0] - jogged) <= 0.2 / 10 + 1e-9
    assert_commands_within_limits(robot, sent)


# ------------------------------------------------------------------------------------------------ (5) sim defaults
def test_sim_keeps_the_scene_box_by_default():
    from lerobot_hep.sim import constants as C

    cfg = UR5eConfig(backend="sim")
    assert cfg.workspace_min == C.SAFE_MIN and cfg.workspace_max == C.SAFE_MAX
    assert cfg.max_linear_speed == 0.25 and cfg.max_angular_speed == 1.0
    assert cfg.cell_path is None and cfg.calibration_path is None
    assert cfg.point_cloud_min == C.WORKSPACE_MIN and cfg.point_cloud_max == C.WORKSPACE_MAX
    partial = UR5eConfig(backend="sim", workspace_max=(0.7, 0.3, 0.4), max_linear_speed=0.1)
    assert partial.workspace_min == C.SAFE_MIN and partial.workspace_max == (0.7, 0.3, 0.4)
    assert partial.max_linear_speed == 0.1 and partial.max_angular_speed == 1.0
    assert UR5eConfig(**{**vars(cfg)}).workspace_min == C.SAFE_MIN  # validating a resolved config again is a no-op


def test_default_point_cloud_box_is_the_policy_workspace():
    import dataclasses

    from lerobot_hep.pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN
    from lerobot_hep.policy.configuration_hep import HEPConfig

    defaults = {f.name: f.default for f in dataclasses.fields(HEPConfig)}
    assert UR5E_WORKSPACE_MIN == defaults["workspace_min"] and UR5E_WORKSPACE_MAX == defaults["workspace_max"]


def test_sim_default_box_still_clamps_unchanged(make_robot):
    robot = make_robot()
    robot.connect()
    _, sent = record_arm(robot)
    rot0 = robot.arm.tcp_pose()[1]
    for _ in range(30):
        robot.send_action(pose10_to_dict(to_pose10([1.2, -0.9, -0.5], rot0, 0.0)))
    assert_commands_within_limits(robot, sent)
    np.testing.assert_allclose(sent[-1][0], [0.78, -0.32, 0.02], atol=1e-9)
    assert math.isclose(robot.limits.max_linear_speed, 0.25)
