"""Training-time scene augmentation moves every pose with the scene; the EMA averages, plans, saves and loads."""

import math

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hep.policy.augmentation import move_positions, random_scene_transforms, transform_scene
from lerobot_hep.policy.frame_transfer import frame_transfer
from lerobot_hep.policy.geometry import POSE10, matrix_to_rot6d, rot6d_to_matrix, rotation_matrix_z
from lerobot_hep.policy.modeling_hep import HEPPolicy
from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors

from .synthetic_data import make_dataset
from .test_policy import CENTER, VOXEL, make_config


def random_pose10(batch, steps, generator):
    rot = torch.linalg.qr(torch.randn(batch, steps, 3, 3, generator=generator)).Q
    rot = rot * torch.linalg.det(rot)[..., None, None].sign()  # proper rotations
    xyz = CENTER + 0.1 * torch.randn(batch, steps, 3, generator=generator)
    gripper = torch.rand(batch, steps, 1, generator=generator)
    return torch.cat([xyz, matrix_to_rot6d(rot), gripper], dim=-1)


def test_transform_scene_moves_cloud_poses_and_keypose_like_one_rigid_motion():
    g = torch.Generator().manual_seed(0)
    cloud = torch.cat([CENTER + 0.1 * torch.randn(2, 50, 3, generator=g), torch.rand(2, 50, 3, generator=g)], -1)
    states, actions = random_pose10(2, 3, g), random_pose10(2, 18, g)
    keypose = CENTER + 0.05 * torch.randn(2, 3, generator=g)
    yaw, shift = torch.tensor([0.7, -2.1]), torch.tensor([[0.01, -0.02, 0.005], [0.0, 0.015, -0.01]])
    cloud2, (states2, actions2), keypose2 = transform_scene(cloud, [states, actions], keypose, POSE10, CENTER, yaw,
                                                            shift)
    rz = rotation_matrix_z(yaw)  # (2, 3, 3)
    # relative to the keypose (what Frame Transfer sees), everything is rotated and nothing is shifted
    rel, rel2 = frame_transfer(cloud, keypose), frame_transfer(cloud2, keypose2)
    assert torch.allclose(rel2[..., :3], rel[..., :3] @ rz.transpose(-1, -2), atol=1e-6)
    assert torch.equal(rel2[..., 3:], rel[..., 3:])  # colour untouched
    for before, after in ((states, states2), (actions, actions2)):
        assert torch.allclose(after[..., :3] - keypose2[:, None], (before[..., :3] - keypose[:, None]) @
                              rz.transpose(-1, -2), atol=1e-6)
        # orientation R -> Rz R, gripper invariant
        assert torch.allclose(rot6d_to_matrix(after[..., 3:9]), rz[:, None] @ rot6d_to_matrix(before[..., 3:9]),
                              atol=1e-5)
        assert torch.equal(after[..., 9], before[..., 9])
    # the absolute shift is the one asked for
    assert torch.allclose(move_positions(CENTER.expand(2, 3), CENTER, yaw, shift), CENTER + shift)


def test_random_transforms_stay_in_their_ranges():
    yaw, shift = random_scene_transforms(2000, 30.0, torch.tensor([0.01, 0.01, 0.02]),
                                         generator=torch.Generator().manual_seed(0))
    assert yaw.abs().max() <= math.radians(30) and yaw.abs().max() > math.radians(29)
    assert (shift.abs() <= torch.tensor([0.01, 0.01, 0.02])).all() and shift[:, 2].abs().max() > 0.019


def test_augmentation_leaves_a_sample_whose_keypose_would_leave_the_grid():
    policy = HEPPolicy(make_config(augment_yaw_deg=180.0, augment_shift_voxels=0.5))
    lo, hi = policy.model.workspace_min, policy.model.workspace_max
    corner = lo + 0.2 * VOXEL  # any rotation or negative shift takes it outside
    keypose = torch.stack([corner, CENTER.float()])
    cloud = torch.cat([keypose[:, None].expand(2, 10, 3), torch.zeros(2, 10, 3)], -1)
    torch.manual_seed(3)
    moved_cloud, _, moved = policy._augment(cloud, [], keypose)
    assert torch.equal(moved[0], keypose[0]) and torch.equal(moved_cloud[0], cloud[0])
    assert not torch.equal(moved[1], keypose[1])
    assert ((moved >= lo) & (moved < hi)).all()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synthetic"
    make_dataset(root, episodes=4, num_points=256)
    return root


def train_steps(root, steps, **overrides):
    torch.manual_seed(0)
    config = make_config(**overrides)
    ds = LeRobotDataset("local/hep_synthetic", root=root)
    dl = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(0))
    pre, _ = make_hep_pre_post_processors(config, ds.meta.stats)
    policy = HEPPolicy(config, dataset_stats=ds.meta.stats)
    policy.use_keyframes_from(root)
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    snapshots = []
    for _, batch in zip(range(steps), dl, strict=False):
        loss, info = policy.forward(pre(batch))
        assert math.isfinite(loss.item()) and math.isfinite(info["keypose_error_m"])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        policy.update()  # as lerobot-train does
        snapshots.append([p.detach().clone() for p in policy.model.parameters()])
    return policy, snapshots


def test_ema_follows_equidiffs_decay_and_plans(dataset):
    policy, snapshots = train_steps(dataset, 3, use_ema=True, augment_yaw_deg=180.0, augment_shift_voxels=0.5)
    assert int(policy.ema.n_averaged) == 3
    expected = snapshots[0]  # the first update copies
    for n, current in ((1, snapshots[1]), (2, snapshots[2])):
        decay = 1 - (1 + n) ** -0.75
        expected = [decay * e + (1 - decay) * c for e, c in zip(expected, current, strict=True)]
    for e, p in zip(expected, policy.ema.module.parameters(), strict=True):
        assert torch.allclose(p, e, atol=1e-6)
    assert policy.planner is policy.ema.module
    assert not all(torch.equal(a, b) for a, b in zip(policy.ema.module.parameters(), policy.model.parameters(),
                                                     strict=True))
    policy.eval()
    with pytest.raises(RuntimeError, match="train mode"):
        policy.update()


def test_an_ema_never_updated_does_not_plan(dataset):
    """A training loop that never calls update() must not plan with the EMA's initial weights."""
    policy = HEPPolicy(make_config(use_ema=True))
    assert policy.planner is policy.model
    policy.update()
    assert policy.planner is policy.ema.module


def test_ema_checkpoints_load_into_either_setting(tmp_path, dataset):
    policy, _ = train_steps(dataset, 2, use_ema=True)
    policy.save_pretrained(tmp_path / "ema")
    with_ema = HEPPolicy.from_pretrained(tmp_path / "ema")
    for a, b in zip(with_ema.ema.module.parameters(), policy.ema.module.parameters(), strict=True):
        assert torch.equal(a, b)
    assert int(with_ema.ema.n_averaged) == 2
    # use_ema=False plans with the trained weights of the same checkpoint
    without = HEPPolicy.from_pretrained(tmp_path / "ema", config=make_config(use_ema=False))
    assert without.ema is None and without.planner is without.model
    for a, b in zip(without.model.parameters(), policy.model.parameters(), strict=True):
        assert torch.equal(a, b)
    # a checkpoint written without an EMA plans with its trained weights, not with a fresh initialization
    without.save_pretrained(tmp_path / "plain")
    upgraded = HEPPolicy.from_pretrained(tmp_path / "plain", config=make_config(use_ema=True))
    for a, b in zip(upgraded.ema.module.parameters(), policy.model.parameters(), strict=True):
        assert torch.equal(a, b)
