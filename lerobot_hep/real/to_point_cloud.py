"""Convert a recorded ``ur5e`` dataset (RGB + depth + state + action) into a HEP training dataset.

    python -m lerobot_hep.real.to_point_cloud --src data/ur5e_raw --dst data/ur5e_hep \
        --calibration calib/extrinsics.json [--num_points 4096] [--keep_images]

For every frame, each camera ``observation.images.<name>`` + ``observation.images.<name>_depth`` (decoded to metres)
is back-projected with the calibration's intrinsics and ``cam_to_base`` (matched by camera name) and all cameras are
fused by ``lerobot_hep.pointcloud.fuse_point_cloud`` (the code path the simulator uses), cropped to the workspace
box (``--workspace_min/max``, default the HEP policy's default grid) and resampled to ``num_points``. The output has
``observation.point_cloud`` (N, 6), ``observation.state``, ``action`` (and the RGB videos with ``--keep_images``),
episode by episode, tasks preserved; train it with
``lerobot-train --policy.type=hep --dataset.repo_id=<dst_repo_id> --dataset.root=<dst>``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import torch
from lerobot.utils.constants import OBS_IMAGES

from lerobot_hep.pointcloud import OBS_POINT_CLOUD, UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN

from .calibration import Calibration, load_calibration

logger = logging.getLogger(__name__)
IMG = f"{OBS_IMAGES}."


def rgbd_cameras(features: dict) -> list[str]:
    """Camera names that have both an RGB and a ``_depth`` image feature."""
    names = [k[len(IMG):] for k in features if k.startswith(IMG) and not k.endswith("_depth")]
    return [n for n in names if f"{IMG}{n}_depth" in features]


def frame_point_cloud(item: dict, cameras: list[str], calib: Calibration, num_points: int, bounds_min, bounds_max,
                      generator: torch.Generator, min_depth: float = 0.1, max_depth: float = 3.0) -> np.ndarray:
    """(N, 6) cloud of one dataset item (tensors as LeRobotDataset returns them: images (3, H, W) in [0, 1], depth
    (1, H, W) metres)."""
    from lerobot_hep.pointcloud import RGBDFrame, fuse_point_cloud

    frames = []
    for name in cameras:
        c = calib.by_name(name)
        rgb = item[f"{IMG}{name}"].permute(1, 2, 0).float()
        depth = item[f"{IMG}{name}_depth"][0].float().clone()
        if c.intrinsics is None:
            raise ValueError(f"calibration of camera {name!r} has no intrinsics: recalibrate or add them")
        if tuple(depth.shape) != tuple(c.image_size):
            raise ValueError(f"camera {name!r}: recorded {tuple(depth.shape)} images, calibration intrinsics are for "
                             f"{tuple(c.image_size)}")
        depth[(depth < min_depth) | (depth > max_depth)] = 0.0  # 0 mm decodes to the quantizer's depth_min
        frames.append(RGBDFrame(rgb, depth, c.intrinsics, c.cam_to_base))
    return fuse_point_cloud(frames, bounds_min, bounds_max, num_points, generator).numpy()


def convert(src: str | Path, dst: str | Path, calibration: str | Path | Calibration, num_points: int = 1024,
            src_repo_id: str = "local/ur5e_raw", dst_repo_id: str = "local/ur5e_hep", bounds_min=UR5E_WORKSPACE_MIN,
            bounds_max=UR5E_WORKSPACE_MAX, keep_images: bool = False, seed: int = 0, min_depth: float = 0.1,
            max_depth: float = 3.0):
    """Write the converted dataset to ``dst`` and return it (a finalized LeRobotDataset)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    calib = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    src_ds = LeRobotDataset(src_repo_id, root=src, depth_output_unit="m")
    feats = src_ds.meta.features
    cameras = rgbd_cameras(feats)
    if not cameras:
        raise ValueError(f"{src} has no RGB + depth camera pairs (features: {sorted(feats)})")
    for name in cameras:
        calib.by_name(name)  # fail before any work when a camera is not calibrated
    out_feats = {
        OBS_POINT_CLOUD: {"dtype": "float32", "shape": (num_points, 6), "names": None},
        "observation.state": dict(feats["observation.state"]),
        "action": dict(feats["action"]),
    }
    if keep_images:
        for name in cameras:
            out_feats[f"{IMG}{name}"] = {k: v for k, v in feats[f"{IMG}{name}"].items()
                                         if k in ("dtype", "shape", "names")}
    dst_ds = LeRobotDataset.create(dst_repo_id, src_ds.fps, features=out_feats, root=dst,
                                   robot_type=src_ds.meta.robot_type, use_videos=keep_images)
    gen = torch.Generator().manual_seed(seed)
    ep_index = src_ds.hf_dataset["episode_index"]
    try:
        current = None
        for i in range(len(src_ds)):
            item = src_ds[i]
            ep = int(ep_index[i])
            if current is not None and ep != current:
                dst_ds.save_episode()
            current = ep
            frame = {
                OBS_POINT_CLOUD: frame_point_cloud(item, cameras, calib, num_points, bounds_min, bounds_max, gen,
                                                   min_depth, max_depth),
                "observation.state": item["observation.state"].numpy(),
                "action": item["action"].numpy(),
                "task": item["task"],
            }
            if keep_images:
                for name in cameras:
                    image = item[f"{IMG}{name}"].permute(1, 2, 0)
                    frame[f"{IMG}{name}"] = (image * 255).round().to(torch.uint8).numpy()
            dst_ds.add_frame(frame)
        if current is not None:
            dst_ds.save_episode()
    finally:
        dst_ds.finalize()
    logger.info("wrote %d episodes, %d frames with %d-point clouds to %s", dst_ds.meta.total_episodes,
                dst_ds.meta.total_frames, num_points, dst)
    return dst_ds


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", required=True, help="root folder of the recorded dataset")
    p.add_argument("--dst", required=True, help="root folder of the new dataset (must not exist)")
    p.add_argument("--calibration", required=True, help="camera extrinsics JSON")
    p.add_argument("--src_repo_id", default="local/ur5e_raw")
    p.add_argument("--dst_repo_id", default="local/ur5e_hep")
    p.add_argument("--num_points", type=int, default=1024)
    p.add_argument("--workspace_min", type=float, nargs=3, default=UR5E_WORKSPACE_MIN)
    p.add_argument("--workspace_max", type=float, nargs=3, default=UR5E_WORKSPACE_MAX)
    p.add_argument("--min_depth", type=float, default=0.1)
    p.add_argument("--max_depth", type=float, default=3.0)
    p.add_argument("--keep_images", action="store_true", help="also copy the RGB videos")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    convert(a.src, a.dst, a.calibration, a.num_points, a.src_repo_id, a.dst_repo_id, tuple(a.workspace_min),
            tuple(a.workspace_max), a.keep_images, a.seed, a.min_depth, a.max_depth)


if __name__ == "__main__":
    main()
