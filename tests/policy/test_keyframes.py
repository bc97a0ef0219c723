import json

import numpy as np
import pytest
import torch

from lerobot_hep.policy.keyframes import (
    KeyframeRule,
    KeyframeTable,
    consistent_still_tolerances,
    discover_keyframes,
    distinct_keyframes,
    next_keyframe_per_step,
    resample_segments,
    still_tolerance_with_subgoals,
)


def constructed_trajectory():
    """Move 10 steps, rest 4, move 5, close the gripper (still moving), move 6: known keyframes."""
    pos = [np.zeros(3)]
    for _ in range(10):
        pos.append(pos[-1] + [0.01, 0, 0])
    pos += [pos[-1]] * 4
    for _ in range(5):
        pos.append(pos[-1] + [0, 0.01, 0])
    for _ in range(6):
        pos.append(pos[-1] + [0, 0, 0.01])
    pos = np.array(pos)
    gripper = np.zeros(len(pos))
    gripper[20:] = 1.0
    return pos, gripper


def test_discovers_pause_gripper_change_and_last_frame():
    pos, gripper = constructed_trajectory()
    assert discover_keyframes(pos, gripper) == [11, 20, len(pos) - 1]


def test_keyframes_invariant_to_rigid_motion():
    pos, gripper = constructed_trajectory()
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = pos @ rot.T + [0.3, -0.2, 0.1]
    assert discover_keyframes(moved, gripper) == discover_keyframes(pos, gripper)


def test_min_gap_suppresses_jitter_pauses():
    pos, gripper = constructed_trajectory()
    jitter = pos.copy()
    jitter[12] += [0.01, 0, 0]  # a twitch inside the rest: the rest resumes at 14
    assert discover_keyframes(jitter, gripper, KeyframeRule(min_gap=4)) == [11, 20, len(pos) - 1]
    assert 14 in discover_keyframes(jitter, gripper, KeyframeRule(min_gap=0))


def test_max_gap_adds_keyframes_where_the_expert_does_not_pause(caplog):
    pos, gripper = constructed_trajectory()  # keyframes 11, 20, 25 on their own
    assert discover_keyframes(pos, gripper, KeyframeRule(max_gap=5)) == [5, 10, 11, 16, 20, 25]
    assert discover_keyframes(pos, gripper, KeyframeRule(max_gap=30)) == [11, 20, 25]
    # periodic keyframes follow the episode lengths: no threshold choice, no warning about differing counts
    short, long = np.cumsum(np.full((12, 3), [0.01, 0.0, 0.0]), axis=0), np.cumsum(np.full((25, 3), [0.01, 0, 0]), 0)
    with caplog.at_level("INFO"):
        table = table_of([short, long], rule=KeyframeRule(max_gap=10), make_consistent=True)
    assert table.keyframes == [[10, 11], [10, 20, 24]] and table.rule.max_gap == 10 and caplog.text == ""


def test_empty_episode_is_an_error():
    with pytest.raises(ValueError, match="empty episode"):
        discover_keyframes(np.zeros((0, 3)), np.zeros(0))


def test_next_keyframe_per_step():
    assert next_keyframe_per_step([3, 7, 9], 10).tolist() == [3, 3, 3, 7, 7, 7, 7, 9, 9, 9]


def test_resample_segments_keeps_ends_and_is_linear():
    chunk = torch.arange(10, dtype=torch.float32).reshape(1, 10, 1).repeat(2, 1, 3)
    out = resample_segments(chunk, torch.tensor([4, 9]), horizon=5)
    assert torch.allclose(out[0, :, 0], torch.tensor([0.0, 1, 2, 3, 4]))
    assert torch.allclose(out[1, :, 0], torch.tensor([0.0, 2.25, 4.5, 6.75, 9]))
    # a zero-length segment (at the keyframe itself) repeats the keyframe action
    assert torch.allclose(resample_segments(chunk, torch.tensor([0, 0]), 3)[..., 0], torch.zeros(2, 3))


