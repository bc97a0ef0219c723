"""The feature names the robot and teleoperator share, and pose10 vectors <-> their dicts (the conversions to and
from ``(position, rotation, gripper)`` are ``lerobot_hep.policy.geometry.to_pose10`` / ``from_pose10``).

Feature names are the pose10 entries (``lerobot_hep.policy.geometry``) with LeRobot's ``.pos`` suffix:
``x.pos y.pos z.pos r00.pos r10.pos r01.pos r11.pos r02.pos r12.pos gripper.pos``. The suffix matters:
``lerobot-rollout`` only forwards scalar robot features whose names end in ``.pos`` / ``.vel`` to the policy and
only sends those action keys back, so plain ``x`` would be silently dropped at deployment.
``rIJ`` is entry (I, J) of the end-effector rotation matrix (base frame), order = geometry.POSE10.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lerobot_hep.policy.geometry import POSE10_NAMES

POSE10_KEYS = tuple(f"{n}.pos" for n in POSE10_NAMES)


def pose10_to_dict(vec) -> dict[str, float]:
    return {k: float(x) for k, x in zip(POSE10_KEYS, np.asarray(vec).reshape(10), strict=True)}


def dict_to_pose10(values: Mapping[str, float]) -> np.ndarray:
    """Action/observation dict -> (10,) vector. Raises KeyError naming the missing keys."""
    missing = [k for k in POSE10_KEYS if k not in values]
    if missing:
        raise KeyError(f"pose10 dict is missing keys {missing} (expected {list(POSE10_KEYS)})")
    return np.array([float(values[k]) for k in POSE10_KEYS], dtype=np.float64)
