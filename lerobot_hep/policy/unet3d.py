"""SO(2)-equivariant 3-D networks on voxel grids: the high-level U-Net and the low-level grid encoder.

Both are built from the same escnn blocks on ``gspaces.rot2dOnR3(N)`` (cyclic rotations ``C_N`` about z):
``[2x2x2 max-pool] -> (R3Conv -> InnerBatchNorm -> ReLU) x 2``, regular fields throughout.

Exactness on a cubic grid: only the 90-degree elements of ``C_N`` map the grid to itself (use ``C4`` to test).
Down-sampling is a ``2x2x2`` max-pool rather than a stride-2 ``3x3x3`` conv because a stride-2 conv with padding 1
samples the even indices, and ``ix -> G - 1 - ix`` maps those to odd ones when ``G`` is even: it would break the
rotation symmetry. Hence every grid side must be divisible by ``2 ** (levels - 1)``.

``N = 1`` (no-equivariance ablation): the same code on the trivial group. escnn's default kernel basis is
band-limited (on a 3x3x3 kernel it spans 160 of the 432 dimensions of a 4 -> 4 channel conv), so for ``N = 1`` the
convolutions use a complete basis by default (``full_basis``): an ordinary 3-D CNN.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from escnn import nn as enn
from torch import Tensor, nn

from .conv3d import R3Conv
from .upsampling import R3Upsampling
from .voxelize import escnn_grid_to_xyz


def _full_basis_kwargs(kernel_size: int) -> dict:
    """``R3Conv`` basis parameters whose basis spans every kernel on the ``k x k x k`` grid.

    One thin ring per distinct radius of the grid points, and on each ring spherical harmonics up to a degree whose
    count ``(L + 1) ** 2`` covers the points on that shell (full rank checked for k = 1..4; tests cover 1..3).
    """
    offsets = [i - (kernel_size - 1) / 2 for i in range(kernel_size)]
    shells: dict[int, int] = {}  # 4 r^2 (an integer for integer and half-integer offsets) -> points on the shell
    for p in itertools.product(offsets, repeat=3):
        key = round(4 * sum(v * v for v in p))
        shells[key] = shells.get(key, 0) + 1
    slack = 1 if kernel_size % 2 else 0
    degree = {key: max(math.ceil(math.sqrt(n)) - slack, 0) for key, n in shells.items()}
    rings = [math.sqrt(key) / 2 for key in sorted(shells)]
    sigma = [0.005 if r == 0 else 0.3 for r in rings]
    return dict(rings=rings, sigma=sigma, frequencies_cutoff=lambda r: degree.get(round(4 * r * r), 0))


def equivariant_conv3d(
    in_type: enn.FieldType,
    out_type: enn.FieldType,
    kernel_size: int = 3,
    padding: int | None = None,
    full_basis: bool | None = None,
) -> R3Conv:
    """``R3Conv`` (escnn's, with a faster CPU backward: :mod:`.conv3d`) with 'same' padding by default;
    ``full_basis`` (default: only for the trivial group) -> complete kernel basis, so ``N = 1`` is an ordinary
    ``Conv3d``."""
    if full_basis is None:
        full_basis = in_type.fibergroup.order() == 1
    kwargs = _full_basis_kwargs(kernel_size) if full_basis else {}
    pad = kernel_size // 2 if padding is None else padding
    return R3Conv(in_type, out_type, kernel_size, padding=pad, **kwargs)


def conv_block(
    in_type: enn.FieldType, out_type: enn.FieldType, kernel_size: int = 3, full_basis: bool | None = None
) -> enn.SequentialModule:
    """``(R3Conv -> InnerBatchNorm -> ReLU) x 2``, grid size kept.

    ``InnerBatchNorm`` (one mean and variance per regular field, shared by its group channels: equivariant) rather
    than ``IIDBatchNorm3d``, which detaches its batch statistics: its backward pass then ignores the normalization,
    and a channel that is constant over the batch (common on sparse voxel grids) has its gradient scaled by
    ``1 / sqrt(eps)``. With ``InnerBatchNorm`` the keypose head learns several times faster.
    """
    return enn.SequentialModule(
        equivariant_conv3d(in_type, out_type, kernel_size, full_basis=full_basis),
        enn.InnerBatchNorm(out_type),
        enn.ReLU(out_type, inplace=True),
        equivariant_conv3d(out_type, out_type, kernel_size, full_basis=full_basis),
        enn.InnerBatchNorm(out_type),
        enn.ReLU(out_type, inplace=True),
    )


def down_blocks(
    in_type: enn.FieldType, widths: Sequence[int], kernel_size: int = 3, full_basis: bool | None = None
) -> nn.ModuleList:
    """Encoder path shared by :class:`EquivariantUNet3D` and :class:`EquivariantGridEncoder`.

    Block ``i`` maps to ``widths[i]`` regular fields; blocks ``i >= 1`` start with a ``2x2x2`` max-pool, so block
    ``i`` runs at ``G / 2 ** i``.
    """
    if len(widths) < 1:
        raise ValueError("widths needs at least one level")
    gspace = in_type.gspace
    blocks, prev = nn.ModuleList(), in_type
    for i, w in enumerate(widths):
        out = enn.FieldType(gspace, int(w) * [gspace.regular_repr])
        block = conv_block(prev, out, kernel_size, full_basis)
        if i > 0:
            block = enn.SequentialModule(enn.PointwiseMaxPool3D(prev, 2), block)
        blocks.append(block)
        prev = out
    return blocks


def _check_grid(x: enn.GeometricTensor, in_type: enn.FieldType, levels: int) -> None:
    if x.type != in_type:
        raise ValueError("input GeometricTensor has the wrong field type")
    sizes = x.tensor.shape[-3:]
    step = 2 ** (levels - 1)
    if any(s % step for s in sizes):
        raise ValueError(f"grid sides {tuple(sizes)} must be divisible by {step} for {levels} levels (exact pooling)")


class EquivariantUNet3D(nn.Module):
    """``C_N``-equivariant 3-D U-Net: feature grid -> invariant per-voxel logits (the high-level heatmap).

    Encoder: :func:`down_blocks`. Decoder per level: trilinear ``R3Upsampling`` x2 (nearest is not equivariant;
    computed as matrix products, :mod:`.upsampling`), concatenation with the skip (the direct sum of their field
    types), :func:`conv_block`. Head: ``GroupPooling`` (max over each regular field: invariant) and a 1x1x1 conv to
    one scalar field.

    Symmetry: rotating the input by 90 degrees (``GeometricTensor.transform``) rotates the logit grid the same way:
    ``unet(rot(x)) == torch.rot90(unet(x), 1, dims=(1, 2))`` for a +90 degree (x -> y) rotation.

    Args:
        in_type: input field type on ``rot2dOnR3(N)`` (e.g. ``StackedVoxelEncoder.out_type``).
        widths: regular fields per level, e.g. ``(8, 16, 32)``; ``len(widths) - 1`` poolings.
        kernel_size: conv kernel size (odd).
        full_basis: complete kernel basis (default: only for ``N = 1``), see module doc.
        zero_init_head: start from all-zero logits (a uniform heatmap, cross-entropy ``log G^3``) rather than
            He-initialised logits of arbitrary scale, so the first training steps learn instead of unlearning.
    """

    def __init__(
        self,
        in_type: enn.FieldType,
        widths: Sequence[int] = (8, 16, 32),
        kernel_size: int = 3,
        full_basis: bool | None = None,
        zero_init_head: bool = True,
    ) -> None:
        super().__init__()
        self.in_type = in_type
        self.widths = tuple(int(w) for w in widths)
        gspace = in_type.gspace
        reg = [gspace.regular_repr]
        self.down = down_blocks(in_type, self.widths, kernel_size, full_basis)
        self.up_samplers = nn.ModuleList()
        self.up = nn.ModuleList()
        for i in reversed(range(len(self.widths) - 1)):
            deep = enn.FieldType(gspace, self.widths[i + 1] * reg)
            skip = enn.FieldType(gspace, self.widths[i] * reg)
            self.up_samplers.append(R3Upsampling(deep))
            self.up.append(conv_block(deep + skip, skip, kernel_size, full_basis))
        top = enn.FieldType(gspace, self.widths[0] * reg)
        self.pool = enn.GroupPooling(top)
        self.head = equivariant_conv3d(
            self.pool.out_type, enn.FieldType(gspace, [gspace.trivial_repr]), 1, full_basis=full_basis
        )
        if zero_init_head:
            with torch.no_grad():
                self.head.weights.zero_()

    @property
    def out_type(self) -> enn.FieldType:
        """Field type of :meth:`decode`'s features (``widths[0]`` regular fields), e.g. for a second head."""
        return self.pool.in_type

    def forward(self, x: enn.GeometricTensor) -> Tensor:
        """``GeometricTensor`` ``(B, C, G, G, G)`` (escnn order) -> logits ``(B, G, G, G)``, ``[b, ix, iy, iz]``."""
        return self.logits(self.decode(x))

    def logits(self, features: enn.GeometricTensor) -> Tensor:
        """:meth:`decode`'s features -> logits ``(B, G, G, G)``, ``[b, ix, iy, iz]``."""
        return escnn_grid_to_xyz(self.head(self.pool(features)).tensor[:, 0]).contiguous()

    def decode(self, x: enn.GeometricTensor) -> enn.GeometricTensor:
        """Encoder and decoder without the head: ``(B, C, G, G, G)`` -> full-resolution :attr:`out_type` features
        (escnn order)."""
        _check_grid(x, self.in_type, len(self.widths))
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
        for sampler, block, skip in zip(self.up_samplers, self.up, reversed(skips[:-1]), strict=True):
            # the concatenation's type is built once, in block.in_type: enn.tensor_directsum builds and compares a
            # new FieldType per call (7 % of the high level's time at batch 1)
            x = block(enn.GeometricTensor(torch.cat([sampler(x).tensor, skip.tensor], dim=1), block.in_type))
        return x


class EquivariantGridEncoder(nn.Module):
    """``C_N``-equivariant voxel-grid encoder -> one global vector of regular fields (EquiDiff's voxel obs encoder).

    :func:`down_blocks` (shared with the U-Net), then extra ``2x2x2`` max-pools while the grid side is even and above
    4, then a valid (padding 0) ``R3Conv`` whose kernel covers the remaining ``s x s x s`` grid: a learned, spatially
    aware read-out to a ``1 x 1 x 1`` grid, as EquiDiff does (global pooling would throw away where things are).

    Output layout: ``(B, out_fields * N)``, field-major, group element minor (``[f0 g0, f0 g1, ..., f1 g0, ...]``), as
    escnn stores regular fields. Symmetry: rotating the input by the group element ``g_k`` (angle ``2 pi k / N``)
    cyclically shifts each field by ``k``: ``out.reshape(B, F, N).roll(k, -1)``.

    Args:
        in_type: input field type on ``rot2dOnR3(N)``.
        widths: regular fields per level.
        out_fields: regular fields of the output vector.
        grid_size: side ``G`` of the (cubic) input grid; fixes the read-out kernel.
        kernel_size: conv kernel size of the blocks.
        full_basis: complete kernel basis (default: only for ``N = 1``).
    """

    def __init__(
        self,
        in_type: enn.FieldType,
        widths: Sequence[int] = (8, 16, 32),
        out_fields: int = 64,
        grid_size: int = 16,
        kernel_size: int = 3,
        full_basis: bool | None = None,
    ) -> None:
        super().__init__()
        self.in_type = in_type
        self.widths = tuple(int(w) for w in widths)
        self.out_fields = int(out_fields)
        self.grid_size = int(grid_size)
        step = 2 ** (len(self.widths) - 1)
        if self.grid_size % step:
            raise ValueError(f"grid_size {grid_size} must be divisible by {step} for {len(self.widths)} levels")
        gspace = in_type.gspace
        self.down = down_blocks(in_type, self.widths, kernel_size, full_basis)
        last = enn.FieldType(gspace, self.widths[-1] * [gspace.regular_repr])
        self.out_type = enn.FieldType(gspace, self.out_fields * [gspace.regular_repr])
        layers, s = [], self.grid_size // step
        while s > 4 and s % 2 == 0:
            layers.append(enn.PointwiseMaxPool3D(last, 2))
            s //= 2
        layers.append(equivariant_conv3d(last, self.out_type, s, padding=0, full_basis=full_basis))
        self.readout = enn.SequentialModule(*layers)

    def forward(self, x: enn.GeometricTensor) -> Tensor:
        """``GeometricTensor`` ``(B, C, G, G, G)`` -> ``(B, out_fields * N)`` regular-field vector."""
        _check_grid(x, self.in_type, len(self.widths))
        if tuple(x.tensor.shape[-3:]) != (self.grid_size,) * 3:
            raise ValueError(f"expected a {self.grid_size}^3 grid, got {tuple(x.tensor.shape[-3:])}")
        for block in self.down:
            x = block(x)
        return self.readout(x).tensor.flatten(1)
