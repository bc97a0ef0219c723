"""Stacked-voxel encoder: T(3) x C4 equivariance of the feature grid, per-voxel grouping, ablations."""

import math

import pytest
import torch
from escnn.nn import GeometricTensor

from lerobot_hep.policy.stacked_voxel import StackedVoxelEncoder
from lerobot_hep.policy.voxelize import escnn_grid_to_xyz, voxelize

N = 4


def _encode(enc, pts, box, k_cap=8):
    cloud = voxelize(pts, box.lo, box.hi, box.grid, k_cap, generator=torch.Generator().manual_seed(0))
    cloud.point_features = cloud.point_features.float()
    return enc(cloud)


def _rotate_regular_grid(grid_xyz, k, n=N):
    """Explicit action of a ``k * 90`` degree rotation on a ``(B, F * n, X, Y, Z)`` grid of regular fields of C_n
    (n = 4 -> one step per 90 degrees): move the voxels (``rot90`` x -> y) and shift every field's group axis by
    ``k * n / 4`` (the regular representation of element ``g_j`` is the cyclic shift ``e_i -> e_{i+j}``)."""
    b, c = grid_xyz.shape[:2]
    moved = torch.rot90(grid_xyz, k, dims=(2, 3))
    fields = moved.reshape(b, c // n, n, *moved.shape[2:])
    return fields.roll(k * n // 4, dims=2).reshape_as(moved)


def _encoder(box, stacked=True, group_order=N, out_fields=3):
    torch.manual_seed(0)
    enc = StackedVoxelEncoder(group_order, out_fields, hidden_fields=4, extra_channels=3,
                              voxel_size=tuple(box.voxel.tolist()), stacked=stacked)
    return enc.eval()


@pytest.mark.parametrize("stacked", [True, False])
def test_rotation_equivariance(box, stacked):
    enc = _encoder(box, stacked)
    pts = box.make_cloud(2, 400, seed=0)
    with torch.no_grad():
        base = _encode(enc, pts, box)
        assert base.type == enc.out_type and base.tensor.shape == (2, 3 * N, 16, 16, 16)
        base_xyz = escnn_grid_to_xyz(base.tensor)
        for k in (1, 2, 3):
            rotated = _encode(enc, box.rotate(pts, k), box)
            # escnn's own group action on the escnn-ordered grid ...
            expect = base.transform(enc.gspace.fibergroup.elements[k]).tensor
            assert box.rel_err(rotated.tensor, expect) < 1e-5
            # ... equals the explicit rot90 + roll in x, y, z order
            assert box.rel_err(escnn_grid_to_xyz(rotated.tensor), _rotate_regular_grid(base_xyz, k)) < 1e-5


def test_wrong_direction_fails(box):
    """Rotating the output the wrong way (or not shifting the fields) must not match: the check can fail."""
    enc = _encoder(box)
    pts = box.make_cloud(1, 400, seed=1)
    with torch.no_grad():
        base = escnn_grid_to_xyz(_encode(enc, pts, box).tensor)
        rotated = escnn_grid_to_xyz(_encode(enc, box.rotate(pts, 1), box).tensor)
    assert box.rel_err(rotated, _rotate_regular_grid(base, 1)) < 1e-5
    assert box.rel_err(rotated, _rotate_regular_grid(base, -1)) > 0.1
    assert box.rel_err(rotated, torch.rot90(base, 1, dims=(2, 3))) > 0.1  # voxels moved, fields not shifted
    assert box.rel_err(rotated, torch.rot90(base, -1, dims=(2, 3)).reshape(1, 3, N, 16, 16, 16)
                       .roll(1, 2).flatten(1, 2)) > 0.1


def test_whole_voxel_translation_shifts_the_grid(box):
    enc = _encoder(box)
    shift = (3, -2, 1)
    pts = box.make_cloud(2, 300, seed=2, lo=4, hi=12)
    moved = pts.clone()
    moved[..., :3] += torch.tensor(shift) * box.voxel
    with torch.no_grad():
        a = escnn_grid_to_xyz(_encode(enc, pts, box).tensor)
        b = escnn_grid_to_xyz(_encode(enc, moved, box).tensor)
    assert box.rel_err(b, torch.roll(a, shift, dims=(2, 3, 4))) < 1e-5


@pytest.mark.parametrize("stacked", [True, False])
def test_each_voxel_sees_its_own_points_and_empty_voxels_are_zero(box, stacked):
    """The packed layout's grouping: a voxel's feature is the PointNet (or the mean, unstacked) of exactly the
    cloud's points inside it, recomputed here voxel by voxel from the raw points; every other voxel is zero."""
    enc = _encoder(box, stacked)
    pts = box.make_cloud(1, 100, seed=3, lo=6, hi=10).float()  # a dense patch: many voxels hold several points
    cloud = voxelize(pts, box.lo.float(), box.hi.float(), box.grid, 64)  # K large: no point dropped
    assert cloud.points_per_voxel.max() > 1
    with torch.no_grad():
        out = escnn_grid_to_xyz(enc(cloud).tensor)
        occupied = torch.zeros(1, 16, 16, 16, dtype=torch.bool)
        occupied[tuple(cloud.voxel_coords.T)] = True
        assert (out.abs().sum(1)[~occupied] == 0).all() and (out.abs().sum(1)[occupied] > 0).all()
        idx = torch.floor((pts[0, :, :3] - box.lo.float()) / box.voxel.float()).long()
        for b, ix, iy, iz in cloud.voxel_coords[:: max(1, len(cloud.voxel_coords) // 12)].tolist():
            inside = pts[0, (idx == torch.tensor([ix, iy, iz])).all(-1)]
            centre = box.lo.float() + (torch.tensor([ix, iy, iz]) + 0.5) * box.voxel.float()
            x = torch.cat([(inside[:, :3] - centre) / box.voxel.float(), inside[:, 3:]], -1)
            if stacked:
                h = enc.point_layer1(GeometricTensor(x, enc.in_type)).tensor
                h = torch.cat([h, h.amax(0, keepdim=True).expand_as(h)], -1)
                h = enc.point_layer2(GeometricTensor(h, enc.point_layer2.in_type)).tensor.amax(0, keepdim=True)
            else:
                h = torch.cat([x.mean(0, keepdim=True), torch.tensor([[len(inside) / 64]])], -1)
            expect = enc.head(GeometricTensor(h, enc.head.in_type)).tensor[0]
            assert torch.allclose(out[b, :, ix, iy, iz], expect, atol=1e-5)


def test_trains_and_back_propagates(box):
    enc = _encoder(box).train()
    cloud = voxelize(box.make_cloud(2, 200, seed=4).float(), box.lo.float(), box.hi.float(), box.grid, 4)
    enc(cloud).tensor.square().mean().backward()
    grads = [p.grad for p in enc.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads) and any(g.abs().sum() > 0 for g in grads)


def test_c2_is_equivariant_to_the_half_turn(box):
    enc = _encoder(box, group_order=2)
    pts = box.make_cloud(1, 300, seed=5)
    with torch.no_grad():
        base = escnn_grid_to_xyz(_encode(enc, pts, box).tensor)
        rotated = escnn_grid_to_xyz(_encode(enc, box.rotate(pts, 2), box).tensor)
    assert base.shape[1] == 3 * 2
    assert box.rel_err(rotated, _rotate_regular_grid(base, 2, n=2)) < 1e-5


def test_no_equivariance_ablation_is_an_ordinary_network(box):
    """group_order=1: one channel per field (caller multiplies widths), and rotating the scene does not simply
    rotate the grid (the symmetry is gone)."""
    enc = _encoder(box, group_order=1, out_fields=12)
    pts = box.make_cloud(1, 300, seed=6)
    with torch.no_grad():
        base = escnn_grid_to_xyz(_encode(enc, pts, box).tensor)
        rotated = escnn_grid_to_xyz(_encode(enc, box.rotate(pts, 1), box).tensor)
    assert base.shape[1] == 12
    assert box.rel_err(rotated, torch.rot90(base, 1, dims=(2, 3))) > 0.05


def test_validation(box):
    with pytest.raises(ValueError):
        StackedVoxelEncoder(0, 2, 2, voxel_size=(0.05, 0.05, 0.03))
    with pytest.raises(ValueError):
        StackedVoxelEncoder(4, 2, 2, voxel_size=(0.05, 0.04, 0.03))
    enc = _encoder(box)
    cloud = voxelize(box.make_cloud(1, 10, seed=7)[..., :4].float(), box.lo.float(), box.hi.float(), 16, 4)
    with pytest.raises(ValueError):
        enc(cloud)  # 1 extra channel, encoder expects 3
    assert math.isclose(enc._offset_scale[0].item(), 1 / 0.05, rel_tol=1e-6)


@pytest.mark.parametrize("stacked", [True, False])
def test_an_empty_cloud_gives_an_all_zero_grid(stacked):
    """A keypose window with no point in it (e.g. above the scene) must not crash the low level."""
    enc = StackedVoxelEncoder(4, out_fields=2, hidden_fields=2, voxel_size=(0.05, 0.05, 0.05), stacked=stacked)
    far = torch.full((2, 10, 6), 5.0)
    grid = enc(voxelize(far, (-0.4, -0.4, -0.4), (0.4, 0.4, 0.4), 16, 4))
    assert grid.tensor.shape == (2, 8, 16, 16, 16) and not grid.tensor.any()
