"""Convert a recorded ``ur5e`` dataset (RGB + depth + state + action) into a HEP training dataset.

    python -m lerobot_hep.real.to_point_cloud --src data/ur5e_raw --dst data/ur5e_hep \
        --calibration calib/extrinsics.json [--num_points 4096] [--keep_images]

For every frame, each camera ``observation.images.<name>`` + ``observation.images.<name>_depth`` (decoded as
lerobot-train decodes it, in millimetres, then scaled to metres) is back-projected with the calibration's intrinsics
and ``cam_to_base`` (matched by camera name) and all cameras are fused by ``lerobot_hep.pointcloud.fuse_point_cloud``
(the code path the simulator uses), cropped to the workspace box (``--workspace_min/max``, default the HEP policy's
default grid) and resampled to ``num_points``: :func:`frame_point_cloud`, which the on-the-fly processor step
(``point_cloud_step.py``, ``--policy.point_cloud_calibration_path``) runs too, so both give the same cloud for the
same frame and seed. The output has ``observation.point_cloud`` (N, 6), ``observation.state``, ``action`` (and the
RGB videos with ``--keep_images``), episode by episode, tasks preserved; train it with
``lerobot-train --policy.type=hep --dataset.repo_id=<dst_repo_id> --dataset.root=<dst>``.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import Tensor

from lerobot_hep.pointcloud import (
    METRES_PER_DEPTH_UNIT,
    OBS_POINT_CLOUD,
    UR5E_WORKSPACE_MAX,
    UR5E_WORKSPACE_MIN,
    RGBDFrame,
    fuse_point_cloud,
    rgbd_camera_names,
    rgbd_image_keys,
)

from .calibration import Calibration, load_calibration
from .errors import CalibrationError

logger = logging.getLogger(__name__)
MIN_EPISODE_FRAMES = 2  # shorter episodes are left out of the converted dataset, with a warning (convert)
MIN_DEPTH_M = 0.1  # depth kept for fusion, metres: nearer pixels are invalid (0 mm decodes to the quantizer's minimum)
MAX_DEPTH_M = 3.0  # farther pixels are dropped (beyond a D455's useful range on a table top)


def check_cameras_calibrated(cameras: list[str], calib: Calibration, source: str = "the calibration") -> None:
    """Raise ``CalibrationError`` naming every camera of ``cameras`` that has no entry in ``calib`` (by name) and
    listing the calibrated ones; ``source`` says where the calibration came from (a file path)."""
    calibrated = sorted(c.name for c in calib.cameras.values())
    missing = [n for n in cameras if n not in calibrated]
    if missing:
        raise CalibrationError(f"camera(s) {missing} of the recording have no entry in {source} (calibrated cameras: "
                               f"{calibrated}): calibrate them or record without them")


def frame_generator(seed: int, index: int) -> torch.Generator:
    """The generator that samples the cloud of dataset frame ``index``: the converter and the on-the-fly processor
    step draw the same points for the same frame and seed."""
    return torch.Generator().manual_seed(seed * 2**32 + index)


def frame_point_cloud(images: Mapping[str, Tensor], index: int, cameras: list[str], calib: Calibration,
                      num_points: int, bounds_min, bounds_max, seed: int = 0, depth_unit: str = "mm",
                      min_depth: float = MIN_DEPTH_M, max_depth: float = MAX_DEPTH_M) -> Tensor:
    """(num_points, 6) float32 cloud (base frame, metres; rgb in [0, 1]) of dataset frame ``index``.

    ``images`` holds, per camera ``<name>`` of ``cameras``, ``observation.images.<name>`` (3, H, W) RGB in [0, 1]
    and ``observation.images.<name>_depth`` (1, H, W) planar depth in ``depth_unit`` ("m" or "mm"), as
    LeRobotDataset decodes them. Each camera is back-projected with the calibration's intrinsics and
    ``cam_to_base`` (matched by name), depth outside ``[min_depth, max_depth]`` metres is dropped, and
    ``fuse_point_cloud`` crops the union to the box and farthest-point samples it with
    ``frame_generator(seed, index)``. Raises ``ValueError`` naming the frame and camera for a depth image without
    a valid pixel (a dropped frame: all NaN, zero or out of range; also the symptom of a wrong ``depth_unit``) and
    naming the frame for a cloud left empty by the crop; ``CalibrationError`` for an uncalibrated camera or one
    without intrinsics.
    """
    frames = []
    for name in cameras:
        rgb_key, depth_key = rgbd_image_keys(name)
        c = calib.by_name(name)
        if c.intrinsics is None:
            raise CalibrationError(f"calibration of camera {name!r} has no intrinsics: recalibrate or add them")
        rgb = images[rgb_key].permute(1, 2, 0).float()
        depth = images[depth_key][0].float() * METRES_PER_DEPTH_UNIT[depth_unit]
        if tuple(depth.shape) != tuple(c.image_size):
            raise ValueError(f"camera {name!r}: recorded {tuple(depth.shape)} images, calibration intrinsics are for "
                             f"{tuple(c.image_size)}")
        valid = (depth >= min_depth) & (depth <= max_depth)  # False for NaN
        if not bool(valid.any()):
            finite = images[depth_key][torch.isfinite(images[depth_key])]
            seen = f"{float(finite.min()):.4g}..{float(finite.max()):.4g} {depth_unit}" if finite.numel() else "all NaN"
            raise ValueError(f"frame {index}, camera {name!r}: no depth pixel in [{min_depth}, {max_depth}] m "
                             f"(decoded depth {seen}): a dropped depth frame, or depth decoded in another unit than "
                             f"{depth_unit!r} (lerobot-train's --dataset.depth_output_unit)")
        frames.append(RGBDFrame(rgb, torch.where(valid, depth, 0.0), c.intrinsics, c.cam_to_base))
    try:
        return fuse_point_cloud(frames, bounds_min, bounds_max, num_points, frame_generator(seed, index))
    except ValueError as e:  # e.g. the crop left nothing: say which frame
        raise ValueError(f"frame {index} (cameras {cameras}): {e}") from e


def convert(src: str | Path, dst: str | Path, calibration: str | Path | Calibration, num_points: int = 1024,
            src_repo_id: str = "local/ur5e_raw", dst_repo_id: str = "local/ur5e_hep", bounds_min=UR5E_WORKSPACE_MIN,
            bounds_max=UR5E_WORKSPACE_MAX, keep_images: bool = False, seed: int = 0, min_depth: float = MIN_DEPTH_M,
            max_depth: float = MAX_DEPTH_M):
    """Write the converted dataset to ``dst`` and return it (a finalized LeRobotDataset)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    source = str(calibration) if not isinstance(calibration, Calibration) else "the calibration"
    calib = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    src_ds = LeRobotDataset(src_repo_id, root=src)  # depth in LeRobot's default unit, as lerobot-train decodes it
    feats = src_ds.meta.features
    cameras = rgbd_camera_names(feats)
    if not cameras:
        raise ValueError(f"{src} has no RGB + depth camera pairs (features: {sorted(feats)})")
    check_cameras_calibrated(cameras, calib, source)  # fail before any work
    depth_unit = src_ds.depth_output_unit
    out_feats = {
        OBS_POINT_CLOUD: {"dtype": "float32", "shape": (num_points, 6), "names": None},
        "observation.state": dict(feats["observation.state"]),
        "action": dict(feats["action"]),
    }
    rgb_keys = [rgbd_image_keys(name)[0] for name in cameras]
    if keep_images:
        for key in rgb_keys:
            out_feats[key] = {k: v for k, v in feats[key].items() if k in ("dtype", "shape", "names")}
    lengths = dict(zip(src_ds.meta.episodes["episode_index"], src_ds.meta.episodes["length"], strict=True))
    # LeRobot 0.6.1 leaves a one-frame episode's statistics of an (N, 6) feature unreduced over the points, and
    # saving the next episode then fails; one frame holds no motion to learn from either
    if all(n < MIN_EPISODE_FRAMES for n in lengths.values()):
        raise ValueError(f"{src}: every episode has fewer than {MIN_EPISODE_FRAMES} frames ({sorted(lengths.values())})"
                         ": nothing to convert")
    for ep in sorted(e for e, n in lengths.items() if n < MIN_EPISODE_FRAMES):
        logger.warning("episode %d of %s has %d frame(s), fewer than %d: not converted (the recording keeps it)", ep,
                       src, lengths[ep], MIN_EPISODE_FRAMES)
    dst_ds = LeRobotDataset.create(dst_repo_id, src_ds.fps, features=out_feats, root=dst,
                                   robot_type=src_ds.meta.robot_type, use_videos=keep_images)
    ep_index = src_ds.hf_dataset["episode_index"]
    try:
        current = None
        for i in range(len(src_ds)):
            ep = int(ep_index[i])
            if lengths[ep] < MIN_EPISODE_FRAMES:
                continue
            item = src_ds[i]
            if current is not None and ep != current:
                dst_ds.save_episode()
            current = ep
            cloud = frame_point_cloud(item, int(item["index"]), cameras, calib, num_points, bounds_min, bounds_max,
                                      seed, depth_unit, min_depth, max_depth)
            frame = {
                OBS_POINT_CLOUD: cloud.numpy(),
                "observation.state": item["observation.state"].numpy(),
                "action": item["action"].numpy(),
                "task": item["task"],
            }
            if keep_images:
                for key in rgb_keys:
                    frame[key] = (item[key].permute(1, 2, 0) * 255).round().to(torch.uint8).numpy()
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
    p.add_argument("--min_depth", type=float, default=MIN_DEPTH_M, help="metres")
    p.add_argument("--max_depth", type=float, default=MAX_DEPTH_M, help="metres")
    p.add_argument("--keep_images", action="store_true", help="also copy the RGB videos")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    convert(a.src, a.dst, a.calibration, a.num_points, a.src_repo_id, a.dst_repo_id, tuple(a.workspace_min),
            tuple(a.workspace_max), a.keep_images, a.seed, a.min_depth, a.max_depth)


if __name__ == "__main__":
    main()
