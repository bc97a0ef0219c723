"""Coloured point clouds from RGB-D cameras, shared by the simulator, the real robot and the policy processor.

Everything is torch (CPU or GPU) and works in the robot-base frame (metres, z up). A cloud is ``(N, 6)`` float32
``[x, y, z, r, g, b]`` with rgb in ``[0, 1]``. Camera poses use OpenCV axes (x right, y down, z forward).
Rotating the scene about z commutes with every step here except the random choices of sampling (which do not
depend on the frame), so the pipeline respects the policy's SO(2) symmetry.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
from lerobot.utils.constants import OBS_IMAGES
from torch import Tensor

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "METRES_PER_DEPTH_UNIT",
    "OBS_POINT_CLOUD",
    "UR5E_WORKSPACE_MAX",
    "UR5E_WORKSPACE_MIN",
    "camera_names",
    "RGBDFrame",
    "add_depth_noise",
    "crop_to_workspace",
    "depth_to_points",
    "farthest_point_sampling",
    "fuse_point_cloud",
    "intrinsics_from_fovy",
    "mujoco_camera_intrinsics",
    "mujoco_camera_to_world",
    "project_points",
    "rgbd_camera_names",
    "rgbd_image_keys",
    "sample_points",
]

OBS_POINT_CLOUD = "observation.point_cloud"  # the LeRobot feature / batch key of a cloud (next to OBS_STATE)
METRES_PER_DEPTH_UNIT = {"m": 1.0, "mm": 1e-3}  # the units LeRobot decodes depth in (--dataset.depth_output_unit)
DEPTH_SUFFIX = "_depth"  # camera <name>'s depth is the image feature <name>_depth (the ur5e robot's convention)
DEFAULT_IMAGE_SIZE = (120, 160)  # (H, W) of the simulated RGB-D cameras, unless a suite sets its own
# The UR5e tabletop workspace (robot-base frame, metres; table top at z = 0): HEPConfig's default voxel grid, the
# simulated suite's crop box and the real robot's default crop box. x and y extents are equal (rotations about z).
UR5E_WORKSPACE_MIN = (0.3, -0.2, -0.02)
UR5E_WORKSPACE_MAX = (0.7, 0.2, 0.38)


def _t(x, dtype=torch.float32) -> Tensor:
    return x.to(dtype) if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x), dtype=dtype)


@dataclass
class RGBDFrame:
    """One camera frame: ``rgb`` (H, W, 3) uint8 (or float in [0, 1]) or None, ``depth`` (H, W) metres (NaN or
    <= 0 = invalid), ``intrinsics`` (3, 3) pinhole ``K``, ``cam_to_base`` (4, 4) OpenCV camera -> base."""

    rgb: np.ndarray | Tensor | None
    depth: np.ndarray | Tensor
    intrinsics: np.ndarray | Tensor
    cam_to_base: np.ndarray | Tensor


def depth_to_points(depth, intrinsics, cam_to_base, rgb=None, max_depth: float | None = None) -> Tensor:
    """Back-project a metric depth image into the base frame.

    Args:
        depth: (H, W) planar depth in metres. NaN, inf, <= 0 (and > ``max_depth`` when given) are dropped.
        intrinsics: (3, 3) ``K`` (fx, fy, cx, cy; pixel centres at integer coordinates, row 0 = top).
        cam_to_base: (4, 4) transform from OpenCV camera axes to the base frame.
        rgb: optional (H, W, 3) colours (uint8 0..255 or float 0..1) to attach to each point.
    Returns:
        (M, 3) float32 xyz, or (M, 6) ``[xyz, rgb in 0..1]`` when ``rgb`` is given; M = number of valid pixels.
    """
    depth = _t(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {tuple(depth.shape)}")
    k = _t(intrinsics, torch.float64)
    pose = _t(cam_to_base, torch.float64)
    h, w = depth.shape
    valid = torch.isfinite(depth) & (depth > 0)
    if max_depth is not None:
        valid &= depth <= max_depth
    v, u = torch.nonzero(valid, as_tuple=True)
    z = depth[v, u].to(torch.float64)
    x = (u.to(torch.float64) - k[0, 2]) * z / k[0, 0]
    y = (v.to(torch.float64) - k[1, 2]) * z / k[1, 1]
    cam = torch.stack([x, y, z], dim=-1)
    # einsum, not a BLAS matmul: multithreaded BLAS on tiny (M,3)@(3,3) products was measured 100x slower here.
    xyz = torch.einsum("ij,mj->mi", pose[:3, :3], cam) + pose[:3, 3]
    xyz = xyz.to(torch.float32)
    if rgb is None:
        return xyz
    rgb = torch.as_tensor(np.asarray(rgb)) if not isinstance(rgb, Tensor) else rgb
    if rgb.shape[:2] != (h, w):
        raise ValueError(f"rgb shape {tuple(rgb.shape)} does not match depth shape {(h, w)}")
    col = rgb[v, u].to(torch.float32)
    if not torch.is_floating_point(rgb):
        col = col / 255.0
    return torch.cat([xyz, col[:, :3]], dim=-1)


def check_workspace_box(bounds_min, bounds_max) -> None:
    """Raise ``ValueError`` unless both corners have 3 entries and ``bounds_min < bounds_max`` on every axis."""
    lo, hi = tuple(bounds_min), tuple(bounds_max)
    if len(lo) != 3 or len(hi) != 3 or any(b <= a for a, b in zip(lo, hi, strict=True)):
        raise ValueError(f"workspace_min {lo} must be below workspace_max {hi} on every axis")


def check_point_cloud_feature(input_features: Mapping, policy: str) -> None:
    """Raise ``ValueError`` naming the problem unless ``input_features`` has an ``(N, 6)`` ``OBS_POINT_CLOUD``."""
    cloud = input_features.get(OBS_POINT_CLOUD)
    if cloud is None:
        raise ValueError(
            f"{policy} needs a point-cloud input feature '{OBS_POINT_CLOUD}' of shape (N, 6); "
            f"got inputs {sorted(input_features)}"
        )
    if len(cloud.shape) != 2 or cloud.shape[1] != 6:
        raise ValueError(f"'{OBS_POINT_CLOUD}' must have shape (N, 6) [xyz, rgb], got {tuple(cloud.shape)}")


def rgbd_image_keys(camera: str) -> tuple[str, str]:
    """The feature keys ``(observation.images.<camera>, observation.images.<camera>_depth)`` of an RGB-D camera."""
    return f"{OBS_IMAGES}.{camera}", f"{OBS_IMAGES}.{camera}{DEPTH_SUFFIX}"


def rgbd_camera_names(keys: Iterable[str]) -> list[str]:
    """Names of the cameras with both an RGB and a depth image among ``keys`` (feature or batch keys), in order."""
    keys = list(keys)
    prefix = f"{OBS_IMAGES}."
    names = [k[len(prefix):] for k in keys if k.startswith(prefix) and not k.endswith(DEPTH_SUFFIX)]
    return [n for n in names if rgbd_image_keys(n)[1] in keys]


def crop_to_workspace(points: Tensor, bounds_min, bounds_max) -> Tensor:
    """Keep the rows of ``points`` (M, C>=3) whose xyz lies inside the closed box ``[bounds_min, bounds_max]``."""
    lo = _t(bounds_min).to(points.device)
    hi = _t(bounds_max).to(points.device)
    xyz = points[:, :3]
    inside = ((xyz >= lo) & (xyz <= hi)).all(dim=-1)
    return points[inside]


def farthest_point_sampling(xyz: Tensor, num_points: int, generator: torch.Generator | None = None) -> Tensor:
    """Indices (..., num_points) of a farthest-point subset of ``xyz`` (..., M, 3), batched over leading dims.

    Starts from a random point (``generator``), then repeatedly takes the point farthest from the chosen set. The
    greedy loop is inherently sequential and its per-iteration overhead, not arithmetic, dominates at these sizes,
    so it runs in NumPy (about 7x less overhead per call than torch) with three calls per iteration: the squared
    distances to the newest point q, ``|p|^2 - 2 p.q + |q|^2``, are one product of the point's row
    ``[-2q, 1, |q|^2]`` with the fixed (5, M) matrix ``[p; |p|^2; 1]``, then a running minimum and its argmax
    (4,096 -> 1,024 points: about 4 ms). Requires ``num_points <= M``. Translating or rotating the cloud keeps the
    choice up to float rounding ties.
    """
    *batch, m, _ = xyz.shape
    if num_points > m:
        raise ValueError(f"farthest_point_sampling: asked for {num_points} points from a cloud of {m}")
    flat = xyz.detach().reshape(-1, m, 3).cpu().to(torch.float32).numpy()
    starts = torch.randint(m, (flat.shape[0],), generator=generator).tolist()
    out = np.empty((flat.shape[0], num_points), dtype=np.int64)
    ones = np.ones((m, 1), dtype=np.float32)
    for chosen, pts, i in zip(out, flat, starts, strict=True):
        pts = pts - pts.mean(0)  # centred: smaller norms, less cancellation in the expansion
        norms = np.einsum("ij,ij->i", pts, pts)[:, None]
        # (5, M) contiguous: a row-vector times this matrix was measured 1.4x faster than the (M, 5) one times a vector
        points_side = np.ascontiguousarray(np.concatenate([pts, norms, ones], axis=1).T)
        query_side = np.concatenate([-2.0 * pts, ones, norms], axis=1)
        min_d = np.full(m, np.inf, dtype=np.float32)
        d = np.empty_like(min_d)
        for k in range(num_points):
            chosen[k] = i
            np.dot(query_side[i], points_side, out=d)
            np.minimum(min_d, d, out=min_d)
            i = min_d.argmax()
    return torch.from_numpy(out).to(xyz.device).reshape(*batch, num_points)


def sample_points(points: Tensor, num_points: int, generator: torch.Generator | None = None,
                  method: str = "fps", max_fps_input: int | None = 4) -> Tensor:
    """Resample a cloud (M, C) to exactly ``num_points`` rows.

    ``method="fps"``: farthest-point sampling (even coverage; before FPS the cloud is randomly thinned to
    ``max_fps_input * num_points`` points, which roughly halves the cost with no visible loss; ``None`` = no thinning).
    ``method="random"``: uniform without replacement. When M < num_points every point is kept and random ones are
    repeated to fill up. Raises ValueError on an empty cloud.
    """
    m = points.shape[0]
    if m == 0:
        raise ValueError("sample_points: the point cloud is empty (nothing valid inside the crop box?)")
    if method not in ("fps", "random"):
        raise ValueError(f"sample_points: unknown method {method!r} (use 'fps' or 'random')")
    if m <= num_points:
        extra = torch.randint(m, (num_points - m,), generator=generator).to(points.device)
        return torch.cat([points, points[extra]], dim=0)
    if method == "random":
        idx = torch.randperm(m, generator=generator)[:num_points].to(points.device)
        return points[idx]
    if max_fps_input is not None and m > max_fps_input * num_points:
        keep = torch.randperm(m, generator=generator)[: max_fps_input * num_points].to(points.device)
        points = points[keep]
    idx = farthest_point_sampling(points[:, :3], num_points, generator)
    return points[idx]


def fuse_point_cloud(frames: Iterable, bounds_min, bounds_max, num_points: int = 1024,
                     generator: torch.Generator | None = None, method: str = "fps",
                     max_depth: float | None = None) -> Tensor:
    """Fuse several RGB-D frames into one coloured cloud cropped to the workspace box.

    Args:
        frames: iterable of :class:`RGBDFrame`, ``(rgb, depth, intrinsics, cam_to_base)`` tuples or dicts with
            those keys (``rgb`` may be None: colour is then 0.5 grey).
        bounds_min, bounds_max: (3,) crop box in the base frame.
        num_points: output size N.
        generator: torch generator for the random parts of sampling (reproducible clouds).
        method: ``"fps"`` or ``"random"`` (see :func:`sample_points`).
    Returns:
        (N, 6) float32 ``[x, y, z, r, g, b]``, rgb in [0, 1], on the CPU.
    Raises:
        ValueError: when no frame is given or no valid point lies inside the box.
    """
    clouds = []
    n_frames = 0
    for f in frames:
        n_frames += 1
        if isinstance(f, Mapping):
            f = RGBDFrame(f.get("rgb"), f["depth"], f["intrinsics"], f["cam_to_base"])
        elif not isinstance(f, RGBDFrame):
            f = RGBDFrame(*f)
        pts = depth_to_points(f.depth, f.intrinsics, f.cam_to_base, rgb=f.rgb, max_depth=max_depth)
        if pts.shape[1] == 3:
            pts = torch.cat([pts, torch.full_like(pts, 0.5)], dim=-1)
        clouds.append(crop_to_workspace(pts, bounds_min, bounds_max))
    if n_frames == 0:
        raise ValueError("fuse_point_cloud: no camera frames given")
    cloud = torch.cat(clouds, dim=0)
    if cloud.shape[0] == 0:
        raise ValueError(
            f"fuse_point_cloud: empty point cloud after cropping to [{list(bounds_min)}, {list(bounds_max)}] "
            f"({n_frames} frames): check the camera extrinsics, the depth units (metres) and the crop box"
        )
    return sample_points(cloud, num_points, generator, method).to(torch.float32).contiguous()


def add_depth_noise(depth, generator: torch.Generator | None = None, axial_coeff: float = 0.0019,
                    hole_fraction: float = 0.01, hole_size: int = 6, edge_threshold: float = 0.03,
                    edge_dropout: float = 0.5) -> Tensor:
    """RealSense-D455-like corruption of a perfect depth map (H, W) metres; invalid pixels become NaN.

    - axial noise with std ``axial_coeff * z**2`` (stereo error grows with z^2; 0.0019 = subpixel 0.08 /
      (f 447 px * baseline 95 mm) gives ~2 mm at 1 m, in line with the datasheet's <2% at 4 m);
    - holes: ~``hole_fraction`` of the image dropped in ``hole_size``-pixel blobs (textureless / specular spots);
    - depth edges: pixels next to a jump larger than ``edge_threshold`` m dropped with prob ``edge_dropout``
      (stereo occlusion shadows / flying pixels).
    """
    d = _t(depth).clone()
    h, w = d.shape
    noisy = d + torch.randn(d.shape, generator=generator) * axial_coeff * d.nan_to_num(0.0) ** 2
    if hole_fraction > 0:
        gh, gw = math.ceil(h / hole_size), math.ceil(w / hole_size)
        blobs = torch.rand(gh, gw, generator=generator) < hole_fraction
        blobs = blobs.repeat_interleave(hole_size, 0).repeat_interleave(hole_size, 1)[:h, :w]
        noisy[blobs] = float("nan")
    if edge_dropout > 0:
        dz = torch.zeros_like(d, dtype=torch.bool)
        gx = (d[:, 1:] - d[:, :-1]).abs() > edge_threshold
        gy = (d[1:, :] - d[:-1, :]).abs() > edge_threshold
        dz[:, 1:] |= gx
        dz[:, :-1] |= gx
        dz[1:, :] |= gy
        dz[:-1, :] |= gy
        drop = dz & (torch.rand(d.shape, generator=generator) < edge_dropout)
        noisy[drop] = float("nan")
    return noisy


def camera_names(cameras) -> tuple[str, ...]:
    """Camera names from a comma-separated string, an iterable of names or ``None`` (no cameras)."""
    if cameras is None:
        return ()
    if isinstance(cameras, str):
        return tuple(c.strip() for c in cameras.split(",") if c.strip())
    return tuple(cameras)


def intrinsics_from_fovy(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole ``K`` (3, 3) of a camera with vertical field of view ``fovy_deg`` and square pixels (MuJoCo's model:
    ``fy = H / (2 tan(fovy / 2))``, principal point at the image centre, pixel centres at integer coordinates)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


_OPENCV_FROM_MUJOCO_CAM = np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up


def mujoco_camera_intrinsics(model, camera: str, height: int, width: int) -> np.ndarray:
    """Pinhole ``K`` (3, 3) of a fixed MuJoCo camera rendered at ``height`` x ``width`` (``model``: an
    ``mujoco.MjModel``; duck-typed, so this module does not import mujoco)."""
    return intrinsics_from_fovy(float(model.camera(camera).fovy[0]), height, width)


def mujoco_camera_to_world(model, data, camera: str) -> np.ndarray:
    """(4, 4) transform from OpenCV camera axes (x right, y down, z forward) to MuJoCo's world frame for a camera of
    ``model`` in the state ``data`` (``mujoco.MjData`` after ``mj_forward``)."""
    cam = model.camera(camera).id
    t = np.eye(4)
    t[:3, :3] = data.cam_xmat[cam].reshape(3, 3) @ _OPENCV_FROM_MUJOCO_CAM
    t[:3, 3] = data.cam_xpos[cam]
    return t


def project_points(xyz, intrinsics, cam_to_base) -> Tensor:
    """Project base-frame points (M, 3) to pixels: returns (M, 3) ``[u, v, depth]`` (u = column, v = row)."""
    xyz = _t(xyz, torch.float64)
    pose = _t(cam_to_base, torch.float64)
    k = _t(intrinsics, torch.float64)
    cam = torch.einsum("ji,mj->mi", pose[:3, :3], xyz - pose[:3, 3])  # R^T (p - t)
    u = k[0, 0] * cam[:, 0] / cam[:, 2] + k[0, 2]
    v = k[1, 1] * cam[:, 1] / cam[:, 2] + k[1, 2]
    return torch.stack([u, v, cam[:, 2]], dim=-1)
