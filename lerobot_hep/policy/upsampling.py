"""escnn's trilinear ``R3Upsampling`` by 2, computed as three small matrix products: the same values, 2-4.5x faster.

The U-Net's decoder doubles its grid with trilinear interpolation (``align_corners=False``; nearest would break the
rotation symmetry). On CPU, PyTorch's ``upsample_trilinear3d`` kernel and its backward are slow on the policy's grids:
on a 2-core AMD EPYC (one thread) the 8^3 -> 16^3 upsampling of the CPU preset's 32 channels at batch 16 took 39 ms
forward and backward, about 5 % of a training step. Linear interpolation is separable, so the same output is one
``(2n, n)`` matrix applied along each axis in turn (:func:`linear_upsampling_matrix`); as matrix products that took
8.5 ms, forward and backward (the 4^3 -> 8^3 one of 64 channels: 5.3 against 10.6 ms). At batch 1 (planning):
0.14 against 0.75 ms and 0.15 against 0.29 ms, about 0.7 ms of the high level's 10.

Values agree with ``F.interpolate(..., scale_factor=2, mode="trilinear", align_corners=False)`` to float rounding
(tests compare them), so equivariance and checkpoints are untouched (the module holds no parameters).
"""

from __future__ import annotations

import functools

import torch
from escnn import nn as enn
from torch import Tensor


@functools.lru_cache(maxsize=64)
def linear_upsampling_matrix(n: int, device: torch.device | None = None, dtype: torch.dtype | None = None) -> Tensor:
    """``(2n, n)`` weights of 1-D linear interpolation by 2 with ``align_corners=False``: output sample ``o`` reads
    the input at ``o / 2 - 1/4``, clamped at the first and last samples, as ``F.interpolate`` does.

    Symmetric under reversing both axes (``m.flip(0, 1) == m``), so it commutes with the grid's 90-degree rotations.
    Cached per size, device and dtype (a dozen small ops to build, which would cost planning's batch-1 high level
    about a millisecond per call); read-only: the cache hands out the same tensor to every caller.
    """
    with torch.inference_mode(False):  # a cached tensor must be usable by autograd later, wherever it was built
        rows = torch.arange(2 * n, device=device)
        source = (rows.double() / 2 - 0.25).clamp(min=0)
        low = source.floor().long().clamp(max=n - 1)
        high = (low + 1).clamp(max=n - 1)
        frac = source - low
        m = torch.zeros(2 * n, n, device=device, dtype=torch.float64)
        m.index_put_((rows, low), 1 - frac, accumulate=True)
        m.index_put_((rows, high), frac, accumulate=True)  # where high == low (the last sample) the weights add to 1
        return m.to(dtype or torch.get_default_dtype())


def upsample_trilinear_2x(x: Tensor) -> Tensor:
    """``(B, C, D, H, W)`` -> ``(B, C, 2D, 2H, 2W)``: ``F.interpolate(x, scale_factor=2, mode="trilinear",
    align_corners=False)`` as one interpolation matrix per axis (W, then H, then D)."""
    b, c, d, h, w = x.shape
    mw, mh, md = (linear_upsampling_matrix(n, x.device, x.dtype) for n in (w, h, d))
    x = x @ mw.T  # (B, C, D, H, 2W)
    x = mh @ x  # (B, C, D, 2H, 2W): the matrix broadcasts over the leading axes
    return (md @ x.reshape(b, c, d, 4 * h * w)).reshape(b, c, 2 * d, 2 * h, 2 * w)


class R3Upsampling(enn.R3Upsampling):
    """``escnn.nn.R3Upsampling(in_type, scale_factor=2, mode="trilinear", align_corners=False)`` whose interpolation
    is :func:`upsample_trilinear_2x` (same values). Equivariant under the grid's rotations, as escnn's is."""

    def __init__(self, in_type: enn.FieldType) -> None:
        super().__init__(in_type, scale_factor=2, mode="trilinear", align_corners=False)

    def forward(self, input: enn.GeometricTensor) -> enn.GeometricTensor:
        if input.type != self.in_type:
            raise ValueError("input GeometricTensor has the wrong field type for this upsampling")
        if input.tensor.dim() != 5:
            raise ValueError(f"expected a (B, C, D, H, W) grid, got shape {tuple(input.tensor.shape)}")
        return enn.GeometricTensor(upsample_trilinear_2x(input.tensor), self.out_type)
