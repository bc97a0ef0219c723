"""Training-time scene augmentation: the symmetry the networks are built for, at the angles and shifts the grid misses.

HEP is ``T(3) x SO(2)``-equivariant in principle, but on a cubic voxel grid with ``C_N`` convolutions it is exact only
for quarter turns about the workspace's vertical axis and for whole-voxel shifts. Rotating a training sample's whole
scene (cloud, state history, action targets, keypose) by a continuous random yaw about that axis, and shifting it by a
random sub-voxel offset, shows the networks the in-between cases the demonstrations never contain. Every pose is moved
the way the scene is: positions ``p -> Rz (p - c) + c + s``, planar rotation entries ``v -> Rz v``, scalars unchanged,
so each augmented sample is an exact demonstration of the transformed scene.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .geometry import PoseLayout, rotate_points_z


def random_scene_transforms(
    batch_size: int, max_yaw_deg: float, max_shift: Tensor, device=None, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """``(B,)`` yaw angles uniform in ``[-max_yaw_deg, max_yaw_deg]`` (radians) and ``(B, 3)`` shifts uniform in
    ``[-max_shift, max_shift]`` per axis (metres; ``max_shift`` ``(3,)``)."""
    u = torch.rand(batch_size, 4, generator=generator).to(device)
    yaw = (2 * u[:, 0] - 1) * math.radians(max_yaw_deg)
    shift = (2 * u[:, 1:] - 1) * max_shift.to(device)
    return yaw, shift


def move_positions(xyz: Tensor, center: Tensor, yaw: Tensor, shift: Tensor) -> Tensor:
    """``Rz(yaw) (p - center) + center + shift`` for positions ``(B, ..., 3)``, per sample ``yaw`` ``(B,)``,
    ``shift`` ``(B, 3)``."""
    flat = xyz.reshape(xyz.shape[0], -1, 3)
    moved = rotate_points_z(flat, yaw, center) + shift[:, None]
    return moved.reshape(xyz.shape)


def transform_scene(
    cloud: Tensor,
    poses: list[Tensor],
    keypose: Tensor,
    layout: PoseLayout,
    center: Tensor,
    yaw: Tensor,
    shift: Tensor,
) -> tuple[Tensor, list[Tensor], Tensor]:
    """Rotate by ``yaw`` ``(B,)`` about the vertical axis through ``center`` ``(3,)``, then translate by ``shift``
    ``(B, 3)``: the cloud ``(B, N, C>=3)`` (colour untouched), each ``(B, T, layout.dim)`` tensor of ``poses``
    (positions in metres and rotation entries as they are: HEP's normalization leaves them unscaled; the gripper is
    invariant) and the keypose ``(B, 3)``. Returns them in the same order."""
    cloud = torch.cat([move_positions(cloud[..., :3], center, yaw, shift), cloud[..., 3:]], dim=-1)
    keypose = move_positions(keypose, center, yaw, shift)
    moved = []
    for x in poses:
        x = x.clone()
        x[..., :3] -= center
        x = layout.rotate_z(x, yaw[:, None])
        x[..., :3] += center + shift[:, None]
        moved.append(x)
    return cloud, moved, keypose
