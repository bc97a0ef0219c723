"""Log HEP episodes to rerun: point cloud, end-effector pose and path, keyframes, keypose heatmap, action chunks.

Two layers:

* pure numpy helpers (no rerun): :func:`cloud_arrays`, :func:`pose_frame`, :func:`heatmap_voxels`,
  :func:`heat_colours`, :func:`episode_keyframes`. They hold every numerical decision (what is drawn where, in
  which colour) and are unit-tested;
* ``log_*`` functions that hand those arrays to a ``rerun.RecordingStream`` (imported lazily).

Entity layout (robot-base frame, metres, z up; everything time-varying is on the ``frame`` sequence timeline):

=============================  ===========================================================================
``world/workspace``            static box of the policy's workspace grid
``world/point_cloud``          ``Points3D`` coloured cloud of the current frame
``world/ee``                   ``Arrows3D`` of the end-effector axes (x red, y green, z blue)
``world/trajectory/<name>``    ``LineStrips3D`` of the gripper path (``state``: measured, ``action``: targets)
``world/keyframes``            labelled ``Points3D`` at the discovered keyposes (translation of the action)
``world/policy/heatmap``       ``Boxes3D`` at voxels whose keypose probability passes the threshold
``world/policy/keypose``       ``Points3D`` at the argmax voxel centre and the (refined) predicted keypose
``world/policy/keypose_yaw``   ``Arrows3D`` from the keypose along the planned end-effector x axis (its yaw, when
                               the high level learns one: ``keypose_yaw_symmetry``)
``world/policy/action_chunk``  ``LineStrips3D`` + ``Points3D`` of the predicted action positions
``cameras/<name>``             ``Image`` per camera
``plots/<name>``               ``Scalars`` (gripper state / command, max keypose probability)
=============================  ===========================================================================
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import rerun as rr

TIMELINE = "frame"
AXIS_COLOURS = np.array([[230, 40, 40, 255], [40, 200, 40, 255], [50, 90, 240, 255]], dtype=np.uint8)
# Piecewise-linear "hot" map from probability (normalized to the max) to RGB: dark red -> red -> yellow -> white.
_HEAT_STOPS = np.array([0.0, 0.35, 0.75, 1.0])
_HEAT_RGB = np.array([[90, 0, 40], [230, 30, 20], [255, 210, 0], [255, 255, 230]], dtype=np.float64)


def _rr():
    import rerun as rr

    return rr


def _np(x) -> np.ndarray:
    """Tensor / array-like -> numpy (detached, on the CPU)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().float().numpy()
    return np.asarray(x)


