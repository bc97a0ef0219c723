"""pose10 <-> (position, rotation, gripper) and the feature names the robot and teleoperator share.

Feature names are the pose10 entries (``lerobot_hep.policy.geometry``) with LeRobot's ``.pos`` suffix:
``x.pos y.pos z.pos r00.pos r10.pos r01.pos r11.pos r02.pos r12.pos gripper.pos``. The suffix matters:
``lerobot-rollout`` only forwards scalar robot features whose names end in ``.pos`` / ``.vel`` to the policy and
only sends those action keys back, so plain ``x`` would be silently dropped at deployment.
``rIJ`` is entry (I, J) of the end-effector rotation matrix (base frame), order = geometry.POSE10.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from lerobot_hep.policy.geometry import matrix_to_rot6d, rot6d_to_matrix

POSE10_NAMES = ("x", "y", "z", "r00", "r10", "r01", "r11", "r02", "r12", "gripper")
POSE10_KEYS = tuple(f"{n}.pos" for n in POSE10_NAMES)


def to_pose10(pos, rot, gripper: float) -> np.ndarray:
    """``pos`` (3,), ``rot`` (3, 3), ``gripper`` in [0, 1] -> (10,) float64 pose10 vector."""
    r6 = matrix_to_rot6d(torch.as_tensor(np.asarray(rot, dtype=np.float64))).numpy()
    return np.concatenate([np.asarray(pos, dtype=np.float64).reshape(3), r6, [float(gripper)]])


def from_pose10(vec) -> tuple[np.ndarray, np.ndarray, float]:
    """(10,) pose10 -> ``(pos (3,), rot (3, 3) nearest rotation, gripper)``."""
    v = np.asarray(vec, dtype=np.float64).reshape(10)
    rot = rot6d_to_matrix(torch.as_tensor(v[3:9])).numpy()
    return v[:3].copy(), rot, float(v[9])


def pose10_to_dict(vec) -> dict[str, float]:
    return {k: float(x) for k, x in zip(POSE10_KEYS, np.asarray(vec).reshape(10), strict=True)}


def dict_to_pose10(values: Mapping[str, float]) -> np.ndarray:
    """Action/observation dict -> (10,) vector. Raises KeyError naming the missing keys."""
    missing = [k for k in POSE10_KEYS if k not in values]
    if missing:
        raise KeyError(f"pose10 dict is missing keys {missing} (expected {list(POSE10_KEYS)})")
    return np.array([float(values[k]) for k in POSE10_KEYS], dtype=np.float64)


def project_to_so3(mat) -> np.ndarray:
    """Nearest rotation matrix (SVD), det +1."""
    u, _, vt = np.linalg.svd(np.asarray(mat, dtype=np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt
