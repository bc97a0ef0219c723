"""Resumable benchmark grid: tasks x demo counts x methods x seeds, trained by lerobot-train, judged by lerobot-eval.

    python benchmarks/run_grid.py --tasks reach_target,pick_lift --demos 10,50 \
        --methods hep,hep_open_loop,hep_no_equi,hep_no_ft,hep_no_stacked_voxel,hep_no_equi_no_ft,diffusion \
        --steps 1000 --eval-episodes 50 --seed 0 --out benchmarks/results
    python benchmarks/run_grid.py --report-only --out benchmarks/results

Meta-World tasks (``reach-v3``, ``push-v3``, ...; ``lerobot_hep.metaworld``) run the same way: their demos come
from Meta-World's scripted policies (``generate --suite metaworld``), HEP uses
``lerobot_hep/configs/hep_metaworld_cpu.json``, the diffusion baseline sees ``observation.images.corner2``, and
``lerobot-eval --env.type=hep_metaworld`` judges by Meta-World's success flag with ``MW_EPISODE_LENGTH``-step
episodes. Each suite gets its own table and plot.

Generalization rows: ``--object-yaw-range 0,45`` (a quarter turn already holds every distinct pose of the suite's
cubes) and/or ``--spawn-region X0,Y0,X1,Y1`` restrict where the demos' objects are placed; evaluation always uses the
task's full range. Such rows carry ``train_range`` (``"full"`` otherwise) and get their own columns; the one-shot
case is ``--demos 1``.

Each finished row is appended to ``<out>/grid.jsonl`` with the commit of the code that ran it (``rev``, ``+dirty``
for uncommitted changes to the package or presets; ``--rev REV`` trains and evaluates that commit's code, checked out
under ``<out>/worktrees/`` and imported through ``PYTHONPATH``, with its own presets, so a grid begun on one commit
can be finished on it while the checkout moves on); rows already there are skipped, so an interrupted grid is
resumed by rerunning the same command (the interrupted row is redone from scratch). Demo datasets are cached under
``<out>/data/<task>_<demos>`` (demo seeds from 0, the suite's video camera stored for the diffusion baseline);
evaluation uses seeds from ``EVAL_SEED0 + 1000 * seed``, disjoint from the demo seeds. Every method gets the same
``--steps`` and batch size. ``wall_s`` is training + evaluation time, split into ``train_wall_s`` and ``eval_wall_s``
(demo generation is cached and excluded); ``machine`` names the CPU they were measured on (:func:`machine`).

A row is ``(task, method, demos, seed, train_steps, train_range)``: each budget gets its own table. The last
checkpoint of a ``learning_curve.py`` run of a grid method (``step == train_steps`` in ``<out>/curves.jsonl``) is a
grid row too, and such a curve for a baseline also gives the equal-training-time view (its last checkpoint trained no
longer than HEP). Afterwards ``<out>/grid.md`` (Wilson 95 % intervals, training minutes, DP3's published Meta-World
numbers beside ours) and the plots are written; for the repository's ``benchmarks/results`` also the README's grid
summary, between its ``SUMMARY_BEGIN`` / ``SUMMARY_END`` markers (``tests/test_run_grid.py`` checks that it matches the
committed rows).
"""

from __future__ import annotations

import argparse
import fcntl
import functools
import json
import os
import shutil
import subprocess
import time
from collections import Counter
from pathlib import Path

from lerobot_hep.commands import eval_command, generate_command, run_stage, train_command
from lerobot_hep.envs.suites import SUITES, suite_of

REPO = Path(__file__).resolve().parents[1]
# Meta-World's own limit is 500 steps (80 Hz); the scripted demos of the grid's tasks take 50-95 steps, so 150 steps
# leave room for a slower policy while a failed episode costs 150 rather than 500 CPU-rendered steps.
MW_EPISODE_LENGTH = 150
EVAL_ARGS = {"metaworld": [f"--env.episode_length={MW_EPISODE_LENGTH}"]}  # extra lerobot-eval flags per suite
IMAGE_METHODS = {"diffusion"}  # the methods that read camera images (the others read the point cloud)
EVAL_SEED0 = 100_000  # demos use seeds 0.. (plus retries of failed ones); far below this
BATCH_SIZE = 16  # hep_cpu.json's batch size, used for every method
# lerobot-eval's parallel envs. A batch runs until its slowest episode ends and keeps rendering the finished ones,
# which costs more than batching the denoiser saves: 20 reach_target episodes took 124 s at 2 and 217 s at 10 (2 cores).
# The episode seeds are the same at any batch size (lerobot-eval seeds episode i with --seed + i).
EVAL_BATCH_SIZE = 2

