"""This project's and LeRobot's command lines, built in one place and run as stages of a longer job (the quickstart,
the benchmark grid and the learning curves): demo generation, ``lerobot-train`` (fresh or resumed) and
``lerobot-eval``. Each builder returns the argument list a user would type."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def console_script(name: str) -> str:
    """A console script of this environment (``lerobot-train``, ``lerobot-eval``), found next to the interpreter."""
    path = Path(sys.executable).with_name(name)
    return str(path) if path.exists() else name


def run_stage(cmd: list[str], log: Path | None = None, env: dict[str, str] | None = None) -> None:
    """Run ``cmd`` offline, streaming its output (progress bars included) to the console and, optionally, ``log``.

    ``env`` replaces the environment (default: this process's). Raises ``SystemExit`` naming the command (and the
    log) when it fails.
    """
    print(f"\n$ {' '.join(cmd)}", flush=True)
    env = dict(os.environ if env is None else env)
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL=env.get("MUJOCO_GL", "egl"))
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, bufsize=1) as p:
        sink = log.open("a") if log else None
        try:
            for line in p.stdout:
                sys.stdout.write(line)
                if sink:
                    sink.write(line)
        finally:
            if sink:
                sink.close()
    if p.returncode != 0:
        where = f" (log: {log})" if log else ""
        raise SystemExit(f"command failed with exit code {p.returncode}{where}:\n{' '.join(cmd)}")


def generate_command(task: str, episodes: int, root: Path, suite: str = "sim", workers: int = 2, seed: int = 0,
                     extra: list[str] | tuple[str, ...] = ()) -> list[str]:
    """``python -m lerobot_hep.envs.generate``: ``episodes`` expert demos of ``task`` into the dataset ``root``."""
    return [sys.executable, "-m", "lerobot_hep.envs.generate", "--suite", suite, "--task", task, "--episodes",
            str(episodes), "--root", str(root), "--workers", str(workers), "--seed", str(seed), *extra]


def train_command(config: list[str] | tuple[str, ...], dataset_root: Path, repo_id: str, output_dir: Path,
                  job_name: str, steps: int, save_freq: int, log_freq: int, seed: int | None = None) -> list[str]:
    """A fresh ``lerobot-train`` run: ``config`` are the policy flags (``--config_path=<preset>`` and overrides)."""
    seed_flag = [] if seed is None else [f"--seed={seed}"]
    return [console_script("lerobot-train"), *config, f"--dataset.repo_id={repo_id}", f"--dataset.root={dataset_root}",
            f"--output_dir={output_dir}", f"--job_name={job_name}", *seed_flag, *_schedule(steps, save_freq, log_freq)]


def resume_command(output_dir: Path, steps: int, save_freq: int, log_freq: int) -> list[str]:
    """``lerobot-train --resume=true`` from the last checkpoint under ``output_dir``, continued to ``steps``."""
    config = output_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    return [console_script("lerobot-train"), f"--config_path={config}", "--resume=true",
            *_schedule(steps, save_freq, log_freq)]


def eval_command(policy_path: Path, env_type: str, task: str, episodes: int, batch_size: int, seed: int,
                 output_dir: Path, extra: list[str] | tuple[str, ...] = ()) -> list[str]:
    """``lerobot-eval`` of the checkpoint ``policy_path`` on ``episodes`` episodes (seeds ``seed``, ``seed + 1``, ...)
    of ``task`` on the CPU; ``extra`` are further env or policy flags."""
    return [console_script("lerobot-eval"), f"--policy.path={policy_path}", f"--env.type={env_type}",
            f"--env.task={task}", f"--eval.n_episodes={episodes}", f"--eval.batch_size={min(batch_size, episodes)}",
            f"--seed={seed}", f"--output_dir={output_dir}", "--policy.device=cpu", *extra]


def _schedule(steps: int, save_freq: int, log_freq: int) -> list[str]:
    return [f"--steps={steps}", f"--save_freq={save_freq}", f"--log_freq={log_freq}", "--wandb.enable=false"]
