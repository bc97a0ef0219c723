"""Scripted experts succeed; keyframes are where PerAct's discovery looks; tasks randomize."""

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")

from lerobot_hep.policy.geometry import from_pose10, pose10_yaw, wrap_angle  # noqa: E402
from lerobot_hep.policy.keypose_yaw import nearest_equivalent_yaw  # noqa: E402
from lerobot_hep.sim.expert import (  # noqa: E402
    Keyframe,
    keyframe_passing_steps,
    keyframe_yaw_errors,
    keyframes_reached,
)
from lerobot_hep.sim.registration import TASK_NAMES  # noqa: E402
from lerobot_hep.sim.scene import UR5eScene  # noqa: E402
from lerobot_hep.sim.tasks import TASKS, make_task  # noqa: E402
from lerobot_hep.sim.transforms import yaw_of  # noqa: E402


def run_expert(scene, task, seed):
    """Returns (success, actions (T, 10), states (T, 5): TCP position, gripper reading and TCP yaw, expert)."""
    scene.reset(seed)
    expert = task.make_expert(scene)
    actions, states = [], []
    for _ in range(min(len(expert), task.max_steps)):
        a = expert.act()
        actions.append(a)
        pos, rot = scene.ee_pose()
        states.append(np.r_[pos, scene.gripper_position(), yaw_of(rot)])
        scene.set_ee_target(*from_pose10(a))
        scene.step_control()
    return task.is_success(scene), np.array(actions), np.array(states), expert


def test_registry_matches_gym_names():
    assert set(TASKS) == set(TASK_NAMES)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_expert_succeeds(name):
    task = make_task(name)
    scene = UR5eScene(task)
    try:
        for seed in (0, 1):
            ok, actions, states, expert = run_expert(scene, task, seed)
            assert ok, f"{name} expert failed on seed {seed}"
            assert len(expert) <= task.max_steps
            # Speed limit: consecutive targets never jump more than 4 cm (10 Hz).
            assert np.abs(np.diff(actions[:, :3], axis=0)).max() < 0.04
            # The progress measure of policy rollouts: the expert passes every keyframe, and a rollout cut where
            # a keyframe's hold ends has passed exactly the keyframes up to that one.
            after = np.r_[states[1:, :3], scene.ee_pose()[0][None]]  # the TCP after each step
            assert keyframes_reached(expert.keyframes, after, actions[:, 9]) == len(expert.keyframes)
            # and where it passes each keyframe it commands the keyframe's yaw, to within a few degrees (still turning)
            yaws = pose10_yaw(actions)
            passing = keyframe_passing_steps(expert.keyframes, after, actions[:, 9])
            assert np.abs(np.degrees(keyframe_yaw_errors(expert.keyframes, passing, yaws))).max() < 5
            for k, end in enumerate(expert.keyframe_steps):
                assert keyframes_reached(expert.keyframes, after[:end + 1], actions[:end + 1, 9]) == k + 1, k
            if name == "slide_block":  # the expert's push ends on the goal, not just inside the tolerance
                assert abs(task.outcome(scene)["along_push"]) < 0.01, task.outcome(scene)
    finally:
        scene.close()


# What each task's outcome reads at reset, before anything moved (is_success reads it after the expert).
AT_RESET = {
    "reach_target": lambda o, task: o["tcp_to_target"] > 0.02,
    "pick_lift": lambda o, task: abs(o["block_lift"]) < 1e-3,
    "push_button": lambda o, task: o["deepest_press"] < 1e-3,
    "slide_block": lambda o, task: abs(o["along_push"] + task.distance) < 1e-3 and abs(o["across_push"]) < 1e-3,
    "stack_blocks": lambda o, task: abs(o["red_above_blue"]) < 1e-3 and o["red_to_blue_xy"] >= task.min_separation,
    "open_drawer": lambda o, task: abs(o["opening"]) < 1e-3,
}


@pytest.mark.parametrize("name", TASK_NAMES)
def test_outcome_at_reset_is_the_scene_as_placed(name):
    task = make_task(name)
    scene = UR5eScene(task)
    try:
        scene.reset(0)
        outcome = task.outcome(scene)
        assert AT_RESET[name](outcome, task), outcome
        assert not task.is_success(scene)
    finally:
        scene.close()


