"""Point cloud -> stacked voxels (per-voxel point sets), and the voxel-grid index conventions.

Pure, vectorized torch (CPU or CUDA): no Python loop over points or voxels.

Grid convention (used by every module of the policy):

* The grid is ``grid_size ** 3`` cells over the axis-aligned box ``[bounds_min, bounds_max)``. Voxel ``(ix, iy, iz)``
  spans ``bounds_min + [i, i + 1) * voxel_size`` per axis, ``voxel_size = (bounds_max - bounds_min) / grid_size``.
* The x and y extents must be equal (so equal voxel sizes): then a 90-degree rotation about the vertical axis through
  the box centre maps voxel centres onto voxel centres and the grid onto itself. A scene rotation by +90 degrees
  (x -> y) moves the content of voxel ``(ix, iy, iz)`` to ``(G - 1 - iy, ix, iz)``; on a grid tensor indexed
  ``[..., x, y, z]`` that is exactly ``torch.rot90(grid, k=1, dims=(x_dim, y_dim))``. A translation by ``k`` whole
  voxels shifts indices by ``k``.
* Dense grids are indexed ``[..., x, y, z]`` in this package; escnn's 3-D grids are ``[..., -z, -y, x]``.
  :func:`xyz_grid_to_escnn` / :func:`escnn_grid_to_xyz` are the only place that conversion happens.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

BoundsLike = Sequence[float] | Tensor


@dataclass
class VoxelizedCloud:
    """Occupied voxels of a batch of point clouds, each with up to ``K`` of its points, packed point by point.

    The points are stored flat (``P`` of them, grouped by voxel) rather than padded to ``(M, K)``: most occupied
    voxels of a scene hold one or two points, so a padded layout would run the per-point network on more rows than
    there are points (2.3 times as many for the UR5e demos' 1,024-point clouds on the CPU preset's 16^3 grid).

    Attributes:
        point_features: ``(P, C)``; the kept points, those of one voxel contiguous and voxels in ``voxel_coords``
            order: xyz offset to the voxel centre (metres, 3 entries) followed by the point's extra channels (rgb).
        points_per_voxel: ``(M,)`` long, how many points each voxel keeps (``1 .. K``); sums to ``P``.
        voxel_coords: ``(M, 4)`` long ``[batch, ix, iy, iz]``; rows sorted by ``(batch, ix, iy, iz)``.
        batch_size: ``B``.
        grid_size: ``G`` (cells per axis).
        max_points_per_voxel: ``K``.
    """

    point_features: Tensor
    points_per_voxel: Tensor
    voxel_coords: Tensor
    batch_size: int
    grid_size: int
    max_points_per_voxel: int

    @property
    def voxel_of_point(self) -> Tensor:
        """``(P,)`` long: the row of ``voxel_coords`` each point belongs to (non-decreasing)."""
        counts = self.points_per_voxel
        return torch.repeat_interleave(torch.arange(counts.numel(), device=counts.device), counts)

    def to(self, device) -> VoxelizedCloud:
        return VoxelizedCloud(
            self.point_features.to(device),
            self.points_per_voxel.to(device),
            self.voxel_coords.to(device),
            self.batch_size,
            self.grid_size,
            self.max_points_per_voxel,
        )


def _bounds(bounds_min: BoundsLike, bounds_max: BoundsLike, like: Tensor) -> tuple[Tensor, Tensor]:
    lo = torch.as_tensor(bounds_min, dtype=like.dtype, device=like.device).reshape(3)
    hi = torch.as_tensor(bounds_max, dtype=like.dtype, device=like.device).reshape(3)
    if not bool((hi > lo).all()):
        raise ValueError(f"bounds_max {hi.tolist()} must exceed bounds_min {lo.tolist()} on every axis")
    return lo, hi


def voxel_size(bounds_min: BoundsLike, bounds_max: BoundsLike, grid_size: int) -> tuple[float, float, float]:
    """Edge lengths ``(sx, sy, sz)`` of one voxel in metres."""
    lo = torch.as_tensor(bounds_min, dtype=torch.float64).reshape(3)
    hi = torch.as_tensor(bounds_max, dtype=torch.float64).reshape(3)
    return tuple(((hi - lo) / grid_size).tolist())


def voxel_index(xyz: Tensor, bounds_min: BoundsLike, bounds_max: BoundsLike, grid_size: int) -> Tensor:
    """``(..., 3)`` metres -> ``(..., 3)`` long voxel indices ``(ix, iy, iz)``, clamped into ``[0, G - 1]``."""
    lo, hi = _bounds(bounds_min, bounds_max, xyz)
    idx = torch.floor((xyz - lo) / ((hi - lo) / grid_size)).long()
    return idx.clamp_(0, grid_size - 1)


def voxel_center(
    index: Tensor, bounds_min: BoundsLike, bounds_max: BoundsLike, grid_size: int, dtype: torch.dtype | None = None
) -> Tensor:
    """``(..., 3)`` long voxel indices -> ``(..., 3)`` voxel centres in metres.

    ``dtype``: default the bounds' dtype when they are floating tensors, else ``torch.get_default_dtype()``.
    """
    if dtype is None:
        floating = isinstance(bounds_min, Tensor) and bounds_min.is_floating_point()
        dtype = bounds_min.dtype if floating else torch.get_default_dtype()
    lo, hi = _bounds(bounds_min, bounds_max, torch.empty(0, dtype=dtype, device=index.device))
    return lo + (index.to(dtype) + 0.5) * ((hi - lo) / grid_size)


def voxelize(
    points: Tensor,
    bounds_min: BoundsLike,
    bounds_max: BoundsLike,
    grid_size: int,
    max_points_per_voxel: int,
    valid_mask: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> VoxelizedCloud:
    """Group a batch of point clouds into the occupied voxels of a ``G ** 3`` grid (VoxelNet's stacked voxels).

    Args:
        points: ``(B, N, C >= 3)``: xyz in metres then ``C - 3`` extra channels (rgb).
        bounds_min, bounds_max: box corners ``(3,)`` (sequence or tensor). Points outside ``[min, max)`` are dropped.
        grid_size: ``G``.
        max_points_per_voxel: ``K``; a voxel holding more points keeps a uniformly random subset of ``K``.
        valid_mask: optional ``(B, N)`` bool; False entries (padding) are dropped.
        generator: RNG for the subset choice; must live on ``points.device``.

    Returns:
        :class:`VoxelizedCloud` with ``M`` occupied voxels and their ``P <= M * K`` kept points. Symmetry: rotating
        the scene by 90 degrees about the box's vertical centre axis, or translating it by whole voxels, gives the
        same voxels at the mapped indices with offsets rotated (resp. unchanged), as long as the content stays
        inside the box.
    """
    if points.dim() != 3 or points.shape[-1] < 3:
        raise ValueError(f"points must be (B, N, C>=3), got {tuple(points.shape)}")
    B, N, C = points.shape
    G, K = int(grid_size), int(max_points_per_voxel)
    device = points.device
    lo, hi = _bounds(bounds_min, bounds_max, points)
    size = (hi - lo) / G

    xyz = points[..., :3]
    keep = ((xyz >= lo) & (xyz < hi)).all(-1)
    if valid_mask is not None:
        keep &= valid_mask.to(device=device, dtype=torch.bool)
    # clamp guards the rare float rounding of (max - eps - min) / size up to G
    idx = torch.floor((xyz - lo) / size).long().clamp_(0, G - 1)
    batch = torch.arange(B, device=device).unsqueeze(1).expand(B, N)

    flat_points = points.reshape(B * N, C)[keep.reshape(-1)]
    flat_idx = idx.reshape(B * N, 3)[keep.reshape(-1)]
    flat_batch = batch.reshape(-1)[keep.reshape(-1)]
    key = ((flat_batch * G + flat_idx[:, 0]) * G + flat_idx[:, 1]) * G + flat_idx[:, 2]

    # random order first, then a stable sort by voxel key: points of one voxel end up contiguous and in random
    # order, so taking the first K of each run is a uniform random subset.
    shuffle = torch.randperm(key.numel(), generator=generator, device=device)
    order = shuffle[torch.sort(key[shuffle], stable=True).indices]
    key = key[order]
    flat_points = flat_points[order]
    flat_idx = flat_idx[order]

    voxel_keys, voxel_of_point, counts = torch.unique_consecutive(key, return_inverse=True, return_counts=True)
    start = torch.cumsum(counts, 0) - counts
    rank = torch.arange(key.numel(), device=device) - start[voxel_of_point]
    sel = rank < K

    centre = lo + (flat_idx[sel].to(points.dtype) + 0.5) * size
    point_features = torch.cat([flat_points[sel, :3] - centre, flat_points[sel, 3:]], dim=-1)

    coords = torch.stack(
        [voxel_keys // G**3, (voxel_keys // G**2) % G, (voxel_keys // G) % G, voxel_keys % G], dim=-1
    )
    return VoxelizedCloud(point_features, counts.clamp(max=K), coords, B, G, K)


def xyz_grid_to_escnn(grid: Tensor) -> Tensor:
    """Dense grid ``(..., X, Y, Z)`` (indexed ``[..., ix, iy, iz]``) -> escnn's ``(..., -Z, -Y, X)`` layout.

    escnn's 3-D gspaces read the last three axes as ``(-z, -y, x)`` (docs/design.md, "Axis order of 3-D grids");
    without this the irrep(1) channels would rotate opposite to the scene.
    """
    return grid.flip(-1, -2).permute(*range(grid.dim() - 3), -1, -2, -3)


def escnn_grid_to_xyz(grid: Tensor) -> Tensor:
    """Inverse of :func:`xyz_grid_to_escnn`: escnn ``(..., -Z, -Y, X)`` -> ``(..., X, Y, Z)``."""
    return grid.permute(*range(grid.dim() - 3), -1, -2, -3).flip(-1, -2)
