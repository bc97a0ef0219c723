"""The keypose yaw learned by the high level (keypose_yaw.py, ``keypose_yaw_symmetry``): its loss and choice of
candidate, its quarter-turn equivariance through the whole plan, that training learns it, and bad settings."""

import math

import pytest
import torch

from lerobot_hep.policy.geometry import POSE10, pose10_yaw, wrap_angle
from lerobot_hep.policy.keypose_yaw import keypose_pose, nearest_equivalent_yaw, vector_yaw, yaw_alignment
from lerobot_hep.policy.modeling_hep import HEPModel, HEPPolicy
from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors

from .synthetic_data import make_dataset
from .test_policy import CENTER, N_POINTS, block_scenes, loader, make_config, relative_error, rotate_about_center


def unit(angle):
    return torch.stack([angle.cos(), angle.sin()], -1)


@pytest.mark.parametrize("symmetry", [1, 2, 4])
def test_the_alignment_is_the_cosine_of_the_m_fold_angle(symmetry):
    """A vector at ``m phi`` names the yaws ``phi + 2 pi k / m``: its alignment with ``psi`` is ``cos(m (phi - psi))``
    at any length, and ``vector_yaw`` gives one of those yaws back."""
    gen = torch.Generator().manual_seed(0)
    phi, psi = (torch.rand(2, 64, generator=gen) * 2 - 1) * math.pi
    scale = 0.1 + 3 * torch.rand(64, 1, generator=gen)
    vectors = scale * unit(symmetry * phi)
    expected = torch.cos(symmetry * (phi - psi))
    assert torch.allclose(yaw_alignment(vectors, psi, symmetry), expected, atol=1e-5)
    # every yaw equivalent modulo 2 pi / m is as good
    assert torch.allclose(yaw_alignment(vectors, psi + 2 * math.pi / symmetry, symmetry), expected, atol=1e-5)
    period = 2 * math.pi / symmetry
    assert torch.allclose(wrap_angle(vector_yaw(vectors, symmetry) - phi, period), torch.zeros(64), atol=1e-5)
    zero = torch.zeros(3, 2, requires_grad=True)
    yaw_alignment(zero, psi[:3], symmetry).sum().backward()
    assert zero.grad.isfinite().all()


def test_the_chosen_candidate_is_the_equivalent_yaw_nearest_the_current_one():
    gen = torch.Generator().manual_seed(1)
    yaw, reference = (torch.rand(2, 200, generator=gen) * 2 - 1) * 3 * math.pi
    for symmetry in (1, 2, 4):
        period = 2 * math.pi / symmetry
        chosen = nearest_equivalent_yaw(yaw, reference, symmetry)
        assert torch.allclose(wrap_angle(chosen - yaw, period), torch.zeros(200), atol=1e-5)  # a candidate
        assert bool(((chosen - reference).abs() <= period / 2 + 1e-5).all())  # the nearest one
    assert torch.allclose(nearest_equivalent_yaw(torch.tensor([3.0]), torch.tensor([0.0]), 2),
                          torch.tensor([3.0 - math.pi]))


def test_the_keypose_row_is_the_state_moved_and_turned():
    _, states = block_scenes(seeds=(0,))
    state = states[:, -1]
    keypose, yaw = torch.tensor([[0.51, -0.02, 0.05]]), torch.tensor([0.7])
    row = keypose_pose(state, keypose, yaw, POSE10)
    assert torch.allclose(row[:, :3], keypose) and row[0, -1] == state[0, -1]
    assert torch.allclose(pose10_yaw(row), yaw, atol=1e-6)
    # turned about z only: the rotation's z column and the tilt are kept
    assert torch.allclose(row[:, 3:9].reshape(3, 2).norm(dim=-1), state[:, 3:9].reshape(3, 2).norm(dim=-1), atol=1e-6)


@pytest.fixture(scope="module")
def yaw_model():
    """An untrained model with the yaw head; the keypose head's zero initial weights replaced by random ones, so the
    argmax is unique. Voxels hold every point (no random subsets)."""
    torch.manual_seed(0)
    model = HEPModel(make_config(keypose_yaw_symmetry=2, max_points_per_voxel=N_POINTS))
    with torch.no_grad():
        model.high_unet.head.weights.normal_()
    return model.eval()  # escnn expands its eval-mode filters from the weights as they are now


