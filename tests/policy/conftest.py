"""Shared fixtures for the policy network tests: a small workspace box and clouds that rotate exactly.

Rotations are about the box's vertical centre axis; a +90 degree rotation (x -> y) sends voxel ``(ix, iy, iz)`` to
``(G - 1 - iy, ix, iz)``, i.e. ``torch.rot90(grid, k=1, dims=(x_dim, y_dim))`` on ``[.., x, y, z]`` grids.
"""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import pytest
import torch

from lerobot_hep.policy.geometry import rotate_points_z

warnings.filterwarnings("ignore", message=".*py3nj.*")


def pytest_configure(config):
    # escnn's use of scipy.sparse.block_diag and its py3nj notice are noise here
    config.addinivalue_line("filterwarnings", "ignore:.*block_diag.*:DeprecationWarning")
    config.addinivalue_line("filterwarnings", "ignore:.*py3nj.*:UserWarning")


GRID = 16
BOUNDS_MIN = torch.tensor([-0.4, -0.4, 0.0], dtype=torch.float64)
BOUNDS_MAX = torch.tensor([0.4, 0.4, 0.48], dtype=torch.float64)
VOXEL = (BOUNDS_MAX - BOUNDS_MIN) / GRID  # 0.05, 0.05, 0.03
CENTRE = (BOUNDS_MIN + BOUNDS_MAX) / 2


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    """``max |a - b| / max |b|``."""
    return ((a - b).abs().max() / b.abs().max().clamp_min(1e-12)).item()


def make_cloud(batch: int, n: int, seed: int, lo: int = 0, hi: int = GRID) -> torch.Tensor:
    """``(batch, n, 6)`` float64 points with voxel indices in ``[lo, hi)`` per axis, each at least 5 % of a voxel
    from the voxel's faces (so float rounding of a rotation never moves a point across a face); rgb random."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(lo, hi, (batch, n, 3), generator=g).double()
    frac = 0.05 + 0.9 * torch.rand(batch, n, 3, generator=g, dtype=torch.float64)
    xyz = BOUNDS_MIN + (idx + frac) * VOXEL
    return torch.cat([xyz, torch.rand(batch, n, 3, generator=g, dtype=torch.float64)], dim=-1)


def rotate_cloud(points: torch.Tensor, k: int) -> torch.Tensor:
    """Rotate a cloud by ``k * 90`` degrees about the box's vertical centre axis."""
    return rotate_points_z(points, k * math.pi / 2, CENTRE.to(points.dtype))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def box() -> SimpleNamespace:
    """The test workspace and helpers (fixtures rather than imports: conftest modules are not importable safely)."""
    return SimpleNamespace(
        grid=GRID, lo=BOUNDS_MIN, hi=BOUNDS_MAX, voxel=VOXEL, centre=CENTRE,
        make_cloud=make_cloud, rotate=rotate_cloud, rel_err=rel_err,
    )
