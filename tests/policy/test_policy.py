"""HEPPolicy end to end: equivariance of predict_action_chunk / predict_keypose, training, save/load."""

import math

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hep.policy.configuration_hep import HEPConfig
from lerobot_hep.policy.geometry import POSE10, rotate_points_z
from lerobot_hep.policy.modeling_hep import HEPPolicy
from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors

from .synthetic_data import WORKSPACE_MAX, WORKSPACE_MIN, episode, make_dataset

N_POINTS = 256
SMALL = dict(
    device="cpu", num_points=N_POINTS, grid_size=16, group_order=4, voxel_feature_fields=4, pointnet_hidden_fields=8,
    unet_widths=(4, 8, 16), local_window=0.24, local_grid_size=16, local_encoder_widths=(2, 4, 8), obs_feature_fields=4,
    denoiser_down_dims=(16, 32, 64), diffusion_step_embed_dim=32, n_groups=4, noise_scheduler_type="DDIM",
    num_inference_steps=3, workspace_min=WORKSPACE_MIN, workspace_max=WORKSPACE_MAX,
)
CENTER = torch.tensor([(lo + hi) / 2 for lo, hi in zip(WORKSPACE_MIN, WORKSPACE_MAX, strict=True)])
VOXEL = (WORKSPACE_MAX[0] - WORKSPACE_MIN[0]) / 16


def make_config(**overrides):
    return HEPConfig(
        input_features={
            "observation.point_cloud": PolicyFeature(FeatureType.STATE, (N_POINTS, 6)),
            "observation.state": PolicyFeature(FeatureType.STATE, (10,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))},
        **{**SMALL, **overrides},
    )


def block_scenes(seeds=(0, 1)):
    """Synthetic pick scenes (cloud, 3-step state history) of the given episode seeds, batched."""
    clouds, states = [], []
    for seed in seeds:
        c, st, _ = episode(seed, N_POINTS)
        clouds.append(torch.from_numpy(c[5]))
        states.append(torch.from_numpy(st[3:6]))
    return torch.stack(clouds), torch.stack(states)


def run(policy, cloud, states, noise):
    torch.manual_seed(0)  # the voxelizer's random subsets
    batch = {"observation.point_cloud": cloud, "observation.state": states}
    return policy.predict_action_chunk(batch, noise=noise), policy.predict_keypose(batch)


def assert_unique_argmax(policy, cloud):
    torch.manual_seed(0)
    top = policy.model.keypose_logits(cloud).flatten(1).topk(2).values
    # the Gaussian target makes neighbouring logits close (gaps near 1e-3); 1e-4 is still far above float32 noise
    assert bool((top[:, 0] - top[:, 1] > 1e-4).all()), "test scene has a (near-)tied keypose argmax"


def rotate_about_center(x, quarter_turns):
    angle = quarter_turns * math.pi / 2
    if x.shape[-1] == 6:
        return rotate_points_z(x, angle, center=CENTER)
    y = x.clone()
    y[..., :3] -= CENTER
    y = POSE10.rotate_z(y, angle)
    y[..., :3] += CENTER
    return y


def relative_error(a, b):
    return float(((a - b).norm() / b.norm().clamp_min(1e-12)).detach())


@pytest.mark.parametrize("quarter_turns", [1, 2, 3])
def test_predict_action_chunk_is_rotation_equivariant(closed_loop_run, quarter_turns):
    trained_policy, _ = closed_loop_run
    cloud, states = block_scenes()
    assert_unique_argmax(trained_policy, cloud)
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(1))
    actions, keypose = run(trained_policy, cloud, states, noise)
    rot = lambda x: rotate_about_center(x, quarter_turns)  # noqa: E731
    # the initial noise lives in the keypose frame: rotate it as a pose (about the frame origin)
    noise_r = POSE10.rotate_z(noise, quarter_turns * math.pi / 2)
    actions_r, keypose_r = run(trained_policy, rot(cloud), rot(states), noise_r)
    k = torch.cat([keypose, torch.zeros(2, 7)], -1).unsqueeze(1)
    assert relative_error(keypose_r, rot(k)[:, 0, :3]) < 1e-5
    assert relative_error(actions_r, rot(actions)) < 1e-4