def test_keyframes_reached_counts_in_order_and_is_invariant():
    kfs = [Keyframe((0.5, 0.0, 0.1), 0.0, 0.0), Keyframe((0.5, 0.0, 0.02), 0.0, 0.0),
           Keyframe((0.5, 0.0, 0.02), 0.0, 1.0), Keyframe((0.6, 0.1, 0.15), 0.0, 1.0)]
    path = np.array([[0.45, 0.0, 0.3], [0.5, 0.01, 0.1], [0.5, 0.0, 0.03], [0.5, 0.0, 0.03], [0.6, 0.1, 0.16]])
    grip = np.array([0.0, 0.0, 0.0, 0.9, 1.0])
    assert keyframes_reached(kfs, path, grip) == 4
    assert keyframes_reached(kfs, path, np.zeros(5)) == 2  # never closed: the close and the lift are not passed
    assert keyframes_reached(kfs, path[[0, 4, 2, 3]], grip[[0, 4, 2, 3]]) == 0  # the first one missed: none count
    assert keyframes_reached(kfs, path[:3], grip[:3]) == 2  # cut before the close
    # the same rollout and script turned about z and shifted
    c, s_ = np.cos(1.1), np.sin(1.1)
    move = lambda p: np.asarray(p) @ np.array([[c, s_, 0], [-s_, c, 0], [0, 0, 1]]) + [0.2, -0.3, 0.05]  # noqa: E731
    moved = [Keyframe(tuple(move(k.pos)), k.yaw + 1.1, k.gripper) for k in kfs]
    assert keyframes_reached(moved, move(path), grip) == 4
    with pytest.raises(ValueError, match="positions must be"):
        keyframes_reached(kfs, path[:, :2], grip)


def test_keyframe_yaw_errors_are_taken_where_each_keyframe_was_passed_modulo_a_half_turn():
    kfs = [Keyframe((0.5, 0.0, 0.1), 0.3, 0.0), Keyframe((0.5, 0.0, 0.02), 0.3, 0.0),
           Keyframe((0.5, 0.0, 0.02), 0.3, 1.0)]
    path = np.array([[0.45, 0.0, 0.3], [0.5, 0.01, 0.1], [0.5, 0.0, 0.03], [0.5, 0.0, 0.03]])
    grip = np.array([0.0, 0.0, 0.0, 0.9])
    steps = keyframe_passing_steps(kfs, path, grip)
    assert steps == [1, 2, 3]
    yaws = np.array([2.0, 0.3 + 0.1, 0.3 - 0.2 + np.pi, 0.3 + 1.7])  # a half turn off is no error for two fingers
    assert np.allclose(keyframe_yaw_errors(kfs, steps, yaws), [0.1, -0.2, 1.7 - np.pi])
    turned = [Keyframe(k.pos, k.yaw + 1.1, k.gripper) for k in kfs]  # the rollout and script turned together
    assert np.allclose(keyframe_yaw_errors(turned, steps, yaws + 1.1), keyframe_yaw_errors(kfs, steps, yaws))
    assert keyframe_yaw_errors(kfs, steps[:1], yaws).shape == (1,)


@pytest.mark.parametrize("name", [n for n in TASK_NAMES if TASKS[n].keypose_yaw_symmetry])
def test_the_policy_s_yaw_rule_gives_back_the_expert_s_next_keyframe_yaw_at_every_step(name):
    """HEP trained with ``--policy.keypose_yaw_symmetry`` at the task's value learns the next keyframe's yaw only
    modulo 360/m degrees and turns it into the equivalent yaw nearest the gripper's measured one
    (``nearest_equivalent_yaw``): at every step of the expert's demos that gives back the yaw the script commands,
    from the yaw the gripper actually has there, and reading the yaws modulo half that period does not. (The script
    picks its yaws with the same ``m``, ``Task.nearest_keyframe_yaw``, so this does not judge ``m`` itself.)"""
    task = make_task(name)
    m = task.keypose_yaw_symmetry
    scene = UR5eScene(task)
    try:
        errors_twice = []
        for seed in range(4):
            _, actions, states, expert = run_expert(scene, task, seed)
            # the next keyframe's yaw at each step, against the gripper's measured yaw there
            targets = torch.tensor([expert.keyframes[k].yaw for k in np.searchsorted(expert.keyframe_steps,
                                                                                    np.arange(len(actions)))])
            current = torch.from_numpy(states[:, 4])
            errors = wrap_angle(nearest_equivalent_yaw(targets, current, m) - targets).numpy()
            errors_twice.append(wrap_angle(nearest_equivalent_yaw(targets, current, 2 * m) - targets).numpy())
            assert np.abs(errors).max() < 1e-6, (seed, np.degrees(np.abs(errors).max()))
        if task.places_yaw:  # object yaws drawn over the whole circle
            assert np.abs(np.concatenate(errors_twice)).max() > 0.1
    finally:
        scene.close()


