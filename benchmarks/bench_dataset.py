"""LeRobotDataset samples per second with a policy's ``delta_timestamps``: LeRobot 0.6.1's own queries against the
single-column views of ``lerobot_hep.dataset_queries``, alternating in one process (figures and their ratio).

    python benchmarks/bench_dataset.py --root benchmarks/results/data/pick_lift_10 --repeats 3

The windows are the DP3-style baseline's at 10 fps (2 observation steps, an action chunk of 16 from the previous
step); a policy without windows (HEP) reads one row per sample and is not affected.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hep import dataset_queries


def ms_per_sample(root: Path, deltas: dict, samples: int) -> float:
    ds = LeRobotDataset(f"local/{root.name}", root=root, delta_timestamps=deltas)
    ds[0]  # open the files outside the timing
    start = time.perf_counter()
    for i in range(samples):
        ds[(i * 37) % len(ds)]
    return (time.perf_counter() - start) / samples * 1000


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, required=True, help="a LeRobot dataset (e.g. generated demos)")
    p.add_argument("--fps", type=float, default=10.0)
    p.add_argument("--samples", type=int, default=48)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    dt = 1 / args.fps
    deltas = {"observation.point_cloud": [-dt, 0.0], "observation.state": [-dt, 0.0],
              "action": [dt * i for i in range(-1, 15)]}
    for r in range(args.repeats):
        dataset_queries.uninstall()
        before = ms_per_sample(args.root, deltas, args.samples)
        if not dataset_queries.install():
            raise SystemExit("this LeRobot is not 0.6.1: dataset_queries does not apply")
        after = ms_per_sample(args.root, deltas, args.samples)
        print(f"[{r + 1}/{args.repeats}] LeRobot's queries {before:.1f} ms/sample, single-column views {after:.1f} "
              f"ms/sample: {before / after:.1f}x", flush=True)


if __name__ == "__main__":
    main()
