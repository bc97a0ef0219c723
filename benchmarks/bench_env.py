"""Env speed with full observations, driven by each suite's scripted expert, optionally against another commit.

    OMP_NUM_THREADS=1 python benchmarks/bench_env.py [--tasks pick_lift,reach-v3] [--steps 60]
    OMP_NUM_THREADS=1 python benchmarks/bench_env.py --baseline fb01b45 --pairs 3

Prints milliseconds and steps/s per env step for each task: the UR5e suite renders its three RGB-D cameras and fuses
them into a 1,024-point cloud (farthest-point sampled) every step; Meta-World renders its cloud cameras and its pixel
camera, and is timed a second time without the pixel camera (``pixel_cameras=""``: the observations a point-cloud
policy reads, as the grid's HEP and DP3 evaluations run). Each task's env comes from its gymnasium id
(``hep_sim/<task>-v0``, ``hep_metaworld/<task>-v0``) with ``terminate_on_success=False``; an episode that ends is
reset with the next seed. ``--baseline REV`` times the same steps on that commit's code too, in alternating
subprocesses (``baseline.py``), and prints the ratios.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402

from baseline import print_ratios, run_alternating, write_figures  # noqa: E402

DEFAULT_TASKS = "pick_lift,reach-v3"


def gym_id(task: str) -> str:
    """The task's gymnasium id (Meta-World's task names end in ``-v3``). Spelled out here rather than taken from
    ``lerobot_hep.envs.suites`` (``Suite.gym_id``) because ``--baseline`` runs this file on commits older than that
    registry; the ids themselves are the same in both."""
    return f"hep_metaworld/{task}-v0" if task.endswith("-v3") else f"hep_sim/{task}-v0"


def env_step_ms(task: str, steps: int, warmup: int = 5, **env_kwargs) -> float:
    """Mean milliseconds per ``env.step`` (its observation included) over ``steps`` expert steps; ``env_kwargs`` go
    to ``gym.make``."""
    import lerobot_hep.metaworld.registration  # noqa: F401  registers the gymnasium ids (no mujoco import)
    import lerobot_hep.sim.registration  # noqa: F401

    env = gym.make(gym_id(task), terminate_on_success=False, **env_kwargs).unwrapped
    seed = 0
    env.reset(seed=seed)
    expert = env.make_expert()
    elapsed = 0.0
    for i in range(warmup + steps):
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(expert.act())
        if i >= warmup:
            elapsed += time.perf_counter() - start
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
            expert = env.make_expert()
    env.close()
    return 1e3 * elapsed / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default=DEFAULT_TASKS, help="comma-separated UR5e and Meta-World task names")
    p.add_argument("--steps", type=int, default=60, help="timed steps per task (after 5 untimed ones)")
    p.add_argument("--baseline", metavar="REV", help="also time this git revision's code, alternating")
    p.add_argument("--pairs", type=int, default=3, help="alternating baseline/this-tree runs for --baseline")
    p.add_argument("--json", type=Path, help="write the figures here")
    args = p.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    variants = {f"{task}_ms_per_step": (task, {}) for task in tasks}
    variants.update({f"{task}_cloud_only_ms_per_step": (task, {"pixel_cameras": ""}) for task in tasks
                     if task.endswith("-v3")})
    keys = list(variants)
    print(f"torch threads {torch.get_num_threads()}, cpus {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}")
    if args.baseline:
        sha, runs = run_alternating(__file__, args.baseline, args.pairs,
                                    ["--tasks", args.tasks, "--steps", str(args.steps)], summary=keys)
        ratios = print_ratios("env step, ms", sha, runs, keys)
        for key in keys:
            print(f"  {key.removesuffix('_ms_per_step')} steps/s ratio: {ratios[key]:.2f}")
        return
    figures = {key: env_step_ms(task, args.steps, **kwargs) for key, (task, kwargs) in variants.items()}
    for key in keys:
        name = key.removesuffix("_ms_per_step")
        print(f"{name:36s} {figures[key]:8.1f} ms per step   {1e3 / figures[key]:6.1f} steps/s", flush=True)
    if args.json:
        write_figures(args.json, figures)


if __name__ == "__main__":
    main()