def test_the_keypose_ensemble_keeps_the_quarter_turn_equivariance(closed_loop_run, monkeypatch):
    """16 placements (keypose_ensemble.py): the plan still turns with the scene. Voxels hold every point here: an
    overfull voxel keeps a random subset, which differs between a placement and its turned twin."""
    trained_policy, _ = closed_loop_run
    monkeypatch.setattr(trained_policy.config, "max_points_per_voxel", N_POINTS)
    cloud, states = block_scenes()
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(1))
    _, plain_keypose = run(trained_policy, cloud, states, noise)
    monkeypatch.setattr(trained_policy.config, "keypose_ensemble", 16)
    assert trained_policy.planner.config.keypose_ensemble == 16
    actions, keypose = run(trained_policy, cloud, states, noise)
    assert (keypose - plain_keypose).norm(dim=-1).min() > 1e-4  # the pooled keypose is not the plain one
    actions_r, keypose_r = run(trained_policy, rotate_about_center(cloud, 1), rotate_about_center(states, 1),
                               POSE10.rotate_z(noise, math.pi / 2))
    k = torch.cat([keypose, torch.zeros(2, 7)], -1).unsqueeze(1)
    assert relative_error(keypose_r, rotate_about_center(k, 1)[:, 0, :3]) < 1e-5
    assert relative_error(actions_r, rotate_about_center(actions, 1)) < 1e-4


def test_low_level_is_translation_equivariant_and_the_keypose_follows_shifts(closed_loop_run):
    """Shifting the scene shifts the actions exactly once the keypose is shifted (Frame Transfer), and moves the
    high level's keypose by the shift to within one voxel.

    The keypose itself is only approximately translation equivariant: the U-Net's zero padding and its 2x2x2
    pooling make its logits depend on where the scene sits in the grid (logit changes of about one unit here).
    """
    trained_policy, _ = closed_loop_run
    model = trained_policy.model
    cloud, states = block_scenes()
    shift = torch.tensor([1 * VOXEL, -1 * VOXEL, 1 * VOXEL])
    moved = lambda x: torch.cat([x[..., :3] + shift, x[..., 3:]], -1)  # noqa: E731
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(2))
    torch.manual_seed(0)
    with torch.no_grad():
        actions, keypose = model.generate(cloud, states, noise=noise)
        actions_t, _ = model.generate(moved(cloud), moved(states), noise=noise, keypose=keypose + shift)
        _, keypose_t = model.generate(moved(cloud), moved(states), noise=noise)
    assert relative_error(actions_t, moved(actions)) < 1e-4
    assert torch.allclose((actions_t - actions)[..., :3], shift.expand(2, 18, 3), atol=1e-4)  # they did move
    assert float((keypose_t - keypose - shift).abs().max()) <= VOXEL + 1e-6


def test_equivariance_check_can_fail(closed_loop_run):
    """Rotating only the cloud (not the states) must change the answer: the test above is not vacuous."""
    trained_policy, _ = closed_loop_run
    cloud, states = block_scenes()
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(1))
    actions, _ = run(trained_policy, cloud, states, noise)
    actions_r, _ = run(trained_policy, rotate_about_center(cloud, 1), states, noise)
    assert relative_error(actions_r, rotate_about_center(actions, 1)) > 1e-2


def test_sampling_gives_the_training_path_actions(closed_loop_run):
    """Without gradients a chunk is sampled through the frozen denoiser graph, matrix-product 1-D convolutions and
    oneDNN 3-D convolutions; with gradients enabled, through the eager modules training runs. Same actions to 1e-4."""
    model = closed_loop_run[0].planner
    cloud, states = block_scenes()
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(3))
    torch.manual_seed(0)
    with torch.no_grad():
        fast, fast_keypose = model.generate(cloud, states, noise=noise)
    assert model.denoiser._graphs, "sampling did not go through the frozen graph"
    torch.manual_seed(0)
    with torch.enable_grad():
        slow, slow_keypose = model.generate(cloud, states, noise=noise)
    # the training path may convolve in another layout (conv3d.training_kernel): the same voxel, rounding apart
    assert torch.allclose(fast_keypose, slow_keypose.detach(), rtol=0, atol=1e-6)
    assert relative_error(fast, slow.detach()) < 1e-4