# HEP variants: overrides on top of lerobot_hep/configs/hep_cpu.json; the ablations in the paper's order (best first).
HEP_METHODS = {
    "hep": [],
    "hep_open_loop": ["--policy.control_mode=open_loop"],
    "hep_closed_loop": ["--policy.control_mode=closed_loop"],
    "hep_no_stacked_voxel": ["--policy.use_stacked_voxels=false"],
    "hep_no_ft": ["--policy.use_frame_transfer=false"],
    "hep_no_equi": ["--policy.use_equivariance=false"],
    "hep_no_equi_no_ft": ["--policy.use_equivariance=false", "--policy.use_frame_transfer=false"],
    # Without the preset's yaw augmentation, which shows every policy every yaw: with demos from a restricted yaw
    # range (generalization rows) the pair tells what the equivariance itself contributes.
    "hep_no_aug": ["--policy.augment_yaw_deg=0"],
    "hep_no_equi_no_aug": ["--policy.use_equivariance=false", "--policy.augment_yaw_deg=0"],
    # Beyond the paper: the high level also learns the keypose yaw, modulo the task's symmetry (method_args adds
    # ``--policy.keypose_yaw_symmetry`` from the UR5e task), at the loss weight measured on slide_block.
    "hep_keypose_yaw": ["--policy.keypose_yaw_loss_weight=0.2"],
}
# The grid trains HEP in float32 on every machine. The CPU presets turn bfloat16 autocast on where the CPU has
# bfloat16 arithmetic (and only there), so a row's precision would depend on the machine it ran on, and at equal
# steps bfloat16 learned a little less (README, "Why the presets use bfloat16"; the five grid rows trained under it
# each scored below the float32 rows of their task and method). Rows trained under autocast are not grid rows.
HEP_PRECISION = ["--policy.use_amp=false"]
# LeRobot's diffusion policy (observation.state + observation.images.front), smaller than its default for CPU:
# UNet (64,128,256) instead of (512,1024,2048), ResNet18 from scratch with GroupNorm (no download) on the front
# camera resized to 84x112 (no crop), horizon 16 / 8 action steps / 2 obs steps (the Diffusion Policy paper's
# setting), HEP's CPU-preset optimizer schedule (lr 5e-4, 50 warm-up steps) and DDIM with 10 steps.
DIFFUSION = ["--policy.type=diffusion", "--policy.down_dims=[64,128,256]", "--policy.pretrained_backbone_weights=null",
             "--policy.crop_shape=null", "--policy.resize_shape=[84,112]", "--policy.use_group_norm=true",
             "--policy.optimizer_lr=5e-4", "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10",
             "--policy.horizon=16",
             "--policy.n_action_steps=8", "--policy.n_obs_steps=2", "--policy.drop_n_last_frames=7",
             "--policy.scheduler_warmup_steps=50", "--policy.device=cpu", "--policy.push_to_hub=false",
             f"--batch_size={BATCH_SIZE}", "--num_workers=1"]
# The DP3-style point-cloud baseline (lerobot_hep.baselines.dp3, docs/dp3.md) at its defaults, cropped to the same
# workspace box as HEP's preset of the suite, with the CPU preset's schedule: lr 5e-4, 50 warm-up steps.
DP3 = ["--policy.type=dp3", "--policy.optimizer_lr=5e-4", "--policy.scheduler_warmup_steps=50", "--policy.device=cpu",
       "--policy.push_to_hub=false", f"--batch_size={BATCH_SIZE}", "--num_workers=1"]
METHODS = [*HEP_METHODS, "dp3", "diffusion"]


def eval_args(suite_name: str, method: str) -> list[str]:
    """Extra lerobot-eval flags of a row: its suite's, and no pixel cameras where the policy reads none (each is
    one more render per step: a quarter of a Meta-World step's time; the episodes are the same either way)."""
    return [*EVAL_ARGS.get(suite_name, []), *([] if method in IMAGE_METHODS else ["--env.pixel_cameras="])]


def keypose_yaw_symmetry(task: str) -> int:
    """The symmetry ``m`` of a UR5e task's keyframe yaws (``Task.keypose_yaw_symmetry``); 0 for a task whose
    keyframes keep the start yaw and for Meta-World's, whose HEP preset has no rotation to learn."""
    from lerobot_hep.sim.tasks import TASKS  # imports MuJoCo: only for the rows that need it

    return TASKS[task].keypose_yaw_symmetry if task in TASKS else 0


# The keyframe-yaw symmetries whose yaw the CPU preset's high level learns: a direction across the scene
# (slide_block's push, open_drawer's pull; m = 2). The sides of a 4.5 cm cube or button (m = 4) stay at chance in
# training on the preset's C4 networks; on C8 the yaw was learned and stack_blocks scored as plain HEP did
# (benchmarks/results/diagnose/README.md, "The cubes' yaw"), so there hep_keypose_yaw leaves its yaw head off, as
# the README advises, and trains as hep.
YAW_HEAD_SYMMETRIES = (2,)


def method_applies(method: str, task: str) -> bool:
    """Whether a grid method has a row of its own on ``task`` (hep_keypose_yaw only where the keyframe yaw is one
    the CPU preset learns, ``YAW_HEAD_SYMMETRIES``)."""
    return method != "hep_keypose_yaw" or keypose_yaw_symmetry(task) in YAW_HEAD_SYMMETRIES


