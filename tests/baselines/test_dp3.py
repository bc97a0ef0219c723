"""The DP3-style baseline (``--policy.type=dp3``): shapes, one training step, save/load, features, xyz vs rgb, CLI."""

import json

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_pre_post_processors

from lerobot_hep.baselines.dp3.configuration_dp3 import DP3Config
from lerobot_hep.baselines.dp3.modeling_dp3 import DP3Policy

from ..policy.synthetic_data import WORKSPACE_MAX, WORKSPACE_MIN, make_dataset

N_POINTS = 64
SMALL = dict(
    device="cpu", num_points=N_POINTS, down_dims=(16, 32, 64), diffusion_step_embed_dim=16, n_groups=4,
    num_inference_steps=3, workspace_min=WORKSPACE_MIN, workspace_max=WORKSPACE_MAX,
)
FEATURES = {
    "observation.point_cloud": PolicyFeature(FeatureType.STATE, (N_POINTS, 6)),
    "observation.state": PolicyFeature(FeatureType.STATE, (10,)),
}
ACTION_FEATURES = {"action": PolicyFeature(FeatureType.ACTION, (10,))}


def make_config(**overrides) -> DP3Config:
    return DP3Config(input_features=dict(FEATURES), output_features=dict(ACTION_FEATURES), **{**SMALL, **overrides})


def observation(batch=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(WORKSPACE_MIN), torch.tensor(WORKSPACE_MAX)
    xyz = lo + (hi - lo) * torch.rand(batch, N_POINTS, 3, generator=g)
    cloud = torch.cat([xyz, torch.rand(batch, N_POINTS, 3, generator=g)], dim=-1)
    return {"observation.point_cloud": cloud, "observation.state": torch.randn(batch, 10, generator=g)}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synthetic"
    make_dataset(root, episodes=2, num_points=N_POINTS)
    return root


def load(root, config, batch_size=4):
    """The dataset with the config's observation/action windows, as lerobot-train builds it, and one batch."""
    meta = LeRobotDatasetMetadata("local/hep_synthetic", root=root)
    ds = LeRobotDataset("local/hep_synthetic", root=root, delta_timestamps=resolve_delta_timestamps(config, meta))
    dl = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True,
                                     generator=torch.Generator().manual_seed(0))
    return ds, next(iter(dl))


def test_chunk_and_select_action_shapes_and_queues():
    torch.manual_seed(0)
    policy = DP3Policy(make_config()).eval()
    obs = observation(batch=2)
    assert policy.predict_action_chunk(obs).shape == (2, 8, 10)
    history = {k: torch.stack([v, v], dim=1) for k, v in obs.items()}  # (B, n_obs_steps, ...)
    noise = torch.randn(2, 16, 10)
    assert torch.allclose(policy.predict_action_chunk(history, noise), policy.predict_action_chunk(obs, noise))
    chunks = []
    original = policy.predict_action_chunk
    policy.predict_action_chunk = lambda batch, noise=None: chunks.append(1) or original(batch, noise)
    actions = [policy.select_action(obs) for _ in range(9)]
    assert all(a.shape == (2, 10) and torch.isfinite(a).all() for a in actions)
    assert len(chunks) == 2  # 8 actions per chunk
    assert len(policy._queues["observation.point_cloud"]) == 2
    policy.reset()
    assert all(len(q) == 0 for q in policy._queues.values())


def test_one_training_step_is_finite_and_reaches_every_parameter(dataset):
    torch.manual_seed(0)
    config = make_config()
    ds, batch = load(dataset, config)
    pre, _ = make_pre_post_processors(config, dataset_stats=ds.meta.stats)
    batch = pre(batch)
    assert batch["observation.point_cloud"].shape == (4, 2, N_POINTS, 6)
    assert batch["observation.state"].shape == (4, 2, 10) and batch["action"].shape == (4, 16, 10)
    assert batch["action"].abs().max() <= 1 + 1e-5  # min-max normalized
    policy = DP3Policy(config).train()
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["loss"] == pytest.approx(loss.item())
    loss.backward()
    for name, p in policy.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert policy.encoder.mlp[0].weight.grad.abs().sum() > 0 and policy.unet.final_conv[1].weight.grad.abs().sum() > 0
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    optimizer.step()
    assert not torch.equal(before["encoder.mlp.0.weight"], policy.encoder.mlp[0].weight)


