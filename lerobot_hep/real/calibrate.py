"""Camera-to-base calibration command (static cameras, marker on the gripper).

    # solve from collected marker observations (see the samples format below)
    python -m lerobot_hep.real.calibrate solve --samples samples.json --out calib/extrinsics.json [--method kabsch]
    # synthetic samples from the MuJoCo scene with known extrinsics (to check the pipeline end to end)
    python -m lerobot_hep.real.calibrate sim --out samples.json [--num_poses 15 --noise 0.001]

Methods: ``kabsch`` (default) fits ``base_T_cam`` to marker *positions*: the marker centre in the camera frame
(e.g. ArUco corners + aligned depth) against its position in the base frame, ``tcp_pose @ marker_offset``
(``marker_offset`` = marker centre in the TCP frame, measured once). ``hand_eye`` solves AX = XB (Park & Martin)
from full marker *poses* in the camera frame and needs no marker offset (it estimates ``tcp_T_marker`` too).

Samples file::

    {"marker_offset": [0, 0, 0.02],
     "cameras": {"<serial>": {"name": "front", "intrinsics": [[...]], "image_size": [H, W],
                 "samples": [{"tcp_pose": 4x4 base_T_tcp, "marker_in_camera": [x, y, z],
                              "marker_pose_in_camera": 4x4 cam_T_marker (hand_eye only)}, ...]}}}
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from .calibration import (
    Calibration,
    CameraCalibration,
    hand_eye_eye_to_hand,
    kabsch,
    marker_positions_in_base,
    save_calibration,
)
from .errors import CalibrationError

logger = logging.getLogger(__name__)


def solve_samples(samples: dict, method: str = "kabsch") -> Calibration:
    """Samples dict (format in the module doc) -> :class:`Calibration` with per-camera rms error metadata."""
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
    from scipy.spatial.transform import Rotation

    from lerobot_hep.policy.geometry import to_pose10

    from .config_ur5e import UR5eConfig
    from .pose import pose10_to_dict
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
            p, r = robot.arm.tcp_pose()
            base_t_tcp = np.eye(4)
            base_t_tcp[:3, :3], base_t_tcp[:3, 3] = r, p
            tcp_t_marker = np.eye(4)
            tcp_t_marker[:3, 3] = offset
            for serial, cam in out["cameras"].items():
                cam_t_marker = np.linalg.inv(truth[serial]) @ base_t_tcp @ tcp_t_marker
                meas = cam_t_marker[:3, 3] + rng.normal(0.0, noise, 3)
                noisy_pose = cam_t_marker.copy()
                noisy_pose[:3, 3] = meas
                cam["samples"].append({"tcp_pose": base_t_tcp.tolist(), "marker_in_camera": meas.tolist(),
                                       "marker_pose_in_camera": noisy_pose.tolist()})
    return out, truth


def main(argv=None):
    p = argparse.ArgumentParser(description="camera-to-base calibration (static cameras, marker on the gripper)")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("solve", help="solve extrinsics from a samples file")
    s.add_argument("--samples", required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--method", default="kabsch", choices=["kabsch", "hand_eye"])
    s.add_argument("--max_rms_m", type=float, default=0.005, help="fail when a camera's residual is larger")
    m = sub.add_parser("sim", help="write synthetic samples from the MuJoCo scene")
    m.add_argument("--out", required=True)
    m.add_argument("--num_poses", type=int, default=15)
    m.add_argument("--noise", type=float, default=0.0)
    m.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    if a.cmd == "solve":
        calib = solve_samples(json.loads(Path(a.samples).read_text()), a.method)
        bad = {s_: c.meta["rms_error_m"] for s_, c in calib.cameras.items() if c.meta["rms_error_m"] > a.max_rms_m}
        save_calibration(calib, a.out)
        if bad:
            raise SystemExit(f"calibration residual too large for {bad} (> {a.max_rms_m} m): check the marker "
                             f"detection and offset; file written to {a.out} anyway")
        print(f"wrote {a.out}")
    else:
        samples, _ = sim_samples(a.num_poses, a.noise, a.seed)
        Path(a.out).write_text(json.dumps(samples))
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
