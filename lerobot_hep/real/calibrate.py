"""Camera-to-base calibration command (static cameras, marker on the gripper).

    # the ChArUco board to print (PNG at --dpi, with a white margin): print at 100 %, measure a square
    python -m lerobot_hep.real.calibrate board --out board.png [--dpi 300]
    # move the arm through N poses around where it stands, detect the board held by the gripper in every camera's
    # colour image, pair the detections with the TCP poses, solve and write the extrinsics (+ the samples)
    python -m lerobot_hep.real.calibrate collect --out calib/extrinsics.json --samples_out calib/samples.json \
        --robot.robot_ip=192.168.1.102 --robot.cameras='{...}' --robot.cell_path=calib/cell.json [--num_poses 24]
    # solve from collected marker observations (see the samples format below)
    python -m lerobot_hep.real.calibrate solve --samples samples.json --out calib/extrinsics.json [--method kabsch]
    # synthetic samples from the MuJoCo scene with known extrinsics (to check the pipeline end to end)
    python -m lerobot_hep.real.calibrate sim --out samples.json [--num_poses 15 --noise 0.001]

Methods: ``kabsch`` (the default of ``solve``) fits ``base_T_cam`` to marker *positions*: the marker centre in the
camera frame (e.g. ArUco corners + aligned depth) against its position in the base frame, ``tcp_pose @
marker_offset`` (``marker_offset`` = marker centre in the TCP frame, measured once). ``hand_eye`` (the default of
``collect``) solves AX = XB (Park & Martin) from full marker *poses* in the camera frame and needs no marker offset
(it estimates ``tcp_T_marker`` too).

Samples file::

    {"marker_offset": [0, 0, 0.02],
     "cameras": {"<serial>": {"name": "front", "intrinsics": [[...]], "image_size": [H, W],
                 "samples": [{"tcp_pose": 4x4 base_T_tcp, "marker_in_camera": [x, y, z],
                              "marker_pose_in_camera": 4x4 cam_T_marker (hand_eye only)}, ...]}}}

``collect`` writes the same format with the board as the marker (``marker_in_camera``: the board centre,
``marker_pose_in_camera``: ``cam_T_board``, ``marker_offset``: the board centre in the TCP frame, only when given
with ``--board_offset``), plus ``board`` (its definition), ``num_poses``, per camera ``missed_poses`` (pose indices
where it did not find the board) and per sample ``pose_index``, ``num_corners``, ``reprojection_error_px``.
Its robot flags are the ``ur5e`` robot's, spelled as for ``lerobot-record`` (``--robot.type=ur5e`` may be left
out); with ``--robot.backend=sim`` the board is put in the simulated gripper (``sim_backends.SIM_TCP_T_BOARD``) and
the simulated cameras render at 480 x 640 unless ``--robot.sim_image_height/width`` say otherwise.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_hep.policy.geometry import to_pose10

from .board import CharucoBoardSpec, detect_board, write_board_png
from .calibration import (
    Calibration,
    CameraCalibration,
    hand_eye_eye_to_hand,
    kabsch,
    marker_positions_in_base,
    pose_matrix,
    save_calibration,
    validate_transform,
)
from .errors import CalibrationError
from .pose import pose10_to_dict
from .safety import workspace_violations

logger = logging.getLogger(__name__)


def solve_samples(samples: dict, method: str = "kabsch") -> Calibration:
    """Samples dict (format in the module doc) -> :class:`Calibration` with per-camera rms error metadata."""
    if method == "kabsch" and "marker_offset" not in samples:
        # a silent zero offset would put every marker at the TCP and bias the extrinsics by the real offset
        raise CalibrationError("Kabsch needs the marker centre in the TCP frame: the samples have no 'marker_offset' "
                               "(measure it, or solve with method 'hand_eye', which estimates it)")
    offset = np.asarray(samples.get("marker_offset", [0.0, 0.0, 0.0]), dtype=np.float64)
    cams = {}
    for serial, cam in samples.get("cameras", {}).items():
        obs = cam.get("samples", [])
        if len(obs) < 4:
            raise CalibrationError(f"camera {serial}: need >= 4 marker observations, got {len(obs)}")
        tcp = np.array([s["tcp_pose"] for s in obs], dtype=np.float64)
        if method == "kabsch":
            in_base = marker_positions_in_base(tcp[:, :3, 3], tcp[:, :3, :3], offset)
            in_cam = np.array([s["marker_in_camera"] for s in obs], dtype=np.float64)
            t, rms = kabsch(in_cam, in_base)
            extra = {}
        elif method == "hand_eye":
            cam_t_marker = np.array([s["marker_pose_in_camera"] for s in obs], dtype=np.float64)
            t, y = hand_eye_eye_to_hand(tcp, cam_t_marker)
            pred = np.einsum("ij,mjk->mik", t, cam_t_marker)[:, :3, 3]
            rms = float(np.sqrt(((pred - np.einsum("mij,j->mi", tcp, np.r_[y[:3, 3], 1.0])[:, :3]) ** 2).sum(1).mean()))
            extra = {"tcp_T_marker": y.tolist()}
        else:
            raise CalibrationError(f"unknown method {method!r} (use 'kabsch' or 'hand_eye')")
        k = cam.get("intrinsics")
        size = cam.get("image_size")
        cams[str(serial)] = CameraCalibration(
            str(serial), cam.get("name", str(serial)), t, None if k is None else np.asarray(k, float),
            None if size is None else (int(size[0]), int(size[1])),
            {"method": method, "rms_error_m": rms, "num_samples": len(obs), **extra},
        )
        logger.info("camera %s (%s): rms %.2f mm over %d samples", serial, cams[str(serial)].name, 1000 * rms, len(obs))
    if not cams:
        raise CalibrationError("samples file has no cameras")
    return Calibration(cams)


def sim_samples(num_poses: int = 15, noise: float = 0.0, seed: int = 0, marker_offset=(0.0, 0.0, 0.02),
                image_size=(96, 128), steps_per_pose: int = 6) -> tuple[dict, dict[str, np.ndarray]]:
    """Drive the simulated arm (through the ``ur5e`` robot and its safety layer) to random poses and record exact
    marker observations (+ Gaussian ``noise`` metres) for every scene camera.

    Returns ``(samples dict, ground-truth {serial: cam_to_base})``.
    """
    from .config_ur5e import UR5eConfig
    from .ur5e import UR5e

    rng = np.random.default_rng(seed)
    robot = UR5e(UR5eConfig(backend="sim", sim_task="", sim_image_height=image_size[0],
                            sim_image_width=image_size[1], max_linear_speed=0.5, max_angular_speed=2.0))
    offset = np.asarray(marker_offset, dtype=np.float64)
    out = {"marker_offset": offset.tolist(), "cameras": {}}
    truth = {}
    with robot:
        for name, cam in robot.cameras.items():
            out["cameras"][cam.serial] = {"name": name, "intrinsics": cam.intrinsics.tolist(),
                                          "image_size": [cam.height, cam.width], "samples": []}
            truth[cam.serial] = cam.cam_to_base()
        down = np.diag([1.0, -1.0, -1.0])
        for _ in range(num_poses):
            pos = rng.uniform([0.35, -0.15, 0.08], [0.6, 0.15, 0.35])
            rot = Rotation.from_rotvec(rng.uniform(-0.35, 0.35, 3)).as_matrix() @ down
            for _ in range(steps_per_pose):  # servo there at the safety-limited speed
                robot.send_action(pose10_to_dict(to_pose10(pos, rot, 0.0)))
            robot.get_observation()
            base_t_tcp = pose_matrix(*robot.arm.tcp_pose())
            tcp_t_marker = pose_matrix(offset, np.eye(3))
            for serial, cam in out["cameras"].items():
                cam_t_marker = np.linalg.inv(truth[serial]) @ base_t_tcp @ tcp_t_marker
                meas = cam_t_marker[:3, 3] + rng.normal(0.0, noise, 3)
                noisy_pose = cam_t_marker.copy()
                noisy_pose[:3, 3] = meas
                cam["samples"].append({"tcp_pose": base_t_tcp.tolist(), "marker_in_camera": meas.tolist(),
                                       "marker_pose_in_camera": noisy_pose.tolist()})
    return out, truth


# ------------------------------------------------------------------------------------------------ collect
METHODS = ("kabsch", "hand_eye")


def sweep_poses(base_T_start, num_poses: int, workspace_min, workspace_max, radius_m: float = 0.08,  # noqa: N803
                max_tilt_deg: float = 15.0, yaw_range_deg: float = 90.0, seed: int = 0,
                margin_m: float = 0.02) -> np.ndarray:
    """(num_poses, 4, 4) ``base_T_tcp`` targets around the start pose ``base_T_start`` (4, 4) for a board held by
    the gripper.

    The yaw about the base z axis sweeps evenly from ``-yaw_range_deg`` to ``+yaw_range_deg`` (a board facing the
    middle camera at the start turns towards the side cameras in turn, in one sweep); every pose also gets a random
    tilt of at most ``max_tilt_deg`` about a random axis (hand-eye needs rotations about >= 2 axes) and a random
    position within ``radius_m`` of the start on each axis (Kabsch needs a volume), kept ``margin_m`` inside the
    workspace box ``workspace_min/max`` (3,) (base frame, metres).
    """
    rng = np.random.default_rng(seed)
    start = np.asarray(base_T_start, dtype=np.float64)
    lo, hi = np.asarray(workspace_min) + margin_m, np.asarray(workspace_max) - margin_m
    poses = np.tile(np.eye(4), (num_poses, 1, 1))
    for i, yaw in enumerate(np.radians(np.linspace(-yaw_range_deg, yaw_range_deg, num_poses))):
        axis = rng.normal(size=3)
        tilt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0.0, max_tilt_deg)))
        poses[i, :3, :3] = (Rotation.from_euler("z", yaw) * tilt).as_matrix() @ start[:3, :3]
        poses[i, :3, 3] = np.clip(start[:3, 3] + rng.uniform(-radius_m, radius_m, 3), lo, hi)
    return poses


def load_poses(path) -> np.ndarray:
    """A JSON file holding a list of (4, 4) ``base_T_tcp`` targets (base frame, metres) -> (N, 4, 4)."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, list) or not data:
        raise CalibrationError(f"{path} must hold a non-empty JSON list of 4x4 base_T_tcp matrices")
    return np.array([validate_transform(t, f"{path}: pose {i}") for i, t in enumerate(data)])


