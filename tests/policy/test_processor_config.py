import pytest
import torch
from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.processor import TransitionKey

from lerobot_hep.policy.configuration_hep import SUPPORTED_NORMALIZATION, HEPConfig
from lerobot_hep.policy.migrate_checkpoint import REMOVED_FIELDS, migrate_checkpoint
from lerobot_hep.policy.migrate_checkpoint import main as migrate_main
from lerobot_hep.policy.processor_hep import HEPPointCloudProcessorStep, make_hep_pre_post_processors

WS_MIN, WS_MAX = (0.3, -0.2, -0.02), (0.7, 0.2, 0.38)


def features(n_points=64, cloud_shape=None, state_dim=10):
    return {
        "observation.point_cloud": PolicyFeature(FeatureType.STATE, cloud_shape or (n_points, 6)),
        "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
    }


def config(**kw):
    return HEPConfig(device="cpu", input_features=features(),
                     output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))}, num_points=64, **kw)


def cloud_inside(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.tensor(WS_MIN) + torch.rand(n, 3, generator=g) * (torch.tensor(WS_MAX) - torch.tensor(WS_MIN))
    return torch.cat([xyz, torch.rand(n, 3, generator=g)], -1)


def step():
    return HEPPointCloudProcessorStep(workspace_min=WS_MIN, workspace_max=WS_MAX, num_points=64)


def test_single_unbatched_cloud_is_cropped_and_resampled():
    inside = cloud_inside(200)
    outside = inside.clone()
    outside[:, 0] += 1.0
    out = step().observation({"observation.point_cloud": torch.cat([inside, outside]).numpy()})
    cloud = out["observation.point_cloud"]
    assert cloud.shape == (1, 64, 6)
    assert bool(((cloud[..., :3] >= torch.tensor(WS_MIN)) & (cloud[..., :3] <= torch.tensor(WS_MAX))).all())
    # every kept point is one of the inside points
    assert bool((cloud[0][:, None, :] == inside[None]).all(-1).any(-1).all())


def test_clean_batches_pass_unchanged():
    batch = torch.stack([cloud_inside(64, 1), cloud_inside(64, 2)])
    out = step().observation({"observation.point_cloud": batch})["observation.point_cloud"]
    assert torch.equal(out, batch)


@pytest.mark.parametrize(
    ("obs", "message"),
    [
        ({"observation.state": torch.zeros(10)}, "no point cloud 'observation.point_cloud'"),
        ({"observation.point_cloud": torch.zeros(64, 3)}, r"must have shape \(N, 6\)"),
        ({"observation.point_cloud": torch.full((64, 6), float("nan"))}, "64 points with NaN or inf"),
        ({"observation.point_cloud": cloud_inside(64) + torch.tensor([5.0, 0, 0, 0, 0, 0])},
         "no point inside the workspace"),
    ],
)
def test_bad_clouds_raise_clear_errors(obs, message):
    with pytest.raises(ValueError, match=message):
        step().observation(obs)


def test_normalization_round_trip_and_symmetry():
    lo, hi = torch.tensor([0.3, -0.2, 0.0] + [-1.0] * 6 + [0.0]), torch.tensor([0.7, 0.2, 0.4] + [1.0] * 6 + [1.0])
    stats = {key: {"min": lo, "max": hi, "mean": torch.zeros(10), "std": torch.ones(10)}
             for key in ("observation.state", "action")}
    pre, post = make_hep_pre_post_processors(config(), stats)
    names = {type(s).__name__ for s in pre.steps} | {type(s).__name__ for s in post.steps}
    assert {"NormalizerProcessorStep", "UnnormalizerProcessorStep", "DeviceProcessorStep",
            "RenameObservationsProcessorStep", "HEPPointCloudProcessorStep"} <= names
    action = torch.tensor([[0.55, -0.1, 0.2, 1, 0, 0, -1, 0, 0, 0.25]])
    normalizer = next(s for s in pre.steps if type(s).__name__ == "NormalizerProcessorStep")
    normed = normalizer({TransitionKey.OBSERVATION: {}, TransitionKey.ACTION: action})[TransitionKey.ACTION]
    assert torch.allclose(normed[:, :9], action[:, :9])  # xyz and rotation are untouched (symmetry-safe)
    assert torch.allclose(normed[:, 9], torch.tensor([-0.5]))  # gripper min-max to [-1, 1]
    assert torch.allclose(post(normed), action, atol=1e-6)


def test_validate_features_names_the_problem():
    with pytest.raises(ValueError, match="observation.point_cloud"):
        HEPConfig(device="cpu", input_features={"observation.state": PolicyFeature(FeatureType.STATE, (10,))},
                  output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))}).validate_features()
    with pytest.raises(ValueError, match=r"'observation.state' must have shape \(10,\)"):
        HEPConfig(device="cpu", input_features=features(state_dim=7),
                  output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))}).validate_features()
    with pytest.raises(ValueError, match=r"must have shape \(N, 6\)"):
        HEPConfig(device="cpu", input_features=features(cloud_shape=(64, 3)),
                  output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))}).validate_features()
    with pytest.raises(ValueError, match="'action' output"):
        HEPConfig(device="cpu", input_features=features(), output_features={}).validate_features()