def test_eval_on_a_model_in_eval_mode_keeps_its_frozen_denoiser_graph():
    """escnn expands its filters anew on every ``train(False)``, which would invalidate the denoiser's frozen graph:
    ``eval()`` on a model already in eval mode changes nothing; a real train/eval switch still rebuilds it, with the
    same chunk."""
    torch.manual_seed(0)
    model = HEPPolicy(make_config()).model.eval()
    cloud, states = block_scenes(seeds=(0,))
    noise = torch.randn(1, 18, 10, generator=torch.Generator().manual_seed(1))

    def chunk():
        torch.manual_seed(0)
        with torch.no_grad():
            return model.generate(cloud, states, noise=noise)[0]

    first = chunk()
    graphs = dict(model.denoiser._graphs)
    assert graphs and all(m.training is False for m in model.modules())
    model.eval()
    torch.testing.assert_close(chunk(), first, rtol=0, atol=0)
    assert model.denoiser._graphs == graphs  # the same graph objects: nothing traced again
    model.train()
    assert all(m.training for m in model.modules())
    model.eval()
    torch.testing.assert_close(chunk(), first, rtol=0, atol=1e-6)
    assert model.denoiser._graphs.keys() == graphs.keys() and all(
        model.denoiser._graphs[k] is not graphs[k] for k in graphs)  # rebuilt after the switch


def test_a_batch_plans_each_scene_as_it_would_alone(closed_loop_run, monkeypatch):
    """lerobot-eval plans its parallel envs as one batch: each scene's chunk and keypose are those of the scene
    alone (deterministic DDIM sampler, the same initial noise), to float rounding. Voxels hold every point here: an
    overfull voxel keeps a random subset, drawn for the whole batch at once."""
    policy = closed_loop_run[0]
    monkeypatch.setattr(policy.config, "max_points_per_voxel", N_POINTS)
    cloud, states = block_scenes()
    noise = torch.randn(2, policy.config.horizon, 10, generator=torch.Generator().manual_seed(5))
    together, keyposes = run(policy, cloud, states, noise)
    for i in range(2):
        alone, keypose = run(policy, cloud[i:i + 1], states[i:i + 1], noise[i:i + 1])
        assert relative_error(together[i:i + 1], alone) < 1e-4, i
        assert torch.allclose(keyposes[i:i + 1], keypose, rtol=0, atol=1e-6), i
    # the check can fail: the other scene's chunk is not this one's
    assert relative_error(together[1:], run(policy, cloud[:1], states[:1], noise[1:])[0]) > 1e-2


def test_bfloat16_autocast_trains_close_to_float32_and_plans_in_float32(dataset, closed_loop_run):
    """LeRobot's ``--policy.use_amp=true`` (bfloat16 autocast on a CPU): escnn's filter expansion stays float32
    (``mixed_precision``), the losses stay close to float32's with float32 gradients, and planning ignores CPU
    autocast: the same chunk and keypose as without it."""
    policy, _ = closed_loop_run
    config = policy.config
    ds, dl = loader(dataset, config)
    pre, _ = make_hep_pre_post_processors(config, ds.meta.stats)
    batch = pre(next(iter(dl)))
    policy.train()
    losses = {}
    for amp in (False, True):
        torch.manual_seed(0)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            loss, info = policy.forward(batch)
        policy.zero_grad()
        loss.backward()
        grads = [p.grad for p in policy.parameters() if p.grad is not None]
        assert loss.dtype == torch.float32 and all(g.dtype == torch.float32 and g.isfinite().all() for g in grads)
        losses[amp] = info
    policy.zero_grad()
    policy.eval()
    for name in ("loss_high", "loss_low"):
        assert math.isclose(losses[True][name], losses[False][name], rel_tol=0.05), (name, losses)
        assert losses[True][name] != losses[False][name]  # autocast did change the arithmetic

    cloud, states = block_scenes()
    noise = torch.randn(2, 18, 10, generator=torch.Generator().manual_seed(1))
    actions, keypose = run(policy, cloud, states, noise)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        actions_amp, keypose_amp = run(policy, cloud, states, noise)
    assert torch.equal(keypose_amp, keypose) and torch.equal(actions_amp, actions)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synthetic"
    make_dataset(root, episodes=6, num_points=N_POINTS)
    return root


