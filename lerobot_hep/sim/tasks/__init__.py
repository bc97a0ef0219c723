"""Task registry: ``TASKS[name]`` -> task class; ``make_task(name)``."""

from __future__ import annotations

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


def make_task(name: str) -> Task:
    try:
        return TASKS[name]()
    except KeyError:
        raise ValueError(f"unknown task {name!r}; available: {sorted(TASKS)}") from None


__all__ = ["TASKS", "Task", "make_task"]
