"""Camera-to-base extrinsics: the JSON file format, validation, and the solvers of the calibration command.

File format (``format = "lerobot_hep.camera_extrinsics"``, ``version = 1``)::

    {
      "format": "lerobot_hep.camera_extrinsics", "version": 1,
      "base_frame": "ur5e_base",               # which frame "base" is (free text, keep it consistent)
      "created": "2026-01-01T12:00:00+00:00",
      "cameras": {
        "<serial>": {
          "name": "front",                     # the robot's camera key (dataset key observation.images.<name>)
          "cam_to_base": [[...], [...], [...], [0, 0, 0, 1]],   # OpenCV camera axes -> base, metres
          "intrinsics": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],  # optional: colour K at image_size
          "image_size": [H, W],                                 # optional, required with intrinsics
          "method": "kabsch", "rms_error_m": 0.0012, "num_samples": 20              # optional metadata
        }
      }
    }

Cameras are keyed by serial (a camera moved to another mount must be recalibrated; a renamed key is not).
Intrinsics are stored so recorded datasets can be converted to point clouds offline; live, the device's own are used.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import CalibrationError

FORMAT = "lerobot_hep.camera_extrinsics"
VERSION = 1


@dataclass
class CameraCalibration:
    serial: str
    name: str
    cam_to_base: np.ndarray  # (4, 4)
    intrinsics: np.ndarray | None = None  # (3, 3)
    image_size: tuple[int, int] | None = None  # (H, W)
    meta: dict = field(default_factory=dict)


def pose_matrix(pos, rot) -> np.ndarray:
    """(4, 4) rigid transform from a position (3,) and a rotation (3, 3)."""
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def validate_transform(t, what: str = "cam_to_base", tol: float = 1e-4) -> np.ndarray:
    """(4, 4) rigid transform check (finite, last row 0 0 0 1, rotation orthonormal with det +1)."""
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (4, 4):
        raise CalibrationError(f"{what} must be 4x4, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise CalibrationError(f"{what} has non-finite entries")
    if not np.allclose(t[3], [0, 0, 0, 1], atol=tol):
        raise CalibrationError(f"{what} last row must be [0, 0, 0, 1], got {t[3].tolist()}")
    r = t[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=tol) or abs(np.linalg.det(r) - 1) > tol:
        raise CalibrationError(f"{what} rotation block is not a rotation (orthonormal, det +1)")
    if np.abs(t[:3, 3]).max() > 10:
        raise CalibrationError(f"{what} translation {t[:3, 3].tolist()} is more than 10 m away: units must be metres")
    return t


@dataclass
class Calibration:
    cameras: dict[str, CameraCalibration]
    base_frame: str = "ur5e_base"
    created: str = ""

    def by_name(self, name: str) -> CameraCalibration:
        for c in self.cameras.values():
            if c.name == name:
                return c
        names = [c.name for c in self.cameras.values()]
        raise CalibrationError(f"no camera named {name!r} in the calibration (have {names})")

    def by_serial(self, serial: str) -> CameraCalibration:
        try:
            return self.cameras[str(serial)]
        except KeyError:
            raise CalibrationError(
                f"camera serial {serial!r} is not calibrated (have {sorted(self.cameras)})"
            ) from None

    def to_dict(self) -> dict:
        cams = {}
        for serial, c in self.cameras.items():
            d = {"name": c.name, "cam_to_base": np.asarray(c.cam_to_base).tolist()}
            if c.intrinsics is not None:
                d["intrinsics"] = np.asarray(c.intrinsics).tolist()
                d["image_size"] = list(c.image_size)
            d.update(c.meta)
            cams[serial] = d
        created = self.created or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        return {"format": FORMAT, "version": VERSION, "base_frame": self.base_frame, "created": created,
                "cameras": cams}

    @classmethod
    def from_dict(cls, d: dict) -> Calibration:
        if d.get("format") != FORMAT:
            raise CalibrationError(f"not a camera-extrinsics file (format={d.get('format')!r}, expected {FORMAT!r})")
        if d.get("version") != VERSION:
            raise CalibrationError(f"unsupported calibration version {d.get('version')!r} (this code reads {VERSION})")
        cams_in = d.get("cameras")
        if not isinstance(cams_in, dict) or not cams_in:
            raise CalibrationError("calibration has no cameras")
        cams, names = {}, set()
        for serial, c in cams_in.items():
            if not serial or not isinstance(c, dict) or not c.get("name"):
                raise CalibrationError(f"camera entry {serial!r} needs a non-empty serial key and a 'name'")
            if c["name"] in names:
                raise CalibrationError(f"camera name {c['name']!r} appears twice")
            names.add(c["name"])
            t = validate_transform(c.get("cam_to_base"), f"cameras[{serial}].cam_to_base")
            k = size = None
            if c.get("intrinsics") is not None:
                k = np.asarray(c["intrinsics"], dtype=np.float64)
                if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
                    raise CalibrationError(f"cameras[{serial}].intrinsics must be a 3x3 K with positive fx, fy")
                size = c.get("image_size")
                if size is None or len(size) != 2:
                    raise CalibrationError(f"cameras[{serial}] has intrinsics but no image_size [H, W]")
                size = (int(size[0]), int(size[1]))
            meta = {k_: v for k_, v in c.items() if k_ not in ("name", "cam_to_base", "intrinsics", "image_size")}
            cams[str(serial)] = CameraCalibration(str(serial), c["name"], t, k, size, meta)
        return cls(cams, d.get("base_frame", "ur5e_base"), d.get("created", ""))


def save_calibration(calib: Calibration, path) -> Path:
    """Validate (by a round trip) and write ``calib`` as JSON; returns the path."""
    d = calib.to_dict()
    Calibration.from_dict(d)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(d, indent=2))
    return path


def load_calibration(path) -> Calibration:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"calibration file {path} does not exist") from None
    except json.JSONDecodeError as e:
        raise CalibrationError(f"calibration file {path} is not valid JSON: {e}") from None
    return Calibration.from_dict(d)


# ------------------------------------------------------------------------------------------------ solvers
def kabsch(src, dst) -> tuple[np.ndarray, float]:
    """Rigid ``T`` (4, 4) minimising ``sum |R src_i + t - dst_i|^2`` over (M, 3) correspondences (M >= 3, not
    collinear); returns ``(T, rms residual in metres)``."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise CalibrationError(f"need >= 3 matching (M, 3) points, got {src.shape} and {dst.shape}")
    cs, cd = src.mean(0), dst.mean(0)
    h = (src - cs).T @ (dst - cd)
    u, s, vt = np.linalg.svd(h)
    if s[1] < 1e-9 * max(s[0], 1e-12):
        raise CalibrationError("calibration points are (nearly) collinear: move the marker over a 3-D volume")
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = r, cd - r @ cs
    res = (src @ r.T + t[:3, 3]) - dst
    return t, float(np.sqrt((res**2).sum(1).mean()))