def loader(root, config, batch_size=8):
    assert config.observation_delta_indices is None and config.action_delta_indices is None  # single frames
    ds = LeRobotDataset("local/hep_synthetic", root=root)
    generator = torch.Generator().manual_seed(0)
    return ds, torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, generator=generator)


def train(root, mode, steps=60):
    torch.manual_seed(0)
    config = make_config(control_mode=mode)
    ds, dl = loader(root, config)
    pre, _ = make_hep_pre_post_processors(config, ds.meta.stats)
    policy = HEPPolicy(config, dataset_stats=ds.meta.stats)
    policy.use_keyframes_from(root)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    history = []
    while len(history) < steps:
        for batch in dl:
            loss, info = policy.forward(pre(batch))
            assert set(info) >= {"loss_high", "loss_low", "keypose_error_m"}
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            history.append((info["loss_high"], info["loss_low"]))
            if len(history) == steps:
                break
    return policy.eval(), history


@pytest.fixture(scope="module")
def closed_loop_run(dataset):
    """A closed-loop policy trained for 60 steps (trained weights also make the keypose argmax unique)."""
    return train(dataset, "closed_loop")


@pytest.mark.parametrize("mode", ["closed_loop", "open_loop"])
def test_training_lowers_the_loss(dataset, closed_loop_run, mode):
    _, history = closed_loop_run if mode == "closed_loop" else train(dataset, mode)
    first, last = torch.tensor(history[:5]).mean(0), torch.tensor(history[-5:]).mean(0)
    assert last[0] < 0.7 * first[0], f"L_high did not drop: {first[0]:.3f} -> {last[0]:.3f}"
    assert last[1] < first[1], f"L_low did not drop: {first[1]:.3f} -> {last[1]:.3f}"


def test_forward_without_dataset_names_the_fix(dataset):
    config = make_config()
    ds, dl = loader(dataset, config)
    pre, _ = make_hep_pre_post_processors(config, ds.meta.stats)
    with pytest.raises(ValueError, match="use_keyframes_from"):
        HEPPolicy(config).forward(pre(next(iter(dl))))


def test_the_config_records_the_pause_threshold_training_chose(dataset):
    # at 21 mm/step some synthetic demos count the slow start of their descent as a pause and others do not; their
    # real pauses (standing still) agree at every candidate, and 5 mm is the nearest to 21 mm
    policy = HEPPolicy(make_config(keyframe_still_tolerance=0.021))
    policy.use_keyframes_from(dataset)
    table = policy._keyframe_table()
    assert policy.config.keyframe_still_tolerance == table.rule.still_tolerance == 5e-3
    assert len(set(table.distinct_counts)) == 1
    assert policy.config.keyframe_max_gap == 0
    fixed = HEPPolicy(make_config(keyframe_still_tolerance=0.021, keyframe_make_consistent=False))
    fixed.use_keyframes_from(dataset)
    assert len(set(fixed._keyframe_table().distinct_counts)) == 2 and fixed.config.keyframe_still_tolerance == 0.021


@pytest.mark.parametrize("overrides", [{}, {"keypose_yaw_symmetry": 2}], ids=["paper", "keypose_yaw"])
def test_save_load_reproduces_actions(tmp_path, dataset, overrides):
    from lerobot.policies.factory import make_pre_post_processors

    config = make_config(**overrides)
    ds, _ = loader(dataset, config)
    torch.manual_seed(0)
    policy = HEPPolicy(config).eval()
    pre, post = make_hep_pre_post_processors(config, ds.meta.stats)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    loaded = HEPPolicy.from_pretrained(tmp_path).eval()
    pre2, post2 = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path))
    for (k1, v1), (k2, v2) in zip(policy.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2), k1
    frame = ds[7]
    obs = {"observation.point_cloud": frame["observation.point_cloud"], "observation.state": frame["observation.state"]}
    out = []
    for p, pr, po in ((policy, pre, post), (loaded, pre2, post2)):
        torch.manual_seed(123)
        p.reset()
        out.append(torch.stack([po(p.select_action(pr(dict(obs)))) for _ in range(3)]))
    assert out[0].shape == (3, 1, 10)
    assert torch.equal(out[0], out[1])
    step_names = [s.__class__.__name__ for s in pre2.steps]
    assert "HEPPointCloudProcessorStep" in step_names and "NormalizerProcessorStep" in step_names


