"""The README's main job: simulated demos -> HEP (CPU preset) -> lerobot-eval -> success rate.

    python -m lerobot_hep.quickstart [--task reach_target] [--episodes 30] [--steps 1500] [--eval-episodes 20]

Each stage runs LeRobot's (or this project's) own command line, so the quickstart is also a worked example of the
commands a user types. Every stage is resumable: a finished stage is skipped on a rerun, an interrupted training
run continues from its last checkpoint (``lerobot-train --resume=true``), and demo generation restarts cleanly.
Outputs (under ``--output``): ``data/`` (LeRobotDataset), ``train/`` (checkpoints, ``train.log``), ``eval/``
(``eval_info.json``, videos), ``training_curves.png``, ``rollout.rrd`` (rerun recording of one policy rollout with
its keypose heatmaps; open it with ``rerun rollout.rrd``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from .commands import console_script, run_stage
from .presets import preset_path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="reach_target")
    parser.add_argument("--episodes", type=int, default=30, help="expert demonstrations to generate")
    parser.add_argument("--steps", type=int, default=1500, help="training steps (batch 16)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-batch-size", type=int, default=2,
                        help="parallel lerobot-eval envs (a batch runs until its slowest episode ends)")
    parser.add_argument("--output", type=Path, default=Path("outputs/quickstart"))
    parser.add_argument("--seed", type=int, default=1000, help="first evaluation seed (demos use seeds from 0)")
    parser.add_argument("--fresh", action="store_true", help="delete previous outputs first")
    args = parser.parse_args(argv)
    out = args.output.resolve()
    if args.fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    data, train_dir, eval_dir = out / "data", out / "train", out / "eval"
    start = time.time()

    # 1. Demonstrations (skipped when a finished dataset is there; an interrupted run restarts cleanly).
    if not (data / "meta" / "info.json").exists():
        run_stage([sys.executable, "-m", "lerobot_hep.sim.generate", "--task", args.task,
                   "--episodes", str(args.episodes), "--root", str(data), "--workers", "2",
                   "--video-cameras", ""])  # HEP reads no images

    # 2. Training with the CPU preset (resumes from the last checkpoint after an interruption).
    last = train_dir / "checkpoints" / "last"
    done = last / "training_state" / "training_step.json"
    log = out / "train.log"
    if not done.exists() or json.loads(done.read_text())["step"] < args.steps:
        common = [f"--steps={args.steps}", f"--save_freq={max(args.steps // 5, 1)}",
                  f"--log_freq={min(50, max(args.steps // 10, 1))}",
                  "--wandb.enable=false"]
        if done.exists():
            cmd = [console_script("lerobot-train"), f"--config_path={last / 'pretrained_model' / 'train_config.json'}",
                   "--resume=true", *common]
        else:
            if train_dir.exists():  # a run that died before its first checkpoint: nothing to resume
                shutil.rmtree(train_dir)
            cmd = [console_script("lerobot-train"), f"--config_path={preset_path('hep_cpu')}",
                   f"--dataset.repo_id=local/{args.task}", f"--dataset.root={data}", f"--output_dir={train_dir}",
                   f"--job_name=hep_{args.task}", *common]
        run_stage(cmd, log)
    checkpoint = last / "pretrained_model"

    # 3. Evaluation through lerobot-eval in the same simulation.
    info_file = eval_dir / "eval_info.json"
    if not info_file.exists():
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run_stage([console_script("lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=hep_sim",
                   f"--env.task={args.task}", f"--eval.n_episodes={args.eval_episodes}",
                   f"--eval.batch_size={args.eval_batch_size}", f"--seed={args.seed}", f"--output_dir={eval_dir}",
                   "--policy.device=cpu"])
    overall = json.loads(info_file.read_text())["overall"]

    # 4. A plot of the training curves and a rerun recording of one rollout with the keypose heatmaps.
    from lerobot_hep.viz.plots import plot_training_curves

    plot_training_curves(log, out / "training_curves.png")
    run_stage([sys.executable, "-m", "lerobot_hep.viz.visualize", "--task", args.task, "--seed", str(args.seed),
          "--policy", str(checkpoint), "--save", str(out / "rollout.rrd")])

    n = overall["n_episodes"]
    success = overall["pc_success"]
    print(f"\nHEP on {args.task}: {args.episodes} demos, {args.steps} training steps, {n} evaluation episodes")
    print(f"success rate: {success:.1f}% ({round(success * n / 100)}/{n})")
    print(f"outputs in {out} (training_curves.png, rollout.rrd, eval/); total {(time.time() - start) / 60:.1f} min")


if __name__ == "__main__":
    main()
