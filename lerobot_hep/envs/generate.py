"""Write scripted-expert demonstrations of one task to a LeRobotDataset v3.

    python -m lerobot_hep.envs.generate --task pick_lift --episodes 20 --root data/pick_lift [--workers 2]
    python -m lerobot_hep.envs.generate --suite metaworld --task reach-v3 --episodes 20 --root data/mw_reach

``--suite`` picks a registered suite (:mod:`lerobot_hep.envs.suites`): ``sim`` (default, the MuJoCo UR5e suite,
:class:`lerobot_hep.sim.env.HEPSimEnv`) or ``metaworld`` (:class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`,
Meta-World's scripted policies); each env's own expert records the demos.
Features: ``observation.point_cloud`` (N, 6) float32, ``observation.state`` (D,) and ``action`` (D,) float32 (the
env's layout: pose10, D = 10, in the UR5e suite; ``[x, y, z, gripper]``, D = 4, in Meta-World),
``observation.images.<cam>`` (H, W, 3) video, ``episode_seed`` (1,) int64 (``env.reset(seed=...)``
replays the episode), and the task string. Only episodes where the expert succeeded are kept; seeds are tried in
order from ``--seed``, so the dataset is the same for any number of workers.

Crash safety: the dataset is written into ``<root>.partial`` and renamed to ``<root>`` only after ``finalize()``,
so ``<root>`` is always complete (``<root>.lock`` keeps a second concurrent run off the same root). A rerun
**starts cleanly**: a stale ``<root>.partial`` from an interrupted run is
deleted; an existing ``<root>`` is kept unless ``--overwrite``. Generation details (task, options, seeds, the
expert's keyframe steps per episode) go to ``<root>/meta/hep_generation.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_hep.envs.demos import run_expert_episode
from lerobot_hep.envs.suites import SUITES, get_suite
from lerobot_hep.pointcloud import DEFAULT_IMAGE_SIZE, OBS_POINT_CLOUD, camera_names

_ENV = None  # one env per worker process


def dataset_features(num_points: int, image_size: tuple[int, int], video_cameras, state_names=None,
                     action_names=None) -> dict:
    """LeRobotDataset feature spec of the demos (state / action names default to the UR5e suite's pose10)."""
    from lerobot_hep.policy.geometry import POSE10_NAMES

    state_names = list(state_names or POSE10_NAMES)
    action_names = list(action_names or state_names)
    feats = {
        OBS_POINT_CLOUD: {"dtype": "float32", "shape": (num_points, 6), "names": None},
        OBS_STATE: {"dtype": "float32", "shape": (len(state_names),), "names": state_names},
        ACTION: {"dtype": "float32", "shape": (len(action_names),), "names": action_names},
        "episode_seed": {"dtype": "int64", "shape": (1,), "names": None},
    }
    for cam in video_cameras:
        feats[f"{OBS_IMAGES}.{cam}"] = {
            "dtype": "video", "shape": (*image_size, 3), "names": ["height", "width", "channels"]
        }
    return feats


def _init_worker(env_kwargs: dict, ignore_sigint: bool = False, suite: str = "sim") -> None:
    if ignore_sigint:  # Ctrl-C is handled by the writer, which then terminates the pool
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # workers share the cores; intra-op threads only add contention here
    global _ENV
    _ENV = get_suite(suite).env_class()(**env_kwargs)


def _simulate(seed: int):
    return run_expert_episode(_ENV, seed)


def _episodes(env_kwargs: dict, seeds, workers: int, suite: str = "sim"):
    """Yield episodes for ``seeds`` in order, simulated by ``workers`` processes (inline when <= 1)."""
    if workers <= 1:
        _init_worker(env_kwargs, suite=suite)
        try:
            for s in seeds:
                yield _simulate(s)
        finally:
            _ENV.close()
        return
    # Fresh interpreters (spawn): no GL / torch thread state inherited from the writer. ProcessPoolExecutor rather
    # than multiprocessing.Pool: a worker that dies raises BrokenProcessPool here, and shutting down never waits on
    # a queue lock a terminated worker held (Pool.terminate() can hang on that).
    executor = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                   initargs=(env_kwargs, True, suite))
    pending: deque = deque()
    seeds = iter(seeds)
    try:
        while True:
            while len(pending) < 2 * workers and (s := next(seeds, None)) is not None:
                pending.append(executor.submit(_simulate, s))  # a few episodes ahead, yielded in seed order
            if not pending:
                return
            yield pending.popleft().result()
    finally:
        executor.shutdown(wait=True, cancel_futures=True)  # waits for at most the episodes already running


