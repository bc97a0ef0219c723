"""benchmarks/diagnose_keypose.py on the synthetic pick dataset: label statistics and the per-step diagnostic rows."""

import importlib.util
import json
import math
from pathlib import Path

import pytest
import torch

from lerobot_hep.presets import preset_path
from tests.policy.synthetic_data import make_dataset

spec = importlib.util.spec_from_file_location(
    "diagnose_keypose", Path(__file__).parents[1] / "benchmarks" / "diagnose_keypose.py"
)
diagnose = importlib.util.module_from_spec(spec)
spec.loader.exec_module(diagnose)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synthetic"
    make_dataset(root, episodes=2, num_points=128)
    return root


def test_label_statistics_find_the_ambiguous_closed_loop_labels(dataset):
    policy, ds, _ = diagnose.build_policy(dataset, preset_path("hep_cpu"), {"num_points": 128})
    stats = diagnose.label_statistics(policy, ds, iou_threshold=0.9)
    # every synthetic episode shows one static cloud for its 30 frames: all pairs are near-identical, and the pairs
    # that straddle a keyframe carry labels more than one voxel apart
    assert stats["frames"] == 60 and stats["near_identical_pairs"] == 2 * 30 * 29 // 2
    ambiguous = stats["near_identical_pairs_with_labels_over_one_voxel_apart"]
    assert 0 < ambiguous < stats["near_identical_pairs"]
    # the gripper closes at the block: it tells apart the pairs across the grasp, not those across the pauses
    assert 0 < stats["of_them_told_apart_by_the_gripper_input"] < ambiguous
    assert stats["labels_outside_box"] == 0 and stats["keyframes_per_episode"] == 4.0
    assert stats["keyframes_per_episode_range"] == [4, 4]
    # the pause at the block and the gripper's closing there share one place: one distinct keyframe
    assert stats["distinct_keyframes_per_episode_range"] == [3, 3]
    assert stats["still_tolerances_with_one_count"][2e-3] == 3  # consistent at the rule's own threshold, which stays
    assert stats["still_tolerance_used"] == 2e-3 and stats["max_gap_used"] == 0


def test_training_rows_carry_every_diagnostic(dataset, tmp_path):
    out = tmp_path / "diag.jsonl"
    diagnose.main(["--root", str(dataset), "--steps", "3", "--every", "1", "--batch-size", "4", "--no-labels",
                   "--set", "num_points=128", "--set", "scheduler_warmup_steps=1", "--out", str(out)])
    rows = [json.loads(s) for s in out.read_text().splitlines()]
    assert rows[0]["settings"] == {"num_points": 128, "scheduler_warmup_steps": 1}
    steps = [r for r in rows if "step" in r]
    assert [r["step"] for r in steps] == [1, 2, 3]
    assert steps[0]["lr"] == [0.0] and steps[1]["lr"][0] > 0  # the schedule actually applied
    keys = {"lr", "loss_high", "loss_low", "keypose_error_m", "logit_margin", "head_weight_norm", "grad_norm/head",
            "grad_norm/unet_body", "grad_norm/stacked_voxels", "grad_norm/low_level", "grad_norm/total"}
    assert keys <= set(steps[0])
    assert steps[0]["head_weight_norm"] == 0.0 and steps[2]["head_weight_norm"] > 0  # zero-initialised, then trained
    assert steps[0]["grad_norm/head"] > 0 and steps[0]["grad_norm/low_level"] > 0


def test_high_only_training_learns_from_the_augmented_inputs_training_uses(dataset, tmp_path, monkeypatch):
    """--high-only backpropagates L_high alone (the low level gets no gradient) on the inputs a policy's training
    step uses, the preset's augmentation included, and logs the keypose yaw's error where the high level learns it."""
    seen = []  # (batch, training_inputs(batch)) of each step
    training_inputs = diagnose.HEPPolicy.training_inputs
    monkeypatch.setattr(diagnose.HEPPolicy, "training_inputs",
                        lambda self, batch: seen.append((batch, training_inputs(self, batch))) or seen[-1][1])
    out = tmp_path / "diag.jsonl"
    diagnose.main(["--root", str(dataset), "--steps", "2", "--every", "1", "--batch-size", "4", "--no-labels",
                   "--high-only", "--set", "num_points=128", "--set", "keypose_yaw_symmetry=4", "--out", str(out)])
    steps = [json.loads(s) for s in out.read_text().splitlines()][1:]
    assert [r["step"] for r in steps] == [1, 2] and "loss_low" not in steps[0]
    assert steps[0]["grad_norm/low_level"] == 0 and steps[0]["grad_norm/unet_body"] > 0
    assert all(0 <= r["keypose_yaw_error_deg"] <= 45 for r in steps)  # modulo a quarter turn
    batch, (cloud, *_) = seen[0]
    assert not torch.allclose(cloud[..., :3], batch["observation.point_cloud"][..., :3])  # the preset's yaw turn