def test_config_defaults_and_checks():
    c = config()
    assert (c.grid_size, c.max_points_per_voxel, c.group_order, c.horizon, c.n_state_history) == (64, 6, 8, 18, 3)
    assert c.n_action_steps == 9 and config(control_mode="open_loop").n_action_steps == 18
    assert (c.optimizer_lr, c.optimizer_weight_decay, c.num_train_timesteps) == (1e-4, 5e-4, 100)
    with pytest.raises(ValueError, match="square in x and y"):
        config(workspace_max=(0.8, 0.2, 0.38))
    with pytest.raises(ValueError, match="control_mode"):
        config(control_mode="sometimes")
    with pytest.raises(ValueError, match="group_order"):
        config(group_order=0)


def test_bfloat16_autocast_only_where_the_cpu_has_bfloat16_arithmetic(monkeypatch, caplog):
    """``use_amp`` (on in the CPU presets) stays on where torch detects AMX or AVX512-BF16 and falls back to float32,
    with a warning that says why, where it detects neither: emulated bfloat16 trains slower than float32."""
    from lerobot_hep.policy import configuration_hep

    cpu = torch._C._cpu
    for amx, avx512_bf16, expected in ((True, False, True), (False, True, True), (False, False, False)):
        monkeypatch.setattr(cpu, "_is_amx_tile_supported", lambda v=amx: v)
        monkeypatch.setattr(cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v)
        caplog.clear()
        assert configuration_hep.cpu_has_native_bfloat16() is expected
        assert config(use_amp=True).use_amp is expected
        assert ("no bfloat16 arithmetic" in caplog.text) is not expected
    assert config(use_amp=False).use_amp is False  # never turned on


def test_a_yaw_symmetry_the_group_cannot_turn_is_warned_about(caplog):
    """The frequency-m yaw vector is invariant under C_N where N divides m: the config warns, naming a group that
    turns it (2m); where it turns (m = 2 on C4, m = 4 on C8) or without equivariance, no warning."""
    for m, n, equivariant, warned in ((4, 4, True, True), (2, 2, True, True), (4, 2, True, True),
                                      (2, 4, True, False), (4, 8, True, False), (4, 4, False, False)):
        caplog.clear()
        config(keypose_yaw_symmetry=m, group_order=n, use_equivariance=equivariant)
        assert (f"keypose_yaw_symmetry={m} on C{n}" in caplog.text) is warned, (m, n, equivariant)
        assert (f"e.g. {2 * m}, turns it" in caplog.text) is warned


@pytest.mark.parametrize(
    "mapping",
    [
        {"VISUAL": "IDENTITY", "STATE": "MIN_MAX", "ACTION": "MEAN_STD"},  # per-axis x/y scaling
        {"VISUAL": "IDENTITY", "STATE": "MEAN_STD", "ACTION": "QUANTILES"},
        {"STATE": "MEAN_STD", "ACTION": "MEAN_STD"},
    ],
)
def test_only_the_equivariant_normalization_is_accepted(mapping):
    with pytest.raises(ValueError, match="break the policy's rotation equivariance"):
        config(normalization_mapping=mapping)


