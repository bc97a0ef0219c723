"""Learning curves: one lerobot-train run, its checkpoints judged by lerobot-eval, rows against steps and time.

    python benchmarks/learning_curve.py --task reach_target --demos 10 --steps 2000 --eval-every 250 \
        --eval-episodes 30
    # the same demos and budget on the code of another commit (a git worktree), in the same sitting:
    python benchmarks/learning_curve.py --task reach_target --demos 10 --steps 2000 --rev b401a25
    python benchmarks/learning_curve.py --report-only

A curve is identified by ``(task, demos, method, seed, rev, train_steps)`` (a 1,000-step and a 2,000-step schedule
of one commit are two curves, each in its own run directory): ``--method`` is one of ``run_grid.py``'s methods
(``hep``, ``hep_no_stacked_voxel``, ..., ``dp3``, ``diffusion``), so baselines get curves too and can be compared at
equal training time as well as at equal steps; ``--label`` names a variant made with extra ``--train-arg`` flags (e.g.
``--label lr1e-3 --train-arg=--policy.optimizer_lr=1e-3``), ``--rev`` runs training and evaluation on the code of
that commit (checked out under ``<out>/worktrees/``, imported through ``PYTHONPATH``, with its own CPU preset).
``--eval-variant NAME=FLAGS`` (repeatable) also evaluates every checkpoint with the extra ``lerobot-eval`` flags
(space-separated) and writes those rows as method ``<method>/<NAME>``: a paired comparison on the same training run,
e.g. ``--eval-variant trained=--policy.use_ema=false`` for the trained weights beside the EMA that plans by default,
or ``--eval-variant "ddim10=--policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10"`` for a sampler.
``--eval-rev REV`` evaluates the variants on the code of another commit (a planning-time option newer than the run's
code; the rows record it as ``eval_rev``), the run's own rows staying on the run's code.

Training saves a checkpoint every ``--eval-every`` steps; each is evaluated with ``--eval-episodes`` episodes on seeds
from ``run_grid.EVAL_SEED0 + 1000 * seed`` (disjoint from the demos'). Every evaluated checkpoint appends one row
``{task, method, demos, seed, rev, step, train_steps, train_wall_s, eval_wall_s, success, ci_low, ci_high, episodes,
loss, keypose_error_m, loss_high, loss_low, machine}`` to ``<out>/curves.jsonl`` (``train_steps``: the schedule's
length; HEP alone logs ``keypose_error_m``, ``loss_high`` and ``loss_low``, and with ``keypose_yaw_symmetry``
``keypose_yaw_error_deg``; ``machine``: the CPU of the process
that wrote the row, ``run_grid.machine``). ``train_wall_s`` is the training compute up to that step (the sum of
lerobot-train's per-step update and data-loading times, so a resumed run adds no start-up time); the losses and the
keypose error are lerobot-train's window averages at that step. Resumable: an interrupted training run continues
from its last checkpoint, and evaluated checkpoints are skipped. Afterwards
``<out>/curves.png`` shows, one row per task, success against steps and training time and the keypose error
against steps.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from lerobot_hep.commands import eval_command, resume_command, run_stage, train_command
from lerobot_hep.envs.suites import suite_of
from lerobot_hep.policy.configuration_hep import cpu_has_native_bfloat16
from run_grid import (
    EVAL_BATCH_SIZE,
    EVAL_SEED0,
    METHODS,
    REPO,
    checkout,
    code_rev,
    demos_dataset,
    eval_args,
    load_rows,
    machine,
    method_applies,
    method_args,
    trained_with_autocast,
    tree_env,
)

KEY = ("task", "demos", "method", "seed", "rev", "train_steps", "step")


def parse_variant(spec: str) -> tuple[str, tuple[str, ...]]:
    """``NAME=--flag=value [--flag=value ...]`` -> ``(NAME, flags)``; SystemExit naming the expected form otherwise."""
    name, sep, flags = spec.partition("=")
    if not (sep and name and flags.split() and all(f.startswith("--") for f in flags.split())):
        raise SystemExit(f"a variant is NAME='--flag=value [--flag=value ...]', got {spec!r}")
    return name, tuple(flags.split())


def train_rows(log: Path) -> list[dict]:
    """lerobot-train's metric rows with ``train_wall_s``: cumulative update + data time up to each logged step."""
    from lerobot_hep.viz.plots import parse_train_log

    rows, total, prev = [], 0.0, 0
    for r in parse_train_log(log) if log.exists() else []:
        if r["step"] <= prev:  # a resumed run logs again from its checkpoint: keep the first pass's rows
            continue
        total += (r.get("update_s", 0.0) + r.get("dataloading_s", 0.0)) * (r["step"] - prev)
        rows.append({**r, "train_wall_s": round(total, 1)})
        prev = r["step"]
    return rows


