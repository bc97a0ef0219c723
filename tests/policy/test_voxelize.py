"""Voxelizer: dropping, K cap, offsets, symmetry (90-degree rotation, whole-voxel translation), axis conventions."""

import math

import pytest
import torch
from escnn import gspaces
from escnn import nn as enn

from lerobot_hep.policy.voxelize import (
    escnn_grid_to_xyz,
    voxel_center,
    voxel_index,
    voxelize,
    xyz_grid_to_escnn,
)


def _points_of(cloud, box):
    """All kept points as absolute ``(P, 1 + C)`` rows ``[batch, x, y, z, rgb...]``, sorted (order-free compare)."""
    voxel = cloud.voxel_of_point
    feats = cloud.point_features.clone()
    feats[:, :3] += voxel_center(cloud.voxel_coords[voxel, 1:], box.lo, box.hi, box.grid)
    rows = torch.cat([cloud.voxel_coords[voxel, :1].to(feats.dtype), feats], -1)
    return rows[torch.argsort(rows[:, 4])]  # red channel: random, unique, invariant


def _rotate_coords(coords, k, grid):
    """Voxel coords ``[b, ix, iy, iz]`` after a ``k * 90`` degree scene rotation: ``(ix, iy) -> (G-1-iy, ix)``."""
    out = coords.clone()
    for _ in range(k % 4):
        out[:, 1], out[:, 2] = grid - 1 - out[:, 2], out[:, 1].clone()
    return out


def _key(coords):
    return ((coords[:, 0] * 100 + coords[:, 1]) * 100 + coords[:, 2]) * 100 + coords[:, 3]


def _sorted_rows(coords):
    return coords[torch.argsort(_key(coords))]


def test_index_and_centre(box):
    idx = torch.tensor([[0, 0, 0], [15, 7, 3], [3, 15, 15]])
    centre = voxel_center(idx, box.lo, box.hi, box.grid)
    assert torch.allclose(centre[0], box.lo + box.voxel / 2)
    assert torch.equal(voxel_index(centre, box.lo, box.hi, box.grid), idx)
    far = torch.tensor([[-5.0, 0.0, 9.0], [0.41, -0.41, 0.0]], dtype=torch.float64)
    assert voxel_index(far, box.lo, box.hi, box.grid).tolist() == [[0, 8, 15], [15, 0, 0]]  # clamped
    # sequences and tensors as bounds give the same
    assert torch.equal(voxel_index(centre, box.lo.tolist(), box.hi.tolist(), box.grid), idx)


def test_offsets_colours_and_coords_reconstruct_points(box):
    pts = box.make_cloud(2, 200, seed=1)
    cloud = voxelize(pts, box.lo, box.hi, box.grid, max_points_per_voxel=64)
    assert cloud.batch_size == 2 and cloud.grid_size == box.grid
    assert cloud.point_features.shape == (400, 6) and cloud.points_per_voxel.sum() == 400  # K large: none capped
    assert cloud.max_points_per_voxel == 64 and cloud.points_per_voxel.min() >= 1
    assert (cloud.point_features[:, :3].abs() <= box.voxel / 2 + 1e-12).all()
    rows = _points_of(cloud, box)
    ref = torch.cat([torch.arange(2).repeat_interleave(200)[:, None].double(), pts.reshape(-1, 6)], -1)
    assert torch.allclose(rows, ref[torch.argsort(ref[:, 4])], atol=1e-12)
    # one row per occupied voxel, sorted, unique
    key = _key(cloud.voxel_coords)
    assert (key[1:] > key[:-1]).all()


def test_outside_and_invalid_points_are_dropped(box):
    pts = box.make_cloud(1, 50, seed=2)
    outside = pts[:, :10].clone()
    outside[0, :5, 0] = 0.4  # on the max face: excluded
    outside[0, 5:, 2] = -0.01
    valid = torch.ones(1, 60, dtype=torch.bool)
    valid[0, 20:30] = False
    cloud = voxelize(torch.cat([pts, outside], 1), box.lo, box.hi, box.grid, 64, valid_mask=valid)
    assert len(cloud.point_features) == 40
    kept = _points_of(cloud, box)[:, 4]
    assert set(kept.tolist()) == set(pts[0, list(range(20)) + list(range(30, 50)), 3].tolist())
    empty = voxelize(outside, box.lo, box.hi, box.grid, 4)
    assert empty.point_features.shape == (0, 6) and empty.voxel_coords.shape == (0, 4)
    assert empty.points_per_voxel.shape == (0,) and empty.voxel_of_point.shape == (0,)


def test_cap_keeps_a_random_subset(box):
    g = torch.Generator().manual_seed(0)
    xyz = box.lo + (torch.tensor([3, 4, 5]) + 0.1 + 0.8 * torch.rand(1, 40, 3, generator=g)) * box.voxel
    pts = torch.cat([xyz, torch.rand(1, 40, 3, generator=g, dtype=torch.float64)], -1)
    subsets = []
    for seed in (0, 0, 1):
        cloud = voxelize(pts, box.lo, box.hi, box.grid, 6, generator=torch.Generator().manual_seed(seed))
        assert len(cloud.voxel_coords) == 1 and cloud.points_per_voxel.tolist() == [6]
        assert cloud.voxel_coords.tolist() == [[0, 3, 4, 5]]
        reds = _points_of(cloud, box)[:, 4]
        assert set(reds.tolist()) <= set(pts[0, :, 3].tolist())
        subsets.append(set(reds.tolist()))
    assert subsets[0] == subsets[1] and subsets[0] != subsets[2]  # reproducible per seed, random across seeds