# ------------------------------------------------------------------------------------------------ pure helpers
def cloud_arrays(cloud) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 6)`` cloud ``[xyz, rgb in 0..1]`` -> ``(xyz (N, 3) float32, rgb (N, 3) uint8)``.

    Rows with a non-finite coordinate are dropped (a sensor hole must not break the viewer's bounding box).
    """
    cloud = _np(cloud).reshape(-1, _np(cloud).shape[-1])
    if cloud.shape[-1] < 3:
        raise ValueError(f"a point cloud needs at least xyz columns, got shape {cloud.shape}")
    cloud = cloud[np.isfinite(cloud[:, :3]).all(axis=1)]
    xyz = cloud[:, :3].astype(np.float32)
    if cloud.shape[-1] >= 6:
        rgb = np.clip(np.rint(cloud[:, 3:6] * 255.0), 0, 255).astype(np.uint8)
    else:
        rgb = np.full((len(xyz), 3), 200, dtype=np.uint8)
    return xyz, rgb


def pose_frame(pose) -> tuple[np.ndarray, np.ndarray, float]:
    """A pose vector -> ``(position (3,), rotation (3, 3), gripper)``.

    ``pose10`` ``[x, y, z, R00, R10, R01, R11, R02, R12, gripper]`` (``lerobot_hep.policy.geometry``): the two stored
    rows are orthonormalized symmetrically (as ``rot6d_to_matrix``) and the third row is their cross product.
    ``xyz_gripper`` (4 entries): identity rotation.
    """
    v = _np(pose).astype(np.float64).reshape(-1)
    if v.shape[0] == 4:
        return v[:3].copy(), np.eye(3), float(v[3])
    if v.shape[0] != 10:
        raise ValueError(f"expected a pose10 (10,) or xyz_gripper (4,) vector, got {v.shape[0]} entries")
    rows = v[3:9].reshape(3, 2).T  # (2, 3): rows 0 and 1 of R
    u, _, vt = np.linalg.svd(rows, full_matrices=False)
    rows = u @ vt
    rot = np.vstack([rows, np.cross(rows[0], rows[1])])
    return v[:3].copy(), rot, float(v[9])


def heat_colours(values, alpha_min: int = 90) -> np.ndarray:
    """``(M,)`` values in ``[0, 1]`` -> ``(M, 4)`` uint8 RGBA on a dark-red -> yellow -> white ramp.

    Alpha grows linearly from ``alpha_min`` (value 0) to 255 (value 1) so faint voxels do not hide the cloud.
    """
    v = np.clip(_np(values).astype(np.float64).reshape(-1), 0.0, 1.0)
    rgb = np.stack([np.interp(v, _HEAT_STOPS, _HEAT_RGB[:, c]) for c in range(3)], axis=-1)
    alpha = alpha_min + (255 - alpha_min) * v
    return np.rint(np.column_stack([rgb, alpha])).astype(np.uint8)


@dataclass
class HeatmapVoxels:
    """The voxels of a keypose heatmap that are drawn, sorted by decreasing probability.

    Attributes:
        index: ``(M, 3)`` int voxel indices ``(ix, iy, iz)``.
        centres: ``(M, 3)`` float32 voxel centres in metres.
        probs: ``(M,)`` float32 probabilities.
        colours: ``(M, 4)`` uint8 RGBA (:func:`heat_colours` of ``probs / max prob``).
        half_size: ``(3,)`` float32 drawn half extent of each box (``shrink`` times half a voxel).
        argmax_index: ``(3,)`` index of the most likely voxel; ``argmax_centre`` ``(3,)`` its centre;
        max_prob: its probability.
    """

    index: np.ndarray
    centres: np.ndarray
    probs: np.ndarray
    colours: np.ndarray
    half_size: np.ndarray
    argmax_index: np.ndarray
    argmax_centre: np.ndarray
    max_prob: float


def yaw_arrow(yaw: float, length: float) -> np.ndarray:
    """``(3,)`` a horizontal vector ``length`` long at ``yaw`` (radians about z, from the x axis): the direction of
    an end effector's x axis turned to that yaw (pose10's yaw convention)."""
    return np.array([np.cos(yaw), np.sin(yaw), 0.0], dtype=np.float32) * length


def voxel_centres(index, workspace_min, workspace_max, grid_size: int) -> np.ndarray:
    """``(..., 3)`` voxel indices -> centres in metres (the policy's ``voxelize.voxel_center`` convention)."""
    lo, hi = np.asarray(workspace_min, np.float64), np.asarray(workspace_max, np.float64)
    return lo + (np.asarray(index, np.float64) + 0.5) * (hi - lo) / grid_size


def heatmap_voxels(heatmap, workspace_min, workspace_max, threshold: float | None = None,
                   relative_threshold: float = 0.02, max_voxels: int = 4096, shrink: float = 0.8) -> HeatmapVoxels:
    """Select and colour the voxels of a ``(G, G, G)`` keypose probability grid (indexed x, y, z).

    A voxel is kept when its probability is ``> threshold`` (absolute), or, with ``threshold=None``, when it is
    ``>= relative_threshold * max``; of those, at most ``max_voxels`` of the highest are kept (ties broken by flat
    index, so the selection is deterministic). Grids with a leading batch dimension of 1 are accepted.
    """
    p = _np(heatmap).astype(np.float64)
    if p.ndim == 4 and p.shape[0] == 1:
        p = p[0]
    if p.ndim != 3 or len(set(p.shape)) != 1:
        raise ValueError(f"expected a (G, G, G) heatmap, got shape {p.shape}")
    g = p.shape[0]
    flat = p.reshape(-1)
    top = int(np.argmax(flat))
    pmax = float(flat[top])
    keep = flat > threshold if threshold is not None else flat >= relative_threshold * pmax
    candidates = np.flatnonzero(keep)
    order = candidates[np.lexsort((candidates, -flat[candidates]))][:max_voxels]
    index = np.stack(np.unravel_index(order, p.shape), axis=-1).astype(np.int64)
    argmax_index = np.array(np.unravel_index(top, p.shape), dtype=np.int64)
    probs = flat[order]
    voxel = (np.asarray(workspace_max, np.float64) - np.asarray(workspace_min, np.float64)) / g
    return HeatmapVoxels(
        index=index,
        centres=voxel_centres(index, workspace_min, workspace_max, g).astype(np.float32).reshape(-1, 3),
        probs=probs.astype(np.float32),
        colours=heat_colours(probs / pmax if pmax > 0 else probs),
        half_size=(0.5 * shrink * voxel).astype(np.float32),
        argmax_index=argmax_index,
        argmax_centre=voxel_centres(argmax_index, workspace_min, workspace_max, g).astype(np.float32),
        max_prob=pmax,
    )


def episode_keyframes(states, actions, rule=None) -> tuple[list[int], np.ndarray]:
    """Keyframes of one episode as HEP's training sees them.

    Args:
        states: ``(T, D)`` ``observation.state`` (positions in ``[:, :3]``); actions: ``(T, D)`` (gripper command in
            ``[:, -1]``); rule: a ``KeyframeRule`` (default: the policy's default rule).
    Returns:
        ``(indices, keyposes (K, 3))``: :func:`lerobot_hep.policy.keyframes.discover_keyframes` on the state
        positions and gripper commands, and the translation of the action at each keyframe (the keypose target).
    """
    from lerobot_hep.policy.keyframes import KeyframeRule, discover_keyframes

    states, actions = _np(states), _np(actions)
    idx = discover_keyframes(states[:, :3], actions[:, -1], rule or KeyframeRule())
    return idx, actions[idx, :3].astype(np.float32)


def to_hwc_uint8(image) -> np.ndarray:
    """An image as ``(H, W, 3)`` uint8: accepts uint8 HWC, or float in ``[0, 1]`` CHW / HWC (LeRobot tensors)."""
    img = _np(image)
    if img.ndim == 4 and img.shape[0] == 1:
        img = img[0]
    if img.ndim != 3:
        raise ValueError(f"expected an (H, W, C) or (C, H, W) image, got shape {img.shape}")
    if img.shape[0] in (1, 3, 4) and img.shape[-1] not in (1, 3, 4):
        img = np.transpose(img, (1, 2, 0))
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    return img


# ------------------------------------------------------------------------------------------------ recordings
def display_available() -> bool:
    """Whether a local viewer could open a window (an X11 / Wayland display, or macOS / Windows)."""
    import sys

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def open_recording(application_id: str = "lerobot_hep", save: str | Path | None = None, spawn: bool = False,
                   recording_id: str | None = None) -> rr.RecordingStream:
    """A new recording streaming to ``save`` (an ``.rrd`` file), to a spawned viewer, or both.

    Nothing global is touched (no ``rr.init``), so several recordings can coexist (tests, eval workers).
    """
    rr = _rr()
    if save is None and not spawn:
        raise ValueError("open_recording needs save=<path.rrd> and/or spawn=True")
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if spawn:
        rec.spawn(connect=save is None)
    if save is not None:
        save = Path(save)
        save.parent.mkdir(parents=True, exist_ok=True)
        if spawn:
            rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(save)))
        else:
            rec.save(str(save))
    return rec