def train(tree: Path, args, data: Path, run_dir: Path, env: dict) -> None:
    """Run (or resume) lerobot-train to ``args.steps``, saving every ``args.eval_every`` steps."""
    last = run_dir / "train" / "checkpoints" / "last"
    state = last / "training_state" / "training_step.json"
    schedule = dict(steps=args.steps, save_freq=args.eval_every, log_freq=args.log_freq)
    if state.exists() and json.loads(state.read_text())["step"] >= args.steps:
        return
    if state.exists():
        cmd = resume_command(run_dir / "train", **schedule)
    else:
        shutil.rmtree(run_dir / "train", ignore_errors=True)  # died before its first checkpoint
        (run_dir / "train.log").unlink(missing_ok=True)
        # that revision's preset (configs/ links to lerobot_hep/configs/)
        preset = tree / "configs" / f"{suite_of(args.task).preset}.json"
        cmd = train_command([*method_args(args.method, preset, args.task), *args.train_arg], data,
                            f"local/{args.task}_{args.demos}", run_dir / "train", f"curve_{args.task}",
                            seed=args.seed, **schedule)
    run_stage(cmd, run_dir / "train.log", env=env)


def evaluate(args, checkpoint: Path, eval_dir: Path, env: dict, extra: tuple[str, ...] = ()) -> tuple[dict, float]:
    suite = suite_of(args.task)
    shutil.rmtree(eval_dir, ignore_errors=True)
    start = time.time()
    run_stage(eval_command(checkpoint, suite.env_type, args.task, args.eval_episodes, EVAL_BATCH_SIZE,
                           EVAL_SEED0 + 1000 * args.seed, eval_dir, [*eval_args(suite.name, args.method), *extra]),
              eval_dir.with_suffix(".log"), env=env)
    return json.loads((eval_dir / "eval_info.json").read_text())["overall"], time.time() - start