class ControlClock:
    """Paces a command loop at one command per ``period_s`` (the real arm interpolates each servo target over one
    period); with ``realtime=False`` (the simulator, which advances one period per command) it never waits."""

    def __init__(self, period_s: float, realtime: bool):
        self.period_s, self.realtime = period_s, realtime
        self._next = time.perf_counter()

    def tick(self) -> None:
        """Wait for the start of the next period (none when the loop has fallen behind)."""
        if self.realtime:
            self._next = max(self._next + self.period_s, time.perf_counter())
            time.sleep(max(0.0, self._next - time.perf_counter()))


def move_to(robot, target: np.ndarray, gripper: float, clock: ControlClock, what: str, settle_steps: int = 0,
            tolerance_m: float = 0.002, tolerance_deg: float = 0.5) -> None:
    """Stream the TCP target ``target`` (4, 4) ``base_T_tcp`` (and the gripper closing ``gripper``) to the connected
    ``ur5e`` ``robot`` through its safety layer until the measured TCP is within the tolerances, then for
    ``settle_steps`` more control periods. CalibrationError naming ``what`` when the arm has not got there in twice
    the time its speed limits need, plus 2 s."""
    limits = robot.limits

    def error(pos, rot) -> tuple[float, float]:
        angle = np.linalg.norm(Rotation.from_matrix(target[:3, :3] @ rot.T).as_rotvec())
        return float(np.linalg.norm(target[:3, 3] - pos)), float(np.degrees(angle))

    err_m, err_deg = error(*robot.arm.tcp_pose())
    periods = max(err_m / limits.max_linear_speed, np.radians(err_deg) / limits.max_angular_speed) / \
        limits.control_period_s
    max_steps = int(2 * periods + 2.0 / limits.control_period_s)
    action = pose10_to_dict(to_pose10(target[:3, 3], target[:3, :3], gripper))
    for _ in range(max_steps):
        robot.send_action(action)
        clock.tick()
        err_m, err_deg = error(*robot.arm.tcp_pose())
        if err_m <= tolerance_m and err_deg <= tolerance_deg:
            break
    else:
        raise CalibrationError(f"{what}: the TCP is still {1000 * err_m:.1f} mm / {err_deg:.2f} deg from its target "
                               f"after {max_steps} control periods: is the pose reachable (joint limits, "
                               "singularities)? Choose other poses (--poses, or a smaller --radius_m, "
                               "--max_tilt_deg or --yaw_range_deg)")
    for _ in range(settle_steps):
        robot.send_action(action)
        clock.tick()