def close_recording(rec: rr.RecordingStream) -> None:
    """Flush everything to the sinks and close them (the ``.rrd`` file is complete afterwards)."""
    rec.flush()
    rec.disconnect()


def set_frame(rec: rr.RecordingStream, frame: int, **timelines: int) -> None:
    """Set the ``frame`` timeline (and any extra sequence timelines, e.g. ``episode=2``) for the next logs."""
    rec.set_time(TIMELINE, sequence=int(frame))
    for name, value in timelines.items():
        rec.set_time(name, sequence=int(value))


def default_blueprint(cameras: Sequence[str] = ()):
    """3-D scene on the left; cameras and the scalar plots stacked on the right."""
    import rerun.blueprint as rrb

    side = [rrb.Spatial2DView(origin=f"cameras/{c}", name=c) for c in cameras]
    side.append(rrb.TimeSeriesView(origin="plots", name="signals"))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin="world", name="scene"), rrb.Vertical(*side), column_shares=[3, 1]),
        collapse_panels=True,
    )


def log_setup(rec: rr.RecordingStream, workspace_min=None, workspace_max=None, cameras: Sequence[str] = (),
              blueprint: bool = True) -> None:
    """Static context: z-up world, the workspace box, and (optionally) the default viewer layout."""
    rr = _rr()
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if workspace_min is not None and workspace_max is not None:
        lo, hi = np.asarray(workspace_min, np.float32), np.asarray(workspace_max, np.float32)
        rec.log("world/workspace", rr.Boxes3D(mins=[lo], sizes=[hi - lo], colors=[(160, 160, 160, 255)],
                                              radii=0.001, labels=["workspace"], show_labels=False), static=True)
    if blueprint:
        rec.send_blueprint(default_blueprint(cameras))