def report(out: Path) -> None:
    from lerobot_hep.viz.plots import plot_learning_curves

    rows = load_rows(out / "curves.jsonl")
    if not rows:
        print("no curve rows yet: nothing to plot")
        return
    print(f"wrote {plot_learning_curves(rows, out / 'curves.png')}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="reach_target")
    p.add_argument("--demos", type=int, default=10)
    p.add_argument("--method", default="hep", choices=METHODS)
    p.add_argument("--label", default=None, help="row name of a --train-arg variant (default: --method)")
    p.add_argument("--train-arg", action="append", default=[], help="extra lerobot-train flag (repeatable)")
    p.add_argument("--eval-variant", action="append", default=[], metavar="NAME=FLAGS",
                   help="also evaluate each checkpoint with these lerobot-eval flags, rows named <method>/NAME")
    p.add_argument("--rev", default=None, help="train and evaluate the code of this git revision")
    p.add_argument("--eval-rev", default=None,
                   help="evaluate the --eval-variant rows on the code of this git revision (default: the run's)")
    p.add_argument("--seed", type=int, default=0, help="training seed (evaluation seeds follow from it)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-episodes", type=int, default=30)
    p.add_argument("--log-freq", type=int, default=25)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--report-only", action="store_true", help="only redraw curves.png")
    args = p.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        return report(out)
    if args.steps % args.eval_every or args.eval_every % args.log_freq:
        raise SystemExit("--steps must be a multiple of --eval-every, and --eval-every of --log-freq")
    if args.train_arg and not args.label:
        raise SystemExit("name a --train-arg variant with --label, so its rows are not mistaken for --method's")
    if args.eval_rev and not args.eval_variant:
        raise SystemExit("--eval-rev applies to --eval-variant rows: name the variant to evaluate on that code")
    try:
        suite_of(args.task)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if not method_applies(args.method, args.task):
        raise SystemExit(f"--method {args.method}: task {args.task!r} has no keyframe yaw to learn")
    if "--policy.use_amp=true" in (a.lower() for a in args.train_arg) and not cpu_has_native_bfloat16():
        # HEPConfig falls back to float32 here, but a --rev from before that check would autocast anyway
        raise SystemExit("--policy.use_amp=true: this CPU has no bfloat16 arithmetic (neither AMX nor AVX512-BF16), "
                         "where autocast trains many times slower than float32 (35-40 s against 1.4 s per step on "
                         "a 2-core AVX2 CPU); run this row where the CPU has it, or without the flag")
    variants = {"": ()}
    for spec in args.eval_variant:
        name, flags = parse_variant(spec)
        variants["/" + name] = flags
    tree, rev = checkout(out, args.rev)
    rev = rev or code_rev()
    method = args.label or args.method
    env = tree_env(tree)
    eval_tree, eval_rev = checkout(out, args.eval_rev) if args.eval_rev else (tree, None)
    variant_env = tree_env(eval_tree)
    data = demos_dataset(out, args.task, args.demos)
    run_dir = out / "runs" / f"curve_{args.task}_{args.demos}_{method}_s{args.seed}_{args.steps}steps_{rev}"
    run_dir.mkdir(parents=True, exist_ok=True)
    curves = out / "curves.jsonl"
    done = {tuple(r.get(k) for k in KEY) for r in load_rows(curves)}
    train(tree, args, data, run_dir, env)
    logged = {r["step"]: r for r in train_rows(run_dir / "train.log")}
    for step in range(args.eval_every, args.steps + 1, args.eval_every):
        for suffix, extra in variants.items():
            ident = {"task": args.task, "demos": args.demos, "method": method + suffix, "seed": args.seed, "rev": rev,
                     "train_steps": args.steps, "step": step}
            if tuple(ident.values()) in done:
                print(f"{ident['method']} @ {rev} step {step}: already in {curves.name}, skipped", flush=True)
                continue
            checkpoint = run_dir / "train" / "checkpoints" / f"{step:06d}" / "pretrained_model"
            if not checkpoint.is_dir():
                raise SystemExit(f"missing checkpoint {checkpoint}: delete {run_dir} to retrain this curve")
            eval_dir = run_dir / f"eval_{step:06d}{suffix.replace('/', '_')}"
            overall, eval_wall = evaluate(args, checkpoint, eval_dir, variant_env if suffix else env, extra)
            from lerobot_hep.viz.plots import wilson_interval

            n, success = int(overall["n_episodes"]), float(overall["pc_success"]) / 100
            lo, hi = wilson_interval(success * n, n)
            log = logged.get(step, {})
            row = {**ident, "train_wall_s": log.get("train_wall_s"),
                   "eval_wall_s": round(eval_wall, 1), "success": success, "ci_low": lo, "ci_high": hi, "episodes": n,
                   **{k: log.get(k) for k in ("loss", "keypose_error_m", "loss_high", "loss_low")},
                   **{k: log[k] for k in ("keypose_yaw_error_deg",) if k in log},
                   "machine": machine(), "use_amp": trained_with_autocast(checkpoint),
                   **({"eval_rev": eval_rev} if suffix and eval_rev else {})}
            with curves.open("a") as f:  # appended only once the row is complete
                f.write(json.dumps(row) + "\n")
            print(f"{ident['method']} @ {rev} step {step}: success {success:.2f} [{lo:.2f}, {hi:.2f}], keypose error "
                  f"{log.get('keypose_error_m')}, train {log.get('train_wall_s')} s", flush=True)
    report(out)


if __name__ == "__main__":
    sys.exit(main())