def slow_down_trajectory(slowest: float):
    """10 mm steps, 3 steps at ``slowest`` metres per step (a sub-goal approached without stopping), 10 mm steps."""
    speeds = [0.01] * 8 + [slowest] * 3 + [0.01] * 8
    pos = np.concatenate([np.zeros((1, 3)), np.cumsum([[v, 0.0, 0.0] for v in speeds], axis=0)])
    return pos, np.zeros(len(pos))


def table_of(trajectories: list[np.ndarray], **kwargs) -> KeyframeTable:
    """A table of episodes with these ``(T, 3)`` positions, an open gripper, and actions equal to the states."""
    states = torch.zeros(sum(map(len, trajectories)), 10)
    states[:, :3] = torch.from_numpy(np.concatenate(trajectories))
    episode_index = torch.cat([torch.full((len(t),), i) for i, t in enumerate(trajectories)])
    return KeyframeTable(states, states.clone(), episode_index, **kwargs)


def test_consistent_still_tolerances_and_the_table_warning(caplog):
    # One demo slows to 1.4 mm/step, the other to 2.6: the default 2 mm splits only the first at its slow-down.
    episodes = [slow_down_trajectory(1.4e-3), slow_down_trajectory(2.6e-3)]
    assert [len(discover_keyframes(p, g)) for p, g in episodes] == [2, 1]
    # at most 1 mm neither demo pauses, from 3 mm both do; 1.5-2.5 mm splits them
    consistent = consistent_still_tolerances(episodes, KeyframeRule())
    assert consistent == {0.5e-3: 1, 0.8e-3: 1, 1e-3: 1, 3e-3: 2, 4e-3: 2, 5e-3: 2}
    assert consistent_still_tolerances(episodes, KeyframeRule(), candidates=[2e-3]) == {}
    with caplog.at_level("WARNING"):
        table = table_of([p for p, _ in episodes], rule=KeyframeRule())
    assert [len(k) for k in table.keyframes] == [2, 1]
    assert "range from 1 to 2" in caplog.text
    advice = "keyframe_still_tolerance=0.0005 (1 each) or 0.0008 (1 each) or 0.001 (1 each) or 0.003 (2 each)"
    assert advice in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        table_of([p for p, _ in episodes], rule=KeyframeRule(still_tolerance=3e-3))
    assert caplog.text == ""  # consistent: no warning


def test_the_table_chooses_the_nearest_consistent_threshold_with_a_subgoal(caplog):
    slows_a_little, slows_more = (slow_down_trajectory(v)[0] for v in (2.6e-3, 1.4e-3))
    # 1 mm and 3 mm are equally near 2 mm; only 3 mm keeps the slow-down as a sub-goal (2 keyframes each)
    assert still_tolerance_with_subgoals({1e-3: 1, 3e-3: 2, 4e-3: 2}, 2e-3) == 3e-3
    assert still_tolerance_with_subgoals({1e-3: 2, 3e-3: 2}, 2e-3) == 1e-3  # a tie goes to the smaller
    assert still_tolerance_with_subgoals({1e-3: 1}, 2e-3) is None
    with caplog.at_level("INFO"):
        table = table_of([slows_more, slows_a_little], rule=KeyframeRule(), make_consistent=True)
    assert table.rule.still_tolerance == 3e-3 and table.distinct_counts == [2, 2]
    assert [len(k) for k in table.keyframes] == [2, 2] and table.next_keyframe.tolist()[0] == 9
    assert "using 0.003, at which every episode gets 2" in caplog.text and "WARNING" not in caplog.text
    # where the agreeing thresholds give only the final pose, the configured one stays, with the warning...
    never_slows = np.cumsum(np.full((20, 3), [0.01, 0.0, 0.0]), axis=0)
    caplog.clear()
    with caplog.at_level("INFO"):
        table = table_of([slows_more, never_slows], rule=KeyframeRule(), make_consistent=True)
    assert table.rule == KeyframeRule() and table.distinct_counts == [2, 1]
    assert "range from 1 to 2" in caplog.text and "using" not in caplog.text and "keyframe_max_gap=N" in caplog.text
    # ... unless a fallback gap is given: then a keyframe every 8 steps, and no warning
    caplog.clear()
    with caplog.at_level("INFO"):
        table = table_of([slows_more, never_slows], rule=KeyframeRule(), make_consistent=True, fallback_max_gap=8)
    assert table.rule == KeyframeRule(max_gap=8) and table.keyframes == [[8, 9, 17, 19], [8, 16, 19]]
    assert "adding a keyframe wherever 8 steps pass" in caplog.text and "WARNING" not in caplog.text


