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
that imports ``lerobot_hep`` first calls :func:`install` itself. A reader pickled into a DataLoader worker (a
spawned interpreter) installs the queries there as it is unpickled.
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


def _reduce_ex(self, protocol):
    """Pickle a reader so that unpickling it installs the fast queries first: LeRobot's DataLoader workers are
    spawned processes that never import this plugin, and would otherwise query with 0.6.1's own methods."""
    state = {k: v for k, v in self.__dict__.items() if k != "_column_views"}  # views are rebuilt on first use
    return _rebuild_reader, (type(self), state)


def _rebuild_reader(cls, state: dict):
    install()
    reader = cls.__new__(cls)
    reader.__dict__.update(state)
    return reader


_REPLACED = {"_query_hf_dataset": _query_hf_dataset, "_get_query_timestamps": _get_query_timestamps,
             "__reduce_ex__": _reduce_ex}
_MISSING = object()  # marks a replaced attribute that LeRobot's class did not define itself (inherited)
_originals: dict = {}  # LeRobot's own attributes, kept by install() for uninstall()


def install() -> bool:
    """Give LeRobot 0.6.1's ``DatasetReader`` the single-column delta queries, also in the processes it is pickled
    into (DataLoader workers); True if installed (idempotent)."""
    import lerobot
    from lerobot.datasets.dataset_reader import DatasetReader

    if lerobot.__version__ != FIXED_VERSION:
        return False
    for name, method in _REPLACED.items():
        _originals.setdefault(name, DatasetReader.__dict__.get(name, _MISSING))
        setattr(DatasetReader, name, method)
    return True


def uninstall() -> None:
    """Put LeRobot's own attributes back (no-op if :func:`install` never ran)."""
    from lerobot.datasets.dataset_reader import DatasetReader

    for name, original in _originals.items():
        if original is not _MISSING:
            setattr(DatasetReader, name, original)
        elif name in DatasetReader.__dict__:
            delattr(DatasetReader, name)