def method_args(method: str, preset: Path, task: str) -> list[str]:
    """lerobot-train flags of a grid method on ``task`` (HEP variants read the suite's CPU preset ``preset``)."""
    if method == "diffusion":
        return DIFFUSION
    if method == "dp3":
        box = json.loads(preset.read_text())["policy"]
        return [*DP3, *(f"--policy.{k}=[{','.join(map(str, box[k]))}]" for k in ("workspace_min", "workspace_max")
                        if k in box)]
    if not method_applies(method, task):
        raise ValueError(f"{method}: not run on {task!r}, whose keyframe yaw symmetry {keypose_yaw_symmetry(task)} is "
                         f"not one the CPU preset learns ({', '.join(map(str, YAW_HEAD_SYMMETRIES))}): there it "
                         f"trains as {STAND_IN}")
    per_task = [f"--policy.keypose_yaw_symmetry={keypose_yaw_symmetry(task)}"] if method == "hep_keypose_yaw" else []
    return [f"--config_path={preset}", *HEP_PRECISION, *HEP_METHODS[method], *per_task]


def train_range(yaw_range: str | None, region: str | None) -> str:
    """Row label of the demos' placement range: ``"full"``, ``"yaw0:90"``, ``"xy0.38:-0.12:0.5:0.12"`` or both."""
    parts = [f"yaw{yaw_range.replace(',', ':')}" if yaw_range else "",
             f"xy{region.replace(',', ':')}" if region else ""]
    return "+".join(p for p in parts if p) or "full"


def demos_dataset(out: Path, task: str, demos: int, yaw_range: str | None = None, region: str | None = None) -> Path:
    """Generate (once) ``demos`` expert episodes of ``task``; a ``.done`` marker makes the cache crash-safe.

    A second runner asking for the same demos while the first generates them waits for it (an advisory lock, which
    the kernel releases if the first dies) and then reads its dataset, instead of failing on the generator's lock.
    """
    setting = train_range(yaw_range, region)
    name = f"{task}_{demos}" + ("" if setting == "full" else f"_{setting}")
    data, marker = out / "data" / name, out / "data" / f"{name}.done"
    data.parent.mkdir(parents=True, exist_ok=True)
    with open(out / "data" / f"{name}.wait", "a") as wait:
        fcntl.flock(wait, fcntl.LOCK_EX)
        if not marker.exists():
            shutil.rmtree(data, ignore_errors=True)
            restrict = ([f"--object-yaw-range={yaw_range}"] if yaw_range else []) + \
                ([f"--spawn-region={region}"] if region else [])
            run_stage(generate_command(task, demos, data, suite=suite_of(task).name, extra=restrict),
                      out / "data" / f"{name}.log")
            marker.touch()
    return data


def checkout(out: Path, rev: str | None) -> tuple[Path, str | None]:
    """The source tree to run and its rows' ``rev``: this checkout and ``None`` (read with ``code_rev()`` as each row
    starts, since the checkout may move), or a worktree of ``rev`` under ``<out>/worktrees/`` and its short hash."""
    if rev is None:
        return REPO, None
    sha = git("rev-parse", "--short", rev)
    tree = out / "worktrees" / sha
    tree.parent.mkdir(parents=True, exist_ok=True)
    with open(tree.parent / f"{sha}.wait", "a") as wait:  # a runner beside this one may be checking it out
        fcntl.flock(wait, fcntl.LOCK_EX)
        if not (tree / "lerobot_hep").is_dir():
            git("worktree", "add", "--force", "--detach", str(tree), sha)
    return tree, sha


def tree_env(tree: Path) -> dict[str, str]:
    """This process's environment with ``tree`` first on ``PYTHONPATH``, so the stages import that tree's package."""
    path = os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path}


