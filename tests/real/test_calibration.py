"""Extrinsics file format, Kabsch / AX=XB solvers, and the calibrate command on synthetic sim data."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hep.real.calibrate import main as calibrate_main
from lerobot_hep.real.calibrate import sim_samples, solve_samples
from lerobot_hep.real.calibration import (
    Calibration,
    CameraCalibration,
    hand_eye_eye_to_hand,
    kabsch,
    load_calibration,
    save_calibration,
)
from lerobot_hep.real.errors import CalibrationError


def rigid(rng):
    t = np.eye(4)
    t[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    t[:3, 3] = rng.uniform(-1, 1, 3)
    return t


def test_round_trip_and_validation(tmp_path):
    rng = np.random.default_rng(0)
    k = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])
    calib = Calibration({"123": CameraCalibration("123", "front", rigid(rng), k, (48, 64), {"rms_error_m": 0.001})})
    path = save_calibration(calib, tmp_path / "c.json")
    back = load_calibration(path)
    np.testing.assert_allclose(back.by_name("front").cam_to_base, calib.cameras["123"].cam_to_base)
    np.testing.assert_allclose(back.by_serial("123").intrinsics, k)
    assert back.by_serial("123").image_size == (48, 64) and back.cameras["123"].meta["rms_error_m"] == 0.001
    d = json.loads(path.read_text())
    for mutate, msg in [
        (lambda d: d.update(format="other"), "not a camera-extrinsics"),
        (lambda d: d["cameras"]["123"]["cam_to_base"][3].__setitem__(3, 2.0), "last row"),
        (lambda d: d["cameras"]["123"]["cam_to_base"][0].__setitem__(0, 3.0), "not a rotation"),
        (lambda d: d["cameras"]["123"].pop("image_size"), "image_size"),
        (lambda d: d["cameras"].update({"456": dict(d["cameras"]["123"])}), "appears twice"),
    ]:
        bad = json.loads(json.dumps(d))
        mutate(bad)
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(CalibrationError, match=msg):
            load_calibration(tmp_path / "bad.json")
    with pytest.raises(CalibrationError, match="not calibrated"):
        back.by_serial("999")


def test_kabsch_exact_and_degenerate():
    rng = np.random.default_rng(1)
    t = rigid(rng)
    src = rng.uniform(-0.5, 0.5, (10, 3))
    est, rms = kabsch(src, src @ t[:3, :3].T + t[:3, 3])
    np.testing.assert_allclose(est, t, atol=1e-10)
    assert rms < 1e-10
    line = np.outer(np.linspace(0, 1, 5), [1.0, 2.0, 3.0])
    with pytest.raises(CalibrationError, match="collinear"):
        kabsch(line, line)


def test_hand_eye_exact():
    rng = np.random.default_rng(2)
    base_t_cam, tcp_t_marker = rigid(rng), rigid(rng)
    tcps = [rigid(rng) for _ in range(6)]
    cam_t_marker = [np.linalg.inv(base_t_cam) @ b @ tcp_t_marker for b in tcps]
    x, y = hand_eye_eye_to_hand(tcps, cam_t_marker)
    np.testing.assert_allclose(x, base_t_cam, atol=1e-8)
    np.testing.assert_allclose(y, tcp_t_marker, atol=1e-8)


@pytest.mark.parametrize("method", ["kabsch", "hand_eye"])
def test_recovers_sim_extrinsics_from_noisy_marker_observations(method):
    samples, truth = sim_samples(num_poses=10, noise=0.0005, seed=3, image_size=(24, 32))
    calib = solve_samples(samples, method)
    for serial, t in truth.items():
        est = calib.by_serial(serial).cam_to_base
        assert np.linalg.norm(est[:3, 3] - t[:3, 3]) < 0.005  # 0.5 mm noise at ~1 m -> mm-level camera position
        angle = np.linalg.norm(Rotation.from_matrix(est[:3, :3] @ t[:3, :3].T).as_rotvec())
        assert angle < np.radians(0.5)
        assert calib.by_serial(serial).meta["rms_error_m"] < 0.002


def test_kabsch_refuses_samples_without_the_marker_offset():
    samples, _ = sim_samples(num_poses=6, seed=3, image_size=(24, 32))
    del samples["marker_offset"]
    with pytest.raises(CalibrationError, match="marker_offset"):
        solve_samples(samples, "kabsch")
    assert solve_samples(samples, "hand_eye").cameras  # AX=XB estimates the offset itself


def test_calibrate_command(tmp_path):
    calibrate_main(["sim", "--out", str(tmp_path / "s.json"), "--num_poses", "6"])
    calibrate_main(["solve", "--samples", str(tmp_path / "s.json"), "--out", str(tmp_path / "c.json")])
    calib = load_calibration(tmp_path / "c.json")
    assert {c.name for c in calib.cameras.values()} == {"front", "left", "right"}
    assert max(c.meta["rms_error_m"] for c in calib.cameras.values()) < 1e-6  # noise-free samples