def collect_samples(robot, board: CharucoBoardSpec, tcp_poses, board_offset=None, settle_steps: int = 5,
                    min_corners: int = 6, progress: bool = True) -> dict:
    """Move the connected ``ur5e`` ``robot`` through ``tcp_poses`` (N, 4, 4) ``base_T_tcp`` targets and detect the
    ``board`` it holds in every camera's colour image at each one (:func:`~lerobot_hep.real.board.detect_board`).

    The gripper keeps the closing it has at the start (it holds the board). At each pose the arm is held for
    ``settle_steps`` control periods before the TCP pose and the frames are read (frames older than the robot's
    ``max_frame_age_s`` raise StaleFrameError); afterwards it returns to its start pose. ``board_offset``: the board
    centre (3,) in the TCP frame, when known (stored as ``marker_offset`` for Kabsch). Returns the samples dict of
    the module doc; a camera that does not find the board at a pose logs it and lists the pose in
    ``missed_poses``.
    """
    from tqdm import tqdm

    clock = ControlClock(robot.limits.control_period_s, realtime=robot.world is None)
    start = pose_matrix(*robot.arm.tcp_pose())
    gripper = robot.gripper.position()
    samples = {"board": board.to_dict(), "num_poses": len(tcp_poses), "cameras": {}}
    if board_offset is not None:
        samples["marker_offset"] = np.asarray(board_offset, dtype=np.float64).reshape(3).tolist()
    entries = {}
    for name, cam in robot.cameras.items():
        entries[name] = samples["cameras"][cam.serial] = {
            "name": name, "intrinsics": np.asarray(cam.intrinsics).tolist(), "image_size": [cam.height, cam.width],
            "samples": [], "missed_poses": []}
    bar = tqdm(tcp_poses, desc="calibration poses", unit="pose", disable=not progress)
    for i, target in enumerate(bar):
        move_to(robot, target, gripper, clock, f"pose {i}", settle_steps)
        frames = {name: cam.read() for name, cam in robot.cameras.items()}
        robot.safety.check_frames(frames)
        base_t_tcp = pose_matrix(*robot.arm.tcp_pose())
        for name, frame in frames.items():
            found = detect_board(frame.rgb, robot.cameras[name].intrinsics, board, min_corners)
            if found is None:
                entries[name]["missed_poses"].append(i)
                logger.info("pose %d: camera %r did not find the board", i, name)
                continue
            entries[name]["samples"].append({
                "pose_index": i, "tcp_pose": base_t_tcp.tolist(), "marker_in_camera": found.cam_T_board[:3, 3].tolist(),
                "marker_pose_in_camera": found.cam_T_board.tolist(), "num_corners": found.num_corners,
                "reprojection_error_px": found.reprojection_error_px})
        bar.set_postfix({name: len(e["samples"]) for name, e in entries.items()})
    move_to(robot, start, gripper, clock, "returning to the start pose")
    return samples