@pytest.mark.parametrize("quarter_turns", [1, 2, 3])
def test_the_plan_turns_with_the_scene(yaw_model, quarter_turns):
    """Vectors, keypose, the chosen yaw and the actions all turn with a quarter turn of the scene."""
    model, angle = yaw_model, quarter_turns * math.pi / 2
    cloud, states = block_scenes()
    rot = lambda x: rotate_about_center(x, quarter_turns)  # noqa: E731
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        _, vectors = model.high_level(cloud, states)
        _, vectors_r = model.high_level(rot(cloud), rot(states))
        plan, plan_r = model.plan_keypose(cloud, states), model.plan_keypose(rot(cloud), rot(states))
        actions, _ = model.generate(cloud, states, noise=noise)
        actions_r, _ = model.generate(rot(cloud), rot(states), noise=POSE10.rotate_z(noise, angle))
    # frequency m = 2: the vectors turn by twice the scene's angle
    turned = POSE10.rotate_z(torch.cat([vectors, torch.zeros(*vectors.shape[:-1], 8)], -1), 2 * angle)[..., :2]
    assert relative_error(vectors_r, torch.rot90(turned, quarter_turns, dims=(1, 2))) < 1e-4
    assert relative_error(plan_r.keypose, rot(torch.cat([plan.keypose, torch.zeros(2, 7)], -1))[:, :3]) < 1e-5
    assert torch.allclose(wrap_angle(plan_r.yaw - plan.yaw - angle, 2 * math.pi), torch.zeros(2), atol=1e-4)
    assert relative_error(actions_r, rot(actions)) < 1e-4


@pytest.mark.parametrize("quarter_turns", [1, 3])
def test_with_the_keypose_ensemble_the_yaw_is_read_at_the_consensus_keypose(yaw_model, quarter_turns, monkeypatch):
    """16 placements pool the keypose (keypose_ensemble.py); the yaw is the unmoved scene's at that consensus
    keypose, and both still turn with the scene."""
    monkeypatch.setattr(yaw_model.config, "keypose_ensemble", 16)
    model, angle = yaw_model, quarter_turns * math.pi / 2
    cloud, states = block_scenes()
    rot = lambda x: rotate_about_center(x, quarter_turns)  # noqa: E731
    with torch.no_grad():
        plan, plan_r = model.plan_keypose(cloud, states), model.plan_keypose(rot(cloud), rot(states))
        _, vectors = model.high_level(cloud, states)
    assert torch.equal(plan.yaw, model.keypose_yaw(vectors, plan.keypose, states))
    assert relative_error(plan_r.keypose, rot(torch.cat([plan.keypose, torch.zeros(2, 7)], -1))[:, :3]) < 1e-5
    assert torch.allclose(wrap_angle(plan_r.yaw - plan.yaw - angle, 2 * math.pi), torch.zeros(2), atol=1e-4)


def test_the_low_level_reads_the_yaw(yaw_model):
    """The keypose row carries the yaw: another yaw, another chunk; and a yaw is required exactly when it is on."""
    cloud, states = block_scenes()
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        plan = yaw_model.plan_keypose(cloud, states)
        a, _ = yaw_model.generate(cloud, states, noise=noise, keypose=plan.keypose, keypose_yaw=plan.yaw)
        b, _ = yaw_model.generate(cloud, states, noise=noise, keypose=plan.keypose, keypose_yaw=plan.yaw + 0.5)
        c, _ = yaw_model.generate(cloud, states, noise=noise, keypose=plan.keypose)  # the high level's yaw there
    assert relative_error(a, b) > 1e-3 and torch.equal(a, c)
    with pytest.raises(ValueError, match="keypose yaw"):
        yaw_model.low_level_condition(cloud, states, plan.keypose)
    with pytest.raises(ValueError, match="state history"):
        yaw_model.plan_keypose(cloud)


def test_without_frame_transfer_the_yaw_row_also_carries_the_keypose_position():
    torch.manual_seed(0)
    model = HEPModel(make_config(keypose_yaw_symmetry=2, use_frame_transfer=False)).eval()
    assert model.denoiser.n_cond_poses == model.config.n_state_history + 1  # one row for both
    cloud, states = block_scenes()
    keypose, yaw = CENTER + torch.tensor([[0.05, -0.03, 0.02], [0.0, 0.04, 0.01]]), torch.tensor([0.3, -1.2])
    with torch.no_grad():
        _, cond_poses, origin = model.low_level_condition(cloud, states, keypose, yaw)
    row = cond_poses[:, -1]
    assert torch.allclose(origin, CENTER.expand(2, 3))
    assert torch.allclose(row[:, :3], (keypose - CENTER) / model.config.translation_scale, atol=1e-6)
    assert torch.allclose(pose10_yaw(row), yaw, atol=1e-6)


def bar_scenes(batch, gen):
    """Clouds of one 16 x 1 cm bar lying at a random yaw near the workspace centre: ``(cloud (B, N, 6), centre (B, 3),
    yaw (B,))``; a bar's yaw is defined modulo a half turn."""
    yaw = (torch.rand(batch, generator=gen) * 2 - 1) * math.pi
    centre = CENTER + torch.cat([(torch.rand(batch, 2, generator=gen) - 0.5) * 0.15, torch.zeros(batch, 1)], -1)
    centre[:, 2] = 0.01
    along = (torch.rand(batch, N_POINTS, 1, generator=gen) - 0.5) * 0.16
    across = (torch.rand(batch, N_POINTS, 1, generator=gen) - 0.5) * 0.01
    xy = centre[:, None, :2] + along * unit(yaw)[:, None] + across * unit(yaw + math.pi / 2)[:, None]
    cloud = torch.cat([xy, centre[:, None, 2:].expand(-1, N_POINTS, 1), torch.rand(batch, N_POINTS, 3, generator=gen)],
                      -1)
    return cloud, centre, yaw


