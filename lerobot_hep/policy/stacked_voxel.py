"""Equivariant stacked-voxel encoder (HEP paper, "Stacked Voxel Representation"; VoxelNet's VFE made equivariant).

Each occupied voxel's points go through a small PointNet whose input is the point's offset to the voxel centre
(T(3)-invariant) and whose layers are escnn equivariant linear maps of the cyclic group ``C_N`` (rotations about z):
the planar offset ``(dx, dy)`` is an ``irrep(1)`` vector, ``dz`` and the colour are invariant scalars. Hidden features
are regular fields, so the point-wise ReLU and the max over a voxel's points commute with the group action. The
per-voxel features are scattered into a dense grid: the result is ``T(3) x C_N``-equivariant (paper's Proposition):
rotating the scene by ``g`` rotates the grid and permutes each regular field by ``g``.

``group_order=1`` (the "no equivariance" ablation) runs the very same code on the trivial group, where every field
is one ordinary channel and escnn's linear maps are unconstrained: an ordinary PointNet. Field counts are
*not* rescaled here: a caller that wants the same channel width as ``C_N`` passes ``fields * N``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from escnn import gspaces
from escnn import nn as enn
from escnn.group import Group, Representation, directsum
from torch import Tensor, nn

from .mixed_precision import Linear
from .voxelize import VoxelizedCloud, xyz_grid_to_escnn


def check_group_order(group_order: int) -> int:
    """Validate the cyclic group order ``N`` (1 = no symmetry, 2 = C2, >= 3 = C_N); returns it as int."""
    if int(group_order) != group_order or group_order < 1:
        raise ValueError(f"group_order must be a positive integer (1 = no equivariance), got {group_order!r}")
    return int(group_order)


def planar_vector_reps(group: Group, frequency: int = 1) -> list[Representation]:
    """Representations of ``C_N`` under which a planar vector ``(v_x, v_y)`` transforms that turns by
    ``frequency * theta`` when the scene turns by ``theta`` (1: an ordinary vector; ``m``: the angle of something
    defined modulo ``2 pi / m``, such as a cube's yaw), as escnn fields.

    With ``k = frequency mod N``: ``k == 0``, two invariant scalars (always so on C1, the no-symmetry case);
    ``2 k == N``, two copies of the 1-D sign irrep (each turn by ``2 pi / N`` negates both entries); ``2 k < N``, the
    2-D ``irrep(k)`` (counter-clockwise, x -> y); ``2 k > N``, ``irrep(N - k)`` with ``v_y`` flipped (turning by
    ``-(N - k) theta`` is turning by ``k theta`` on ``C_N``).
    """
    n = group.order()
    k = frequency % n
    if k == 0:
        return [group.trivial_representation] * 2
    if 2 * k == n:
        return [group.irrep(k)] * 2
    if 2 * k < n:
        return [group.irrep(k)]
    return [directsum([group.irrep(n - k)], change_of_basis=np.diag([1.0, -1.0]), name=f"planar_frequency_{k}")]


class StackedVoxelEncoder(nn.Module):
    """Per-voxel equivariant PointNet -> dense feature grid of regular fields.

    Args:
        group_order: ``N`` of the cyclic rotation group ``C_N`` about z (1 disables equivariance, see module doc).
        out_fields: regular fields of the output grid (``out_fields * N`` channels).
        hidden_fields: regular fields of the PointNet's hidden layers.
        extra_channels: channels per point after xyz (3 for rgb).
        voxel_size: ``(sx, sy, sz)`` metres (required; :func:`~lerobot_hep.policy.voxelize.voxel_size`); offsets
            are divided by it so the inputs are O(1). ``sx == sy`` is required (a rotation about z must map the voxel
            to itself).
        stacked: True: VoxelNet-style stacked voxels (two point-wise layers, the second seeing the voxel's max-pooled
            feature, then a masked max over the ``K`` points). False: the paper's "no stacked voxel" ablation: the
            voxel's mean offset, mean colour and occupancy (``points in voxel / K``) lifted by one equivariant linear
            map.

    Attributes:
        gspace: ``gspaces.rot2dOnR3(N)``, the 3-D space of the output grid.
        in_type: per-point (stacked) or per-voxel (not stacked) input field type on ``no_base_space(C_N)``:
            planar offset, z offset, extra channels (, occupancy).
        out_type: ``out_fields`` regular fields on ``gspace``: the type of :meth:`forward`'s output.
    """

    def __init__(
        self,
        group_order: int,
        out_fields: int,
        hidden_fields: int,
        extra_channels: int = 3,
        voxel_size: Sequence[float] | None = None,
        stacked: bool = True,
    ) -> None:
        super().__init__()
        self.group_order = check_group_order(group_order)
        if voxel_size is None:
            raise ValueError("voxel_size (sx, sy, sz) in metres is required, e.g. voxelize.voxel_size(lo, hi, G)")
        sx, sy, sz = (float(v) for v in voxel_size)
        if not math.isclose(sx, sy, rel_tol=1e-6):
            raise ValueError(f"voxel_size x and y must be equal for rotation equivariance, got {voxel_size}")
        self.register_buffer("_offset_scale", torch.tensor([1 / sx, 1 / sy, 1 / sz]), persistent=False)
        self.extra_channels = int(extra_channels)
        self.stacked = bool(stacked)

        self.gspace = gspaces.rot2dOnR3(self.group_order)
        group = self.gspace.fibergroup
        points = gspaces.no_base_space(group)
        trivial = group.trivial_representation
        in_reps = planar_vector_reps(group) + [trivial] * (1 + self.extra_channels + (0 if stacked else 1))
        self.in_type = enn.FieldType(points, in_reps)
        hidden = enn.FieldType(points, hidden_fields * [group.regular_representation])
        per_voxel = enn.FieldType(points, out_fields * [group.regular_representation])
        self.out_type = enn.FieldType(self.gspace, out_fields * [self.gspace.regular_repr])

        if self.stacked:
            self.point_layer1 = enn.SequentialModule(Linear(self.in_type, hidden), enn.ReLU(hidden))
            self.point_layer2 = enn.SequentialModule(Linear(hidden + hidden, hidden), enn.ReLU(hidden))
            self.head = Linear(hidden, per_voxel)
        else:
            self.head = Linear(self.in_type, per_voxel)

    def point_inputs(self, cloud: VoxelizedCloud) -> Tensor:
        """``(P, C)`` packed point features -> ``(P, 3 + extra)`` scaled inputs in ``in_type`` order."""
        feats = cloud.point_features
        if feats.shape[-1] != 3 + self.extra_channels:
            raise ValueError(f"expected {3 + self.extra_channels} point channels, got {feats.shape[-1]}")
        # planar offset first (the irrep(1) field), then dz, then colour: matches in_type
        return torch.cat([feats[..., :3] * self._offset_scale.to(feats.dtype), feats[..., 3:]], dim=-1)

    def voxel_features(self, cloud: VoxelizedCloud) -> Tensor:
        """``(M, out_fields * N)`` feature of every occupied voxel (field-major, group element minor).

        The point-wise layers run on the ``P`` packed points and the max over each voxel's points is a segment
        reduction over their contiguous runs, so no padding slot is ever computed.
        """
        x = self.point_inputs(cloud)
        counts = cloud.points_per_voxel
        if counts.numel() == 0:  # no point in the grid (e.g. an empty local window above the keypose): all empty
            return x.new_zeros(0, self.out_type.size)
        if not self.stacked:
            mean = torch.segment_reduce(x, "mean", lengths=counts)
            occupancy = (counts.to(x.dtype) / cloud.max_points_per_voxel).unsqueeze(-1)
            return self.head(enn.GeometricTensor(torch.cat([mean, occupancy], -1), self.in_type)).tensor
        h = self.point_layer1(enn.GeometricTensor(x, self.in_type)).tensor
        h = torch.cat([h, _voxel_max(h, counts)[cloud.voxel_of_point]], dim=-1)
        h = self.point_layer2(enn.GeometricTensor(h, self.point_layer2.in_type)).tensor
        return self.head(enn.GeometricTensor(_voxel_max(h, counts), self.head.in_type)).tensor

    def forward(self, cloud: VoxelizedCloud) -> enn.GeometricTensor:
        """Voxelized cloud -> ``GeometricTensor`` ``(B, out_fields * N, G, G, G)`` of ``out_type``, escnn axis order
        ``(-z, -y, x)``; empty voxels are zero."""
        feats = self.voxel_features(cloud)
        B, G = cloud.batch_size, cloud.grid_size
        b, ix, iy, iz = cloud.voxel_coords.unbind(-1)
        flat = ((b * G + ix) * G + iy) * G + iz
        dense = feats.new_zeros(B * G**3, feats.shape[-1]).index_put((flat,), feats)
        dense = dense.reshape(B, G, G, G, -1).permute(0, 4, 1, 2, 3)  # (B, C, x, y, z)
        return enn.GeometricTensor(xyz_grid_to_escnn(dense).contiguous(), self.out_type)


def _voxel_max(h: Tensor, counts: Tensor) -> Tensor:
    """``(P, C)`` point features, grouped in runs of ``counts`` ``(M,)`` (each >= 1) -> ``(M, C)`` max per run.

    Permutation-invariant within a voxel; a max commutes with the regular representation's permutations."""
    return torch.segment_reduce(h, "max", lengths=counts)