def test_select_action_queue_and_reset():
    torch.manual_seed(0)
    policy = HEPPolicy(make_config(n_action_steps=4)).eval()
    cloud, states = block_scenes(seeds=(0,))
    obs = {"observation.point_cloud": cloud, "observation.state": states[:, -1]}
    chunk_calls = []
    original = policy.predict_action_chunk
    policy.predict_action_chunk = lambda batch, noise=None: chunk_calls.append(1) or original(batch, noise)
    actions = [policy.select_action(obs) for _ in range(5)]
    assert all(a.shape == (1, 10) for a in actions)
    assert len(chunk_calls) == 2  # one chunk of 4, then a new one
    policy.reset()
    assert len(policy._queues["action"]) == 0 and len(policy._queues["observation.state"]) == 0


@pytest.mark.parametrize("overrides", [{}, {"keypose_gripper_input": True}, {"keypose_yaw_symmetry": 2}],
                         ids=["paper", "gripper_input", "keypose_yaw"])
def test_last_plan_keeps_the_heatmap_keypose_and_yaw_it_used(overrides):
    policy = HEPPolicy(make_config(**overrides)).eval()
    cloud, states = block_scenes()
    batch = {"observation.point_cloud": cloud, "observation.state": states}
    noise = torch.randn(2, policy.config.horizon, 10)
    assert policy.last_keypose_heatmap is None
    torch.manual_seed(0)
    chunk = policy.predict_action_chunk(batch, noise=noise)
    torch.manual_seed(0)  # the same voxelizer draws: the plan is what the model's own generate() gives
    actions, keypose = policy.model.generate(cloud, states, noise=noise)
    torch.testing.assert_close(chunk, actions[:, : policy.config.n_action_steps])
    torch.testing.assert_close(policy.last_keypose, keypose)
    torch.manual_seed(0)
    torch.testing.assert_close(policy.last_keypose_heatmap, policy.keypose_heatmap(batch))
    if overrides.get("keypose_yaw_symmetry"):
        torch.manual_seed(0)
        torch.testing.assert_close(policy.last_keypose_yaw, policy.model.plan_keypose(cloud, states).yaw)
    else:
        assert policy.last_keypose_yaw is None
    policy.reset()
    assert policy.last_keypose_heatmap is None and policy.last_keypose is None and policy.last_keypose_yaw is None


@pytest.mark.parametrize(
    "ablation",
    [dict(use_equivariance=False), dict(use_frame_transfer=False), dict(use_stacked_voxels=False),
     dict(use_equivariance=False, use_frame_transfer=False), dict(action_layout="xyz_gripper")],
)
def test_ablations_build_and_run(ablation):
    config = make_config(**ablation)
    if ablation.get("action_layout") == "xyz_gripper":
        config.input_features["observation.state"] = PolicyFeature(FeatureType.STATE, (4,))
        config.output_features["action"] = PolicyFeature(FeatureType.ACTION, (4,))
    policy = HEPPolicy(config).eval()
    cloud, states = block_scenes(seeds=(0,))
    states = states[..., : config.layout.dim]
    actions = policy.predict_action_chunk({"observation.point_cloud": cloud, "observation.state": states})
    assert actions.shape == (1, config.n_action_steps, config.layout.dim)
    assert torch.isfinite(actions).all()


