"""In-process link from the ``ur5e`` robot to the ``spacemouse`` teleoperator.

LeRobot's record loop never hands observations to a teleoperator, but lerobot-record, -teleoperate and -rollout
create robot and teleoperator in one process. The robot registers itself here on connect; the SpaceMouse reads
the robot's last *sent* (post-safety) target from it to start integrating and to avoid wind-up.
"""

from __future__ import annotations

import weakref

import numpy as np

_robot_ref: weakref.ref | None = None


def register(robot) -> None:
    global _robot_ref
    _robot_ref = weakref.ref(robot)


def unregister(robot) -> None:
    global _robot_ref
    if _robot_ref is not None and _robot_ref() is robot:
        _robot_ref = None


def current_target() -> np.ndarray | None:
    """The connected robot's last commanded pose10 target (its measured pose before the first command), or None
    when no ``ur5e`` robot is connected in this process."""
    robot = _robot_ref() if _robot_ref is not None else None
    if robot is None or not robot.is_connected:
        return None
    return robot.last_target()