def marker_positions_in_base(tcp_pos, tcp_rot, marker_offset) -> np.ndarray:
    """(M, 3) marker centres in the base frame from TCP poses (M, 3), (M, 3, 3) and the marker's offset (3,) in the
    TCP frame."""
    return np.asarray(tcp_pos) + np.einsum("mij,j->mi", np.asarray(tcp_rot), np.asarray(marker_offset, float))


def _log_so3(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_rotvec()


def solve_ax_xb(a_list, b_list) -> np.ndarray:
    """Park & Martin (1994): the (4, 4) ``X`` with ``A_k X = X B_k`` for motion pairs (rotations need >= 2
    non-parallel axes)."""
    alphas = np.array([_log_so3(a[:3, :3]) for a in a_list])
    betas = np.array([_log_so3(b[:3, :3]) for b in b_list])
    m = betas.T @ alphas  # sum beta_k alpha_k^T
    w, v = np.linalg.eigh(m.T @ m)
    if w.min() < 1e-10:
        raise CalibrationError("hand-eye motions do not excite enough rotation axes (use >= 2 different axes)")
    rx = v @ np.diag(w**-0.5) @ v.T @ m.T
    lhs = np.concatenate([a[:3, :3] - np.eye(3) for a in a_list])
    rhs = np.concatenate([rx @ b[:3, 3] - a[:3, 3] for a, b in zip(a_list, b_list, strict=True)])
    tx = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    x = np.eye(4)
    x[:3, :3], x[:3, 3] = rx, tx
    return x


def hand_eye_eye_to_hand(base_T_tcp, cam_T_marker) -> tuple[np.ndarray, np.ndarray]:  # noqa: N803  (a_T_b: b in a)
    """Static camera, marker on the gripper: returns ``(base_T_cam, tcp_T_marker)``.

    ``base_T_tcp_i @ tcp_T_marker = base_T_cam @ cam_T_marker_i``; consecutive pairs give
    ``(B_j^-1 B_i) Y = Y (C_j^-1 C_i)`` (AX = XB for Y = tcp_T_marker), then ``base_T_cam`` is averaged.
    """
    b = [np.asarray(x, float) for x in base_T_tcp]
    c = [np.asarray(x, float) for x in cam_T_marker]
    if len(b) != len(c) or len(b) < 3:
        raise CalibrationError("hand-eye needs >= 3 matching pose pairs")
    a_list = [np.linalg.inv(b[j]) @ b[i] for i in range(len(b)) for j in range(i)]
    b_list = [np.linalg.inv(c[j]) @ c[i] for i in range(len(c)) for j in range(i)]
    y = solve_ax_xb(a_list, b_list)
    xs = np.array([b_i @ y @ np.linalg.inv(c_i) for b_i, c_i in zip(b, c, strict=True)])
    u, _, vt = np.linalg.svd(xs[:, :3, :3].sum(0))
    x = np.eye(4)
    x[:3, :3] = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
    x[:3, 3] = xs[:, :3, 3].mean(0)
    return x, y
