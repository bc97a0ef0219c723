"""Planning-time keypose ensemble: one high level, the scene at several placements on its grid, one consensus t_high.

The high level's keypose is read off a voxel grid (2.5 cm voxels in the CPU preset), and the soft-argmax over the
argmax's neighbours refines it only as far as the logits around it are informative. The same scene moved by a
fraction of a voxel, or turned by an angle between the grid's quarter turns, lands on the grid at another sub-voxel
phase, and its keypose, moved back, errs differently; training already shows the networks such placements
(``augment_yaw_deg``, ``augment_shift_voxels``). Pooling the copies' keyposes cuts the quantization error. The pool
is the mean of the keyposes within one voxel edge of their medoid, so copies that picked another keyframe (a voxel or
more away) are left out rather than averaged in.

The copies: the cloud shifted by a quarter voxel either way on every axis (8 copies), and with 16 also each of those
turned by half the group's rotation step (``pi / group_order``) about the workspace's vertical axis. That set is
closed under quarter turns about the axis ((+-d/4, +-d/4) maps onto itself) and the medoid and mean do not depend on
the copies' order, so the ensemble keeps the plain high level's exact equivariance under quarter turns.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor

from .augmentation import move_positions

ENSEMBLE_SIZES = (1, 8, 16)  # keypose_ensemble's choices: off, quarter-voxel shifts, those at two yaws


def ensemble_placements(copies: int, group_order: int, voxel_size: Tensor) -> tuple[Tensor, Tensor]:
    """``(K,)`` yaws (radians) and ``(K, 3)`` shifts (metres) of the ``copies`` placements (one of ENSEMBLE_SIZES
    above 1); ``voxel_size`` ``(3,)`` is a voxel's edge per axis."""
    if copies not in ENSEMBLE_SIZES[1:]:
        raise ValueError(f"an ensemble has {ENSEMBLE_SIZES[1:]} copies, got {copies}")
    signs = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=3)), device=voxel_size.device)
    shifts = signs * voxel_size / 4
    yaws = [0.0] if copies == 8 else [0.0, math.pi / group_order]
    yaw = torch.tensor(yaws, device=voxel_size.device).repeat_interleave(len(shifts))
    return yaw, shifts.repeat(len(yaws), 1)


def consensus_keypose(estimates: Tensor, radius: float) -> Tensor:
    """``(B, K, 3)`` keyposes of K copies -> ``(B, 3)``: the mean of those within ``radius`` (metres) of their medoid
    (the copy with the least summed distance to the others). Permutation invariant in K; commutes with rigid motions
    of all the estimates."""
    distances = torch.cdist(estimates, estimates)  # (B, K, K)
    medoid = distances.sum(-1).argmin(-1)
    near = distances[torch.arange(len(estimates), device=estimates.device), medoid] <= radius  # (B, K), medoid in it
    weights = near.to(estimates.dtype).unsqueeze(-1)
    return (weights * estimates).sum(1) / weights.sum(1)


def place_copies(cloud: Tensor, center: Tensor, yaw: Tensor, shift: Tensor) -> Tensor:
    """``(B, N, C)`` cloud -> ``(B * K, N, C)``: each scene at the K placements ``yaw`` ``(K,)``, ``shift``
    ``(K, 3)`` about the vertical axis through ``center`` ``(3,)``, scene-major (copies of scene 0 first)."""
    batch, k = cloud.shape[0], len(yaw)
    copies = cloud.repeat_interleave(k, 0)
    xyz = move_positions(copies[..., :3], center, yaw.repeat(batch), shift.repeat(batch, 1))
    return torch.cat([xyz, copies[..., 3:]], dim=-1)


def return_keyposes(keyposes: Tensor, center: Tensor, yaw: Tensor, shift: Tensor) -> Tensor:
    """``(B * K, 3)`` keyposes of the placed copies -> ``(B, K, 3)`` in the scene's own frame (the inverse of
    :func:`place_copies`' motion)."""
    k = len(yaw)
    batch = keyposes.shape[0] // k
    back = move_positions(keyposes - shift.repeat(batch, 1), center, -yaw.repeat(batch), torch.zeros_like(keyposes))
    return back.view(batch, k, 3)
