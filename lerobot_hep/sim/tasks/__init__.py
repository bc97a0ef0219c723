"""Task registry: ``TASKS[name]`` -> task class; ``make_task(name)``."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.tasks.base import Task
from lerobot_hep.sim.tasks.open_drawer import OpenDrawer
from lerobot_hep.sim.tasks.pick_lift import PickLift
from lerobot_hep.sim.tasks.push_button import PushButton
from lerobot_hep.sim.tasks.reach_target import ReachTarget
from lerobot_hep.sim.tasks.slide_block import SlideBlock
from lerobot_hep.sim.tasks.stack_blocks import StackBlocks

TASKS: dict[str, type[Task]] = {
    t.name: t for t in (ReachTarget, PickLift, PushButton, SlideBlock, StackBlocks, OpenDrawer)
}


def make_task(name: str, spawn_region=None, object_yaw_range=None) -> Task:
    """A fresh task; ``spawn_region`` ``(x_min, y_min, x_max, y_max)`` metres and ``object_yaw_range`` ``(lo, hi)``
    degrees restrict object placement (:meth:`Task.restrict`; ValueError if outside the task's ranges)."""
    try:
        task = TASKS[name]()
    except KeyError:
        raise ValueError(f"unknown task {name!r}; available: {sorted(TASKS)}") from None
    task.restrict(
        xy_region=None if spawn_region is None else (tuple(spawn_region[:2]), tuple(spawn_region[2:])),
        yaw_range=None if object_yaw_range is None else tuple(np.deg2rad(np.asarray(object_yaw_range, float))),
    )
    return task


__all__ = ["TASKS", "Task", "make_task"]
