"""Cost per training sample of fusing the point cloud on the fly (``--policy.point_cloud_calibration_path``).

    OMP_NUM_THREADS=1 python benchmarks/bench_rgbd_point_cloud.py [--height 480 --width 640] [--num-points 4096]

Renders one observation of the simulated ur5e (the pick_lift scene, three RGB-D cameras at ``--height x --width``,
depth in millimetres as lerobot-record stores it), makes a batch of ``--frames`` copies of it in the layout
lerobot-train hands to the preprocessor (RGB (B, 3, H, W) in [0, 1], depth (B, 1, H, W) mm, distinct frame
indices), and times the fusion step (``hep_rgbd_point_cloud_processor``: back-projection, crop, farthest-point
sampling to ``--num-points``, HEPConfig's default) ``--repeats`` times. Prints milliseconds per frame (median and
best over the repeats), the points inside the crop box before sampling, the torch thread count and the load average,
so the figure can be read against the machine's state. The step runs in the training process, serially, so a batch
of B frames adds about B times this to every training step.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402
from lerobot.processor import TransitionKey, create_transition  # noqa: E402

from lerobot_hep.pointcloud import OBS_POINT_CLOUD, crop_to_workspace, depth_to_points, rgbd_image_keys  # noqa: E402
from lerobot_hep.policy.configuration_hep import HEPConfig  # noqa: E402


def sim_observation(height: int, width: int, calibration_out: Path) -> dict[str, torch.Tensor]:
    """One frame of the three sim cameras as dataset tensors, and their exact calibration written to a file."""
    from lerobot_hep.real.calibration import save_calibration
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.sim_backends import ground_truth_calibration
    from lerobot_hep.real.ur5e import UR5e

    with tempfile.TemporaryDirectory() as cal_dir:
        robot = UR5e(UR5eConfig(backend="sim", calibration_dir=Path(cal_dir), sim_image_height=height,
                                sim_image_width=width))
        with robot:
            obs = robot.get_observation()
            save_calibration(ground_truth_calibration(robot.cameras), calibration_out)
    frame = {}
    for name in robot.cameras:
        rgb_key, depth_key = rgbd_image_keys(name)
        frame[rgb_key] = torch.from_numpy(obs[name]).permute(2, 0, 1).float() / 255.0
        frame[depth_key] = torch.from_numpy(obs[f"{name}_depth"].astype("float32")).permute(2, 0, 1)
    return frame


def points_in_box(frame: dict, step) -> int:
    """Valid depth pixels of all cameras that fall inside the crop box (what the sampling starts from)."""
    total = 0
    for c in step.calibration.cameras.values():
        rgb_key, depth_key = rgbd_image_keys(c.name)
        depth = frame[depth_key][0] / 1000.0
        depth = torch.where((depth >= step.min_depth) & (depth <= step.max_depth), depth, 0.0)
        xyz = depth_to_points(depth, c.intrinsics, c.cam_to_base)
        total += crop_to_workspace(xyz, step.workspace_min, step.workspace_max).shape[0]
    return total


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--num-points", type=int, default=HEPConfig.num_points)
    p.add_argument("--frames", type=int, default=8, help="frames per timed batch")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)

    from lerobot_hep.real.point_cloud_step import RGBDPointCloudProcessorStep

    with tempfile.TemporaryDirectory() as tmp:
        calibration = Path(tmp) / "extrinsics.json"
        frame = sim_observation(a.height, a.width, calibration)
        config = HEPConfig(device="cpu")
        step = RGBDPointCloudProcessorStep(str(calibration), tuple(config.workspace_min),
                                           tuple(config.workspace_max), a.num_points)
        batch = {key: value.unsqueeze(0).expand(a.frames, *value.shape).clone() for key, value in frame.items()}
        in_box = points_in_box(frame, step)
        per_frame = []
        for r in range(a.repeats):
            index = torch.arange(r * a.frames, (r + 1) * a.frames)
            transition = create_transition(observation=dict(batch), complementary_data={"index": index})
            start = time.perf_counter()
            cloud = step(transition)[TransitionKey.OBSERVATION][OBS_POINT_CLOUD]
            per_frame.append((time.perf_counter() - start) * 1000 / a.frames)
    assert cloud.shape == (a.frames, a.num_points, 6)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"on-the-fly fusion, 3 cameras {a.height}x{a.width}, {in_box} points in the box -> {a.num_points}: "
          f"{statistics.median(per_frame):.1f} ms per frame (median of {a.repeats} batches of {a.frames}; best "
          f"{min(per_frame):.1f} ms); torch threads {torch.get_num_threads()}, {os.cpu_count()} CPUs, "
          f"load average {load}")


if __name__ == "__main__":
    main()
