import math

import torch

from lerobot_hep.policy.frame_transfer import frame_transfer, inverse_frame_transfer
from lerobot_hep.policy.geometry import (
    POSE10,
    XYZ_GRIPPER,
    matrix_to_rot6d,
    rot6d_to_matrix,
    rotate_points_z,
    rotation_matrix_z,
)


def random_rotations(n):
    q = torch.nn.functional.normalize(torch.randn(n, 4, dtype=torch.float64), dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], -1).reshape(n, 3, 3)


def test_frame_transfer_inverse_and_invariance():
    cloud = torch.randn(2, 50, 6, dtype=torch.float64)
    poses = torch.randn(2, 4, 10, dtype=torch.float64)
    t = torch.randn(2, 3, dtype=torch.float64)
    for x in (cloud, poses):
        assert torch.allclose(inverse_frame_transfer(frame_transfer(x, t), t), x)
        moved = x.clone()
        moved[..., :3] += torch.tensor([0.3, -0.1, 0.2], dtype=torch.float64)
        assert torch.allclose(frame_transfer(moved, t + torch.tensor([0.3, -0.1, 0.2], dtype=torch.float64)),
                              frame_transfer(x, t))
        assert torch.equal(frame_transfer(x, t)[..., 3:], x[..., 3:])


def test_frame_transfer_commutes_with_z_rotation():
    poses = torch.randn(3, 5, 10, dtype=torch.float64)
    t = torch.randn(3, 3, dtype=torch.float64)
    angle = 0.9
    rotated_t = POSE10.rotate_z(torch.cat([t, torch.zeros(3, 7, dtype=torch.float64)], -1), angle)[:, :3]
    lhs = frame_transfer(POSE10.rotate_z(poses, angle), rotated_t)
    rhs = POSE10.rotate_z(frame_transfer(poses, t), angle)
    assert torch.allclose(lhs, rhs)


def test_rot6d_roundtrip_and_layout_rotation_matches_matrix_product():
    rot = random_rotations(8)
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(rot)), rot, atol=1e-10)
    angle = 1.1
    xyz, gripper = torch.randn(8, 3, dtype=torch.float64), torch.rand(8, 1, dtype=torch.float64)
    pose = torch.cat([xyz, matrix_to_rot6d(rot), gripper], -1)
    rz = rotation_matrix_z(angle, dtype=torch.float64)
    rotated = POSE10.rotate_z(pose, angle)
    assert torch.allclose(rotated[:, :3], pose[:, :3] @ rz.T)
    assert torch.allclose(rot6d_to_matrix(rotated[:, 3:9]), rz @ rot)
    assert torch.equal(rotated[:, 9], pose[:, 9])


def test_rot6d_to_matrix_is_equivariant_off_the_manifold():
    r6 = torch.randn(16, 6, dtype=torch.float64)
    angle = 0.4
    pose = torch.cat([torch.zeros(16, 3, dtype=torch.float64), r6, torch.zeros(16, 1, dtype=torch.float64)], -1)
    lhs = rot6d_to_matrix(POSE10.rotate_z(pose, angle)[:, 3:9])
    rhs = rotation_matrix_z(angle, dtype=torch.float64) @ rot6d_to_matrix(r6)
    assert torch.allclose(lhs, rhs, atol=1e-10)
    assert torch.allclose(torch.linalg.det(lhs), torch.ones(16, dtype=torch.float64))


def test_xyz_gripper_layout_and_point_rotation():
    x = torch.tensor([[1.0, 0.0, 0.5, 0.7]])
    assert torch.allclose(XYZ_GRIPPER.rotate_z(x, math.pi / 2), torch.tensor([[0.0, 1.0, 0.5, 0.7]]), atol=1e-7)
    pts = torch.tensor([[[1.0, 0.0, 0.3, 0.1, 0.2, 0.3]]])
    out = rotate_points_z(pts, math.pi / 2, center=torch.tensor([0.5, 0.0, 0.0]))
    assert torch.allclose(out, torch.tensor([[[0.5, 0.5, 0.3, 0.1, 0.2, 0.3]]]), atol=1e-7)


def test_numpy_pose10_helpers_match_the_torch_ones():
    import numpy as np

    from lerobot_hep.policy.geometry import POSE10_NAMES, from_pose10, project_to_so3, to_pose10

    g = np.random.default_rng(0)
    rot = project_to_so3(g.normal(size=(3, 3)))
    assert np.isclose(np.linalg.det(rot), 1.0) and np.allclose(rot @ rot.T, np.eye(3))
    vec = to_pose10([0.1, 0.2, 0.3], rot, 0.4)
    assert vec.shape == (len(POSE10_NAMES),) and vec.dtype == np.float64
    assert to_pose10([0.1, 0.2, 0.3], rot, 0.4, np.float32).dtype == np.float32
    assert np.allclose(vec[3:9], matrix_to_rot6d(torch.from_numpy(rot)).numpy())
    pos, back, grip = from_pose10(vec)
    assert np.allclose(pos, [0.1, 0.2, 0.3]) and np.allclose(back, rot) and grip == 0.4
    # off the manifold, the same symmetric orthonormalization as rot6d_to_matrix
    noisy = vec.copy()
    noisy[3:9] += 0.1 * g.normal(size=6)
    assert np.allclose(from_pose10(noisy)[1], rot6d_to_matrix(torch.from_numpy(noisy[3:9])).numpy(), atol=1e-10)
    # a reflection is turned into the nearest proper rotation
    reflected = project_to_so3(rot @ np.diag([1.0, 1.0, -1.0]))
    assert np.isclose(np.linalg.det(reflected), 1.0)
