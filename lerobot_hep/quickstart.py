"""The README's main job: simulated demos -> HEP (CPU preset) -> lerobot-eval -> success rate.

    python -m lerobot_hep.quickstart [--task reach_target] [--episodes 30] [--steps 1000] [--eval-episodes 20]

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

from .commands import eval_command, generate_command, resume_command, run_stage, train_command
from .presets import preset_path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="reach_target")
    parser.add_argument("--episodes", type=int, default=30, help="expert demonstrations to generate")
    parser.add_argument("--steps", type=int, default=1000, help="training steps (batch 16)")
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
        # HEP reads no images: no video cameras
        run_stage(generate_command(args.task, args.episodes, data, extra=["--video-cameras", ""]))

    # 2. Training with the CPU preset (resumes from the last checkpoint after an interruption).
    last = train_dir / "checkpoints" / "last"
    done = last / "training_state" / "training_step.json"
    log = out / "train.log"
    if not done.exists() or json.loads(done.read_text())["step"] < args.steps:
        schedule = dict(steps=args.steps, save_freq=max(args.steps // 5, 1), log_freq=min(50, max(args.steps // 10, 1)))
        if done.exists():
            cmd = resume_command(train_dir, **schedule)
        else:
            if train_dir.exists():  # a run that died before its first checkpoint: nothing to resume
                shutil.rmtree(train_dir)
            cmd = train_command([f"--config_path={preset_path('hep_cpu')}"], data, f"local/{args.task}", train_dir,
                                f"hep_{args.task}", **schedule)
        run_stage(cmd, log)
    checkpoint = last / "pretrained_model"

    # 3. Evaluation through lerobot-eval in the same simulation.
    info_file = eval_dir / "eval_info.json"
    if not info_file.exists():
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run_stage(eval_command(checkpoint, "hep_sim", args.task, args.eval_episodes, args.eval_batch_size, args.seed,
                               eval_dir))
    overall = json.loads(info_file.read_text())["overall"]

    # 4. A plot of the training curves and a rerun recording of one rollout with the keypose heatmaps (the recording
    # is kept on a rerun: it shows the same checkpoint).
    from lerobot_hep.viz.plots import plot_training_curves

    plot_training_curves(log, out / "training_curves.png")
    recording = out / "rollout.rrd"
    if not recording.exists():
        run_stage([sys.executable, "-m", "lerobot_hep.viz.visualize", "--task", args.task, "--seed", str(args.seed),
                   "--policy", str(checkpoint), "--save", str(recording)])

    n = overall["n_episodes"]
    success = overall["pc_success"]
    print(f"\nHEP on {args.task}: {args.episodes} demos, {args.steps} training steps, {n} evaluation episodes")
    print(f"success rate: {success:.1f}% ({round(success * n / 100)}/{n})")
    print(f"outputs in {out} (training_curves.png, rollout.rrd, eval/); total {(time.time() - start) / 60:.1f} min")


if __name__ == "__main__":
    main()
