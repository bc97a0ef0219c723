"""Generate simulated expert demos, load them as a LeRobotDataset and look at one episode's keyframes.

    python examples/1_generate_demos.py [--task pick_lift] [--episodes 4] [--root outputs/examples/demos]

The same generator is ``python -m lerobot_hep.envs.generate`` on the command line. Each frame holds the fused,
cropped point cloud ``observation.point_cloud`` (N, 6) (xyz in metres in the robot-base frame, rgb in [0, 1]), the
end-effector state ``observation.state`` and the absolute action (both ``pose10``: xyz, 6-D rotation, gripper).
HEP's high level is trained on the keypose of the next keyframe (a gripper change or a pause of the arm).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hep.envs.generate import generate
from lerobot_hep.policy.keyframes import KeyframeTable


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pick_lift")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--num-points", type=int, default=1024)
    parser.add_argument("--root", type=Path, default=Path("outputs/examples/demos"))
    args = parser.parse_args(argv)

    # Scripted expert episodes; failed attempts are retried with new seeds, only successes are written.
    root = generate(args.task, args.episodes, args.root, workers=1, num_points=args.num_points, video_cameras="",
                    overwrite=True)
    dataset = LeRobotDataset(f"local/{args.task}", root=root)
    print(f"{dataset.num_episodes} episodes, {dataset.num_frames} frames at {dataset.fps} fps in {root}")
    for key, feature in dataset.features.items():
        print(f"  {key}: {feature['dtype']} {tuple(feature['shape'])}")

    frame = dataset[0]
    cloud = frame["observation.point_cloud"]
    print(f"frame 0: cloud xyz from {cloud[:, :3].min(0).values.tolist()} to {cloud[:, :3].max(0).values.tolist()}")
    print(f"frame 0: state xyz {frame['observation.state'][:3].tolist()}, gripper {frame['action'][-1].item():.2f}")

    # Keyframes: found once per dataset from the low-dimensional columns (cached under <root>/hep_keyframes).
    table = KeyframeTable.from_dataset_root(root)
    keyframes = table.keyframes[0]
    print(f"episode 0: keyframes at steps {keyframes}")
    for step in keyframes:
        print(f"  step {step}: keypose xyz {table.actions[step, :3].tolist()}, gripper {table.actions[step, -1]:.2f}")


if __name__ == "__main__":
    main()
