"""The planning-time keypose ensemble (keypose_ensemble.py): its placements, the consensus, and that pooling placed
copies of a scene cuts the grid's quantization error of the keypose."""

import math

import pytest
import torch

from lerobot_hep.policy.geometry import rotation_matrix_z
from lerobot_hep.policy.keypose_ensemble import (
    consensus_keypose,
    ensemble_placements,
    place_copies,
    return_keyposes,
)
from lerobot_hep.policy.modeling_hep import HEPModel
from lerobot_hep.policy.voxelize import voxel_center

from .test_policy import CENTER, make_config


@pytest.mark.parametrize("copies", [8, 16])
def test_placements_are_quarter_voxel_shifts_closed_under_quarter_turns(copies):
    voxel = torch.tensor([0.05, 0.05, 0.03])
    yaw, shift = ensemble_placements(copies, 4, voxel)
    assert yaw.shape == (copies,) and shift.shape == (copies, 3)
    assert torch.allclose(shift.abs(), (voxel / 4).expand(copies, 3))
    assert torch.allclose(yaw.unique(), torch.tensor([0.0] if copies == 8 else [0.0, math.pi / 4]))
    turned = torch.stack([-shift[:, 1], shift[:, 0], shift[:, 2]], dim=-1)  # each shift turned a quarter about z

    def placements(s):
        return sorted(zip(yaw.tolist(), map(tuple, s.mul(1e4).round().tolist()), strict=True))

    assert placements(turned) == placements(shift)
    assert len(set(placements(shift))) == copies


def test_other_ensemble_sizes_are_refused():
    with pytest.raises(ValueError, match="copies"):
        ensemble_placements(4, 4, torch.full((3,), 0.05))
    with pytest.raises(ValueError, match="keypose_ensemble must be one of"):
        make_config(keypose_ensemble=4)


def test_copies_placed_and_returned_land_where_they_started():
    g = torch.Generator().manual_seed(0)
    scenes = torch.cat([0.1 * torch.randn(2, 5, 3, generator=g), torch.rand(2, 5, 3, generator=g)], dim=-1)
    center = torch.tensor([0.5, 0.0, 0.2])
    yaw, shift = ensemble_placements(16, 4, torch.full((3,), 0.025))
    placed = place_copies(scenes, center, yaw, shift)
    assert placed.shape == (32, 5, 6)
    own = scenes.repeat_interleave(16, 0)
    assert torch.equal(placed[..., 3:], own[..., 3:])  # colour untouched
    # each copy is its scene moved rigidly, and moved: distances kept, positions not
    distances = torch.cdist(placed[..., :3], placed[..., :3])
    assert torch.allclose(distances, torch.cdist(own[..., :3], own[..., :3]), atol=1e-6)
    assert (placed[:, 0, :3] - own[:, 0, :3]).norm(dim=-1).min() > 5e-3
    back = return_keyposes(placed[:, 0, :3], center, yaw, shift)  # every copy's first point, returned
    assert back.shape == (2, 16, 3)
    assert torch.allclose(back, scenes[:, None, 0, :3].expand(2, 16, 3), atol=1e-6)


def test_consensus_averages_the_copies_near_their_medoid_and_leaves_out_the_far_ones():
    g = torch.Generator().manual_seed(0)
    truth = torch.tensor([0.5, 0.1, 0.2])
    near = truth + 0.005 * torch.randn(7, 3, generator=g)
    other_keyframe = truth + torch.tensor([0.08, 0.0, 0.03])
    estimates = torch.cat([near, other_keyframe[None]])[None]
    pooled = consensus_keypose(estimates, radius=0.025)
    assert torch.allclose(pooled[0], near.mean(0), atol=1e-7)
    assert not torch.allclose(pooled[0], estimates[0].mean(0), atol=1e-3)
    order = torch.randperm(8, generator=g)
    assert torch.allclose(consensus_keypose(estimates[:, order], radius=0.025), pooled, atol=1e-7)
    rotation, offset = rotation_matrix_z(0.7, torch.float32, "cpu"), torch.tensor([0.3, -0.2, 0.1])
    moved = consensus_keypose(estimates @ rotation.T + offset, radius=0.025)
    assert torch.allclose(moved, pooled @ rotation.T + offset, atol=1e-6)


@pytest.mark.parametrize("copies", [8, 16])
def test_the_ensemble_cuts_the_grids_quantization_error(copies, monkeypatch):
    """A stand-in high level whose logits peak at the voxel holding the cloud's centroid (all a perfect network on
    this grid could say): alone its keypose errs by the quantization, pooled over the placements by much less."""
    config = make_config(keypose_ensemble=copies)
    model = HEPModel(config).eval()
    g = config.grid_size
    index = torch.stack(torch.meshgrid(*[torch.arange(g)] * 3, indexing="ij"), dim=-1)
    centres = voxel_center(index, model.workspace_min, model.workspace_max, g)  # (G, G, G, 3)

    def centroid_logits(cloud, states=None):
        centroid = cloud[..., :3].mean(1)
        return -1e5 * (centres[None] - centroid[:, None, None, None]).square().sum(-1)  # soft-argmax ~ argmax

    monkeypatch.setattr(model, "high_level", lambda cloud, states=None: (centroid_logits(cloud), None))
    gen = torch.Generator().manual_seed(0)
    targets = CENTER + (torch.rand(64, 3, generator=gen) - 0.5) * torch.tensor([0.2, 0.2, 0.1])
    cloud = torch.cat([targets[:, None] + 0.01 * torch.randn(64, 32, 3, generator=gen), torch.rand(64, 32, 3)], -1)
    truth = cloud[..., :3].mean(1)
    pooled, logits, _ = model.plan_keypose(cloud)
    assert torch.equal(logits, centroid_logits(cloud))  # the heatmap kept is the unmoved scene's
    plain = model.keypose(logits)
    plain_error, pooled_error = (plain - truth).norm(dim=-1).mean(), (pooled - truth).norm(dim=-1).mean()
    voxel = config.keypose_resolution
    assert 0.3 * voxel < plain_error < 0.6 * voxel  # the quantization: about half a voxel edge
    assert pooled_error < 0.6 * plain_error