def log_point_cloud(rec: rr.RecordingStream, cloud, entity: str = "world/point_cloud", radius: float = 0.003) -> int:
    """Log an ``(N, 6)`` cloud as coloured points; returns the number of points logged."""
    rr = _rr()
    xyz, rgb = cloud_arrays(cloud)
    rec.log(entity, rr.Points3D(xyz, colors=rgb, radii=radius))
    return len(xyz)


def log_ee_pose(rec: rr.RecordingStream, pose, entity: str = "world/ee", axis_length: float = 0.05,
                gripper_entity: str | None = "plots/gripper_state") -> tuple[np.ndarray, np.ndarray]:
    """Log the end-effector axes (columns of ``R`` scaled by ``axis_length``) and the gripper value."""
    rr = _rr()
    pos, rot, grip = pose_frame(pose)
    vectors = (rot * axis_length).T.astype(np.float32)  # row i = axis i
    rec.log(entity, rr.Arrows3D(origins=np.repeat(pos[None].astype(np.float32), 3, 0), vectors=vectors,
                                colors=AXIS_COLOURS, radii=0.002))
    if gripper_entity:
        rec.log(gripper_entity, rr.Scalars(grip))
    return pos, rot


def log_trajectory(rec: rr.RecordingStream, positions, entity: str = "world/trajectory/state",
                   colour=(60, 160, 255), radius: float = 0.002, static: bool = False) -> int:
    """Log a ``(T, >=3)`` path (first three columns used) as one line strip; returns ``T``."""
    rr = _rr()
    pts = _np(positions).reshape(-1, _np(positions).shape[-1])[:, :3].astype(np.float32)
    if len(pts) == 0:
        return 0
    rec.log(entity, rr.LineStrips3D([pts], colors=[colour], radii=radius), static=static)
    return len(pts)


def log_keyframes(rec: rr.RecordingStream, indices: Sequence[int], positions, entity: str = "world/keyframes",
                  static: bool = True, radius: float = 0.008) -> None:
    """Log keyposes as labelled points (``kf<i> @<frame>``)."""
    rr = _rr()
    pts = _np(positions).reshape(-1, 3).astype(np.float32)
    labels = [f"kf{i} @{int(k)}" for i, k in enumerate(indices)]
    rec.log(entity, rr.Points3D(pts, colors=[(255, 120, 0)], radii=radius, labels=labels, show_labels=True),
            static=static)


