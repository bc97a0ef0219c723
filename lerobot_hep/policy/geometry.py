"""Pose layouts, rotations about the world z axis and the field types they carry.

HEP is equivariant to ``T(3) x SO(2)``: translations of the whole scene and rotations about the world (robot-base)
z axis. Every low-dimensional vector the policy reads or writes (end-effector state, actions) is described by a
:class:`PoseLayout` that says which of its entries form planar vectors (they rotate with the scene: ``irrep(1)``
of SO(2)) and which are invariant scalars (``trivial``).

Layouts (all absolute, in the robot-base frame, metres):

``pose10`` (default) ``[x, y, z, R00, R10, R01, R11, R02, R12, gripper]``
    ``R`` is the end-effector rotation matrix; the six rotation entries are its first two *rows*, stored column by
    column, so each column ``j`` contributes the planar vector ``(R0j, R1j)`` (EquiDiff's rot6d, ordered so every
    vector pair is contiguous). The third row is ``row0 x row1``. Field type: ``[irrep1, trivial, irrep1, irrep1,
    irrep1, trivial]``.
``xyz_gripper`` ``[x, y, z, gripper]`` for fixed-orientation robots. Field type ``[irrep1, trivial, trivial]``.

``gripper`` is a normalized closing command in ``[0, 1]``: 0 fully open, 1 fully closed (Robotiq convention).

The torch functions serve the policy; :func:`to_pose10`, :func:`from_pose10` and :func:`project_to_so3` are their
NumPy counterparts for single poses in the simulator and on the robot (the one place pose10 is converted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass(frozen=True)
class PoseLayout:
    """Which entries of a pose vector are planar vectors and which are scalars.

    Attributes:
        name: layout name (``"pose10"`` or ``"xyz_gripper"``).
        dim: vector length.
        fields: the vector split into consecutive fields, each ``"vector"`` (2 entries, rotates with the scene
            about z) or ``"scalar"`` (1 entry, invariant); this is the order of the escnn field type.
    """

    name: str
    dim: int
    fields: tuple[str, ...]

    @property
    def gripper_index(self) -> int:
        return self.dim - 1

    @property
    def vector_starts(self) -> list[int]:
        """Index of the first entry of each planar vector field."""
        starts, i = [], 0
        for f in self.fields:
            if f == "vector":
                starts.append(i)
            i += 2 if f == "vector" else 1
        return starts

    def rotate_z(self, x: Tensor, angle: float | Tensor) -> Tensor:
        """Rotate pose vectors ``x`` of shape ``(..., dim)`` by ``angle`` (radians) about the world z axis.

        Every vector field ``(a, b)`` becomes ``(cos a - sin b, sin a + cos b)``; scalars are unchanged. This is
        exactly how rotating the scene acts on positions and on the end-effector rotation ``R -> Rz R``.
        """
        angle = torch.as_tensor(angle, dtype=x.dtype, device=x.device)
        c, s = torch.cos(angle), torch.sin(angle)
        out = x.clone()
        for i in self.vector_starts:
            a, b = x[..., i], x[..., i + 1]
            out[..., i] = c * a - s * b
            out[..., i + 1] = s * a + c * b
        return out


POSE10 = PoseLayout("pose10", 10, ("vector", "scalar", "vector", "vector", "vector", "scalar"))
POSE10_NAMES = ("x", "y", "z", "r00", "r10", "r01", "r11", "r02", "r12", "gripper")  # dataset feature names
XYZ_GRIPPER = PoseLayout("xyz_gripper", 4, ("vector", "scalar", "scalar"))
POSE_LAYOUTS = {layout.name: layout for layout in (POSE10, XYZ_GRIPPER)}


def rotation_matrix_z(angle: float | Tensor, dtype=torch.float32, device=None) -> Tensor:
    """``(3, 3)`` rotation by ``angle`` radians about z (or ``(..., 3, 3)`` for a tensor of angles)."""
    angle = torch.as_tensor(angle, dtype=dtype, device=device)
    c, s, z, o = torch.cos(angle), torch.sin(angle), torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*angle.shape, 3, 3)


def rotate_points_z(points: Tensor, angle: float | Tensor, center: Tensor | None = None) -> Tensor:
    """Rotate the xyz of ``points`` ``(..., N, C>=3)`` about the vertical axis through ``center`` (default origin).

    Extra channels (colour) are left alone.
    """
    rot = rotation_matrix_z(angle, points.dtype, points.device)
    xyz = points[..., :3]
    if center is not None:
        xyz = xyz - center
    xyz = xyz @ rot.transpose(-1, -2)
    if center is not None:
        xyz = xyz + center
    return torch.cat([xyz, points[..., 3:]], dim=-1)


def matrix_to_rot6d(rot: Tensor) -> Tensor:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 6)`` ``[R00, R10, R01, R11, R02, R12]`` (see module doc)."""
    return rot[..., :2, :].transpose(-1, -2).reshape(*rot.shape[:-2], 6)


