"""Point-cloud maths on synthetic depth (no simulator)."""

import math

import numpy as np
import pytest
import torch

from lerobot_hep.pointcloud import (
    add_depth_noise,
    crop_to_workspace,
    depth_to_points,
    farthest_point_sampling,
    fuse_point_cloud,
    intrinsics_from_fovy,
    project_points,
    sample_points,
)


def _down_camera(height=1.0):
    """Camera at (0, 0, height) looking straight down (OpenCV axes: z forward = -z world, x = +x, y = -y)."""
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0])
    t[:3, 3] = [0, 0, height]
    return t


def test_plane_back_projects_onto_plane_and_reprojects():
    k = intrinsics_from_fovy(60, 48, 64)
    depth = np.full((48, 64), 0.8, np.float32)  # table plane at z = 0.2 seen from z = 1.0
    pts = depth_to_points(depth, k, _down_camera())
    assert pts.shape == (48 * 64, 3)
    assert torch.allclose(pts[:, 2], torch.full((48 * 64,), 0.2), atol=1e-6)
    # Footprint matches the field of view: half height = 0.8 tan(30 deg) (minus half a pixel).
    half = 0.8 * math.tan(math.radians(30)) * (47 / 48)
    assert abs(pts[:, 1].max().item() - half) < 1e-4
    uvz = project_points(pts, k, _down_camera())
    v, u = np.meshgrid(np.arange(48), np.arange(64), indexing="ij")
    assert np.allclose(uvz[:, 0].numpy(), u.ravel(), atol=1e-4)
    assert np.allclose(uvz[:, 1].numpy(), v.ravel(), atol=1e-4)


def test_invalid_depth_dropped_and_colour_attached():
    k = intrinsics_from_fovy(60, 4, 4)
    depth = np.ones((4, 4), np.float32)
    depth[0, 0], depth[1, 1], depth[2, 2] = np.nan, 0.0, np.inf
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 255
    pts = depth_to_points(depth, k, np.eye(4), rgb=rgb)
    assert pts.shape == (13, 6)
    assert torch.all(pts[:, 3] == 1.0) and torch.all(pts[:, 4:] == 0.0)


def test_crop_and_empty_cloud_error():
    pts = torch.tensor([[0.5, 0.0, 0.1, 1, 1, 1], [2.0, 0.0, 0.1, 1, 1, 1]])
    assert crop_to_workspace(pts, (0.3, -0.2, -0.02), (0.7, 0.2, 0.38)).shape == (1, 6)
    frame = (None, np.full((8, 8), 0.8, np.float32), intrinsics_from_fovy(60, 8, 8), _down_camera())
    with pytest.raises(ValueError, match="empty point cloud"):
        fuse_point_cloud([frame], (5, 5, 5), (6, 6, 6), 16)
    with pytest.raises(ValueError, match="empty"):
        sample_points(torch.zeros(0, 6), 16)


def test_fps_is_the_exact_greedy_farthest_point_order():
    """Against a float64 reference of the greedy rule (each pick is the point farthest from those already picked),
    on a cloud the size the envs sample from, away from the origin (the expansion's rounding grows with the norms)."""
    g = torch.Generator().manual_seed(0)
    cloud = torch.rand(4096, 3, generator=g) * torch.tensor([0.8, 0.8, 0.5]) + torch.tensor([0.2, -0.4, 0.0])
    idx = farthest_point_sampling(cloud, 512, torch.Generator().manual_seed(2))
    pts = cloud.double()
    expect = [int(idx[0])]
    min_d = (pts - pts[expect[0]]).square().sum(-1)
    for _ in range(511):
        expect.append(int(min_d.argmax()))
        min_d = torch.minimum(min_d, (pts - pts[expect[-1]]).square().sum(-1))
    assert idx.tolist() == expect


def test_fps_covers_clusters_and_is_reproducible():
    g = torch.Generator().manual_seed(0)
    # 1000 points in a tight cluster + 3 far outliers: FPS must pick all outliers, random sampling would not.
    cloud = torch.cat([torch.randn(1000, 3, generator=g) * 0.01, torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])])
    idx = farthest_point_sampling(cloud, 8, torch.Generator().manual_seed(1))
    assert {1000, 1001, 1002} <= set(idx.tolist())
    assert len(set(idx.tolist())) == 8
    a = sample_points(cloud, 64, torch.Generator().manual_seed(3), "fps")
    b = sample_points(cloud, 64, torch.Generator().manual_seed(3), "fps")
    assert torch.equal(a, b)
    batched = farthest_point_sampling(torch.stack([cloud, cloud.flip(0)]), 8, g)
    assert batched.shape == (2, 8)
    r = sample_points(cloud, 2000, g, "random")  # fewer points than asked: all kept, padded by repeats
    assert r.shape == (2000, 3) and torch.equal(r[:1003], cloud)


def test_fused_cloud_shape_and_depth_noise():
    g = torch.Generator().manual_seed(0)
    k = intrinsics_from_fovy(60, 48, 64)
    depth = np.full((48, 64), 0.8, np.float32)
    depth[20:30, 20:40] = 0.7  # a 10 cm step: noisy edges get dropped
    rgb = np.full((48, 64, 3), 128, np.uint8)
    noisy = add_depth_noise(depth, g)
    assert torch.isnan(noisy).any() and torch.isnan(noisy).float().mean() < 0.2
    valid = ~torch.isnan(noisy)
    err = (noisy[valid] - torch.as_tensor(depth)[valid]).abs()
    assert 1e-4 < err.mean() < 0.005  # ~1-2 mm at 0.8 m
    cloud = fuse_point_cloud([(rgb, noisy, k, _down_camera())], (-1, -1, 0), (1, 1, 0.5), 256, g)
    assert cloud.shape == (256, 6) and cloud.dtype == torch.float32
    assert torch.isfinite(cloud).all() and torch.allclose(cloud[:, 3:], torch.full((256, 3), 128 / 255))