def test_supported_normalization_survives_a_save_and_load(tmp_path):
    c = config(normalization_mapping={"VISUAL": "IDENTITY", "STATE": "MEAN_STD", "ACTION": "MEAN_STD"})
    assert c.normalization_mapping == SUPPORTED_NORMALIZATION
    c._save_pretrained(tmp_path)
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert loaded.normalization_mapping == SUPPORTED_NORMALIZATION
    assert all(isinstance(v, NormalizationMode) for v in loaded.normalization_mapping.values())


def recording_features(cameras=("front", "left"), with_clouds=False):
    """Dataset features of a ur5e RGB-D recording (lerobot-record), optionally with converted clouds."""
    feats = {"observation.state": {"dtype": "float32", "shape": (10,), "names": None},
             "action": {"dtype": "float32", "shape": (10,), "names": None}}
    for name in cameras:
        feats[f"observation.images.{name}"] = {"dtype": "video", "shape": (48, 64, 3),
                                               "names": ["height", "width", "channels"]}
        feats[f"observation.images.{name}_depth"] = {"dtype": "video", "shape": (48, 64, 1),
                                                     "names": ["height", "width", "channels"]}
    if with_clouds:
        feats["observation.point_cloud"] = {"dtype": "float32", "shape": (64, 6), "names": None}
    return feats


def config_for(dataset_features, **kw):
    """What LeRobot's make_policy does with a dataset: inputs from its features, then the config's own hook."""
    from lerobot.utils.feature_utils import dataset_to_policy_features

    feats = dataset_to_policy_features(dataset_features)
    c = HEPConfig(device="cpu", num_points=64, input_features={k: f for k, f in feats.items() if k != "action"},
                  output_features={"action": feats["action"]}, **kw)
    c.set_dataset_feature_metadata(dataset_features)
    return c


def test_an_rgbd_recording_trains_on_the_fused_cloud(tmp_path):
    calib = tmp_path / "extrinsics.json"
    calib.write_text("{}")  # the config only checks that the file exists; the step parses it at the first batch
    c = config_for(recording_features(), point_cloud_calibration_path=str(calib))
    assert c.input_features == features()  # what the converted dataset gives: cloud (64, 6) + state
    c.validate_features()
    pre, _ = make_hep_pre_post_processors(c)
    names = [type(s).__name__ for s in pre.steps]
    assert names == ["RenameObservationsProcessorStep", "AddBatchDimensionProcessorStep", "RGBDPointCloudProcessorStep",
                     "HEPPointCloudProcessorStep", "DeviceProcessorStep", "NormalizerProcessorStep"]
    fusion = pre.steps[2].get_config()
    assert (fusion["calibration_path"], fusion["num_points"], fusion["depth_unit"]) == (str(calib), 64, "mm")
    assert tuple(fusion["workspace_min"]) == WS_MIN and tuple(fusion["workspace_max"]) == WS_MAX
    # without a calibration path the pipeline is the one checkpoints written before the fusion step have
    plain = [type(s).__name__ for s in make_hep_pre_post_processors(config())[0].steps]
    assert plain == [n for n in names if n != "RGBDPointCloudProcessorStep"]


def test_rgbd_feature_inference_names_the_problem(tmp_path):
    with pytest.raises(ValueError, match=r"no 'observation.point_cloud' but RGB-D cameras \['front', 'left'\]: set "
                                         r"--policy.point_cloud_calibration_path"):
        config_for(recording_features())
    assert "observation.point_cloud" in config_for(recording_features(with_clouds=True)).input_features
    calib = tmp_path / "extrinsics.json"
    calib.write_text("{}")
    with pytest.raises(ValueError, match="already has 'observation.point_cloud': leave point_cloud_calibration_path"):
        config_for(recording_features(with_clouds=True), point_cloud_calibration_path=str(calib))
    with pytest.raises(ValueError, match=r"no RGB \+ depth camera pair"):
        config_for(recording_features(cameras=()), point_cloud_calibration_path=str(calib))
    with pytest.raises(FileNotFoundError, match="missing.json' is not a file"):
        config_for(recording_features(), point_cloud_calibration_path=str(tmp_path / "missing.json"))
    with pytest.raises(ValueError, match="point_cloud_depth_unit must be one of"):
        config(point_cloud_depth_unit="cm")