def rot6d_to_matrix(rot6d: Tensor) -> Tensor:
    """``(..., 6)`` -> ``(..., 3, 3)``: nearest rotation to the two stored rows, third row their cross product.

    The two rows are orthonormalised symmetrically (polar decomposition ``U V^T`` of the ``2 x 3`` block) rather
    than by Gram-Schmidt, so the map stays exactly SO(2)-equivariant for any input:
    ``rot6d_to_matrix(rotate_z(r)) == Rz @ rot6d_to_matrix(r)``.
    """
    rows = rot6d.reshape(*rot6d.shape[:-1], 3, 2).transpose(-1, -2)  # (..., 2, 3): rows 0 and 1
    u, _, vh = torch.linalg.svd(rows, full_matrices=False)
    rows = u @ vh
    row2 = torch.cross(rows[..., 0, :], rows[..., 1, :], dim=-1)
    return torch.cat([rows, row2.unsqueeze(-2)], dim=-2)


# --- NumPy, one pose at a time (simulator, robot, teleoperator) ------------------------------------------------------


def to_pose10(pos, rot, gripper: float, dtype=np.float64) -> np.ndarray:
    """``pos`` (3,), ``rot`` (3, 3), ``gripper`` in [0, 1] -> ``(10,)`` pose10 vector of ``dtype``."""
    rot = np.asarray(rot, dtype=np.float64)
    return np.concatenate([np.asarray(pos, dtype=np.float64).reshape(3), rot[:2, :].T.reshape(6),
                           [float(gripper)]]).astype(dtype)


def pose10_yaw(poses):
    """Yaw (radians) of pose10 poses ``(..., 10)``, a NumPy array or a torch tensor: the direction of the end
    effector's x axis in the plane, ``atan2(R10, R00)``."""
    atan2 = torch.atan2 if isinstance(poses, Tensor) else np.arctan2
    return atan2(poses[..., 4], poses[..., 3])


def wrap_angle(angle, period: float = 2 * np.pi):
    """Wrap ``angle`` (a float, NumPy array or torch tensor) into ``[-period/2, period/2)`` (``period=pi/2`` for a
    cube's symmetry, ``pi`` for a two-finger grasp's)."""
    return (angle + period / 2) % period - period / 2


def from_pose10(vec) -> tuple[np.ndarray, np.ndarray, float]:
    """``(10,)`` pose10 -> ``(pos (3,), rot (3, 3), gripper)``, float64. The rotation is the nearest one to the
    stored rows, orthonormalized symmetrically as :func:`rot6d_to_matrix` does; unnormalized rows are fine."""
    v = np.asarray(vec, dtype=np.float64).reshape(10)
    u, _, vt = np.linalg.svd(v[3:9].reshape(3, 2).T, full_matrices=False)  # rows 0 and 1 of R, (2, 3)
    rows = u @ vt
    return v[:3].copy(), np.vstack([rows, np.cross(rows[0], rows[1])]), float(v[9])


def project_to_so3(mat) -> np.ndarray:
    """Nearest rotation matrix (det +1) to a ``(3, 3)`` array: SVD, and for a reflection the axis of the smallest
    singular value flipped."""
    u, _, vt = np.linalg.svd(np.asarray(mat, dtype=np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt
