"""Why does (or doesn't) HEP's keypose head learn? Training diagnostics and label statistics, as JSON lines.

    python benchmarks/diagnose_keypose.py --root benchmarks/results/data/reach_target_10 --steps 600 \
        --out benchmarks/results/diagnose/reach_target.jsonl [--set unet_widths=[4,8,16] --set optimizer_lr=1e-3]

Trains the CPU preset (``lerobot_hep/configs/hep_cpu.json`` with ``--set`` overrides, JSON values) the way
``lerobot-train`` does (the preset's AdamW, warm-up + cosine schedule over ``--steps``, gradient clipping, bfloat16
autocast where the preset's ``use_amp`` is on: ``--set use_amp=false`` trains float32) and every
``--every`` steps appends a row with:

* ``lr``: the learning rate actually applied at that step (per parameter group);
* ``loss_high``, ``loss_low``, ``keypose_error_m`` (training batch);
* ``logit_margin``: max minus median keypose logit, batch mean; ``head_weight_norm``: the keypose head's weights;
* ``grad_norm/<module>``: gradient norms before clipping for the stacked voxels, the U-Net body, its head and the
  low level, and ``grad_norm/total``.

``--high-only`` backpropagates ``L_high`` alone, on the inputs a training step uses (``HEPPolicy.training_inputs``:
the preset's augmentation included); with ``--set keypose_yaw_symmetry=m`` the rows also carry
``keypose_yaw_error_deg``, the yaw head's mean error at the demonstrated keypose's voxel (training batch, degrees
modulo ``360 / m``).

Before training it prints (and writes as the first row) the label statistics of the dataset: how many keypose
labels fall outside the workspace box (clamped onto the grid border), and how often two frames of one episode with
near-identical clouds (occupancy IoU >= ``--iou``, on the high-level grid) carry next-keyframe labels further than
one voxel apart (the ambiguity of closed-loop labels at a gripper change or a pause) and how many of those pairs the
high level's optional gripper input tells apart (``of_them_told_apart_by_the_gripper_input``), and the fewest
and most keyframes the rule finds in one episode (a spread: demos of one task segmented differently, e.g. a
slow-down that falls just under ``keyframe_still_tolerance`` in some demos and just over it in others), with the pause
thresholds at which every episode gets the same count of distinct keyframes (``still_tolerances_with_one_count``, each
with that count; keyframes closer than one voxel to the next count as one, ``distinct_keyframes_per_episode_range``).
The ranges are those at the rule training uses (``still_tolerance_used`` and ``max_gap_used``: the configured ones, or
those ``keyframe_make_consistent`` picked).

``--checkpoint DIR`` judges a trained policy on held-out demos instead (``--root``, e.g. generated with other seeds):
one row with the keypose error (mean, median, 90th percentile, share of frames off by more than one voxel side, and the
shares of those that land on an earlier or a later keyframe of their episode instead) and the position error
of the executed actions (the first ``n_action_steps`` of each chunk, against the demonstrated ones) and their yaw
error (median over frames, degrees modulo the gripper's half turn; also by the label's place among the episode's
keyframes, ``"0"``: the first; and at each episode's first frame the last executed action's, the turn a rollout
makes from its still start, against that of holding the start's rotation), sampled from the predicted keypose and
from the demonstrated one (``--first-frames K``: on each episode's first K frames alone); with
``keypose_yaw_symmetry`` ``m`` also the planned keypose yaw's error against the next keyframe's (median, degrees
modulo ``360 / m``, the turn that gives the same grasp; ``keypose_yaw_error_deg``, and ``..._at_episode_start``);
``--set`` then overrides the sampler (``--set noise_scheduler_type='"DDPM"' --set num_inference_steps=100``) or
how the keypose is planned (``--set keypose_ensemble=16``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch
from lerobot.configs import FeatureType
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.feature_utils import dataset_to_policy_features
from tqdm import tqdm

from lerobot_hep.pointcloud import OBS_POINT_CLOUD
from lerobot_hep.policy.configuration_hep import HEPConfig
from lerobot_hep.policy.geometry import pose10_yaw, wrap_angle
from lerobot_hep.policy.keypose_yaw import nearest_equivalent_yaw
from lerobot_hep.policy.modeling_hep import HEPPolicy
from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors
from lerobot_hep.policy.voxelize import voxel_index
from lerobot_hep.presets import preset_path

# The gripper input tells two frames apart where it differs by more than this: a quarter of its normalized range.
GRIPPER_INPUT_DIFFERENCE = 0.5


def build_policy(root: Path, preset: Path, overrides: dict) -> tuple[HEPPolicy, LeRobotDataset, object]:
    dataset = LeRobotDataset("local/diagnose", root=root)
    features = dataset_to_policy_features(dataset.meta.features)
    policy_cfg = {k: v for k, v in json.loads(preset.read_text())["policy"].items() if k != "type"}
    policy_cfg.update(overrides)
    for k, v in policy_cfg.items():
        if isinstance(v, list):
            policy_cfg[k] = tuple(v)
    config = HEPConfig(
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
        **policy_cfg,
    )
    policy = HEPPolicy(config, dataset_stats=dataset.meta.stats, dataset_meta=dataset.meta).train()
    pre, _ = make_hep_pre_post_processors(config, dataset.meta.stats)
    return policy, dataset, pre


def label_statistics(policy: HEPPolicy, dataset: LeRobotDataset, iou_threshold: float) -> dict:
    """Clamped keypose labels and closed-loop label ambiguity between near-identical clouds of one episode."""
    c, table = policy.config, policy._keyframe_table()
    lo, hi = torch.tensor(c.workspace_min), torch.tensor(c.workspace_max)
    n = len(table.next_keyframe)
    keyposes = table.keypose(torch.arange(n))
    outside = ~((keyposes >= lo) & (keyposes < hi)).all(-1)
    per_axis = {ax: int(((keyposes[:, i] < lo[i]) | (keyposes[:, i] >= hi[i])).sum()) for i, ax in enumerate("xyz")}
    # occupancy of every frame on the high-level grid
    occupancy = []
    for i in range(n):
        xyz = torch.as_tensor(dataset.hf_dataset[i][OBS_POINT_CLOUD])[:, :3].float()
        idx = voxel_index(xyz[((xyz >= lo) & (xyz < hi)).all(-1)], lo, hi, c.grid_size)
        grid = torch.zeros(c.grid_size**3, dtype=torch.bool)
        grid[(idx[:, 0] * c.grid_size + idx[:, 1]) * c.grid_size + idx[:, 2]] = True
        occupancy.append(grid)
    occupancy = torch.stack(occupancy).float()
    # the high level's optional gripper input (keypose_gripper_input) of every frame, as it sees it
    gripper = policy.dataset_state_history(torch.arange(n))[:, -1, c.layout.gripper_index]
    pairs = ambiguous = told_apart = 0
    episodes = torch.unique(table.episode_start)
    for start in episodes.tolist():
        frames = torch.nonzero(table.episode_start == start).flatten()
        occ = occupancy[frames]
        inter = occ @ occ.T
        union = occ.sum(1, keepdim=True) + occ.sum(1) - inter
        iou = inter / union.clamp_min(1)
        near = torch.triu(iou >= iou_threshold, diagonal=1)
        dist = (keyposes[frames].unsqueeze(1) - keyposes[frames].unsqueeze(0)).norm(dim=-1)
        pairs += int(near.sum())
        ambiguous_here = near & (dist > c.keypose_resolution)
        ambiguous += int(ambiguous_here.sum())
        differ = (gripper[frames].unsqueeze(1) - gripper[frames].unsqueeze(0)).abs() > GRIPPER_INPUT_DIFFERENCE
        told_apart += int((ambiguous_here & differ).sum())
    counts = [len(k) for k in table.keyframes]
    return {
        "frames": n,
        "keyframes_per_episode": sum(counts) / len(counts),
        # a spread means the rule splits episodes of one task differently (a pause found in some, missed in others):
        # the same phase of the task then has different keypose labels from one demo to the next
        "keyframes_per_episode_range": [min(counts), max(counts)],
        # keyframes closer than one voxel to the next one merged (an arrival, then a wait at the final pose)
        "distinct_keyframes_per_episode_range": [min(table.distinct_counts), max(table.distinct_counts)],
        "still_tolerance_used": table.rule.still_tolerance,
        "max_gap_used": table.rule.max_gap,
        # JSON keys are strings: {"0.0025": 3, ...}
        "still_tolerances_with_one_count": table.still_tolerances_with_one_count,
        "labels_outside_box": int(outside.sum()),
        "labels_outside_box_per_axis": per_axis,
        "near_identical_pairs": pairs,
        "near_identical_pairs_with_labels_over_one_voxel_apart": ambiguous,
        # of those, the pairs whose keypose_gripper_input differs
        "of_them_told_apart_by_the_gripper_input": told_apart,
        "iou_threshold": iou_threshold,
    }


def keyframe_confusions(table, index: torch.Tensor, predicted: torch.Tensor, resolution: float) -> dict:
    """Where the far-off keyposes go: of all ``index`` frames, the shares whose ``predicted`` ``(F, 3)`` keypose is
    more than ``resolution`` from the label but within it of an earlier keyframe target of the episode (one already
    reached) or of a later one (skipping ahead); the rest of the far-off frames point elsewhere.
    ``keypose_far_frames_by_label``: the far-off frames counted by the label's place among its episode's targets
    (``"2"``: the third), each as ``[at an earlier target, at a later one, elsewhere]``."""
    earlier = later = 0
    by_label: dict[str, list[int]] = {}
    targets_of: dict[int, torch.Tensor] = {}
    for i, p in zip(index.tolist(), predicted, strict=True):
        label = table.next_keyframe[i]
        if (table.actions[label, :3] - p).norm() <= resolution:
            continue
        targets = episode_targets(table, i, targets_of)
        distance = (table.actions[targets, :3] - p).norm(dim=-1)
        nearest = targets[distance.argmin()]  # the nearest target decides, if it is within a voxel
        kind = 2 if distance.min() > resolution else int(nearest > label)
        earlier, later = earlier + (kind == 0), later + (kind == 1)
        by_label.setdefault(str(int((targets < label).sum())), [0, 0, 0])[kind] += 1
    return {"keypose_far_frames_at_an_earlier_keyframe": earlier / len(index),
            "keypose_far_frames_at_a_later_keyframe": later / len(index),
            "keypose_far_frames_by_label": dict(sorted(by_label.items(), key=lambda item: int(item[0])))}


@torch.no_grad()
def heldout_errors(policy: HEPPolicy, dataset: LeRobotDataset, pre, batch_size: int) -> dict:
    """Keypose and executed-action position errors (metres) of ``policy`` on every frame of ``dataset``: means, and
    for the keypose also the 90th percentile, the share of frames off by more than one voxel side and where those
    go (:func:`keyframe_confusions`). Judged on the weights that plan (:attr:`HEPPolicy.planner`: the EMA with
    ``use_ema``), the high level's keypose feeding the low level as in :meth:`HEPPolicy.predict_action_chunk`."""
    c, table, planner = policy.config, policy._keyframe_table(), policy.planner
    keypose_err, action_err, indices, predicted = [], {"predicted": [], "demonstrated": []}, [], []
    yaw_err = {"predicted": [], "demonstrated": []}
    held_yaw_err = []  # a low level that holds the current rotation: the reference for the yaw errors
    keypose_yaw_err = []  # with keypose_yaw_symmetry: the planned keypose yaw against the next keyframe's
    for batch in torch.utils.data.DataLoader(dataset, batch_size=batch_size):
        index, obs = batch["index"], pre({k: batch[k] for k in (OBS_POINT_CLOUD, OBS_STATE)})
        states = policy.dataset_state_history(index)
        demonstrated = table.closed_loop_actions(index, c.horizon)[:, : c.n_action_steps]
        target = demonstrated[..., :3]
        truth = table.keypose(index)
        indices.append(index)
        plan = planner.plan_keypose(obs[OBS_POINT_CLOUD], states)
        predicted.append(plan.keypose)
        if plan.yaw is not None:
            demonstrated_yaw = pose10_yaw(table.keypose_action(index))
            equivalent = nearest_equivalent_yaw(plan.yaw, demonstrated_yaw, c.keypose_yaw_symmetry)
            keypose_yaw_err.append(torch.rad2deg(equivalent - demonstrated_yaw).abs())
        held_yaw_err.append(yaw_difference(states[:, -1:].expand_as(demonstrated), demonstrated).abs())
        keypose_err.append((predicted[-1] - truth).norm(dim=-1))
        for name, keypose in (("predicted", predicted[-1]), ("demonstrated", truth)):
            actions, _ = planner.generate(obs[OBS_POINT_CLOUD], states, keypose=keypose)
            action_err[name].append((actions[:, : c.n_action_steps, :3] - target).norm(dim=-1))
            yaw_err[name].append(yaw_difference(actions[:, : c.n_action_steps], demonstrated).abs())
    keypose_err = torch.cat(keypose_err)
    row = {"frames": len(keypose_err), "keypose_error_m": float(keypose_err.mean()),
           "keypose_error_m_median": float(keypose_err.median()),
           "keypose_error_m_p90": float(keypose_err.quantile(0.9)),
           "keypose_frames_over_one_voxel": float((keypose_err > c.keypose_resolution).float().mean()),
           **keyframe_confusions(table, torch.cat(indices), torch.cat(predicted), c.keypose_resolution)}
    index = torch.cat(indices)
    places = label_places(table, index)
    starts = index == table.episode_start[index]  # where a rollout's yaw is chosen: from a still, unturned history
    for name, errs in action_err.items():
        e = torch.cat(errs)
        row[f"action_error_m/{name}_keypose"] = float(e.mean())
        row[f"last_action_error_m/{name}_keypose"] = float(e[:, -1].mean())
        yaws = torch.cat(yaw_err[name])  # (frames, executed steps)
        yaw = yaws.mean(-1)  # per frame, over its executed steps
        row[f"action_yaw_error_deg/{name}_keypose"] = float(yaw.median())
        row[f"action_yaw_error_deg_by_label/{name}_keypose"] = {
            str(p): float(yaw[places == p].median()) for p in places.unique().tolist()}
        row[f"last_action_yaw_error_deg_at_episode_start/{name}_keypose"] = float(yaws[starts, -1].median())
    row["last_action_yaw_error_deg_at_episode_start/holding_the_current_rotation"] = float(
        torch.cat(held_yaw_err)[starts, -1].median())
    if keypose_yaw_err:
        errors = torch.cat(keypose_yaw_err)
        row["keypose_yaw_error_deg"] = float(errors.median())
        row["keypose_yaw_error_deg_at_episode_start"] = float(errors[starts].median())
    return row


def yaw_difference(poses: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """``(..., D)`` pose10 poses -> ``(...)`` degrees by which their yaw (the end effector's x axis in the plane)
    differs from ``reference``'s, modulo the two-finger gripper's half turn: in ``[-90, 90)``."""
    return torch.rad2deg(wrap_angle(pose10_yaw(poses) - pose10_yaw(reference), math.pi))


def episode_targets(table, frame: int, cache: dict[int, torch.Tensor]) -> torch.Tensor:
    """The keyframe targets (frame indices, in order) of ``frame``'s episode, found once per episode (``cache``:
    episode start -> targets)."""
    start = int(table.episode_start[frame])
    if start not in cache:
        cache[start] = torch.unique(table.next_keyframe[start : int(table.episode_end[frame]) + 1])
    return cache[start]


def label_places(table, index: torch.Tensor) -> torch.Tensor:
    """``(F,)`` the place of each frame's label among its episode's keyframe targets (0: the first)."""
    cache: dict[int, torch.Tensor] = {}
    return torch.tensor([int((episode_targets(table, i, cache) < table.next_keyframe[i]).sum())
                         for i in index.tolist()], dtype=torch.long)


def module_groups(policy: HEPPolicy) -> dict[str, list[torch.nn.Parameter]]:
    m = policy.model
    head = list(m.high_unet.head.parameters())
    head_ids = {id(p) for p in head}
    return {
        "stacked_voxels": list(m.high_encoder.parameters()),
        "unet_body": [p for p in m.high_unet.parameters() if id(p) not in head_ids],
        "head": head,
        "low_level": [*m.low_encoder.parameters(), *m.low_grid_encoder.parameters(), *m.denoiser.parameters()],
    }


def grad_norm(params) -> float:
    grads = [p.grad.detach().flatten() for p in params if p.grad is not None]
    return float(torch.cat(grads).norm()) if grads else 0.0


def judge_checkpoint(args, overrides: dict) -> None:
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import NormalizerProcessorStep

    from lerobot_hep.policy.modeling_hep import make_noise_scheduler

    policy = HEPPolicy.from_pretrained(args.checkpoint)
    for k, v in overrides.items():
        setattr(policy.config, k, v)
    policy.planner.noise_scheduler = make_noise_scheduler(policy.config)  # a --set sampler: the weights that plan
    policy.eval()
    dataset = LeRobotDataset("local/heldout", root=args.root)
    policy.use_keyframes_from(args.root)
    if args.first_frames:  # each episode's first frames alone: where a rollout starts from a still history
        table = policy._keyframe_table()
        frames = torch.arange(len(table.next_keyframe))
        dataset = torch.utils.data.Subset(dataset, frames[frames - table.episode_start < args.first_frames].tolist())
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(args.checkpoint))
    # targets normalized with the checkpoint's (training) stats, as the preprocessor normalizes the observation
    normalizer = next(step for step in pre.steps if isinstance(step, NormalizerProcessorStep))
    policy._target_stats = {k: normalizer._tensor_stats[k] for k in (OBS_STATE, ACTION)}
    row = {"checkpoint": str(args.checkpoint), "root": str(args.root), "settings": overrides,
           "first_frames": args.first_frames,
           **heldout_errors(policy, dataset, pre, args.batch_size)}
    print(json.dumps(row))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(row) + "\n")