@dataclass(frozen=True)
class GenerationOptions:
    """Everything :func:`generate` needs besides the output root (one field per ``python -m ... generate`` flag)."""

    task: str
    episodes: int
    workers: int = 2  # simulation processes (<= 1: inline)
    num_points: int = 1024  # points per fused cloud
    seed: int = 0  # first seed tried
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE  # (H, W) of every camera
    cameras: str | None = None  # comma-separated cameras fused into the cloud; None: the env's CAMERAS
    video_cameras: str | None = None  # comma-separated cameras stored as video; None: the env's PIXEL_CAMERAS; "": none
    depth_noise: bool = False  # D455-like depth noise and holes
    repo_id: str | None = None  # dataset repo id; None: local/<suite prefix>_<task>
    overwrite: bool = False  # replace an existing root
    max_attempts: int | None = None  # seeds tried at most; None: 2 * episodes + 10
    progress: bool = True  # tqdm bar
    spawn_region: tuple[float, float, float, float] | None = None  # objects only in (x0, y0, x1, y1), UR5e suite
    object_yaw_range: tuple[float, float] | None = None  # objects' yaw range in degrees, UR5e suite
    suite: str = "sim"  # a registered suite: "sim" (UR5e) or "metaworld"

    def env_kwargs(self, env_class) -> dict:
        """Keyword arguments of ``env_class`` (the suite's env) for recording demos with these options."""
        kwargs = dict(task=self.task, num_points=self.num_points, observation_height=self.image_size[0],
                      observation_width=self.image_size[1], depth_noise=self.depth_noise, terminate_on_success=False,
                      cameras=list(camera_names(env_class.CAMERAS if self.cameras is None else self.cameras)),
                      pixel_cameras=list(camera_names(env_class.PIXEL_CAMERAS if self.video_cameras is None
                                                      else self.video_cameras)))
        restriction = {"spawn_region": self.spawn_region, "object_yaw_range": self.object_yaw_range}
        for name, value in restriction.items():
            if value is not None:
                if name not in get_suite(self.suite).env_options:
                    raise ValueError(f"{name} is not an option of suite {self.suite!r} (its env options: "
                                     f"{list(get_suite(self.suite).env_options)})")
                kwargs[name] = value
        return kwargs


def generate(task: str, episodes: int, root: str | Path, **options) -> Path:
    """Generate ``episodes`` successful demos into ``root``; returns the dataset root. See the module doc.

    ``options`` are :class:`GenerationOptions` fields. ``cameras`` / ``video_cameras`` (comma-separated) default
    to the suite env's ``CAMERAS`` / ``PIXEL_CAMERAS``. ``spawn_region`` / ``object_yaw_range`` (degrees; options
    of the UR5e suite's env) restrict where objects are placed, for training on part of the task's range; they are
    recorded in ``meta/hep_generation.json``."""
    opts = GenerationOptions(task, episodes, **options)
    suite = get_suite(opts.suite)
    if task not in suite.tasks:
        raise ValueError(f"unknown task {task!r} for suite {opts.suite!r}; available: {list(suite.tasks)}")
    env_class = suite.env_class()
    env_kwargs = opts.env_kwargs(env_class)
    env_class(**env_kwargs).close()  # a bad option (camera, restriction, ...) fails here, not in a worker
    root = Path(root).expanduser().resolve()
    partial = root.with_name(root.name + ".partial")
    lock = root.with_name(root.name + ".lock")
    _acquire(lock)
    try:
        return _generate(opts, env_class, env_kwargs, root, partial)
    finally:
        lock.unlink(missing_ok=True)


