"""Keyframe discovery and the per-frame training targets of HEP's two control modes.

A keyframe is a step where the gripper opens or closes, or where the arm comes to rest with a stable gripper
(PerAct's ``keypoint_discovery`` rule; docs/design.md, "Keyframes"), plus the last step of the episode.

* closed loop: at step ``t`` the high level predicts the translation of the next keyframe ``k > t`` and the low
  level the next ``horizon`` actions (edge-padded at the episode end), both expressed in that keyframe's frame;
* open loop: the low-level target is the segment ``t .. k`` resampled to ``horizon`` steps (linear interpolation,
  Hierarchical Diffusion Policy's scheme), so executing it drives the robot to the keyframe.

The keypose of keyframe ``k`` is the translation of the action at ``k`` (the paper's ``t_n`` of ``a_n``).
Everything here is deterministic; :class:`KeyframeTable` caches the discovered indices next to the dataset.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor


@dataclass(frozen=True)
class KeyframeRule:
    """Parameters of PerAct-style keyframe discovery."""

    gripper_threshold: float = 0.5  # gripper command above this counts as closed
    still_tolerance: float = 2e-3  # metres per step below which the end effector counts as at rest
    stable_steps: int = 2  # the gripper must be unchanged this many steps before a pause counts
    min_gap: int = 4  # steps after a keyframe during which a pause cannot start a new keyframe
    max_gap: int = 0  # a keyframe is added wherever this many steps pass without one (0: never)


def discover_keyframes(positions: np.ndarray, gripper: np.ndarray, rule: KeyframeRule = KeyframeRule()) -> list[int]:
    """Keyframe indices of one episode.

    Args:
        positions: ``(T, 3)`` end-effector positions (state) in metres.
        gripper: ``(T,)`` gripper commands in ``[0, 1]``.
    Returns:
        Sorted step indices, always ending with ``T - 1``. Invariant to translations and z-rotations of the
        trajectory (only speeds, gripper changes and, with ``rule.max_gap``, step counts matter).
    """
    positions, gripper = np.asarray(positions, dtype=np.float64), np.asarray(gripper, dtype=np.float64)
    n = len(positions)
    if n == 0:
        raise ValueError("cannot discover keyframes in an empty episode")
    closed = gripper > rule.gripper_threshold
    speed = np.zeros(n)
    speed[1:] = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    keyframes: list[int] = []
    last = -rule.min_gap - 1
    for t in range(1, n - 1):
        changed = closed[t] != closed[t - 1]
        lo = max(0, t - rule.stable_steps)
        stable = bool(np.all(closed[lo : t + 2] == closed[t]))
        # A pause is the first resting step after motion, so one long rest yields one keyframe.
        paused = speed[t] < rule.still_tolerance and speed[t - 1] >= rule.still_tolerance and stable
        if changed or (paused and t - last > rule.min_gap):
            keyframes.append(t)
            last = t
    keyframes.append(n - 1)
    if rule.max_gap > 0:  # sub-goals for an expert that never pauses: at most max_gap steps ahead
        filled, previous = [], 0
        for k in keyframes:
            filled += range(previous + rule.max_gap, k, rule.max_gap)
            filled.append(k)
            previous = k
        keyframes = filled
    return keyframes


# Pause thresholds (metres per step) tried when the default splits a task's episodes differently.
STILL_TOLERANCE_CANDIDATES = (0.5e-3, 0.8e-3, 1e-3, 1.5e-3, 2e-3, 2.5e-3, 3e-3, 4e-3, 5e-3)


def distinct_keyframes(keyframes: list[int], positions: np.ndarray, label_resolution: float) -> list[int]:
    """The keyframes more than ``label_resolution`` metres from the next one (the last is always kept).

    An arm that arrives and then waits until the episode ends, or closes its gripper where it paused, adds a keyframe
    at the next one's place: the same keypose label to within the high level's resolution, so no new phase.
    ``positions``: ``(T, 3)``; only distances enter, so the result is invariant to rigid motions of the trajectory.
    """
    gaps = np.linalg.norm(np.diff(positions[keyframes], axis=0), axis=1)
    return [k for k, gap in zip(keyframes[:-1], gaps, strict=True) if gap > label_resolution] + [keyframes[-1]]


def consistent_still_tolerances(
    episodes: list[tuple[np.ndarray, np.ndarray]],
    rule: KeyframeRule,
    label_resolution: float = 0.0,
    candidates=STILL_TOLERANCE_CANDIDATES,
) -> dict[float, int]:
    """The pause thresholds among ``candidates`` at which every episode gets the same number of distinct keyframes.

    Where the gripper never changes, pauses are the only keyframes, and an expert that slows down near a sub-goal
    without stopping is split at one threshold in some episodes and not in others: one phase of the task then has
    different keypose labels from demo to demo. A threshold at which all counts agree labels each phase alike.

    Args:
        episodes: ``(positions (T, 3), gripper (T,))`` per episode, as :func:`discover_keyframes` takes them.
        rule: the other parameters of the rule (its ``still_tolerance`` is replaced by each candidate, and periodic
            keyframes, ``max_gap``, are left out: they follow the episode lengths).
        label_resolution: keyframes this close (metres) to the next one count as one (:func:`distinct_keyframes`).
    Returns:
        ``{threshold: the count every episode gets}`` for the consistent candidates, ascending.
    """
    found = {}
    for tolerance in sorted(candidates):
        trial = dataclasses.replace(rule, still_tolerance=tolerance, max_gap=0)  # the pauses' split alone
        counts = {len(distinct_keyframes(discover_keyframes(p, g, trial), p, label_resolution)) for p, g in episodes}
        if len(counts) == 1:
            found[tolerance] = counts.pop()
    return found


def still_tolerance_with_subgoals(consistent: dict[float, int], reference: float) -> float | None:
    """The threshold of ``consistent`` (:func:`consistent_still_tolerances`) nearest ``reference`` that gives every
    episode at least two distinct keyframes, or ``None`` where none does.

    A single keyframe, the final pose, leaves the whole task to the low level: on Meta-World's door-open, a threshold
    at which every demo got only that one scored below the default's mixed split (docs/design.md, "Keyframes"), so a
    consistent split counts only where it still has a sub-goal. Ties go to the smaller threshold (fewer pauses).
    """
    useful = [t for t, count in consistent.items() if count >= 2]
    return min(useful, key=lambda t: (abs(t - reference), t), default=None)


def next_keyframe_per_step(keyframes: list[int], length: int) -> np.ndarray:
    """``(T,)`` index of the first keyframe strictly after each step (the last step maps to itself)."""
    kf = np.asarray(keyframes)
    steps = np.arange(length)
    idx = np.searchsorted(kf, steps, side="right")
    return kf[np.minimum(idx, len(kf) - 1)]


def resample_segments(chunk: Tensor, last: Tensor, horizon: int) -> Tensor:
    """Linearly resample the first ``last + 1`` steps of each trajectory to ``horizon`` steps, keeping both ends.

    Args:
        chunk: ``(B, L, D)`` trajectories.
        last: ``(B,)`` index of each segment's final step (``0 <= last < L``).
    Returns:
        ``(B, horizon, D)``. Linear interpolation commutes with rotations and translations, so targets stay
        equivariant; rotation entries are interpolated component-wise (the network output is re-orthonormalised
        where a matrix is needed).
    """
    pos = torch.linspace(0, 1, horizon, dtype=chunk.dtype, device=chunk.device) * last.unsqueeze(-1).to(chunk.dtype)
    lo = pos.floor().long().clamp(min=0)
    hi = torch.minimum(lo + 1, last.unsqueeze(-1))
    w = (pos - lo.to(pos.dtype)).unsqueeze(-1)
    take = lambda i: torch.gather(chunk, 1, i.unsqueeze(-1).expand(-1, -1, chunk.shape[-1]))  # noqa: E731
    return take(lo) * (1 - w) + take(hi) * w


class KeyframeTable:
    """The low-dimensional side of a whole dataset: states, actions and keyframes, in global frame-index order.

    HEP's training targets span many frames (a state history, an action chunk or a whole keyframe segment, the
    next keyframe's translation). Gathering them here from in-memory arrays costs microseconds, while LeRobot's
    ``delta_timestamps`` would fetch every extra frame from the dataset (milliseconds each, point clouds included).

    Keyframes are discovered once per dataset and rule and cached as ``<root>/hep_keyframes/<digest>.json`` (the
    digest covers the rule and the data): delete that folder, or change the rule, to rediscover. Where episodes get
    different numbers of distinct keyframes (:func:`distinct_keyframes`; ``label_resolution``: the high level's voxel
    edge), ``make_consistent`` switches to the nearest pause threshold at which they agree on two or more
    (:func:`still_tolerance_with_subgoals`) or, where there is none, adds a keyframe every ``fallback_max_gap`` steps
    (``rule`` then holds the rule used); where the counts still differ, a warning names the thresholds at which they
    would agree (:func:`consistent_still_tolerances`).
    """

    def __init__(self, states: Tensor, actions: Tensor, episode_index: Tensor, rule: KeyframeRule, cache_dir=None,
                 label_resolution: float = 0.0, make_consistent: bool = False, fallback_max_gap: int = 0):
        if len(episode_index) and not bool((episode_index[1:] >= episode_index[:-1]).all()):
            raise ValueError("dataset frames must be stored episode by episode (global index order)")
        _, lengths = torch.unique_consecutive(episode_index, return_counts=True)
        starts = (torch.cumsum(lengths, 0) - lengths).tolist()
        lengths = lengths.tolist()
        self.states, self.actions = states.float(), actions.float()
        self._spans = list(zip(starts, lengths, strict=True))
        self._cache_dir = cache_dir
        self._data_digest = [lengths, float(actions.double().sum()), float(states.double().sum())]  # cache key
        self.label_resolution = label_resolution
        self._use_rule(rule)
        fewest, most = self.distinct_count_range
        spread = (f"distinct keyframes per episode range from {fewest} to {most} at keyframe_still_tolerance="
                  f"{rule.still_tolerance:g} m/step")
        # with periodic keyframes (max_gap) the counts follow the episode lengths: their spread says nothing
        if make_consistent and rule.max_gap == 0 and self.counts_differ:
            chosen = still_tolerance_with_subgoals(self.still_tolerances_with_one_count, rule.still_tolerance)
            if chosen is not None:
                logging.info("%s; using %g, at which every episode gets %d (keyframe_make_consistent; docs/design.md, "
                             "'Keyframes')", spread, chosen, self.still_tolerances_with_one_count[chosen])
                self._use_rule(dataclasses.replace(rule, still_tolerance=chosen))
            elif fallback_max_gap > 0:
                logging.info("%s, and no pause threshold gives every episode the same sub-goals: adding a keyframe "
                             "wherever %d steps pass without one (keyframe_fallback_max_gap; docs/design.md, "
                             "'Keyframes')", spread, fallback_max_gap)
                self._use_rule(dataclasses.replace(rule, max_gap=fallback_max_gap))
        if self.rule.max_gap == 0 and self.counts_differ:  # still the given rule: a chosen one is consistent
            consistent = self.still_tolerances_with_one_count
            advice = (
                "Every episode gets the same count at --policy.keyframe_still_tolerance="
                + " or ".join(f"{t:g} ({count} each)" for t, count in consistent.items())
                if consistent
                else "No tried threshold gives every episode the same count"
            )
            logging.warning(
                "%s: the demos are split into phases differently, so one phase can get different keypose labels from "
                "demo to demo. %s, and --policy.keyframe_max_gap=N adds a keyframe wherever N steps pass without one "
                "(docs/design.md, 'Keyframes')", spread, advice,
            )
        counts = torch.tensor(lengths)
        self.episode_start = torch.repeat_interleave(torch.tensor(starts), counts)
        self.episode_end = self.episode_start + torch.repeat_interleave(counts, counts) - 1
        self.next_keyframe = torch.cat(
            [
                torch.from_numpy(next_keyframe_per_step(kf, n)) + s
                for kf, s, n in zip(self.keyframes, starts, lengths, strict=True)
            ]
        )

    def _use_rule(self, rule: KeyframeRule) -> None:
        """Discover (or read from the cache) every episode's keyframes under ``rule`` and count the distinct ones."""
        payload = json.dumps([asdict(rule), *self._data_digest])
        cache = (Path(self._cache_dir) / f"{hashlib.sha256(payload.encode()).hexdigest()[:16]}.json"
                 if self._cache_dir else None)
        if cache is not None and cache.exists():
            keyframes = json.loads(cache.read_text())["keyframes"]
        else:
            keyframes = [discover_keyframes(positions, gripper, rule) for positions, gripper in self.episodes()]
            if cache is not None:
                try:
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    cache.write_text(json.dumps({"rule": asdict(rule), "keyframes": keyframes}))
                except OSError as err:  # a read-only dataset still trains; it just rediscovers next time
                    logging.warning("could not cache keyframes in %s: %s", cache, err)
        self.rule, self.keyframes = rule, keyframes
        # per episode, the keyframes more than label_resolution from the next one (distinct_keyframes)
        self.distinct_counts: list[int] = [
            len(distinct_keyframes(k, positions, self.label_resolution))
            for k, (positions, _) in zip(keyframes, self.episodes(), strict=True)
        ]

    @property
    def distinct_count_range(self) -> tuple[int, int]:
        """The fewest and the most distinct keyframes of one episode."""
        return min(self.distinct_counts, default=0), max(self.distinct_counts, default=0)

    @property
    def counts_differ(self) -> bool:
        """Whether the episodes get different numbers of distinct keyframes (one phase, different labels)."""
        fewest, most = self.distinct_count_range
        return fewest != most

    @functools.cached_property
    def still_tolerances_with_one_count(self) -> dict[float, int]:
        """``{pause threshold: count}`` where this dataset's episodes get equal distinct counts (computed once)."""
        return consistent_still_tolerances(self.episodes(), self.rule, self.label_resolution)

    def episodes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(positions (T, 3), gripper commands (T,))`` of each episode, the inputs of :func:`discover_keyframes`."""
        return [(self.states[s : s + n, :3].numpy(), self.actions[s : s + n, -1].numpy()) for s, n in self._spans]

    @classmethod
    def from_dataset_root(
        cls, root, rule: KeyframeRule = KeyframeRule(), label_resolution: float = 0.0,
        make_consistent: bool = False, fallback_max_gap: int = 0,
    ) -> KeyframeTable:
        """Read the low-dimensional columns of a LeRobot v3 dataset (never its point clouds or videos)."""
        import pyarrow.parquet as pq

        root = Path(root)
        files = sorted((root / "data").glob("*/*.parquet"))
        if not files:
            raise FileNotFoundError(f"no LeRobot data files under {root / 'data'}")
        columns = ["index", "episode_index", OBS_STATE, ACTION]
        table = pq.read_table([str(f) for f in files], columns=columns)
        index = torch.as_tensor(table.column("index").to_numpy())
        order = torch.argsort(index)
        if not torch.equal(index[order], torch.arange(len(order))):
            raise ValueError(f"{root}: frame indices are not contiguous from 0")
        column = lambda name: torch.as_tensor(np.stack(table.column(name).to_numpy(zero_copy_only=False)))[order]  # noqa: E731
        return cls(column(OBS_STATE), column(ACTION), column("episode_index"), rule, root / "hep_keyframes",
                   label_resolution, make_consistent, fallback_max_gap)

    def _frames(self, index: Tensor, offsets: Tensor) -> Tensor:
        """``(B, L)`` frame indices ``index + offsets``, clamped to each frame's episode (edge padding)."""
        return (index.unsqueeze(-1) + offsets).clamp(self.episode_start[index].unsqueeze(-1),
                                                     self.episode_end[index].unsqueeze(-1))

    def state_history(self, index: Tensor, steps: int) -> Tensor:
        """``(B, steps, D)`` states ``t - steps + 1 .. t`` (the first state repeated before the episode start)."""
        index = index.long().cpu()
        return self.states[self._frames(index, torch.arange(1 - steps, 1))]

    def keypose(self, index: Tensor) -> Tensor:
        """``(B, 3)`` the keypose label: translation of the next keyframe's action."""
        return self.keypose_action(index)[:, :3]

    def keypose_action(self, index: Tensor) -> Tensor:
        """``(B, D)`` the next keyframe's action: the keypose label's translation and the end effector's rotation
        there."""
        return self.actions[self.next_keyframe[index.long().cpu()]]

    def closed_loop_actions(self, index: Tensor, horizon: int) -> Tensor:
        """``(B, horizon, D)`` actions ``t .. t + horizon - 1`` (the last action repeated after the episode end)."""
        index = index.long().cpu()
        return self.actions[self._frames(index, torch.arange(horizon))]

    def open_loop_actions(self, index: Tensor, horizon: int) -> Tensor:
        """``(B, horizon, D)``: the actions from ``t`` to the next keyframe, resampled to ``horizon`` steps."""
        index = index.long().cpu()
        last = self.next_keyframe[index] - index
        chunk = self.actions[self._frames(index, torch.arange(int(last.max()) + 1))]
        return resample_segments(chunk, last, horizon)