@pytest.mark.parametrize("k", [1, 2, 3])
def test_rotation_maps_voxels_and_rotates_offsets(box, k):
    pts = box.make_cloud(2, 300, seed=3)
    a = voxelize(pts, box.lo, box.hi, box.grid, 64)
    b = voxelize(box.rotate(pts, k), box.lo, box.hi, box.grid, 64)
    assert torch.equal(_sorted_rows(_rotate_coords(a.voxel_coords, k, box.grid)), b.voxel_coords)
    # the same points, rotated: compare per voxel after matching voxels by the index map
    rows_a = _points_of(a, box)
    rows_a[:, 1:4] = box.rotate(rows_a[None, :, 1:4], k)[0]
    assert torch.allclose(rows_a, _points_of(b, box), atol=1e-9)
    # offsets rotate with the scene: a point's offset in b is its offset in a, rotated (points matched by colour)
    off_a = a.point_features[torch.argsort(a.point_features[:, 3])][:, :3]
    off_b = b.point_features[torch.argsort(b.point_features[:, 3])][:, :3]
    c, s = round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))
    rot = torch.stack([c * off_a[:, 0] - s * off_a[:, 1], s * off_a[:, 0] + c * off_a[:, 1], off_a[:, 2]], -1)
    assert torch.allclose(rot, off_b, atol=1e-9)


def test_wrong_rotation_direction_is_detected(box):
    """The check above can fail: mapping indices the wrong way (as for a -90 degree rotation) does not match."""
    pts = box.make_cloud(1, 300, seed=4)
    a = voxelize(pts, box.lo, box.hi, box.grid, 64)
    b = voxelize(box.rotate(pts, 1), box.lo, box.hi, box.grid, 64)
    wrong = _sorted_rows(_rotate_coords(a.voxel_coords, 3, box.grid))
    assert not torch.equal(wrong, b.voxel_coords)


def test_whole_voxel_translation(box):
    shift = torch.tensor([2, -3, 1])
    pts = box.make_cloud(2, 200, seed=5, lo=4, hi=12)
    moved = pts.clone()
    moved[..., :3] += shift * box.voxel
    a = voxelize(pts, box.lo, box.hi, box.grid, 64, generator=torch.Generator().manual_seed(0))
    b = voxelize(moved, box.lo, box.hi, box.grid, 64, generator=torch.Generator().manual_seed(0))
    expect = a.voxel_coords.clone()
    expect[:, 1:] += shift
    assert torch.equal(_sorted_rows(expect), b.voxel_coords)
    assert torch.allclose(a.point_features[:, 3:], b.point_features[:, 3:])  # same order: same keys, same RNG
    ra, rb = _points_of(a, box), _points_of(b, box)
    assert torch.allclose(ra[:, 1:4] + shift * box.voxel, rb[:, 1:4], atol=1e-9)


def test_grid_conversion_matches_escnn_axes():
    """``xyz_grid_to_escnn`` is escnn's convention: the position field ``v(p) = (p_x, p_y)`` is invariant under
    escnn's own ``transform`` (it is the only irrep(1) field that is), and a scalar blob moves as ``rot90``."""
    gs = gspaces.rot2dOnR3(4)
    g = 8
    c = torch.arange(g) + 0.5 - g / 2
    x, y, _ = torch.meshgrid(c, c, c, indexing="ij")
    pos = torch.stack([x, y])[None]  # (1, 2, X, Y, Z)
    field = enn.GeometricTensor(xyz_grid_to_escnn(pos).contiguous(), enn.FieldType(gs, [gs.irrep(1)]))
    rotated = field.transform(gs.fibergroup.elements[1]).tensor
    assert torch.allclose(rotated, field.tensor, atol=1e-6)
    # without the conversion it is not invariant (the test can fail)
    naive = enn.GeometricTensor(pos.permute(0, 1, 4, 3, 2).contiguous(), field.type)
    assert not torch.allclose(naive.transform(gs.fibergroup.elements[1]).tensor, naive.tensor, atol=1e-3)

    blob = torch.zeros(1, 1, g, g, g)
    blob[0, 0, 6, 1, 2] = 1.0
    scalar = enn.GeometricTensor(xyz_grid_to_escnn(blob).contiguous(), enn.FieldType(gs, [gs.trivial_repr]))
    moved = escnn_grid_to_xyz(scalar.transform(gs.fibergroup.elements[1]).tensor)
    assert torch.equal(moved, torch.rot90(blob, 1, dims=(2, 3)))
    assert moved[0, 0, g - 1 - 1, 6, 2] == 1.0  # (ix, iy) = (6, 1) -> (G - 1 - iy, ix)
    assert torch.equal(escnn_grid_to_xyz(xyz_grid_to_escnn(pos)), pos)
