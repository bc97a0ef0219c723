"""Equivariant 3-D U-Net (invariant logits rotate with the grid) and grid encoder (regular fields permuted)."""

import pytest
import torch
from escnn import gspaces
from escnn import nn as enn

from lerobot_hep.policy.stacked_voxel import StackedVoxelEncoder
from lerobot_hep.policy.unet3d import EquivariantGridEncoder, EquivariantUNet3D, equivariant_conv3d
from lerobot_hep.policy.voxelize import voxelize

N = 4
WIDTHS = (2, 4, 8)


@pytest.fixture(scope="module")
def in_type():
    gs = gspaces.rot2dOnR3(N)
    return enn.FieldType(gs, 2 * [gs.regular_repr])


def _random_input(in_type, batch=2, side=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, in_type.size, side, side, side, generator=g)
    x[x < 0.8] = 0  # sparse, like a voxelized scene
    return enn.GeometricTensor(x, in_type)


def _element(in_type, k):
    return in_type.fibergroup.elements[k]


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_unet_logits_rotate_with_the_grid(in_type, box, mode):
    torch.manual_seed(0)
    net = EquivariantUNet3D(in_type, WIDTHS, zero_init_head=False).train(mode == "train")
    x = _random_input(in_type)
    with torch.no_grad():
        base = net(x)
        assert base.shape == (2, 16, 16, 16)
        for k in (1, 2, 3):
            rotated = net(x.transform(_element(in_type, k)))
            # a +90 degree scene rotation (x -> y) is rot90 from the x axis towards the y axis of [b, x, y, z]
            assert box.rel_err(rotated, torch.rot90(base, k, dims=(1, 2))) < 1e-4
        assert box.rel_err(net(x.transform(_element(in_type, 1))), torch.rot90(base, -1, dims=(1, 2))) > 0.1


def test_unet_from_point_cloud_end_to_end(box):
    """Rotating the scene about the box's centre axis rotates the heatmap: argmax moves to (G-1-iy, ix, iz)."""
    torch.manual_seed(0)
    enc = StackedVoxelEncoder(N, 2, 4, voxel_size=tuple(box.voxel.tolist())).eval()
    net = EquivariantUNet3D(enc.out_type, WIDTHS, zero_init_head=False).eval()
    pts = box.make_cloud(1, 300, seed=1)

    def heat(p):
        cloud = voxelize(p, box.lo, box.hi, box.grid, 6, generator=torch.Generator().manual_seed(0))
        cloud.point_features = cloud.point_features.float()
        return net(enc(cloud))

    with torch.no_grad():
        base, rotated = heat(pts), heat(box.rotate(pts, 1))
    assert box.rel_err(rotated, torch.rot90(base, 1, dims=(1, 2))) < 1e-4
    ix, iy, iz = torch.unravel_index(base[0].argmax(), base[0].shape)
    assert rotated[0].argmax() == (((15 - iy) * 16 + ix) * 16 + iz)


@pytest.mark.parametrize("side", [24, 32])
def test_unet_grid_sizes(in_type, side):
    net = EquivariantUNet3D(in_type, (1, 2, 2), zero_init_head=False).eval()
    with torch.no_grad():
        assert net(_random_input(in_type, 1, side)).shape == (1, side, side, side)


def test_unet_rejects_indivisible_grid(in_type):
    net = EquivariantUNet3D(in_type, WIDTHS, zero_init_head=False)
    with pytest.raises(ValueError):
        net(_random_input(in_type, 1, 18))


def test_unet_trains(in_type):
    net = EquivariantUNet3D(in_type, WIDTHS, zero_init_head=False).train()
    logits = net(_random_input(in_type, 2))
    target = torch.tensor([5 * 256 + 3 * 16 + 2, 100])
    loss = torch.nn.functional.cross_entropy(logits.flatten(1), target)
    loss.backward()
    assert torch.isfinite(loss) and all(p.grad is not None for p in net.parameters())


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_grid_encoder_permutes_regular_fields(in_type, box, mode):
    torch.manual_seed(0)
    enc = EquivariantGridEncoder(in_type, WIDTHS, out_fields=5, grid_size=16).train(mode == "train")
    x = _random_input(in_type)
    with torch.no_grad():
        base = enc(x)
        assert base.shape == (2, 5 * N)
        for k in (1, 2, 3):
            rotated = enc(x.transform(_element(in_type, k)))
            # field-major, group element minor; element g_k shifts each field by +k
            assert box.rel_err(rotated, base.reshape(2, 5, N).roll(k, -1).flatten(1)) < 1e-4
        wrong = base.reshape(2, 5, N).roll(-1, -1).flatten(1)
        assert box.rel_err(enc(x.transform(_element(in_type, 1))), wrong) > 0.1


def test_grid_encoder_other_sizes_and_validation(in_type):
    for side in (24, 32):
        enc = EquivariantGridEncoder(in_type, (1, 2, 2), out_fields=3, grid_size=side).eval()
        with torch.no_grad():
            assert enc(_random_input(in_type, 1, side)).shape == (1, 3 * N)
    with pytest.raises(ValueError):
        enc(_random_input(in_type, 1, 16))  # built for 32
    with pytest.raises(ValueError):
        EquivariantGridEncoder(in_type, WIDTHS, 3, grid_size=18)


@pytest.mark.parametrize("kernel_size", [3, 2, 1])
def test_trivial_group_uses_a_complete_kernel_basis(kernel_size):
    """group_order=1 (no equivariance): convolutions span every k x k x k kernel, i.e. an ordinary Conv3d
    (escnn's default basis is band-limited: a strict subspace)."""
    gs = gspaces.rot2dOnR3(1)
    ft = enn.FieldType(gs, 2 * [gs.regular_repr])
    full = 4 * kernel_size**3
    options = (True, None, False) if kernel_size == 3 else (True, None)  # None: default, full for C1
    for option in options:
        conv = equivariant_conv3d(ft, ft, kernel_size, padding=0, full_basis=option)
        n = conv.weights.numel()
        filters = torch.stack([conv.basisexpansion(torch.eye(n)[i]).flatten() for i in range(n)])
        rank = torch.linalg.matrix_rank(filters).item()
        assert rank == full if option is not False else rank < full


def test_trivial_group_networks_run():
    gs = gspaces.rot2dOnR3(1)
    ft = enn.FieldType(gs, 2 * [gs.regular_repr])
    x = enn.GeometricTensor(torch.randn(1, 2, 16, 16, 16), ft)
    with torch.no_grad():
        assert EquivariantUNet3D(ft, (8, 8), zero_init_head=False).eval()(x).shape == (1, 16, 16, 16)
        assert EquivariantGridEncoder(ft, (8, 8), 5, grid_size=16).eval()(x).shape == (1, 5)


def test_default_head_starts_from_a_uniform_heatmap():
    g = gspaces.rot2dOnR3(4)
    ft = enn.FieldType(g, [g.regular_repr])
    logits = EquivariantUNet3D(ft, (1, 2)).eval()(enn.GeometricTensor(torch.randn(2, 4, 8, 8, 8), ft))
    assert torch.allclose(logits, logits.flatten(1)[:, :1, None, None])  # one constant per sample: uniform softmax
