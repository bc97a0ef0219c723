"""Benchmark of the MuJoCo UR5e suite on this machine.

    OMP_NUM_THREADS=2 python benchmarks/bench_sim.py [--seeds 50] [--tasks pick_lift,...] [--demo-episodes 6]

Prints, per task: scripted-expert success over ``--seeds`` seeds (physics only, no rendering) and mean episode
length; then env steps/s with full observations (3 RGB-D cameras 120x160 + 1024-point FPS cloud; ``bench_env.py``,
which also compares with another commit), point-cloud
frames/s (render + fuse + sample), and demo generation minutes per 100 episodes (``generate`` with ``--workers``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from bench_env import env_step_ms  # noqa: E402
from lerobot_hep.sim.registration import TASK_NAMES  # noqa: E402


def expert_success(task_name: str, seeds: int) -> tuple[float, float, list[int]]:
    from lerobot_hep.policy.geometry import from_pose10
    from lerobot_hep.sim.scene import UR5eScene
    from lerobot_hep.sim.tasks import make_task

    task = make_task(task_name)
    scene = UR5eScene(task)
    ok, lengths, failed = 0, [], []
    for seed in range(seeds):
        scene.reset(seed)
        expert = task.make_expert(scene)
        success = False
        for _ in range(min(len(expert), task.max_steps)):
            scene.set_ee_target(*from_pose10(expert.act()))
            scene.step_control()
        success = task.is_success(scene)
        ok += success
        lengths.append(len(expert))
        if not success:
            failed.append(seed)
    scene.close()
    return ok / seeds, float(np.mean(lengths)), failed


def point_cloud_fps(task_name: str, frames: int = 20) -> float:
    """Fused point clouds per second (3 RGB-D renders, back-projection, crop, 1,024-point FPS)."""
    from lerobot_hep.sim.scene import UR5eScene
    from lerobot_hep.sim.tasks import make_task

    scene = UR5eScene(make_task(task_name))
    scene.reset(0)
    g = torch.Generator().manual_seed(0)
    t = time.perf_counter()
    for _ in range(frames):
        scene.point_cloud(1024, g)
    fps = frames / (time.perf_counter() - t)
    scene.close()
    return fps


def demo_minutes_per_100(task_name: str, episodes: int, workers: int) -> float:
    from lerobot_hep.envs.generate import generate

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(task_name, episodes, os.path.join(tmp, "ds"), workers=workers, progress=False)
        return (time.perf_counter() - t) / episodes * 100 / 60


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--tasks", default=",".join(TASK_NAMES))
    p.add_argument("--demo-task", default="pick_lift")
    p.add_argument("--demo-episodes", type=int, default=6)
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    tasks = [t for t in a.tasks.split(",") if t]
    print(f"torch threads {torch.get_num_threads()}, cpus {os.cpu_count()}")
    print(f"{'task':14s} {'expert success':>15s} {'mean len':>9s}  failed seeds")
    for name in tasks:
        t = time.perf_counter()
        rate, length, failed = expert_success(name, a.seeds)
        print(f"{name:14s} {rate * 100:14.0f}% {length:9.1f}  {failed}  ({time.perf_counter() - t:.0f} s)", flush=True)
    print(f"env steps/s (full obs, {a.demo_task}): {1e3 / env_step_ms(a.demo_task, 60):.1f}")
    print(f"point-cloud frames/s (3 cams 120x160 -> 1024 pts FPS): {point_cloud_fps(a.demo_task):.1f}")
    if a.demo_episodes > 0:
        minutes = demo_minutes_per_100(a.demo_task, a.demo_episodes, a.workers)
        print(f"demo generation ({a.demo_task}, {a.workers} workers): {minutes:.1f} min per 100 episodes "
              f"(measured on {a.demo_episodes}, incl. startup)")


if __name__ == "__main__":
    main()