@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_keypose_target_peaks_at_the_keypose_voxel_and_rotates_with_the_grid(sigma):
    model = HEPPolicy(make_config(keypose_target_sigma=sigma)).model
    g = model.config.grid_size
    keypose = CENTER + torch.tensor([[0.061, -0.032, 0.017], [-0.11, 0.09, -0.047]])
    target = model.keypose_target(keypose)
    index = ((keypose - torch.tensor(WORKSPACE_MIN)) / VOXEL).floor().long()
    expected = (index[:, 0] * g + index[:, 1]) * g + index[:, 2]
    if sigma == 0:
        assert torch.equal(target, expected)
        return
    assert target.shape == (2, g**3) and torch.allclose(target.sum(-1), torch.ones(2))
    assert torch.equal(target.argmax(-1), expected)
    # a +90 degree rotation about the workspace axis is rot90 on the (x, y) axes of the target grid
    rotated = model.keypose_target(rotate_about_center(torch.cat([keypose, torch.zeros(2, 7)], -1), 1)[:, :3])
    grid = target.reshape(2, g, g, g)
    assert relative_error(rotated.reshape(2, g, g, g), torch.rot90(grid, 1, dims=(1, 2))) < 1e-5
    assert relative_error(rotated.reshape(2, g, g, g), grid) > 0.5  # not vacuous: the target moved


def test_gripper_input_changes_the_heatmap_and_keeps_it_equivariant():
    torch.manual_seed(0)
    policy = HEPPolicy(make_config(keypose_gripper_input=True))
    torch.nn.init.normal_(policy.model.high_unet.head.weights)  # the zero-initialised head hides every input
    policy.eval()  # escnn expands the filters of the new weights here
    cloud, states = block_scenes()
    with pytest.raises(ValueError, match=r"needs the state history \(B, n_state_history=3, 10\), got None"):
        policy.model.keypose_logits(cloud)
    with pytest.raises(ValueError, match=r"got \(2, 10\)"):
        policy.model.keypose_logits(cloud, states[:, -1])
    with pytest.raises(ValueError, match="needs 'observation.state' in the batch"):
        policy.predict_keypose({"observation.point_cloud": cloud})

    def logits(c, s):
        torch.manual_seed(0)
        return policy.model.keypose_logits(c, s)

    base = logits(cloud, states)
    other = states.clone()
    other[:, -1, -1] = -states[:, -1, -1] + 0.5
    assert relative_error(logits(cloud, other), base) > 1e-3
    rotated = logits(rotate_about_center(cloud, 1), rotate_about_center(states, 1))
    assert relative_error(rotated, torch.rot90(base, 1, dims=(1, 2))) < 1e-4


def test_version_0_1_checkpoints_are_refused_with_their_version():
    policy = HEPPolicy(make_config())
    state = policy.state_dict()
    # lerobot-hep 0.1 stored escnn IIDBatchNorm3d statistics under these names
    state["model.high_unet.down.0.1.regular_running_var"] = torch.ones(4)
    with pytest.raises(ValueError, match=r"written by lerobot-hep 0\.1 .*retrain it"):
        policy.load_state_dict(state)


def test_noise_draws_noise_each_chunk_several_times_on_one_encoding():
    torch.manual_seed(0)
    draws = 3
    model = HEPPolicy(make_config(noise_draws_per_sample=draws)).model
    cloud, states = block_scenes()
    actions = states[:, -1:].repeat(1, model.config.horizon, 1)
    keypose = states[:, -1, :3]
    seen = {}
    encoder = model.low_grid_encoder.register_forward_hook(lambda m, args, out: seen.update(encoded=out))
    denoiser = model.denoiser.register_forward_hook(lambda m, args, out: seen.update(args=args))
    loss = model.low_level_loss(cloud, states, actions, keypose)
    encoder.remove()
    denoiser.remove()
    noisy, _, cond_poses, obs_features = seen["args"]
    assert seen["encoded"].shape[0] == 2 and noisy.shape[0] == obs_features.shape[0] == 2 * draws
    for rows in (obs_features, cond_poses):  # each chunk's frame, encoded once, read by its `draws` copies
        assert torch.equal(rows, rows[::draws].repeat_interleave(draws, dim=0))
    # the copies are noised independently: no two rows of a chunk share their noisy sample
    per_chunk = noisy.reshape(2, draws, -1)
    assert (per_chunk[:, :, None] - per_chunk[:, None]).abs().amax(-1).add(torch.eye(draws)).min() > 1e-3
    assert loss.ndim == 0 and torch.isfinite(loss)
    with pytest.raises(ValueError, match="noise_draws_per_sample must be >= 1, got 0"):
        make_config(noise_draws_per_sample=0)
