"""Scripted experts: smooth, speed-limited motion through keyframes, with pauses PerAct's discovery can find.

An expert is planned once, open loop, from the object poses drawn at reset (they are known exactly in sim) and
replayed as absolute pose10 actions. Between keyframes the TCP follows a cosine-eased straight line (zero velocity at
both ends) whose duration respects a linear and a yaw speed limit; at each keyframe the target is held for
``pause`` control steps with the gripper unchanged (the arm comes to rest: a keyframe by PerAct's "still" rule),
and gripper open/close happens in its own keyframe (a keyframe by the "gripper changed" rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lerobot_hep.policy.geometry import to_pose10, wrap_angle
from lerobot_hep.sim.transforms import tool_down


@dataclass
class Keyframe:
    """Target of one segment: TCP ``pos`` (3,), tool-down ``yaw`` (rad), ``gripper`` (0 open .. 1 closed).

    ``speed``: max TCP speed on the way there (m per control step); ``pause``: steps held on arrival;
    ``name``: label (pre_grasp, grasp, close, lift, ...) kept for debugging / visualization.
    """

    pos: tuple
    yaw: float
    gripper: float
    name: str = ""
    speed: float = 0.03
    pause: int = 3


class WaypointExpert:
    """Replays a keyframe plan as per-step pose10 actions.

    Args:
        start_pos, start_yaw, start_gripper: the commanded pose at reset.
        keyframes: the script; a keyframe whose gripper differs from the previous one is reached at the previous
            gripper value and the change is then held for ``pause`` steps (use ``pause >= 4`` so the fingers close).
        yaw_speed: max yaw change per step (rad).
    """

    def __init__(self, start_pos, start_yaw: float, start_gripper: float, keyframes: list[Keyframe],
                 yaw_speed: float = 0.25):
        self.keyframes = keyframes
        self.actions: list[np.ndarray] = []
        self.keyframe_steps: list[int] = []  # step index at which each keyframe's pause ends
        pos, yaw, grip = np.asarray(start_pos, dtype=np.float64), float(start_yaw), float(start_gripper)
        for kf in keyframes:
            target = np.asarray(kf.pos, dtype=np.float64)
            dist = float(np.linalg.norm(target - pos))
            dyaw = float(kf.yaw - yaw)
            # Cosine easing peaks at pi/2 x the mean speed: size the segment so the peak obeys the limits.
            n = max(1, math.ceil(math.pi / 2 * dist / kf.speed), math.ceil(math.pi / 2 * abs(dyaw) / yaw_speed))
            if dist < 1e-6 and abs(dyaw) < 1e-6:
                n = 0
            for i in range(1, n + 1):
                s = 0.5 - 0.5 * math.cos(math.pi * i / n)
                self._add(pos + s * (target - pos), yaw + s * dyaw, grip)
            pos, yaw, grip = target, float(kf.yaw), float(kf.gripper)
            for _ in range(kf.pause):
                self._add(pos, yaw, grip)
            self.keyframe_steps.append(len(self.actions) - 1)
        self.t = 0

    def _add(self, pos, yaw, grip) -> None:
        self.actions.append(to_pose10(pos, tool_down(yaw), grip, np.float32))

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def done(self) -> bool:
        return self.t >= len(self.actions)

    def act(self) -> np.ndarray:
        """Next action (10,) float32; after the script ends the last one is repeated."""
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a.copy()


def keyframe_passing_steps(keyframes: list[Keyframe], positions: np.ndarray, gripper_commands: np.ndarray,
                           tolerance: float = 0.025, gripper_tolerance: float = 0.25) -> list[int]:
    """The steps at which a rollout passed a script's ``keyframes``, in order: where a policy's episode got to.

    ``positions`` ``(T, 3)``: the TCP after each step; ``gripper_commands`` ``(T,)``: the gripper command of the
    action that led there. Keyframe ``i`` counts once keyframes ``0 .. i-1`` have and a later step has the TCP within
    ``tolerance`` metres of its position with a command within ``gripper_tolerance`` of its gripper (the command, not
    the reading: fingers closed on a block read about half way; so a grasp and the close that follows it at the same
    place are told apart). Yaw is not compared (:func:`keyframe_yaw_errors` does). Invariant under T(3) x SO(2) when
    the keyframes and the positions move together.
    """
    positions, commands = np.asarray(positions, dtype=np.float64), np.asarray(gripper_commands, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or commands.shape != positions.shape[:1]:
        raise ValueError(f"positions must be (T, 3) and gripper_commands (T,), got {positions.shape} and "
                         f"{commands.shape}")
    steps: list[int] = []
    for step, (position, command) in enumerate(zip(positions, commands, strict=True)):
        while len(steps) < len(keyframes) and (
            np.linalg.norm(position - np.asarray(keyframes[len(steps)].pos)) <= tolerance
            and abs(command - keyframes[len(steps)].gripper) <= gripper_tolerance
        ):
            steps.append(step)
    return steps


def keyframes_reached(keyframes: list[Keyframe], positions: np.ndarray, gripper_commands: np.ndarray,
                      tolerance: float = 0.025, gripper_tolerance: float = 0.25) -> int:
    """How many of a script's ``keyframes`` a rollout passed through, in order (:func:`keyframe_passing_steps`)."""
    return len(keyframe_passing_steps(keyframes, positions, gripper_commands, tolerance, gripper_tolerance))


def keyframe_yaw_errors(keyframes: list[Keyframe], steps: list[int], yaws: np.ndarray) -> np.ndarray:
    """``(len(steps),)`` the TCP's yaw (radians; ``yaws`` ``(T,)`` after each step) where it passed each keyframe
    (``steps`` from :func:`keyframe_passing_steps`) minus that keyframe's, wrapped to ``[-pi/2, pi/2)``: the
    two-finger gripper is the same turned by half a turn. Invariant under rotations about z of the whole rollout."""
    yaws = np.asarray(yaws, dtype=np.float64)
    return np.array([wrap_angle(yaws[step] - keyframes[i].yaw, np.pi) for i, step in enumerate(steps)])