def test_configs_saved_before_the_fusion_fields_load_with_their_defaults(tmp_path):
    import json

    config()._save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    del saved["point_cloud_calibration_path"], saved["point_cloud_depth_unit"]
    (tmp_path / "config.json").write_text(json.dumps(saved))
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert (loaded.point_cloud_calibration_path, loaded.point_cloud_depth_unit) == ("", "mm")


@pytest.mark.parametrize("name", sorted(REMOVED_FIELDS))
def test_a_checkpoint_with_a_removed_field_off_is_migrated_and_one_with_it_on_is_refused(tmp_path, name):
    """migrate_checkpoint on a checkpoint saved while the field existed (config.json and train_config.json): off,
    both load afterwards as the config that was saved; on, the error names the field and the commit whose code runs
    it, and the files are left as they were."""
    import dataclasses
    import json


    off, rev = REMOVED_FIELDS[name]
    saved_config = config(grid_size=8)
    saved_config._save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())

    def write(value):
        (tmp_path / "config.json").write_text(json.dumps({**saved, name: value}))
        (tmp_path / "train_config.json").write_text(json.dumps({"policy": {**saved, name: value}, "steps": 7}))

    write(off)
    with pytest.raises(Exception, match=name):  # what LeRobot says before the migration
        PreTrainedConfig.from_pretrained(tmp_path)
    assert migrate_checkpoint(tmp_path) == [name]
    assert dataclasses.asdict(PreTrainedConfig.from_pretrained(tmp_path)) == dataclasses.asdict(saved_config)
    train = json.loads((tmp_path / "train_config.json").read_text())
    assert name not in train["policy"] and train["steps"] == 7
    assert migrate_checkpoint(tmp_path) == []  # idempotent

    write(not off if isinstance(off, bool) else 0.02)
    before = {f: (tmp_path / f).read_text() for f in ("config.json", "train_config.json")}
    with pytest.raises(ValueError, match=rf"HEPConfig\.{name}=.*commit {rev}"):
        migrate_checkpoint(tmp_path)
    assert before == {f: (tmp_path / f).read_text() for f in before}
    with pytest.raises(SystemExit, match=name):
        migrate_main([str(tmp_path)])


def test_optimizer_preset_is_a_fused_adamw_with_the_loop_kernels_update():
    """lerobot-train's preset: AdamW with the config's settings and PyTorch's fused kernel on a CPU; one step moves
    the parameters as the per-tensor loop does (to float rounding)."""
    preset = config(optimizer_lr=1e-2).get_optimizer_preset()
    assert preset.type == "adamw_fused" and preset.fused is True and preset.lr == 1e-2
    g = torch.Generator().manual_seed(0)
    params = {name: [torch.randn(5, 3, generator=g).requires_grad_() for _ in range(3)] for name in ("fused", "loop")}
    params["loop"] = [p.detach().clone().requires_grad_() for p in params["fused"]]
    initial = [p.detach().clone() for p in params["fused"]]
    grads = [torch.randn(5, 3, generator=g) for _ in range(3)]
    optimizers = {"fused": preset.build(params["fused"]),
                  "loop": type(preset)(**{**vars(preset), "fused": None}).build(params["loop"])}
    assert optimizers["fused"].defaults["fused"] is True and not optimizers["loop"].defaults["fused"]
    for _ in range(3):
        for name, optimizer in optimizers.items():
            for p, grad in zip(params[name], grads, strict=True):
                p.grad = grad.clone()
            optimizer.step()
    for a, b, start in zip(params["fused"], params["loop"], initial, strict=True):
        assert torch.allclose(a, b, atol=1e-6)
        assert (a - start).abs().min() > 1e-3  # every entry moved (three steps at lr 1e-2)