def training_loss(policy: HEPPolicy, batch: dict, high_only: bool) -> tuple[torch.Tensor, dict]:
    """The loss a training step backpropagates and its logged parts: the policy's, or the high level's alone (on the
    same augmented inputs)."""
    if not high_only:
        return policy.forward(batch)
    cloud, states, _, keypose, yaw = policy.training_inputs(batch)
    loss, errors, yaw_errors = policy.model.high_level_loss(cloud, keypose, states, yaw)
    parts = {"loss_high": loss.item(), "keypose_error_m": float(errors.mean())}
    if yaw_errors is not None:
        parts["keypose_yaw_error_deg"] = float(torch.rad2deg(yaw_errors).mean())
    return loss, parts


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, required=True, help="LeRobotDataset root (e.g. from lerobot_hep.envs.generate)")
    p.add_argument("--preset", type=Path, default=preset_path("hep_cpu"))
    p.add_argument("--set", action="append", default=[], metavar="FIELD=JSON", help="HEPConfig override")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--every", type=int, default=25)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iou", type=float, default=0.9,
                   help="occupancy IoU above which two clouds count as near-identical")
    p.add_argument("--no-labels", action="store_true", help="skip the label statistics")
    p.add_argument("--high-only", action="store_true", help="train the high level alone (L_high)")
    p.add_argument("--checkpoint", type=Path, default=None, help="judge this pretrained_model on --root instead")
    p.add_argument("--first-frames", type=int, default=None, metavar="K",
                   help="with --checkpoint: judge only the first K frames of each episode")
    p.add_argument("--out", type=Path, required=True, help="JSON-lines output (overwritten)")
    args = p.parse_args(argv)
    if args.first_frames is not None and (args.checkpoint is None or args.first_frames < 1):
        p.error(f"--first-frames takes a count >= 1 and applies with --checkpoint, got {args.first_frames}"
                + ("" if args.checkpoint else " without --checkpoint"))
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    torch.manual_seed(args.seed)
    if args.checkpoint is not None:
        return judge_checkpoint(args, overrides)
    policy, dataset, pre = build_policy(args.root, args.preset, overrides)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sink = args.out.open("w")

    def emit(row: dict) -> None:
        sink.write(json.dumps(row) + "\n")
        sink.flush()

    emit({"settings": overrides, "root": str(args.root), "steps": args.steps, "batch_size": args.batch_size})
    if not args.no_labels:
        stats = label_statistics(policy, dataset, args.iou)
        print(json.dumps(stats))
        emit({"labels": stats})

    config = policy.config
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    scheduler = config.get_scheduler_preset().build(optimizer, args.steps)
    groups = module_groups(policy)
    loader = torch.utils.data.DataLoader(dataset, batch_size=args.batch_size, shuffle=True, drop_last=True,
                                         num_workers=1, generator=torch.Generator().manual_seed(args.seed))
    # as lerobot-train with the preset's use_amp: autocast at torch's default dtype for the device (CPU: bfloat16)
    autocast = torch.autocast(torch.device(config.device).type, enabled=config.use_amp)
    progress, step, start = tqdm(total=args.steps, desc="training"), 0, time.time()
    while step < args.steps:
        for batch in loader:
            batch = pre(batch)
            with autocast:
                loss, parts = training_loss(policy, batch, args.high_only)
            optimizer.zero_grad()
            loss.backward()
            step += 1
            if step % args.every == 0 or step == 1:
                with torch.no_grad():
                    index = batch["index"]
                    logits = policy.planner.keypose_logits(batch[OBS_POINT_CLOUD],
                                                           policy.dataset_state_history(index)).flatten(1)
                margin = float((logits.max(1).values - logits.median(1).values).mean())
                row = {"step": step, "wall_s": round(time.time() - start, 1),
                       "lr": [g["lr"] for g in optimizer.param_groups], **parts, "logit_margin": margin,
                       "head_weight_norm": float(torch.cat([q.detach().flatten() for q in groups["head"]]).norm())}
                row.update({f"grad_norm/{k}": grad_norm(v) for k, v in groups.items()})
                row["grad_norm/total"] = grad_norm(policy.parameters())
                emit(row)
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.optimizer_grad_clip_norm)
            optimizer.step()
            scheduler.step()
            progress.update()
            progress.set_postfix(loss_high=f"{parts['loss_high']:.2f}", err=f"{parts['keypose_error_m']:.3f}")
            if step == args.steps:
                break
    progress.close()
    sink.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
