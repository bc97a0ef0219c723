import math

import pytest
import torch

from lerobot_hep.policy.geometry import POSE10
from lerobot_hep.policy.state_inputs import keyframes_passed, state_channel_count, state_channels

UNIT = 2e-3  # metres per step, the keyframe rule's at-rest speed


def history(displacements, gripper=0.3):
    """A (1, T, 10) pose10 history from (T - 1, 3) per-step displacements (metres), starting at (0.5, -0.1, 0.2)."""
    positions = torch.tensor([0.5, -0.1, 0.2]) + torch.cat([torch.zeros(1, 3), torch.cumsum(displacements, 0)])
    states = torch.zeros(1, len(positions), 10)
    states[0, :, :3] = positions
    states[0, :, 3], states[0, :, 7], states[0, :, -1] = 1.0, 1.0, gripper  # identity rotation (rot6d)
    return states


def test_motion_channels_are_the_log_of_each_steps_horizontal_and_vertical_motion():
    d = torch.tensor([[0.006, 0.008, -0.004], [0.0, 0.0, 0.0]])  # 1 cm horizontal, 4 mm down, then at rest
    channels = state_channels(history(d), POSE10, gripper=True, motion=True, motion_unit=UNIT)
    expected = torch.tensor([[0.3, math.log1p(5.0), math.log1p(0.0), -math.log1p(2.0), math.log1p(0.0)]])
    assert channels.shape == (1, state_channel_count(3, gripper=True, motion=True))
    torch.testing.assert_close(channels, expected)


def test_motion_channels_are_invariant_to_translations_and_rotations_about_z():
    torch.manual_seed(0)
    states = history(0.02 * torch.randn(4, 3))
    moved = POSE10.rotate_z(states, 0.7)  # any angle, not only the group's: the channels are SO(2) invariant
    moved[..., :3] += torch.tensor([0.3, -0.2, 0.05])
    base = state_channels(states, POSE10, gripper=True, motion=True, motion_unit=UNIT)
    assert base[:, 1:].abs().min() > 0.1  # not vacuous: every step moved
    torch.testing.assert_close(state_channels(moved, POSE10, gripper=True, motion=True, motion_unit=UNIT), base)


def test_state_channels_need_a_history_of_the_layouts_poses():
    with pytest.raises(ValueError, match=r"history \(B, T, 10\), got \(2, 10\)"):
        state_channels(torch.zeros(2, 10), POSE10, gripper=False, motion=True, motion_unit=UNIT)
    assert state_channels(torch.zeros(2, 3, 10), POSE10, gripper=False, motion=False, motion_unit=UNIT).shape == (2, 0)


def test_keyframes_passed_counts_pauses_and_gripper_changes_step_by_step():
    # 1 cm steps (x) and rests (.): a pause at 4; the rest at 7 is within keyframe_min_gap (4) of it and does not
    # count; the gripper reading crosses the middle of its range at 9; the rest at 12 is too close to 9, that at 14 not
    moving = [1, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 0]
    d = torch.tensor(moving, dtype=torch.float32)[:, None] * torch.tensor([0.006, 0.008, 0.0])
    states = history(d, gripper=-1.0)
    states[0, 9:, -1] = 1.0
    moved = POSE10.rotate_z(states, 0.7)
    moved[..., :3] += torch.tensor([0.3, -0.2, 0.05])
    both = torch.cat([states, moved])
    passed = keyframes_passed(both, POSE10, still_tolerance=UNIT, min_gap=4)
    expected = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 3])
    assert torch.equal(passed, expected.expand(2, -1))
    # causal: a step's count depends on the states up to it only, as in a rollout
    assert torch.equal(keyframes_passed(both[:, :8], POSE10, UNIT, 4), passed[:, :8])
    with pytest.raises(ValueError, match=r"episodes \(B, T, 10\) of states, got \(15, 10\)"):
        keyframes_passed(states[0], POSE10, UNIT, 4)