def log_heatmap(rec: rr.RecordingStream, heatmap, workspace_min, workspace_max, entity: str = "world/policy/heatmap",
                threshold: float | None = None, relative_threshold: float = 0.02, max_voxels: int = 4096,
                keypose=None, keypose_entity: str = "world/policy/keypose", keypose_yaw=None,
                yaw_arrow_length: float = 0.06) -> HeatmapVoxels:
    """Log a ``(G, G, G)`` keypose heatmap (see :func:`heatmap_voxels`) and its argmax.

    ``keypose`` ``(3,)``: the policy's (refined) keypose, drawn next to the argmax voxel centre when given;
    ``keypose_yaw`` (radians, needs ``keypose``): the planned yaw there, an arrow ``yaw_arrow_length`` long along the
    end effector's x axis (``<keypose_entity>_yaw``). The maximum probability also goes to ``plots/keypose_max_prob``.
    """
    if keypose_yaw is not None and keypose is None:
        raise ValueError("log_heatmap: a keypose_yaw is drawn at the keypose, so it needs keypose too")
    rr = _rr()
    vox = heatmap_voxels(heatmap, workspace_min, workspace_max, threshold, relative_threshold, max_voxels)
    rec.log(entity, rr.Boxes3D(centers=vox.centres, half_sizes=np.repeat(vox.half_size[None], len(vox.centres), 0),
                               colors=vox.colours, fill_mode="solid"))
    points, labels, colours = [vox.argmax_centre], [f"argmax p={vox.max_prob:.3g}"], [(255, 0, 255)]
    if keypose is not None:
        points.append(_np(keypose).reshape(3).astype(np.float32))
        labels.append("keypose")
        colours.append((0, 255, 255))
    rec.log(keypose_entity, rr.Points3D(np.stack(points), colors=colours, radii=0.01, labels=labels, show_labels=True))
    if keypose_yaw is not None:
        arrow = yaw_arrow(float(keypose_yaw), yaw_arrow_length)
        rec.log(f"{keypose_entity}_yaw", rr.Arrows3D(origins=points[-1][None], vectors=arrow[None],
                                                     colors=[(0, 255, 255)], radii=0.004))
    rec.log("plots/keypose_max_prob", rr.Scalars(vox.max_prob))
    return vox


def log_action_chunk(rec: rr.RecordingStream, actions, entity: str = "world/policy/action_chunk",
                     colour=(0, 230, 120)) -> np.ndarray:
    """Log a predicted chunk ``(T, D)`` of absolute actions: its positions as a strip and points; returns them."""
    rr = _rr()
    a = _np(actions)
    pts = a.reshape(-1, a.shape[-1])[:, :3].astype(np.float32)
    rec.log(entity, rr.LineStrips3D([pts], colors=[colour], radii=0.003),
            rr.Points3D(pts, colors=[colour], radii=0.005))
    return pts


def log_image(rec: rr.RecordingStream, image, camera: str = "front") -> tuple[int, int]:
    """Log a camera image to ``cameras/<camera>`` (uint8 HWC or float CHW); returns ``(H, W)``."""
    rr = _rr()
    img = to_hwc_uint8(image)
    rec.log(f"cameras/{camera}", rr.Image(img))
    return img.shape[:2]


def log_scalar(rec: rr.RecordingStream, name: str, value: float) -> None:
    """One value on ``plots/<name>``."""
    rec.log(f"plots/{name}", _rr().Scalars(float(value)))


def clear(rec: rr.RecordingStream, entity: str) -> None:
    """Hide ``entity`` from the current time on (e.g. the previous episode's keyframes)."""
    rec.log(entity, _rr().Clear(recursive=False))


def log_text(rec: rr.RecordingStream, text: str, entity: str = "log") -> None:
    rec.log(entity, _rr().TextLog(text))


def log_observation(rec: rr.RecordingStream, cloud=None, state=None, action=None, images: dict[str, Any] | None = None,
                    path=None) -> None:
    """Everything of one frame at the current time: cloud, EE pose, commanded gripper, images, path so far.

    ``path``: ``(t + 1, 3)`` positions up to this frame (drawn as ``world/trajectory/state``).
    """
    if cloud is not None:
        log_point_cloud(rec, cloud)
    if state is not None:
        log_ee_pose(rec, state)
    if action is not None:
        log_scalar(rec, "gripper_command", float(_np(action).reshape(-1)[-1]))
    for cam, img in (images or {}).items():
        log_image(rec, img, cam)
    if path is not None and len(path) > 0:  # a 1-point strip draws nothing but replaces the last episode's path
        log_trajectory(rec, path)