def check_detections(samples: dict, min_detections: int) -> None:
    """CalibrationError naming every camera (name, serial, the poses it missed) that found the board at fewer than
    ``min_detections`` poses, and what to do about it."""
    short = [f"camera {c['name']!r} (serial {serial}) found the board at {len(c['samples'])} of "
             f"{samples['num_poses']} poses (missed poses {c['missed_poses']})"
             for serial, c in samples["cameras"].items() if len(c["samples"]) < min_detections]
    if short:
        raise CalibrationError(
            "; ".join(short) + f". Each camera needs the board at >= {min_detections} poses: check that the board is "
            "in that camera's view, lit and not hidden by the arm, turn its printed face towards the camera "
            "(the start pose, --yaw_range_deg) or give more poses (--num_poses, --poses)")


def calibrate_from_images(robot, board: CharucoBoardSpec, tcp_poses, method: str = "hand_eye", board_offset=None,
                          min_detections: int = 6, settle_steps: int = 5, min_corners: int = 6,
                          progress: bool = True, samples_out=None) -> tuple[Calibration, dict]:
    """Extrinsics of the connected ``robot``'s cameras from a ChArUco ``board`` held by its gripper: visit
    ``tcp_poses`` (N, 4, 4) ``base_T_tcp`` and collect the detections (:func:`collect_samples`), check every camera
    has >= ``min_detections`` (:func:`check_detections`), solve them (:func:`solve_samples`).

    ``method``: ``hand_eye`` (AX = XB on full board poses; estimates the board mount ``tcp_T_marker``) or ``kabsch``
    (board centres against ``tcp_pose @ board_offset``; needs ``board_offset``, the board centre (3,) in the TCP
    frame, metres). The poses are checked against the workspace box before anything moves. ``samples_out``: a JSON
    file the samples are written to as soon as they are collected (so a failed check keeps them). Returns the
    calibration (per camera: ``rms_error_m`` of the fit, ``reprojection_error_px`` mean of the board fits,
    ``missed_poses``) and the samples dict.
    """
    if method not in METHODS:
        raise CalibrationError(f"unknown method {method!r} (use one of {METHODS})")
    if method == "kabsch" and board_offset is None:
        raise CalibrationError("method 'kabsch' needs the board centre in the TCP frame (--board_offset X Y Z, "
                               "metres); method 'hand_eye' estimates it")
    if min_detections < 4:
        raise CalibrationError(f"min_detections must be >= 4 (the solvers need 4 samples), got {min_detections}")
    tcp_poses = np.asarray(tcp_poses, dtype=np.float64)
    if len(tcp_poses) < min_detections:
        raise CalibrationError(f"{len(tcp_poses)} poses cannot give a camera {min_detections} detections: use more "
                               "poses (a camera that sees the board from one side only needs them all there)")
    limits = robot.limits
    for i, target in enumerate(tcp_poses):
        outside = workspace_violations(target[:3, 3], limits.workspace_min, limits.workspace_max)
        if outside:
            raise CalibrationError(f"pose {i}: " + "; ".join(outside) + " (nothing moved: give poses inside the box)")
    samples = collect_samples(robot, board, tcp_poses, board_offset, settle_steps, min_corners, progress)
    if samples_out:
        Path(samples_out).parent.mkdir(parents=True, exist_ok=True)
        Path(samples_out).write_text(json.dumps(samples))
        print(f"wrote {samples_out}")
    check_detections(samples, min_detections)
    calib = solve_samples(samples, method)
    for serial, cam in calib.cameras.items():
        found = samples["cameras"][serial]
        cam.meta["reprojection_error_px"] = float(np.mean([s["reprojection_error_px"] for s in found["samples"]]))
        cam.meta["missed_poses"] = found["missed_poses"]
    return calib, samples