def save_untrained_checkpoint(dataset, path, **overrides):
    """The CPU preset (128 points, 2 sampling steps, ``overrides``) untrained, saved as lerobot-train saves a
    checkpoint (policy, pre- and postprocessor) at ``path``; returns the policy."""
    from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors

    policy, ds, _ = diagnose.build_policy(dataset, preset_path("hep_cpu"), {"num_points": 128,
                                                                          "num_inference_steps": 2, **overrides})
    policy.update()  # a checkpoint of lerobot-train's: the EMA, updated every step, plans
    pre, post = make_hep_pre_post_processors(policy.config, ds.meta.stats)
    for part in (policy, pre, post):
        part.save_pretrained(path)
    return policy


def test_checkpoint_mode_reports_held_out_errors(dataset, tmp_path, monkeypatch):
    judged = []  # the scheduler each judged policy plans with: a --set sampler must reach the planning weights
    heldout_errors = diagnose.heldout_errors
    monkeypatch.setattr(diagnose, "heldout_errors", lambda policy, *a: judged.append(
        type(policy.planner.noise_scheduler).__name__) or heldout_errors(policy, *a))

    policy = save_untrained_checkpoint(dataset, tmp_path / "ckpt")
    out = tmp_path / "heldout.jsonl"
    diagnose.main(["--root", str(dataset), "--checkpoint", str(tmp_path / "ckpt"), "--batch-size", "30",
                   "--set", 'noise_scheduler_type="DDIM"', "--out", str(out)])
    row = json.loads(out.read_text())
    assert row["frames"] == 60 and row["settings"] == {"noise_scheduler_type": "DDIM"}
    assert judged == ["DDIMScheduler"]  # the preset's is DDPM
    for key in ("keypose_error_m", "keypose_error_m_median", "keypose_error_m_p90", "action_error_m/predicted_keypose",
                "last_action_error_m/demonstrated_keypose"):
        assert 0 < row[key] < 1, key  # metres, finite: an untrained policy is off, but inside the workspace scale
    # untrained (the keypose head starts at zero logits): most frames are more than a voxel off, the 90th percentile too
    assert 0.5 < row["keypose_frames_over_one_voxel"] <= 1
    assert row["keypose_error_m_p90"] > policy.config.keypose_resolution  # the largest voxel edge
    for name in ("predicted", "demonstrated"):
        by_label = row[f"action_yaw_error_deg_by_label/{name}_keypose"]
        assert 0 <= row[f"action_yaw_error_deg/{name}_keypose"] <= 90 and set(by_label) <= {"0", "1", "2", "3"}
        assert all(0 <= v <= 90 for v in by_label.values()) and by_label
        assert 0 <= row[f"last_action_yaw_error_deg_at_episode_start/{name}_keypose"] <= 90
    far = row["keypose_frames_over_one_voxel"]
    assert row["keypose_far_frames_at_an_earlier_keyframe"] + row["keypose_far_frames_at_a_later_keyframe"] <= far
    assert "keypose_yaw_error_deg" not in row  # the paper's translation-only high level

    diagnose.main(["--root", str(dataset), "--checkpoint", str(tmp_path / "ckpt"), "--batch-size", "30",
                   "--first-frames", "3", "--out", str(out)])
    row = json.loads(out.read_text())
    assert row["frames"] == 2 * 3 and row["first_frames"] == 3  # two episodes, their first three frames
    assert set(row["action_yaw_error_deg_by_label/predicted_keypose"]) == {"0"}  # all on the way to the first keyframe
    assert 0 <= row["last_action_yaw_error_deg_at_episode_start/holding_the_current_rotation"] <= 90
    for bad in (["--first-frames", "0", "--checkpoint", str(tmp_path / "ckpt")], ["--first-frames", "2"]):
        with pytest.raises(SystemExit):
            diagnose.main(["--root", str(dataset), *bad, "--out", str(out)])


def test_checkpoint_mode_judges_the_keypose_yaw_where_the_high_level_learns_it(dataset, tmp_path):
    save_untrained_checkpoint(dataset, tmp_path / "ckpt", keypose_yaw_symmetry=4)
    out = tmp_path / "heldout.jsonl"
    diagnose.main(["--root", str(dataset), "--checkpoint", str(tmp_path / "ckpt"), "--batch-size", "30",
                   "--first-frames", "3", "--out", str(out)])
    row = json.loads(out.read_text())
    # the synthetic demos grasp at the block's yaw, judged modulo a quarter turn (the cube's symmetry)
    assert 0 < row["keypose_yaw_error_deg"] <= 45 and 0 < row["keypose_yaw_error_deg_at_episode_start"] <= 45