def test_the_high_level_learns_a_yaw_set_by_the_scene():
    """50 steps on bars at random yaws: the yaw head's error at the keypose on 32 other bars drops under a quarter of
    chance (45 degrees modulo a half turn): 3.3 degrees after 50 steps (1.7 after 80), and 2.8-6.2 with four other
    bases of escnn's kernel spaces. A bar turned by a half turn is the same bar: lerobot-hep 0.3's head, an ordinary
    vector at the yaw, got to 20.8 and 10.9 degrees, and fails this bound. The untrained head's error is no bound's
    business: an equivariant head is off by one fixed turn, which the initial weights and escnn's basis set (39.5
    degrees here, 22-64 with other bases)."""
    torch.manual_seed(0)
    model = HEPModel(make_config(keypose_yaw_symmetry=2))
    _, states = block_scenes(seeds=(0,))
    held_out = bar_scenes(32, torch.Generator().manual_seed(99))

    def error_deg():
        model.eval()
        with torch.no_grad():
            cloud, centre, yaw = held_out
            errors = model.high_level_loss(cloud, centre, states.expand(32, -1, -1), yaw)[2]
        model.train()
        return float(torch.rad2deg(errors).mean())

    before = error_deg()
    gen = torch.Generator().manual_seed(0)
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(50):
        cloud, centre, yaw = bar_scenes(8, gen)
        loss = model.high_level_loss(cloud, centre, states.expand(8, -1, -1), yaw)[0]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after = error_deg()
    assert after < 45 / 4, (before, after)


def test_policy_training_logs_the_yaw_and_trains_its_head(tmp_path):
    """Through HEPPolicy.forward (the keyframe table's next keyframe action, yaw augmentation): the yaw error is
    logged, within the half range of the symmetry, and the yaw head gets gradients."""
    root = tmp_path / "synthetic"
    make_dataset(root, episodes=2, num_points=N_POINTS)
    config = make_config(keypose_yaw_symmetry=4, augment_yaw_deg=180.0)
    ds, dl = loader(root, config)
    pre, _ = make_hep_pre_post_processors(config, ds.meta.stats)
    torch.manual_seed(0)
    policy = HEPPolicy(config, dataset_stats=ds.meta.stats)
    policy.use_keyframes_from(root)
    loss, info = policy.forward(pre(next(iter(dl))))
    loss.backward()
    assert 0 <= info["keypose_yaw_error_deg"] <= 45
    head = policy.model.keypose_yaw_head.conv.weights
    assert head.grad is not None and head.grad.abs().sum() > 0


@pytest.mark.parametrize(("overrides", "match"), [
    ({"keypose_yaw_symmetry": -1}, "keypose_yaw_symmetry must be >= 0"),
    ({"keypose_yaw_symmetry": 2, "action_layout": "xyz_gripper"}, "needs the pose10 layout"),
])
def test_bad_yaw_settings_are_refused(overrides, match):
    with pytest.raises(ValueError, match=match):
        make_config(**overrides)


def test_vector_yaw_is_atan2_over_the_frequency():
    v = torch.tensor([[0.0, 2.0], [-1.0, 0.0]])
    assert torch.allclose(vector_yaw(v, 1), torch.tensor([math.pi / 2, math.pi]))
    assert torch.allclose(vector_yaw(v, 4), torch.tensor([math.pi / 8, math.pi / 4]))


@pytest.mark.parametrize("group_order", [1, 2, 3, 4, 8])
def test_frequency_m_vectors_turn_m_times_as_far_as_the_scene(group_order):
    """``planar_vector_reps(C_N, m)``: a turn by ``theta = 2 pi j / N`` acts on the vector as the rotation by
    ``m theta``, for every ``m`` (also where ``m`` is a multiple of ``N``, or above ``N / 2``)."""
    from escnn.group import cyclic_group, directsum

    from lerobot_hep.policy.stacked_voxel import planar_vector_reps

    group = cyclic_group(group_order)
    for frequency in range(10):
        rep = directsum(planar_vector_reps(group, frequency))
        for j in range(group_order):
            a = frequency * 2 * math.pi * j / group_order
            expected = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=torch.float64)
            got = torch.from_numpy(rep(group.element(j)))
            assert torch.allclose(got, expected, atol=1e-9), (frequency, j, got)


def test_a_checkpoint_of_the_earlier_yaw_head_is_refused_by_name(yaw_model):
    """lerobot-hep 0.3 read the yaw off an ordinary vector: its yaw-head weights load into this head's shapes only by
    chance and would mean something else, so a state dict without the head's ``frequency`` marker is refused."""
    state = {k: v for k, v in yaw_model.state_dict().items() if k != "keypose_yaw_head.frequency"}
    fresh = HEPModel(yaw_model.config)
    with pytest.raises(ValueError, match="written by lerobot-hep 0.3 or earlier"):
        fresh.load_state_dict(state)
    fresh.load_state_dict(yaw_model.state_dict())  # this version's own checkpoint loads
    assert int(fresh.keypose_yaw_head.frequency) == 2
