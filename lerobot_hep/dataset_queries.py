"""Fast ``delta_timestamps`` queries for LeRobot 0.6.1's datasets: a backport of huggingface/lerobot#4314.

A policy with ``delta_timestamps`` (an action chunk, an observation history: the DP3-style baseline, LeRobot's
diffusion) makes ``LeRobotDataset`` read several rows per sample. LeRobot 0.6.1 reads them with
``hf_dataset[key][indices]``; since ``datasets`` 4.4 a dataset with a transform (LeRobot always sets
``hf_transform_to_torch``) answers that by converting whole rows, so every sample converts the point clouds of every
queried row only to keep one column: on a 1,024-point cloud dataset 120-150 ms per sample against 10 ms without
deltas, which leaves a 2-core machine's training waiting on its data loader. Upstream answers each key from a cached
single-column view (``select_columns``), which returns the same tensors; :func:`install` does the same for 0.6.1's
``DatasetReader`` (with NumPy-formatted views, see :func:`_column`) and nothing for any other version.

LeRobot's CLIs import the plugin after their dataset module, so ``import lerobot_hep`` installs it there; a script
that imports ``lerobot_hep`` first calls :func:`install` itself.
"""

from __future__ import annotations

import numpy as np
import torch

FIXED_VERSION = "0.6.1"  # the release whose DatasetReader this replaces (upstream fixed it after)


def _column(reader, key: str, indices: list[int]) -> torch.Tensor:
    """Rows ``indices`` (absolute frame indices) of column ``key``, stacked, read from a cached one-column view.

    The view is NumPy-formatted: a fixed-shape column (a point cloud, a state) comes back as one array instead of
    nested Python lists that LeRobot's transform turns into tensors row by row (about 8 ms per 1,024-point cloud).
    The dtypes are those the transform gives (``torch.tensor`` of Python numbers): float32, int64 or bool.
    """
    if reader._absolute_to_relative_idx is not None:
        indices = [reader._absolute_to_relative_idx[i] for i in indices]
    views = reader.__dict__.setdefault("_column_views", {})
    source, view = views.get(key, (None, None))
    if source is not reader.hf_dataset:  # (re)loaded dataset: a new view
        view = reader.hf_dataset.select_columns([key]).with_format("numpy")
        views[key] = (reader.hf_dataset, view)
    rows = torch.from_numpy(np.ascontiguousarray(view[indices][key]))
    if rows.is_floating_point():
        return rows.to(torch.get_default_dtype())
    return rows if rows.dtype == torch.bool else rows.to(torch.int64)


def _query_hf_dataset(self, query_indices: dict[str, list[int]]) -> dict:
    return {key: _column(self, key, q_idx) for key, q_idx in query_indices.items()
            if key not in self._meta.video_keys}


def _get_query_timestamps(self, current_ts: float, query_indices: dict[str, list[int]] | None = None):
    return {key: _column(self, "timestamp", query_indices[key]).tolist()
            if query_indices is not None and key in query_indices else [current_ts]
            for key in self._meta.video_keys}


_REPLACED = {"_query_hf_dataset": _query_hf_dataset, "_get_query_timestamps": _get_query_timestamps}
_originals: dict = {}  # LeRobot's own methods, kept by install() for uninstall()


def install() -> bool:
    """Give LeRobot 0.6.1's ``DatasetReader`` the single-column delta queries; True if installed (idempotent)."""
    import lerobot
    from lerobot.datasets.dataset_reader import DatasetReader

    if lerobot.__version__ != FIXED_VERSION:
        return False
    for name, method in _REPLACED.items():
        _originals.setdefault(name, DatasetReader.__dict__[name])
        setattr(DatasetReader, name, method)
    return True


def uninstall() -> None:
    """Put LeRobot's own query methods back (no-op if :func:`install` never ran)."""
    from lerobot.datasets.dataset_reader import DatasetReader

    for name, method in _originals.items():
        setattr(DatasetReader, name, method)
