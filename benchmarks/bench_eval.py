"""Wall time of a ``lerobot-eval`` row, one setting against another, alternating in one sitting.

    python benchmarks/bench_eval.py --policy-path <checkpoint>/pretrained_model --task reach_target \
        --episodes 10 --pairs 2 --variant "ddim10=--policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10"

Each pair runs the checkpoint's own setting (``as saved``) and then the ``--variant`` flags, on the same episode
seeds; the medians of the wall times, their ratio and each run's success rate are printed. Alternating pairs keep
slow drifts of a shared machine out of the ratio. ``--env-type`` defaults to the task's suite.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from learning_curve import parse_variant
from lerobot_hep.commands import eval_command, run_stage
from lerobot_hep.envs.suites import suite_of


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy-path", type=Path, required=True, help="a pretrained_model directory")
    p.add_argument("--task", required=True)
    p.add_argument("--env-type", default=None, help="default: the task's suite")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--seed", type=int, default=100_000, help="first episode seed")
    p.add_argument("--pairs", type=int, default=2)
    p.add_argument("--variant", required=True, metavar="NAME=FLAGS", help="lerobot-eval flags, space-separated")
    args = p.parse_args(argv)
    name, flags = parse_variant(args.variant)
    env_type = args.env_type or suite_of(args.task).env_type
    settings = {"as saved": (), name: flags}
    walls: dict[str, list[float]] = {k: [] for k in settings}
    success: dict[str, list[float]] = {k: [] for k in settings}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            for label, extra in settings.items():
                out = Path(tmp) / f"{i}_{len(walls[label])}_{label.replace(' ', '_')}"
                start = time.perf_counter()
                run_stage(eval_command(args.policy_path, env_type, args.task, args.episodes, args.batch_size,
                                       args.seed, out, extra), out.with_suffix(".log"))
                walls[label].append(time.perf_counter() - start)
                success[label].append(json.loads((out / "eval_info.json").read_text())["overall"]["pc_success"])
                print(f"pair {i + 1}/{args.pairs} {label}: {walls[label][-1]:.1f} s, "
                      f"success {success[label][-1]:.0f} %", flush=True)
    base, fast = (statistics.median(walls[k]) for k in settings)
    print(f"\n[lerobot-eval, {args.task}, {args.episodes} episodes, batch {args.batch_size}, median of {args.pairs} "
          "alternating pairs]")
    for label in settings:
        wall, rate = statistics.median(walls[label]), statistics.mean(success[label])
        print(f"  {label:12s} {wall:8.1f} s   success {rate:.0f} %")
    print(f"  ratio        {base / fast:8.2f}  (as saved / {name})")


if __name__ == "__main__":
    sys.exit(main())
