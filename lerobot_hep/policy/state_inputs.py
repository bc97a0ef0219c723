"""Invariant per-point inputs of the high level, read from the end-effector state history.

A closed-loop keypose label is the next keyframe strictly after a step, so it changes where the arm comes to rest:
the cloud of a gripper that has just arrived at a keyframe and that of one resting there before it leaves look the
same, yet their labels are a keyframe apart. The state history tells them apart (decelerating, at rest, setting off),
and so does the gripper opening across a grasp. These inputs keep the policy's symmetry: the gripper opening, and
for each step of the history the horizontal length and the vertical component of the end effector's displacement,
are invariant under translations and rotations about z. They enter the stacked-voxel encoder as extra per-point
scalars, beside the colour, so its T(3) x C_N equivariance is untouched. Both are off by default: on held-out demos
the motion removes the confusion, but in closed loop a high level that reads it follows the arm's own motion
(docs/design.md, "What the high level reads besides the cloud", has the rows). A third, :func:`keyframes_passed`,
counts the pauses and gripper changes of the whole episode so far: how far through the task the arm is, which a
momentary motion cannot flip.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .geometry import PoseLayout


def state_channel_count(n_state_history: int, gripper: bool, motion: bool) -> int:
    """Channels :func:`state_channels` gives: 1 for the gripper, 2 per step of motion (``n_state_history - 1``)."""
    return int(gripper) + (2 * (n_state_history - 1) if motion else 0)


def state_channels(states: Tensor, layout: PoseLayout, gripper: bool, motion: bool, motion_unit: float) -> Tensor:
    """``(B, T, D)`` state history (oldest first; positions in metres) -> ``(B, C)`` invariant channels.

    ``gripper``: the current gripper entry. ``motion``: per step ``t`` of the history, ``log1p(|d_xy| / u)`` and
    ``sign(d_z) log1p(|d_z| / u)`` of the displacement ``d = p_t - p_{t-1}``, with ``u = motion_unit`` (the keyframe
    rule's at-rest speed, metres per step): the logarithm keeps "at rest" (about 0) apart from "slow" (about 1) while
    a fast step, 10-20 units, stays O(1). Invariant under T(3) x SO(2) of the whole history (rotations about z).
    """
    if states.dim() != 3 or states.shape[-1] != layout.dim:
        raise ValueError(f"the high level's state input must be a history (B, T, {layout.dim}), "
                         f"got {tuple(states.shape)}")
    channels = []
    if gripper:
        channels.append(states[:, -1, layout.gripper_index : layout.gripper_index + 1])
    if motion:
        step = (states[:, 1:, :3] - states[:, :-1, :3]) / motion_unit
        vertical = step[..., 2]
        channels += [torch.log1p(step[..., :2].norm(dim=-1)), torch.sign(vertical) * torch.log1p(vertical.abs())]
    return torch.cat(channels, dim=-1) if channels else states.new_zeros(states.shape[0], 0)


def keyframes_passed(states: Tensor, layout: PoseLayout, still_tolerance: float, min_gap: int) -> Tensor:
    """``(B, T, D)`` normalized states of episodes from their first step -> ``(B, T)`` events passed by each step.

    An event is one of the keyframe rule's two kinds of keyframe (keyframes.py) read from the states alone: a step
    where the gripper reading crosses the middle of its range (0 after the preprocessor's min-max normalization), or
    where the end effector comes to rest (speed below ``still_tolerance`` metres per step after a step at or above it,
    more than ``min_gap`` steps after the last event). Step ``t``'s count uses states ``0..t`` only, so a rollout counts
    its own steps exactly as training counts a demo's. Invariant under T(3) x SO(2) of the whole episode.
    """
    if states.dim() != 3 or states.shape[-1] != layout.dim:
        raise ValueError(f"keyframes_passed needs episodes (B, T, {layout.dim}) of states, got {tuple(states.shape)}")
    closed = states[..., layout.gripper_index] > 0
    speed = (states[:, 1:, :3] - states[:, :-1, :3]).norm(dim=-1)  # speed[:, t - 1]: from step t - 1 to t
    changed = closed[:, 1:] != closed[:, :-1]
    rests = (speed[:, 1:] < still_tolerance) & (speed[:, :-1] >= still_tolerance)
    events = torch.zeros_like(closed)
    events[:, 1:] = changed
    events[:, 2:] |= rests
    # only the gap since the last event is sequential, and only steps that could be events need it
    last = torch.full(closed.shape[:1], -min_gap - 1, dtype=torch.long, device=states.device)
    for t in torch.nonzero(events.any(0)).flatten().tolist():
        events[:, t] &= changed[:, t - 1] | (t - last > min_gap)
        last = torch.where(events[:, t], t, last)
    return events.long().cumsum(1)