def robot_config_from_flags(flags: list[str]):
    """A ``UR5eConfig`` from ``--robot.<field>=<value>`` (or ``--robot.<field> <value>``) flags, spelled as for
    ``lerobot-record`` (``--robot.type=ur5e`` is accepted and implied). The simulated scene defaults to the bare
    robot with 480 x 640 cameras (the board needs the pixels)."""
    import draccus

    from .config_ur5e import UR5eConfig

    args = ["--sim_task=", "--sim_image_height=480", "--sim_image_width=640"]
    takes_value = False  # the flag before had no "=value"
    for token in flags:
        if token.startswith("--robot."):
            if token != "--robot.type=ur5e":
                args.append("--" + token.removeprefix("--robot."))
            takes_value = "=" not in token
        elif takes_value and not token.startswith("-"):
            args.append(token)
            takes_value = False
        else:
            raise CalibrationError(f"unrecognized argument {token!r} (robot settings are --robot.<field>=<value>)")
    return draccus.parse(UR5eConfig, args=args)


def write_calibration(calib: Calibration, out, max_rms_m: float) -> None:
    """Save ``calib`` to ``out`` and print each camera's residuals; SystemExit (after writing) when a camera's
    ``rms_error_m`` exceeds ``max_rms_m``."""
    for serial, c in calib.cameras.items():
        board_fit = f", board fits {c.meta['reprojection_error_px']:.2f} px rms" if "reprojection_error_px" in c.meta \
            else ""
        missed = f", missed poses {c.meta['missed_poses']}" if c.meta.get("missed_poses") else ""
        print(f"camera {c.name} ({serial}): {c.meta['method']} rms {1000 * c.meta['rms_error_m']:.2f} mm over "
              f"{c.meta['num_samples']} samples{board_fit}{missed}")
    bad = {s_: c.meta["rms_error_m"] for s_, c in calib.cameras.items() if c.meta["rms_error_m"] > max_rms_m}
    save_calibration(calib, out)
    if bad:
        raise SystemExit(f"calibration residual too large for {bad} (> {max_rms_m} m): check the marker "
                         f"detection and offset; file written to {out} anyway")
    print(f"wrote {out}")


