"""Reading an ``.rrd`` recording back (rerun >= 0.32's ``RrdReader``), to check what the logging wrote."""

from __future__ import annotations

from pathlib import Path

from lerobot_hep.viz import rerun_log as rl


def rrd_entity_rows(path: str | Path) -> dict[str, int]:
    """``{entity_path: rows}`` of the first recording in an ``.rrd`` file (e.g. ``rows["/world/policy/heatmap"]`` is
    the number of replans)."""
    from rerun.experimental import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def rrd_column(path: str | Path, entity: str, column: str) -> list:
    """All values of one component column (e.g. ``"Boxes3D:centers"``) of ``entity``, ordered by ``frame``.

    Returns one Python list per logged row (static rows first).
    """
    from rerun.experimental import RrdReader

    out = []
    for chunk in RrdReader(str(path)).store().stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names:
            continue
        values = batch.column(column).to_pylist()
        frames = batch.column(rl.TIMELINE).to_pylist() if rl.TIMELINE in batch.schema.names else [-1] * len(values)
        out.extend(zip(frames, values, strict=True))
    out.sort(key=lambda fv: -1 if fv[0] is None else fv[0])
    return [v for _, v in out]