def run_row(out: Path, task: str, demos: int, method: str, seed: int, steps: int, episodes: int,
            yaw_range: str | None = None, region: str | None = None, tree: Path = REPO,
            rev: str | None = None) -> dict:
    """Train and evaluate one grid row on the code of ``tree`` (``rev``: its commit; ``None`` for this checkout)."""
    data = demos_dataset(out, task, demos, yaw_range, region)
    setting = train_range(yaw_range, region)
    row_dir = out / "runs" / (f"{task}_{demos}_{method}_s{seed}" + ("" if setting == "full" else f"_{setting}"))
    shutil.rmtree(row_dir, ignore_errors=True)  # leftovers of an interrupted attempt
    row_dir.mkdir(parents=True)
    start, rev = time.time(), rev or code_rev()  # the code as the row starts (the checkout may move while it runs)
    suite, env = suite_of(task), tree_env(tree)
    # that tree's preset (configs/ links to it)
    base = method_args(method, tree / "configs" / f"{suite.preset}.json", task)
    checkpoint = row_dir / "train" / "checkpoints" / "last" / "pretrained_model"
    run_stage(train_command(base, data, f"local/{task}_{demos}", row_dir / "train", f"{method}_{task}_{demos}",
                            steps=steps, save_freq=steps, log_freq=max(1, min(50, steps // 10)), seed=seed),
              row_dir / "train.log", env=env)
    train_wall = time.time() - start
    run_stage(eval_command(checkpoint, suite.env_type, task, episodes, EVAL_BATCH_SIZE, EVAL_SEED0 + 1000 * seed,
                           row_dir / "eval", eval_args(suite.name, method)), row_dir / "eval.log", env=env)
    overall = json.loads((row_dir / "eval" / "eval_info.json").read_text())["overall"]
    use_amp = trained_with_autocast(checkpoint)
    from lerobot_hep.viz.plots import wilson_interval

    n = int(overall["n_episodes"])
    success = float(overall["pc_success"]) / 100
    lo, hi = wilson_interval(success * n, n)
    return {"task": task, "method": method, "demos": demos, "success": success, "seed": seed, "episodes": n,
            "train_steps": steps, "wall_s": round(time.time() - start, 1), "train_wall_s": round(train_wall, 1),
            "eval_wall_s": round(time.time() - start - train_wall, 1), "ci_low": lo, "ci_high": hi,
            "train_range": setting, "rev": rev, "machine": machine(), "use_amp": use_amp}


def trained_with_autocast(checkpoint: Path) -> bool:
    """Whether the policy saved at ``checkpoint`` trained under bfloat16 autocast (its config's ``use_amp``, as
    training ran it: HEPConfig turns it off on a CPU without bfloat16 arithmetic): the ``use_amp`` rows record."""
    return bool(json.loads((checkpoint / "config.json").read_text()).get("use_amp", False))


def _curve_end(r: dict) -> bool:
    """A learning-curve row that can be a grid row: a grid method evaluated at the end of its schedule."""
    return r["method"] in METHODS and r.get("train_steps") == r["step"]


def _grid_row(r: dict) -> bool:
    """A row trained in float32 (``use_amp`` false or absent: before the CPU presets' autocast, or on a CPU without
    bfloat16 arithmetic), as the grid trains (``HEP_PRECISION``)."""
    return not r.get("use_amp", False)


def load_rows(path: Path) -> list[dict]:
    return [json.loads(s) for s in path.read_text().splitlines() if s.strip()] if path.exists() else []


def row_key(r: dict) -> tuple:
    """What makes a grid row: task, method, demo count, training seed, budget and the demos' placement range."""
    return (r["task"], r["method"], int(r["demos"]), int(r["seed"]), int(r["train_steps"]),
            r.get("train_range", "full"))


def curve_grid_rows(path: Path) -> list[dict]:
    """The learning-curve rows (``learning_curve.py``'s ``curves.jsonl``) that are grid rows: a grid method's
    evaluation at the end of its schedule (``step == train_steps``), on the grid's demos, evaluation seeds and
    episode count, so a curve's last checkpoint needs no second training run. Per ``row_key`` the row of the newest
    commit wins (a curve rerun on newer code replaces the older one, and a baseline curve of older code, e.g.
    ``learning_curve.py --rev``, run after it does not); between rows of one commit, or of commits git does not know
    here, the later row in the file."""
    rows: dict[tuple, dict] = {}
    for r in load_rows(path):
        if _curve_end(r) and _grid_row(r):
            r = {**r, "wall_s": round(r["train_wall_s"] + r["eval_wall_s"], 1), "train_range": "full"}
            key = row_key(r)
            if key not in rows or commit_time(r.get("rev")) >= commit_time(rows[key].get("rev")):
                rows[key] = r
    return list(rows.values())


def git(*args: str, check: bool = True) -> str:
    """``git -C <this repository> *args``: its stripped output; with ``check=False`` "" where git fails."""
    done = subprocess.run(["git", "-C", str(REPO), *args], check=check, capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else ""


def code_rev() -> str:
    """The short commit of the code this script runs (its checkout), with ``+dirty`` where that checkout's package or
    presets differ from the commit: the ``rev`` of the rows it writes."""
    return git("rev-parse", "--short", "HEAD") + (
        "+dirty" if git("status", "--porcelain", "lerobot_hep", "configs") else "")


@functools.cache
def machine() -> str:
    """The machine a row ran on, as rows record it (``machine``): CPU model, cores, torch's CPU kernel level and
    whether it has bfloat16 arithmetic, which the presets train with (e.g. ``"AMD EPYC, 2 cores, AVX2"``). Training
    minutes compare only between rows of one machine."""
    import platform

    import torch

    from lerobot_hep.policy.configuration_hep import cpu_has_native_bfloat16

    cpuinfo = Path("/proc/cpuinfo")
    names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
             if line.startswith("model name")] if cpuinfo.exists() else []
    parts = [names[0] if names else platform.processor() or platform.machine(), f"{os.cpu_count()} cores",
             torch.backends.cpu.get_cpu_capability()]
    return ", ".join(parts + (["bfloat16"] if cpu_has_native_bfloat16() else []))


@functools.cache
def commit_time(rev: str | None) -> int:
    """Committer time (Unix seconds) of a row's ``rev`` (``+dirty`` ignored) in this repository; 0 if git has none."""
    return int(git("show", "-s", "--format=%ct", rev.split("+")[0], "--", check=False) or 0) if rev else 0


def all_rows(out: Path) -> list[dict]:
    """``grid.jsonl``'s rows, then the curve rows of ``curves.jsonl`` that no grid row already covers."""
    rows = [r for r in load_rows(out / "grid.jsonl") if _grid_row(r)]
    have = {row_key(r) for r in rows}
    return rows + [r for r in curve_grid_rows(out / "curves.jsonl") if row_key(r) not in have]


def not_counted_rows(out: Path) -> list[dict]:
    """The rows :func:`all_rows` leaves out for their precision: ``grid.jsonl``'s and the grid methods' curve ends
    (``_curve_end``) trained under bfloat16 autocast, which the report lists as not counted."""
    candidates = (*load_rows(out / "grid.jsonl"), *(r for r in load_rows(out / "curves.jsonl") if _curve_end(r)))
    return [r for r in candidates if not _grid_row(r)]


def _columns(rows: list[dict]) -> tuple[list[str], list[int], list[tuple[str, int]]]:
    """Tasks (in first-seen order), demo counts and the (task, demos) columns that have rows."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    demos = sorted({int(r["demos"]) for r in rows})
    present = {(r["task"], int(r["demos"])) for r in rows}
    return tasks, demos, [(t, d) for t in tasks for d in demos if (t, d) in present]  # no all-empty columns


def _methods(rows: list[dict]) -> list[str]:
    return [m for m in METHODS if any(r["method"] == m for r in rows)]


STAND_IN = "hep"  # the method a grid method trains as where it does not apply (method_applies)


def _cell(agg: dict, task: str, method: str, demos: int) -> tuple[dict | None, bool]:
    """``method``'s aggregate on ``(task, demos)`` and whether it is ``STAND_IN``'s: where the method does not apply
    (``method_applies``) its training is hep's, so hep's rows stand in, also over rows of its own run before the rule
    (the table names those), and the method still gets a mean over the suite."""
    if not method_applies(method, task):
        stand_in = agg.get((task, STAND_IN, demos))
        return stand_in, stand_in is not None
    return agg.get((task, method, demos)), False


# Published success rates at 10 demos, beside the suite's own rows under their own protocol: DP3 (Ze et al., RSS
# 2024), Table XVIII, Meta-World: 3 seeds, the mean of the top-5 of evaluations every 200 epochs, 200-step episodes.
PUBLISHED = {"metaworld": {
    "DP3 (published)": {"reach-v3": 0.24, "button-press-topdown-v3": 1.00, "push-v3": 0.51, "drawer-open-v3": 1.00,
                        "door-open-v3": 0.99},
    "Diffusion Policy (published)": {"reach-v3": 0.18, "button-press-topdown-v3": 0.98, "push-v3": 0.30,
                                     "drawer-open-v3": 0.93, "door-open-v3": 0.98},
}}
PUBLISHED_DEMOS = 10
PUBLISHED_PROTOCOL = {"metaworld": "DP3's paper (Table XVIII): 3 seeds, the mean of the top-5 of evaluations every "
                                   "200 epochs, 200-step episodes; the rows above: the last checkpoint of one run per "
                                   "seed, 50 episodes of 150 steps"}


def _success_table(rows: list[dict]) -> list[str]:
    """Markdown table: success [Wilson 95 % CI] per method x (task, demos), plus the mean over the suite's tasks per
    demo count (only where the method has every task of the suite, counting ``STAND_IN``'s rows where it does not
    apply, ``_cell``: so the means stay comparable), then the suite's published rows (``PUBLISHED``) at their demo
    count."""
    from lerobot_hep.viz.plots import aggregate_success

    agg = aggregate_success(rows)
    _, demos, cols = _columns(rows)
    suite = suite_of(rows[0]["task"])
    tasks = suite.tasks
    if suite.name in PUBLISHED and PUBLISHED_DEMOS in demos:  # every task the published rows have
        cols += [(t, PUBLISHED_DEMOS) for t in tasks if (t, PUBLISHED_DEMOS) not in cols]
    lines = ["| method | " + " | ".join(f"{t} @{d}" for t, d in cols) + " | " +
             " | ".join(f"mean @{d}" for d in demos) + " |", "|---" * (1 + len(cols) + len(demos)) + "|"]
    stood_in, not_counted = False, []
    for m in _methods(rows):
        cells = []
        for t, d in cols:
            a, stand_in = _cell(agg, t, m, d)
            stood_in |= stand_in
            if stand_in and (own := agg.get((t, m, d))):
                n = own["n_rows"]
                not_counted.append(f"{m} on {t} @{d}: {own['success']:.2f}, {n} seed{'s' * (n > 1)}")
            cells.append((f"{a['success']:.2f} [{a['ci_low']:.2f}, {a['ci_high']:.2f}]" if a else "–")
                         + (f" ({STAND_IN}'s)" if stand_in else ""))
        for d in demos:
            vals = [a["success"] for t in tasks if (a := _cell(agg, t, m, d)[0])]
            # three decimals: a mean of six two-decimal rates, read against targets such as 0.85
            cells.append(f"{sum(vals) / len(vals):.3f}" if len(vals) == len(tasks) else "–")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    for name, success in PUBLISHED.get(suite.name, {}).items():
        cells = [f"{success[t]:.2f}" if d == PUBLISHED_DEMOS and t in success else "–" for t, d in cols]
        cells += [f"{sum(success[t] for t in tasks) / len(tasks):.3f}" if d == PUBLISHED_DEMOS else "–" for d in demos]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if stood_in:
        lines += ["", f"({STAND_IN}'s): the method does not apply to that task and trains there exactly as {STAND_IN}, "
                  f"whose rows stand in: hep_keypose_yaw turns its yaw head on where the keyframe yaw is a direction "
                  f"across the scene (symmetry {', '.join(map(str, YAW_HEAD_SYMMETRIES))}); a cube's or button's "
                  f"sides (4) stay at chance in training at the CPU preset, and reach_target's keyframes keep the "
                  f"start yaw." + (f" Not counted, run before this rule: {'; '.join(not_counted)}." if not_counted
                                   else "")]
    return lines


def _machines(rows: list[dict]) -> str:
    """The machines ``rows`` ran on, with their row counts, most rows first (rows from before ``machine`` was
    recorded: "not recorded")."""
    counts = Counter(r.get("machine", "not recorded") for r in rows)
    return "; ".join(f"{name} ({n} row{'s' * (n > 1)})" for name, n in counts.most_common())


def _minutes_table(rows: list[dict]) -> list[str]:
    """Markdown table: training minutes per row (mean over seeds) per method x (task, demos); rows of old runs that
    did not split training from evaluation show their train+eval time in brackets."""
    _, _, cols = _columns(rows)
    lines = ["| train min | " + " | ".join(f"{t} @{d}" for t, d in cols) + " |", "|---" * (1 + len(cols)) + "|"]
    for m in _methods(rows):
        cells = []
        for t, d in cols:
            rs = [r for r in rows if (r["method"], r["task"], int(r["demos"])) == (m, t, d)]
            split = [r["train_wall_s"] for r in rs if r.get("train_wall_s") is not None]
            cells.append(f"{sum(split) / len(split) / 60:.0f}" if split else
                         f"({sum(r['wall_s'] for r in rs) / len(rs) / 60:.0f})" if rs else "–")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return lines


def _equal_time_table(rows: list[dict], curves: list[dict]) -> list[str]:
    """Markdown table: beside HEP's end-of-schedule row, each baseline's success at its last curve checkpoint trained
    no longer than HEP was (same task, demos and seed; ``curves.jsonl``'s training time). Empty without such curves."""
    hep = {(r["task"], int(r["demos"]), int(r["seed"])): r for r in rows
           if r["method"] == "hep" and r.get("train_wall_s") is not None}
    baselines = [m for m in ("dp3", "diffusion") if any(c["method"] == m and
                                                         (c["task"], int(c["demos"]), int(c["seed"])) in hep
                                                         for c in curves)]
    if not baselines:
        return []
    lines = ["| task @demos, seed | hep | " + " | ".join(f"{m}, trained no longer" for m in baselines) + " |",
             "|---" * (2 + len(baselines)) + "|"]
    for (task, demos, seed), h in sorted(hep.items()):
        cells = []
        for m in baselines:
            pts = [c for c in curves
                   if (c["method"], c["task"], int(c["demos"]), int(c["seed"])) == (m, task, demos, seed)
                   and c.get("train_wall_s") is not None and c["train_wall_s"] <= h["train_wall_s"]]
            c = max(pts, key=lambda c: c["train_wall_s"], default=None)
            cells.append(f"{c['success']:.2f} (step {c['step']:,}, {c['train_wall_s'] / 60:.0f} min)" if c else "–")
        if any(c != "–" for c in cells):
            lines.append(f"| {task} @{demos}, s{seed} | {h['success']:.2f} ({h['train_steps']:,} steps, "
                         f"{h['train_wall_s'] / 60:.0f} min) | " + " | ".join(cells) + " |")
    return lines if len(lines) > 2 else []


def _tables(rows: list[dict]) -> list[tuple[str, int, list[dict]]]:
    """``(suite, train_steps, rows)`` of the full-range rows, one per suite (in the order the rows first name them)
    and budget (largest first)."""
    full = [r for r in rows if r.get("train_range", "full") == "full"]
    return [(suite, steps, [r for r in full if suite_of(r["task"]).name == suite and r["train_steps"] == steps])
            for suite in dict.fromkeys(suite_of(r["task"]).name for r in full)
            for steps in sorted({r["train_steps"] for r in full if suite_of(r["task"]).name == suite}, reverse=True)]


def summary(rows: list[dict]) -> list[str]:
    """The README's results paragraph: one bullet per suite, budget and demo count, each method's success per task
    (``STAND_IN``'s where it does not apply, ``_cell``) and its mean where it has every task of the suite (else how
    many it has), then one bullet per restricted placement range."""
    from lerobot_hep.viz.plots import aggregate_success

    lines = []
    for suite, steps, rs in _tables(rows):
        agg = aggregate_success(rs)
        _, demos, _ = _columns(rs)
        tasks = SUITES[suite].tasks
        for d in demos:
            parts = []
            for m in _methods(rs):
                cells = [(t, *_cell(agg, t, m, d)) for t in dict.fromkeys(r["task"] for r in rs)]
                vals = [(t, a, stand_in) for t, a, stand_in in cells if a]
                if all(stand_in for _, _, stand_in in vals):  # no row of its own (or none at all)
                    continue
                seeds = [a["n_rows"] for _, a, stand_in in vals if not stand_in]
                mean = (f" (mean {sum(a['success'] for _, a, _ in vals) / len(vals):.3f})" if len(vals) == len(tasks)
                        else f" ({len(vals)} of {len(tasks)} tasks)")
                parts.append(f"{m} " + ", ".join(f"{t} {a['success']:.2f}" + (f" ({STAND_IN}'s)" if stand_in else "")
                                                 for t, a, stand_in in vals) + mean
                             + (f", {max(seeds)} seeds" if max(seeds) > 1 else ""))
            lines.append(f"- {SUITES[suite].title}, {d} demo{'s' * (d != 1)}, {steps:,} steps: " + "; ".join(parts)
                         + ".")
    restricted = [r for r in rows if r.get("train_range", "full") != "full"]
    for setting in dict.fromkeys((r["train_range"], int(r["demos"]), r["train_steps"]) for r in restricted):
        rs = [r for r in restricted if (r["train_range"], int(r["demos"]), r["train_steps"]) == setting]
        agg = aggregate_success(rs)
        lines.append(f"- Demos from {setting[0]}, evaluation on the full range, {setting[1]} demos, {setting[2]:,} "
                     "steps: " + "; ".join(f"{m} {t} {a['success']:.2f}" for (t, m, _), a in sorted(agg.items()))
                     + ".")
    return lines


SUMMARY_BEGIN = "<!-- grid summary: written from the rows by `python benchmarks/run_grid.py --report-only` -->"
SUMMARY_END = "<!-- end of grid summary -->"


def write_summary(readme: Path, rows: list[dict]) -> bool:
    """Replace the block between ``SUMMARY_BEGIN`` and ``SUMMARY_END`` in ``readme``; False if it has no block."""
    text = readme.read_text()
    if SUMMARY_BEGIN not in text or SUMMARY_END not in text:
        return False
    head, rest = text.split(SUMMARY_BEGIN, 1)
    readme.write_text(head + "\n".join([SUMMARY_BEGIN, *summary(rows), SUMMARY_END]) + rest.split(SUMMARY_END, 1)[1])
    return True


def report(out: Path, rows: list[dict], curves: list[dict] = (), not_counted: list[dict] = ()) -> None:
    """``grid.md``: per suite and training budget a success table, the training minutes and (where baselines have
    learning curves) the equal-training-time view, then the generalization rows; one success-vs-demos plot and one of
    success per method per suite, of its largest budget (``success_vs_demos.png``, ``success_by_method.png`` for the
    UR5e suite, ``..._<suite>.png`` otherwise). ``curves``: every ``curves.jsonl`` row, for the equal-time view;
    ``not_counted``: :func:`not_counted_rows`, listed at the end."""
    from lerobot_hep.viz.plots import aggregate_success, plot_success_by_method, plot_success_vs_demos

    if not rows:
        print("no rows yet: nothing to report")
        return
    restricted = [r for r in rows if r.get("train_range", "full") != "full"]
    lines = ["# Benchmark grid", "", "Success rate [Wilson 95 % CI] of `lerobot-eval` episodes on seeds disjoint from "
             "the demos, pooled over training seeds; one table per suite and training budget (steps at batch 16, "
             "every method alike). Rows: `grid.jsonl`, and the last checkpoint of each learning curve of a grid "
             "method (`curves.jsonl`). All on 2 CPU cores; training minutes depend on the machine (each table lists "
             "its rows' machines; machines of one kind differ up to 3x in speed) and on what else ran beside (see "
             "each row's `train_wall_s`)."]
    plots, plotted = [], set()
    for suite, steps, suite_rows in _tables(rows):
        lines += ["", f"## {SUITES[suite].title} (`{SUITES[suite].env_type}`), {steps:,} training steps", "",
                  f"Seeds: {sorted({r['seed'] for r in suite_rows})}; episodes per row: "
                  f"{sorted({r['episodes'] for r in suite_rows})}; machines: {_machines(suite_rows)}.", "",
                  *_success_table(suite_rows), "",
                  *([f"Published rows: {PUBLISHED_PROTOCOL[suite]}.", ""] if suite in PUBLISHED else []),
                  *_minutes_table(suite_rows)]
        if equal_time := _equal_time_table(suite_rows, list(curves)):
            lines += ["", "At equal training time (a baseline's last checkpoint trained no longer than HEP, on the "
                      "same demos and seed):", "", *equal_time]
        if suite not in plotted:
            plotted.add(suite)
            suffix = "" if suite == "sim" else f"_{suite}"
            plots += [plot_success_vs_demos(suite_rows, out / f"success_vs_demos{suffix}.png",
                                            methods=_methods(suite_rows)),
                      plot_success_by_method(suite_rows, out / f"success_by_method{suffix}.png",
                                             methods=_methods(suite_rows))]
    if restricted:
        agg = {(steps, *k): v for _, steps, rs in _tables(rows) for k, v in aggregate_success(rs).items()}
        lines += ["", "## Generalization: demos from a restricted placement range, evaluation on the full range", "",
                  f"Machines: {_machines(restricted)}.", "",
                  "| task | train range | demos | steps | method | success [95 % CI] | same demos count, full range |",
                  "|---|---|---|---|---|---|---|"]
        for r in sorted(restricted, key=lambda r: (r["task"], r["train_range"], int(r["demos"]), r["method"])):
            ref = agg.get((r["train_steps"], r["task"], r["method"], int(r["demos"])))
            lines.append(f"| {r['task']} | {r['train_range']} | {r['demos']} | {r['train_steps']:,} | {r['method']} | "
                         f"{r['success']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}] | "
                         f"{f'{ref['success']:.2f}' if ref else '–'} |")
    if not_counted:
        lines += ["", "Not counted: grid methods' rows trained under bfloat16 autocast (the CPU presets' `use_amp` "
                  "on a CPU with bfloat16 arithmetic), where the grid trains in float32 on every machine "
                  "(`run_grid.HEP_PRECISION`): " + "; ".join(
                      f"{r['method']} on {r['task']} @{r['demos']}, seed {r['seed']}, {r['train_steps']:,} steps: "
                      f"{r['success']:.2f} (rev {r.get('rev', '?')})" for r in not_counted) + "."]
    wall = sum(float(r["wall_s"]) for r in rows)
    lines += ["", f"{len(rows)} rows, total train+eval wall time {wall / 60:.1f} min."]
    (out / "grid.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'grid.md'}" + "".join(f" and {png}" for png in plots))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default="reach_target")
    p.add_argument("--demos", default="10,50", help="comma-separated demo counts")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--seeds", "--seed", dest="seeds", default="0", help="comma-separated training seeds")
    p.add_argument("--steps", type=int, default=1000, help="training steps, equal for every method")
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--object-yaw-range", default=None, metavar="LO,HI",
                   help="demos' object yaw in degrees (generalization rows; evaluation uses the full range)")
    p.add_argument("--spawn-region", default=None, metavar="X0,Y0,X1,Y1",
                   help="demos' object region in metres (generalization rows; evaluation uses the full range)")
    p.add_argument("--rev", default=None, help="train and evaluate the code of this git revision")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--report-only", action="store_true", help="only rewrite grid.md and the plots")
    args = p.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    grid = out / "grid.jsonl"
    methods = args.methods.split(",")
    if unknown := [m for m in methods if m not in METHODS]:
        raise SystemExit(f"unknown methods {unknown}; known: {METHODS}")
    tasks = args.tasks.split(",")
    try:
        suites = {suite_of(t).name for t in tasks}
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if (args.object_yaw_range or args.spawn_region) and "metaworld" in suites:
        raise SystemExit("--object-yaw-range / --spawn-region restrict the UR5e suite's tasks, not Meta-World's")
    if not args.report_only:
        setting = train_range(args.object_yaw_range, args.spawn_region)
        tree, rev = checkout(out, args.rev)
        done = {row_key(r) for r in all_rows(out)}
        todo = [(t, int(d), m, int(s)) for t in tasks for d in args.demos.split(",")
                for m in methods for s in args.seeds.split(",")]
        start = time.time()
        for i, (t, d, m, s) in enumerate(todo, 1):
            tag = f"[{i}/{len(todo)}] {t} demos={d} {m} seed={s}" + ("" if setting == "full" else f" {setting}")
            if (t, m, d, s, args.steps, setting) in done:
                print(f"{tag}: already in {grid.name}, skipped", flush=True)
                continue
            if not method_applies(m, t):
                print(f"{tag}: the method does not apply to the task (method_applies), skipped", flush=True)
                continue
            row = run_row(out, t, d, m, s, args.steps, args.eval_episodes, args.object_yaw_range,
                          args.spawn_region, tree, rev)
            with grid.open("a") as f:  # appended only once the row is complete
                f.write(json.dumps(row) + "\n")
            print(f"{tag}: success {row['success']:.2f} [{row['ci_low']:.2f}, {row['ci_high']:.2f}] in "
                  f"{row['wall_s']:.0f} s (grid elapsed {(time.time() - start) / 60:.1f} min)", flush=True)
    rows = all_rows(out)
    report(out, rows, load_rows(out / "curves.jsonl"), not_counted_rows(out))
    if out == (REPO / "benchmarks" / "results").resolve() and write_summary(REPO / "README.md", rows):
        print(f"updated the grid summary in {REPO / 'README.md'}")


if __name__ == "__main__":
    main()
