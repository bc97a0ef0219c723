"""Small numpy rotation helpers shared by the scene, the IK and the scripted experts (no mujoco import); pose10
conversions live in ``lerobot_hep.policy.geometry``.

Frames: robot base, z up. The "tool down" orientation with yaw ``psi`` is ``Rz(psi) @ diag(1, -1, -1)``: the TCP
z axis points down, its x axis points along ``(cos psi, sin psi, 0)`` and the fingers close along its y axis.
"""

from __future__ import annotations

import numpy as np

TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def rot_z(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tool_down(yaw: float) -> np.ndarray:
    """Gripper pointing straight down, turned by ``yaw`` about z. ``(3, 3)``."""
    return rot_z(yaw) @ TOOL_DOWN


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotation vector ``(3,)`` (world frame) taking ``current`` to ``target``: ``log(target @ current.T)``."""
    r = target @ current.T
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-6:
        return 0.5 * axis
    if np.pi - angle < 1e-4:  # near 180 degrees the antisymmetric part vanishes: use the diagonal
        k = np.argmax(np.diag(r))
        v = r[:, k] + np.eye(3)[k]
        return angle * v / np.linalg.norm(v)
    return angle * axis / (2.0 * np.sin(angle))


def yaw_of(rot: np.ndarray) -> float:
    """Yaw (radians) of the TCP x axis projected on the table plane."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))