def test_a_wait_at_the_final_pose_is_no_distinct_keyframe(caplog):
    # arrive after 10 steps and wait 5 (a keyframe at the arrival, 0 m from the last step's pose), against an episode
    # that ends on arrival: two keyframes against one, but the same labels
    arrive = np.cumsum(np.full((11, 3), [0.01, 0.0, 0.0]), axis=0)
    waits, ends = np.concatenate([arrive, arrive[-1:].repeat(5, 0)]), arrive
    assert discover_keyframes(waits, np.zeros(len(waits))) == [11, 15]
    assert distinct_keyframes([11, 15], waits, 0.0) == [15]
    assert distinct_keyframes([5, 15], waits, 0.025) == [5, 15]  # 5 cm apart: two phases
    assert distinct_keyframes([5, 15], waits, 0.1) == [15]
    with caplog.at_level("WARNING"):
        table = table_of([waits, ends], rule=KeyframeRule(), label_resolution=0.01)
    assert table.keyframes == [[11, 15], [10]] and table.distinct_counts == [1, 1] and caplog.text == ""
    with caplog.at_level("WARNING"):
        table_of([waits, ends], rule=KeyframeRule(), label_resolution=-1.0)  # -1: even keyframes 0 m apart count
    assert "range from 1 to 2" in caplog.text


def test_table_targets_and_cache(tmp_path):
    pos, gripper = constructed_trajectory()
    n = len(pos)
    states = torch.zeros(2 * n, 10)
    states[:n, :3] = torch.from_numpy(pos)
    states[n:, :3] = torch.from_numpy(pos) + 1.0
    actions = states.clone()
    actions[:, :3] += 0.5  # actions differ from states, to see which one each target uses
    actions[:n, -1] = torch.from_numpy(gripper)
    actions[n:, -1] = torch.from_numpy(gripper)
    episode_index = torch.cat([torch.zeros(n), torch.ones(n)]).long()
    table = KeyframeTable(states, actions, episode_index, KeyframeRule(), cache_dir=tmp_path)
    assert table.keyframes == [[11, 20, n - 1]] * 2
    index = torch.tensor([0, 11, n + 12, 2 * n - 1])
    assert torch.equal(table.keypose(index), actions[[11, 20, n + 20, 2 * n - 1], :3])
    # state history: edge-padded at each episode's start, never crossing into the previous episode
    hist = table.state_history(torch.tensor([0, n + 1]), 3)
    assert torch.equal(hist[0], states[[0, 0, 0]]) and torch.equal(hist[1], states[[n, n, n + 1]])
    # closed loop: the next actions, edge-padded at the episode end
    chunk = table.closed_loop_actions(torch.tensor([n - 2]), 4)
    assert torch.equal(chunk[0], actions[[n - 2, n - 1, n - 1, n - 1]])
    # open loop: the segment to the next keyframe (11 -> 20), resampled with both ends kept
    seg = table.open_loop_actions(torch.tensor([11]), 5)
    assert torch.equal(seg[0, 0], actions[11]) and torch.allclose(seg[0, -1], actions[20])
    assert torch.allclose(seg[0, 2], (actions[15] + actions[16]) / 2)
    cached = list(tmp_path.glob("*.json"))
    assert len(cached) == 1
    # A second table reads the cache (corrupt it to prove it is used).
    cached[0].write_text(json.dumps({"keyframes": [[5, n - 1], [5, n - 1]]}))
    again = KeyframeTable(states, actions, episode_index, KeyframeRule(), cache_dir=tmp_path)
    assert again.keyframes == [[5, n - 1]] * 2