def _acquire(lock: Path) -> None:
    """One writer per root: a second concurrent run would delete the first one's ``.partial``."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or 0)
            os.kill(pid, 0)
        except (ValueError, ProcessLookupError, PermissionError):
            pass  # stale lock of a dead run
        else:
            raise RuntimeError(f"{lock} is held by running process {pid}: another generate writes this root")
    lock.write_text(str(os.getpid()))


def _generate(opts: GenerationOptions, cls: type, env_kwargs: dict, root: Path, partial: Path) -> Path:
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    datasets.disable_progress_bars()  # one "Map" bar per saved episode would drown ours
    os.environ.setdefault("SVT_LOG", "1")  # the AV1 encoder prints a 20-line banner per episode; keep its errors
    task, episodes, suite = opts.task, opts.episodes, opts.suite
    if root.exists():
        if not opts.overwrite:
            raise FileExistsError(f"{root} exists (pass --overwrite to replace it)")
        shutil.rmtree(root)
    if partial.exists():
        print(f"[generate] removing stale {partial} from an interrupted run", file=sys.stderr)
        shutil.rmtree(partial)
    partial.parent.mkdir(parents=True, exist_ok=True)

    cams, vcams = env_kwargs["cameras"], env_kwargs["pixel_cameras"]
    ds = LeRobotDataset.create(repo_id=opts.repo_id or f"local/{get_suite(suite).env_type}_{task}",
                               fps=cls.metadata["render_fps"],
                               features=dataset_features(opts.num_points, opts.image_size, vcams, cls.STATE_NAMES,
                                                         cls.ACTION_NAMES),
                               root=partial, robot_type=cls.ROBOT_TYPE, use_videos=True)
    max_attempts = opts.max_attempts or 2 * episodes + 10
    seeds = list(range(opts.seed, opts.seed + max_attempts))
    kept: list[dict] = []
    attempts, t0 = 0, time.time()
    bar = tqdm(total=episodes, desc=f"{task} demos", unit="ep", disable=not opts.progress)
    description = None
    try:
        for ep in _episodes(env_kwargs, seeds, opts.workers, suite):
            attempts += 1
            if ep.success and len(ep) > 0:
                if description is None:
                    description = cls.describe(task)
                for t in range(len(ep)):
                    frame = {
                        OBS_POINT_CLOUD: ep.point_cloud[t],
                        OBS_STATE: ep.state[t],
                        ACTION: ep.action[t],
                        "episode_seed": np.array([ep.seed], dtype=np.int64),
                        "task": description,
                    }
                    for cam in vcams:
                        frame[f"{OBS_IMAGES}.{cam}"] = ep.images[cam][t]
                    ds.add_frame(frame)
                ds.save_episode()
                kept.append({"episode_index": len(kept), "seed": ep.seed, "length": len(ep),
                             "keyframe_steps": ep.keyframe_steps})
                bar.update(1)
            bar.set_postfix(attempts=attempts, failed=attempts - len(kept))
            if len(kept) >= episodes:
                break
    except KeyboardInterrupt:
        bar.close()
        print(f"\n[generate] interrupted: {root} was not written; {partial} is incomplete and will be removed "
              "by the next run", file=sys.stderr)
        raise
    bar.close()
    if len(kept) < episodes:
        raise RuntimeError(f"only {len(kept)}/{episodes} expert successes in {attempts} attempts for {task}")
    ds.finalize()
    meta = {"suite": suite, "task": task, "description": description, "episodes": kept, "attempts": attempts,
            "seed": opts.seed, "num_points": opts.num_points, "image_size": list(opts.image_size), "cameras": cams,
            "video_cameras": vcams, "depth_noise": opts.depth_noise, "workers": opts.workers,
            "spawn_region": None if opts.spawn_region is None else list(opts.spawn_region),
            "object_yaw_range": None if opts.object_yaw_range is None else list(opts.object_yaw_range),
            "seconds": round(time.time() - t0, 1)}
    (partial / "meta" / "hep_generation.json").write_text(json.dumps(meta, indent=1))
    images = partial / "images"  # the writer's temporary frames (empty once videos are encoded)
    if images.exists() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)
    partial.rename(root)
    return root


def _floats(n: int):
    """argparse type: ``n`` comma-separated numbers."""
    def parse(text: str) -> tuple[float, ...]:
        values = tuple(float(v) for v in text.split(","))
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return values
    return parse


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", default="sim", choices=list(SUITES),
                   help="sim: the MuJoCo UR5e suite; metaworld: Meta-World V3 (the metaworld extra)")
    p.add_argument("--task", required=True,
                   help="; ".join(f"{name}: {', '.join(s.tasks)}" for name, s in SUITES.items()))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--root", required=True, help="output dataset directory")
    p.add_argument("--workers", type=int, default=2, help="simulation processes (<=1: inline)")
    p.add_argument("--num-points", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0, help="first seed tried")
    p.add_argument("--image-height", type=int, default=DEFAULT_IMAGE_SIZE[0])
    p.add_argument("--image-width", type=int, default=DEFAULT_IMAGE_SIZE[1])
    p.add_argument("--cameras", default=None, help="cameras fused into the point cloud (default: the env's)")
    p.add_argument("--video-cameras", default=None,
                   help="cameras stored as observation.images.<cam> (default: the env's; empty string: none)")
    p.add_argument("--depth-noise", action="store_true", help="D455-like depth noise and holes")
    p.add_argument("--repo-id", default=None)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--max-attempts", type=int, default=None)
    p.add_argument("--spawn-region", type=_floats(4), default=None, metavar="X0,Y0,X1,Y1",
                   help="place objects only in this box (metres, robot-base frame); default: the whole spawn box")
    p.add_argument("--object-yaw-range", type=_floats(2), default=None, metavar="LO,HI",
                   help="objects' yaw in degrees, e.g. -45,45; default: the full circle")
    a = p.parse_args(argv)
    if a.task not in SUITES[a.suite].tasks:
        p.error(f"unknown task {a.task!r} for --suite {a.suite}; choose from {', '.join(SUITES[a.suite].tasks)}")
    try:
        root = generate(a.task, a.episodes, a.root, workers=a.workers, num_points=a.num_points, seed=a.seed,
                        image_size=(a.image_height, a.image_width), cameras=a.cameras,
                        video_cameras=a.video_cameras, depth_noise=a.depth_noise, repo_id=a.repo_id,
                        overwrite=a.overwrite, max_attempts=a.max_attempts, spawn_region=a.spawn_region,
                        object_yaw_range=a.object_yaw_range, suite=a.suite)
    except KeyboardInterrupt:
        sys.exit(130)
    print(f"[generate] wrote {root}")


if __name__ == "__main__":
    main()