def test_padded_actions_are_left_out_of_the_loss():
    class ZeroDenoiser(torch.nn.Module):  # predicts 0: the loss is then the mean square of the unpadded targets
        def forward(self, x, t, global_cond):
            return torch.zeros_like(x)

    policy = DP3Policy(make_config(prediction_type="sample"))
    policy.unet = ZeroDenoiser()
    obs = observation(batch=2)
    batch = {k: torch.stack([v, v], dim=1) for k, v in obs.items()}
    batch["action"] = torch.rand(2, 16, 10) * 2 - 1
    batch["action"][:, 10:] = 100.0
    batch["action_is_pad"] = torch.zeros(2, 16, dtype=torch.bool)
    batch["action_is_pad"][:, 10:] = True
    loss, _ = policy.forward(batch)
    assert torch.allclose(loss, batch["action"][:, :10].square().mean())


def test_save_load_reproduces_actions(tmp_path, dataset):
    config = make_config()
    ds, _ = load(dataset, config)
    torch.manual_seed(0)
    policy = DP3Policy(config).eval()
    pre, post = make_pre_post_processors(config, dataset_stats=ds.meta.stats)
    for thing in (policy, pre, post):
        thing.save_pretrained(tmp_path)
    loaded = DP3Policy.from_pretrained(tmp_path).eval()
    pre2, post2 = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path))
    assert loaded.config.type == "dp3" and loaded.config.num_points == N_POINTS
    for (k1, v1), (k2, v2) in zip(policy.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2), k1
    plain = LeRobotDataset("local/hep_synthetic", root=dataset)
    out = []
    for p, pr, po in ((policy, pre, post), (loaded, pre2, post2)):
        torch.manual_seed(123)
        p.reset()
        actions = []
        for i in (5, 6, 7):
            frame = plain[i]
            obs = {k: frame[k] for k in ("observation.point_cloud", "observation.state")}
            actions.append(po(p.select_action(pr(obs))))
        out.append(torch.stack(actions))
    assert out[0].shape == (3, 1, 10)
    assert torch.equal(out[0], out[1])
    names = [s.__class__.__name__ for s in pre2.steps]
    assert "HEPPointCloudProcessorStep" in names and "NormalizerProcessorStep" in names
    normalizer = next(s for s in pre2.steps if s.__class__.__name__ == "NormalizerProcessorStep")
    assert set(normalizer.stats) == {"observation.state", "action"}  # the cloud stays metric


def test_missing_or_misshaped_point_cloud_is_named():
    config = DP3Config(input_features={"observation.state": FEATURES["observation.state"]},
                       output_features=dict(ACTION_FEATURES), **SMALL)
    with pytest.raises(ValueError, match=r"needs a point-cloud input feature 'observation.point_cloud'"):
        DP3Policy(config)
    config = make_config()
    config.input_features["observation.point_cloud"] = PolicyFeature(FeatureType.STATE, (N_POINTS, 3))
    with pytest.raises(ValueError, match=r"must have shape \(N, 6\)"):
        DP3Policy(config)


@pytest.mark.parametrize("use_rgb", [False, True])
def test_xyz_only_or_xyz_rgb(use_rgb):
    torch.manual_seed(0)
    policy = DP3Policy(make_config(use_rgb=use_rgb)).eval()
    assert policy.encoder.mlp[0].in_features == (6 if use_rgb else 3)
    obs = observation(batch=1)
    recoloured = {**obs, "observation.point_cloud": obs["observation.point_cloud"].clone()}
    recoloured["observation.point_cloud"][..., 3:] = 1 - recoloured["observation.point_cloud"][..., 3:]
    noise = torch.randn(1, 16, 10)
    plain, coloured = policy.predict_action_chunk(obs, noise), policy.predict_action_chunk(recoloured, noise)
    changed = not torch.allclose(plain, coloured)
    assert changed == use_rgb


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*py3nj.*:UserWarning")  # the HEP test helpers import escnn
def test_lerobot_train_cli_two_steps(tmp_path, dataset):
    """LeRobot's own CLI finds the config, DP3Policy and make_dp3_pre_post_processors through the plugin."""
    from ..policy.test_lerobot_cli import train

    out = tmp_path / "run"
    policy = {k: list(v) if isinstance(v, tuple) else v for k, v in SMALL.items()}
    config = tmp_path / "dp3_tiny.json"
    config.write_text(json.dumps({"policy": {"type": "dp3", "push_to_hub": False, **policy}}))
    log = train(f"--config_path={config}", "--dataset.repo_id=local/hep_synthetic", f"--dataset.root={dataset}",
          f"--output_dir={out}", "--steps=2", "--save_freq=2", "--batch_size=2", "--num_workers=0",
          "--log_freq=1", "--wandb.enable=false")
    assert "dp3" in log and "loss:" in log
    last = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((last / "config.json").read_text())["type"] == "dp3"
    loaded = DP3Policy.from_pretrained(last)
    assert all(torch.isfinite(p).all() for p in loaded.parameters())