def _add_board_arguments(p: argparse.ArgumentParser) -> None:
    d = CharucoBoardSpec()
    p.add_argument("--squares_x", type=int, default=d.squares_x, help="chessboard squares along the board's width")
    p.add_argument("--squares_y", type=int, default=d.squares_y, help="chessboard squares along its height")
    p.add_argument("--square_length_m", type=float, default=d.square_length_m, help="printed square side, metres")
    p.add_argument("--marker_length_m", type=float, default=d.marker_length_m, help="printed marker side, metres")
    p.add_argument("--dictionary", default=d.dictionary, help="OpenCV ArUco dictionary of the markers")


def _board_from_args(a) -> CharucoBoardSpec:
    return CharucoBoardSpec(a.squares_x, a.squares_y, a.square_length_m, a.marker_length_m, a.dictionary)


def main(argv=None):
    p = argparse.ArgumentParser(description="camera-to-base calibration (static cameras, marker on the gripper)")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("solve", help="solve extrinsics from a samples file")
    s.add_argument("--samples", required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--method", default="kabsch", choices=METHODS)
    s.add_argument("--max_rms_m", type=float, default=0.005, help="fail when a camera's residual is larger")
    m = sub.add_parser("sim", help="write synthetic samples from the MuJoCo scene")
    m.add_argument("--out", required=True)
    m.add_argument("--num_poses", type=int, default=15)
    m.add_argument("--noise", type=float, default=0.0)
    m.add_argument("--seed", type=int, default=0)
    b = sub.add_parser("board", help="write the ChArUco board as a PNG to print")
    b.add_argument("--out", required=True, help="PNG file (its dpi is stored in it)")
    b.add_argument("--dpi", type=int, default=300, help="print resolution, dots per inch")
    b.add_argument("--margin_m", type=float, default=0.01, help="white margin around the chessboard, metres")
    _add_board_arguments(b)
    c = sub.add_parser("collect", allow_abbrev=False,
                       help="move the arm through poses, find the board it holds in every camera, solve, write",
                       epilog="Robot flags: --robot.<field>=<value> of the ur5e robot, as for lerobot-record.")
    c.add_argument("--out", required=True, help="the extrinsics file to write")
    c.add_argument("--samples_out", help="also write the collected samples here (re-solve them with `solve`); "
                   "written before the checks, so kept when one fails")
    c.add_argument("--method", default="hand_eye", choices=METHODS,
                   help="hand_eye: AX = XB on board poses, estimates the mount; kabsch: needs --board_offset")
    c.add_argument("--board_offset", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="the board centre in the TCP frame, metres (kabsch)")
    _add_board_arguments(c)
    c.add_argument("--poses", help="JSON list of 4x4 base_T_tcp targets to visit instead of the generated sweep")
    c.add_argument("--num_poses", type=int, default=24, help="generated poses, around the TCP pose at the start")
    c.add_argument("--radius_m", type=float, default=0.08, help="generated positions: start +- this per axis")
    c.add_argument("--max_tilt_deg", type=float, default=15.0, help="generated poses: random tilt up to this")
    c.add_argument("--yaw_range_deg", type=float, default=90.0,
                   help="generated poses: yaw about base z swept from -this to +this (0: face one way)")
    c.add_argument("--seed", type=int, default=0, help="of the generated poses")
    c.add_argument("--settle_steps", type=int, default=5, help="control periods held still before each capture")
    c.add_argument("--min_detections", type=int, default=6,
                   help="fail when a camera finds the board at fewer poses (>= 4; 8+ gives a safer fit)")
    c.add_argument("--min_corners", type=int, default=6, help="ChArUco corners a board detection needs")
    c.add_argument("--max_rms_m", type=float, default=0.005, help="fail when a camera's residual is larger")
    a, extra = p.parse_known_args(argv)
    if extra and a.cmd != "collect":
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(level=logging.INFO)
    if a.cmd == "solve":
        write_calibration(solve_samples(json.loads(Path(a.samples).read_text()), a.method), a.out, a.max_rms_m)
    elif a.cmd == "sim":
        samples, _ = sim_samples(a.num_poses, a.noise, a.seed)
        Path(a.out).write_text(json.dumps(samples))
        print(f"wrote {a.out}")
    elif a.cmd == "board":
        board = _board_from_args(a)
        width, height = write_board_png(board, a.out, a.dpi, a.margin_m)
        print(f"wrote {a.out}: {1000 * width:.0f} x {1000 * height:.0f} mm at {a.dpi} dpi; print at 100 % and "
              f"check that a square measures {1000 * board.square_length_m:.1f} mm")
    else:
        from .ur5e import UR5e

        board = _board_from_args(a)
        robot = UR5e(robot_config_from_flags(extra))
        if robot.world is not None:
            robot.world.hold_board(board)
        with robot:
            poses = load_poses(a.poses) if a.poses else sweep_poses(
                pose_matrix(*robot.arm.tcp_pose()), a.num_poses, robot.limits.workspace_min,
                robot.limits.workspace_max, a.radius_m, a.max_tilt_deg, a.yaw_range_deg, a.seed)
            calib, _ = calibrate_from_images(robot, board, poses, a.method, a.board_offset, a.min_detections,
                                             a.settle_steps, a.min_corners, samples_out=a.samples_out)
        write_calibration(calib, a.out, a.max_rms_m)


if __name__ == "__main__":
    main()
