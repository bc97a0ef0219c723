"""The U-Net's upsampling as matrix products gives F.interpolate's trilinear values and gradients, and rotates with
the grid."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from escnn import gspaces
from escnn import nn as enn

from lerobot_hep.policy.upsampling import R3Upsampling, linear_upsampling_matrix, upsample_trilinear_2x


@pytest.mark.parametrize("shape", [(2, 3, 4, 4, 4), (1, 5, 8, 8, 8), (3, 2, 1, 2, 5)])
def test_upsampling_matches_interpolate_values_and_gradients(shape):
    g = torch.Generator().manual_seed(sum(shape))
    x = torch.randn(shape, generator=g)
    grad_out = torch.randn(*shape[:2], *(2 * s for s in shape[2:]), generator=g)
    ours, theirs = x.clone().requires_grad_(), x.clone().requires_grad_()
    out = upsample_trilinear_2x(ours)
    ref = F.interpolate(theirs, scale_factor=2, mode="trilinear", align_corners=False)
    out.backward(grad_out)
    ref.backward(grad_out)
    assert out.shape == ref.shape
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(ours.grad, theirs.grad, rtol=1e-5, atol=1e-5)


def test_interpolation_matrix_rows_sum_to_one_and_are_flip_symmetric():
    for n in (1, 2, 3, 8):
        m = linear_upsampling_matrix(n, dtype=torch.float64)
        assert m.shape == (2 * n, n)
        torch.testing.assert_close(m.sum(1), torch.ones(2 * n, dtype=torch.float64))
        torch.testing.assert_close(m.flip(0, 1), m)
    # the first samples: output 0 reads input 0 (clamped), output 1 reads 3/4 of input 0 and 1/4 of input 1
    m = linear_upsampling_matrix(4, dtype=torch.float64)
    torch.testing.assert_close(m[:3], torch.tensor([[1, 0, 0, 0], [0.75, 0.25, 0, 0], [0.25, 0.75, 0, 0]],
                                                    dtype=torch.float64))


def test_module_is_equivariant_and_checks_its_input():
    gspace = gspaces.rot2dOnR3(4)
    field = enn.FieldType(gspace, 2 * [gspace.regular_repr])
    up = R3Upsampling(field)
    x = enn.GeometricTensor(torch.randn(2, field.size, 4, 4, 4), field)
    rotation = gspace.fibergroup.element(1)  # 90 degrees about z
    torch.testing.assert_close(up(x.transform(rotation)).tensor, up(x).transform(rotation).tensor,
                               rtol=1e-5, atol=1e-6)
    other = enn.FieldType(gspace, 3 * [gspace.regular_repr])
    with pytest.raises(ValueError, match="wrong field type"):
        up(enn.GeometricTensor(torch.randn(2, other.size, 4, 4, 4), other))


def test_matrices_built_during_inference_serve_training_later():
    """Planning (inference mode) may build a size's matrix first; a training step in the same process reuses it."""
    linear_upsampling_matrix.cache_clear()
    with torch.inference_mode():
        upsample_trilinear_2x(torch.randn(1, 2, 3, 3, 3))
    x = torch.randn(1, 2, 3, 3, 3, requires_grad=True)
    upsample_trilinear_2x(x).sum().backward()
    torch.testing.assert_close(x.grad, torch.full_like(x, 8.0))  # each input sample's weights sum to 2 per axis