def test_keyframes_are_still_with_stable_gripper():
    """At the end of each keyframe hold the commanded pose and gripper are unchanged for >= 2 steps."""
    task = make_task("pick_lift")
    scene = UR5eScene(task)
    try:
        _, actions, states, expert = run_expert(scene, task, 4)
        for k in expert.keyframe_steps[:-1]:
            assert np.allclose(actions[k], actions[k - 1]) and np.allclose(actions[k - 1], actions[k - 2])
        # The gripper closes exactly once (the "close" keyframe) and the measured gripper follows.
        changes = np.flatnonzero(np.diff(actions[:, 9]))
        assert len(changes) == 1
        assert states[-1, 3] > 0.3  # holding the 45 mm block (pads stop at ~0.47)
    finally:
        scene.close()


def test_reset_randomizes_positions_and_yaw():
    task = make_task("pick_lift")
    scene = UR5eScene(task)
    try:
        poses = []
        for seed in range(4):
            scene.reset(seed)
            poses.append((*task.block_pos[:2], task.block_yaw))
        poses = np.array(poses)
        assert np.all(poses[:, 0] >= 0.38) and np.all(poses[:, 0] <= 0.62)
        assert np.all(np.abs(poses[:, 1]) <= 0.12)
        assert np.ptp(poses[:, 2]) > 0.5 and np.ptp(poses[:, 0]) > 0.01
        scene.reset(2)
        assert np.allclose(task.block_pos[:2], poses[2, :2])  # same seed, same episode
    finally:
        scene.close()


def test_default_placement_draws_are_the_suite_s_usual_ones():
    """``sample_xy`` / ``sample_yaw`` with unrestricted ranges consume the generator exactly as a plain
    ``uniform(SPAWN_MIN, SPAWN_MAX)`` then ``uniform(-pi, pi)``: existing seeds keep their scenes."""
    from lerobot_hep.sim import constants as C

    task = make_task("pick_lift")
    scene = UR5eScene(task)
    try:
        for seed in (0, 7):
            scene.reset(seed)
            rng = np.random.default_rng(seed)
            assert np.array_equal(task.block_pos[:2], rng.uniform(C.SPAWN_MIN, C.SPAWN_MAX))
            assert task.block_yaw == rng.uniform(-np.pi, np.pi)
    finally:
        scene.close()


@pytest.mark.parametrize("name", ["pick_lift", "stack_blocks"])
def test_restricted_placement_stays_inside_and_expert_succeeds(name):
    region, yaw_deg = (0.45, -0.12, 0.62, 0.02), (0.0, 90.0)
    task = make_task(name, spawn_region=region, object_yaw_range=yaw_deg)
    scene = UR5eScene(task)
    try:
        for seed in range(12):
            scene.reset(seed)
            if name == "pick_lift":
                xys, yaws = [task.block_pos[:2]], [task.block_yaw]
            else:
                xys, yaws = [task.red_xy, task.blue_xy], [task.red_yaw, task.blue_yaw]
            for xy in xys:
                assert np.all(xy >= region[:2]) and np.all(xy <= region[2:]), (seed, xy)
            for yaw in yaws:
                assert np.deg2rad(yaw_deg[0]) <= yaw <= np.deg2rad(yaw_deg[1]), (seed, yaw)
        ok, *_ = run_expert(scene, task, 3)
        assert ok, f"{name} expert failed in the restricted range"
    finally:
        scene.close()


def test_bad_restrictions_are_refused():
    with pytest.raises(ValueError, match="no object with a free yaw"):
        make_task("reach_target", object_yaw_range=(0, 90))
    with pytest.raises(ValueError, match="spawn box"):
        make_task("open_drawer", spawn_region=(0.4, -0.1, 0.5, 0.1))
    with pytest.raises(ValueError, match="inside"):
        make_task("pick_lift", spawn_region=(0.0, -0.1, 0.5, 0.1))  # x below the spawn box
    with pytest.raises(ValueError, match="non-empty"):
        make_task("pick_lift", spawn_region=(0.5, 0.1, 0.45, 0.2))
    with pytest.raises(ValueError, match="lo < hi"):
        make_task("pick_lift", object_yaw_range=(90, 0))
    from lerobot_hep.sim.config import HEPSimEnvConfig

    with pytest.raises(ValueError, match="spawn_region takes 4 numbers"):
        HEPSimEnvConfig(task="pick_lift", spawn_region=(0.4, 0.1))