def test_yaw_difference_is_taken_modulo_a_half_turn():
    def pose(yaw):
        p = torch.zeros(10)
        p[3], p[4] = math.cos(yaw), math.sin(yaw)
        return p

    reference = torch.stack([pose(0.3)] * 4)
    poses = torch.stack([pose(0.3 + 0.2), pose(0.3 - 0.5), pose(0.3 + math.pi + 0.1), pose(0.3 + 1.7)])
    assert torch.allclose(diagnose.yaw_difference(poses, reference),
                          torch.rad2deg(torch.tensor([0.2, -0.5, 0.1, 1.7 - math.pi])), atol=1e-4)


def test_keyframe_confusions_tell_earlier_and_later_keyframes_from_elsewhere(dataset):
    policy, _, _ = diagnose.build_policy(dataset, preset_path("hep_cpu"), {"num_points": 128})
    table, resolution = policy._keyframe_table(), policy.config.keypose_resolution
    frames = torch.arange(len(table.next_keyframe))
    label = table.next_keyframe
    first = label[table.episode_start]  # each frame's episode's first keyframe target
    last = label[table.episode_end]
    position = lambda frame: table.actions[frame, :3]  # noqa: E731
    # frames whose label is more than a voxel from the episode's first / last target
    after_first = (position(label) - position(first)).norm(dim=-1) > resolution
    before_last = (position(label) - position(last)).norm(dim=-1) > resolution
    assert after_first.any() and before_last.any()
    confusions = lambda predicted: diagnose.keyframe_confusions(table, frames, predicted, resolution)  # noqa: E731
    n = len(frames)
    assert confusions(position(label)) == {"keypose_far_frames_at_an_earlier_keyframe": 0.0,
                                           "keypose_far_frames_at_a_later_keyframe": 0.0,
                                           "keypose_far_frames_by_label": {}}
    at_first = confusions(position(first))
    assert at_first["keypose_far_frames_at_an_earlier_keyframe"] == int(after_first.sum()) / n
    assert at_first["keypose_far_frames_at_a_later_keyframe"] == 0.0
    assert "0" not in at_first["keypose_far_frames_by_label"]  # the first target's own frames are not off
    assert sum(c[0] for c in at_first["keypose_far_frames_by_label"].values()) == int(after_first.sum())
    at_last = confusions(position(last))
    assert at_last["keypose_far_frames_at_a_later_keyframe"] == int(before_last.sum()) / n
    assert all(c[1] > 0 and c[0] == c[2] == 0 for c in at_last["keypose_far_frames_by_label"].values())
    elsewhere = confusions(position(label) + torch.tensor([0.0, 0.0, 5.0]))  # 5 m up: no keyframe of any episode
    assert elsewhere["keypose_far_frames_at_an_earlier_keyframe"] == 0.0
    assert elsewhere["keypose_far_frames_at_a_later_keyframe"] == 0.0
    assert sum(c[2] for c in elsewhere["keypose_far_frames_by_label"].values()) == n  # every frame, elsewhere


def test_the_judge_gives_the_high_level_the_state_history_training_gives_it(dataset):
    policy, _, _ = diagnose.build_policy(dataset, preset_path("hep_cpu"), {"num_points": 128,
                                                                          "keypose_gripper_input": True})
    table = policy._keyframe_table()
    states = policy.dataset_state_history(torch.tensor([0, 5, 31]))  # episodes of 30 frames: the second from 30
    assert states.shape == (3, policy.config.n_state_history, 10)
    torch.testing.assert_close(states[1], policy._normalize(table.states[3:6], "observation.state"))
    assert not torch.equal(states[1, 0], states[1, -1])  # not vacuous: the arm moves over frames 3-5
    assert torch.equal(states[0], states[0, :1].expand_as(states[0]))  # an episode's first frame: its state repeated
    torch.testing.assert_close(states[2], policy._normalize(table.states[[30, 30, 31]], "observation.state"))


def test_the_judge_plans_with_the_weights_that_plan(dataset):
    """Held-out errors come from :attr:`HEPPolicy.planner` (the EMA), not from the trained weights beside it."""
    policy, ds, pre = diagnose.build_policy(dataset, preset_path("hep_cpu"), {"num_points": 128,
                                                                             "num_inference_steps": 2})
    policy.update()  # the EMA's first update copies the trained weights: from here on it is what plans
    assert policy.planner is policy.ema.module
    policy.eval()

    def judge() -> dict:
        torch.manual_seed(0)  # the same diffusion noise for every call
        return diagnose.heldout_errors(policy, ds, pre, batch_size=30)

    planned = judge()
    with torch.no_grad():  # the trained weights drift away from the EMA, as they do after a training step
        for p in policy.model.parameters():
            p.add_(torch.randn_like(p))
    assert judge() == planned
    with torch.no_grad():  # and the EMA moving does change the judgement (the check is not vacuous)
        for p in policy.ema.module.denoiser.parameters():
            p.add_(torch.randn_like(p))
    assert judge()["action_error_m/demonstrated_keypose"] != planned["action_error_m/demonstrated_keypose"]
