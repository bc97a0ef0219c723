"""hep-visualize on a dataset episode (with and without a policy), PolicyRecorder, the sim paths, eval_recorder."""

import json
import math

import numpy as np
import pytest
import torch

from lerobot_hep.viz import rerun_log as rl
from lerobot_hep.viz import visualize

from .rrd import rrd_column, rrd_entity_rows


def episode_arrays(root, episode):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/synthetic", root=root, episodes=[episode])
    states = torch.stack([torch.as_tensor(s) for s in ds.hf_dataset["observation.state"]]).numpy()
    actions = torch.stack([torch.as_tensor(a) for a in ds.hf_dataset["action"]]).numpy()
    return states, actions


def test_dataset_episode(dataset_root, tmp_path):
    out = tmp_path / "ep1.rrd"
    summary = visualize.run(["--dataset-root", str(dataset_root), "--episode", "1", "--save", str(out),
                              "--no-progress"])
    states, actions = episode_arrays(dataset_root, 1)
    from tests.policy.synthetic_data import episode

    _, ref_states, ref_actions = episode(1, 256)  # make_dataset's episode 1
    np.testing.assert_array_equal(states, ref_states)
    np.testing.assert_array_equal(actions, ref_actions)
    idx, keyposes = rl.episode_keyframes(states, actions)
    assert summary == {"frames": len(states), "keyframes": idx, "replans": 0}
    rows = rrd_entity_rows(out)
    assert rows["/world/point_cloud"] == len(states) and rows["/world/ee"] == len(states)
    assert "/world/policy/heatmap" not in rows
    (positions,) = rrd_column(out, "/world/keyframes", "Points3D:positions")
    np.testing.assert_allclose(np.array(positions), keyposes, atol=1e-7)
    (path,) = rrd_column(out, "/world/trajectory/state", "LineStrips3D:strips")
    np.testing.assert_allclose(np.array(path[0]), states[:, :3], atol=1e-7)


def test_dataset_keyframes_follow_the_rule_training_chooses(dataset_root):
    from lerobot_hep.policy.keyframes import KeyframeRule
    from tests.policy.test_policy import make_config

    # at 21 mm/step these demos disagree on their phases and training switches to 5 mm
    # (test_policy.test_the_config_records_the_pause_threshold_training_chose): the view shows those keyframes
    rule = visualize.training_keyframe_rule(dataset_root, make_config(keyframe_still_tolerance=0.021))
    assert rule == KeyframeRule(still_tolerance=5e-3)
    assert visualize.training_keyframe_rule(dataset_root) == KeyframeRule()  # the defaults agree on them


def test_dataset_episode_with_policy(dataset_root, checkpoint, tmp_path):
    out = tmp_path / "ep0_policy.rrd"
    summary = visualize.run(["--dataset-root", str(dataset_root), "--episode", "0", "--policy", str(checkpoint),
                              "--save", str(out), "--no-progress", "--relative-threshold", "0.5"])
    n = summary["frames"]
    assert summary["replans"] == math.ceil(n / 4)  # the checkpoint executes 4 actions per chunk
    rows = rrd_entity_rows(out)
    assert rows["/world/policy/heatmap"] == summary["replans"] == rows["/world/policy/action_chunk"]
    assert rows["/plots/policy_gripper_command"] == n and rows["/world/keyframes"] == 1  # only the dataset's
    for centres in rrd_column(out, "/world/policy/heatmap", "Boxes3D:centers"):
        c = np.array(centres)
        assert 1 <= len(c) <= 16**3
        assert np.all(c >= np.array(visualize.SIM_WORKSPACE[0])) and np.all(c <= np.array(visualize.SIM_WORKSPACE[1]))


def test_policy_recorder_logs_the_plans_it_used(checkpoint, tmp_path):
    from lerobot_hep.viz.eval_recorder import PolicyRecorder
    from tests.policy.test_policy import block_scenes

    policy, pre, post = visualize.load_policy(checkpoint)
    cloud, states = block_scenes(seeds=(0,))
    obs = {"observation.point_cloud": cloud[0], "observation.state": states[0, -1]}
    path = tmp_path / "rec.rrd"
    rec = rl.open_recording("test", save=path)
    policy.reset()
    with PolicyRecorder(rec, policy, post, threshold=0.0) as recorder:
        torch.manual_seed(0)
        actions = [post(policy.select_action(pre(dict(obs)))) for _ in range(6)]
        assert "select_action" in policy.__dict__
    rl.close_recording(rec)
    assert "select_action" not in policy.__dict__ and "keypose_logits" not in policy.model.__dict__
    assert recorder.replans == 2 and recorder.replan_frames == [0, 4] and recorder.frame == 6

    # the logged heatmap is the one the first plan used: same voxelizer draw when re-seeded identically
    torch.manual_seed(0)
    heat = policy.keypose_heatmap(pre(dict(obs)))[0]
    np.testing.assert_allclose(recorder.heatmaps[0].probs, np.sort(heat.flatten().numpy())[::-1], rtol=1e-5)
    chunks = rrd_column(path, "/world/policy/action_chunk", "LineStrips3D:strips")
    executed = torch.cat(actions[:4]).numpy()[:, :3]
    np.testing.assert_allclose(np.array(chunks[0][0]), executed, atol=1e-6)
    rows = rrd_entity_rows(path)
    assert rows["/world/point_cloud"] == 6 and rows["/world/keyframes"] == 1 and rows["/world/policy/keypose"] == 2
    assert "/world/policy/keypose_yaw" not in rows  # the paper's high level plans no yaw


def test_policy_recorder_draws_the_planned_keypose_yaw(tmp_path):
    from lerobot_hep.policy.modeling_hep import HEPPolicy
    from lerobot_hep.viz.eval_recorder import PolicyRecorder
    from tests.policy.test_policy import block_scenes, make_config

    policy = HEPPolicy(make_config(keypose_yaw_symmetry=2)).eval()
    cloud, states = block_scenes(seeds=(0,))
    obs = {"observation.point_cloud": cloud, "observation.state": states[:, -1]}
    path = tmp_path / "yaw.rrd"
    rec = rl.open_recording("test", save=path)
    yaws, keyposes = [], []
    with PolicyRecorder(rec, policy, None, threshold=0.0):
        for step in range(policy.config.n_action_steps + 1):
            policy.select_action(dict(obs))
            if step % policy.config.n_action_steps == 0:  # a plan was made at this step
                yaws.append(float(policy.last_keypose_yaw[0]))
                keyposes.append(policy.last_keypose[0].numpy())
    rl.close_recording(rec)
    origins = rrd_column(path, "/world/policy/keypose_yaw", "Arrows3D:origins")
    vectors = rrd_column(path, "/world/policy/keypose_yaw", "Arrows3D:vectors")
    assert len(vectors) == len(yaws) == 2
    for origin, vector, yaw, keypose in zip(origins, vectors, yaws, keyposes, strict=True):
        np.testing.assert_allclose(np.array(origin[0]), keypose, atol=1e-6)
        np.testing.assert_allclose(np.array(vector[0]), rl.yaw_arrow(yaw, 0.06), atol=1e-6)


def test_expert_rollout_in_sim(tmp_path):
    pytest.importorskip("mujoco")
    out = tmp_path / "expert.rrd"
    summary = visualize.run(["--task", "pick_lift", "--seed", "0", "--max-steps", "4", "--num-points", "256",
                              "--save", str(out), "--no-progress"])
    assert summary["frames"] == 4 and summary["keyframes"][-1] == 3
    rows = rrd_entity_rows(out)
    assert rows["/world/point_cloud"] == 4 and rows["/cameras/front"] == 4 and rows["/world/target"] == 4
    clouds = rrd_column(out, "/world/point_cloud", "Points3D:positions")
    assert [len(c) for c in clouds] == [256] * 4


def test_eval_recorder_runs_lerobot_eval_loop(checkpoint, tmp_path):
    pytest.importorskip("mujoco")
    from lerobot_hep.viz import eval_recorder

    out, rrd = tmp_path / "eval", tmp_path / "eval.rrd"
    info = eval_recorder.run([
        "--rrd", str(rrd), f"--policy.path={checkpoint}", "--policy.device=cpu", "--env.type=hep_sim",
        "--env.task=pick_lift", "--env.episode_length=5", "--env.num_points=256", "--eval.n_episodes=2",
        "--eval.batch_size=1", f"--output_dir={out}",
    ])
    assert info["overall"]["n_episodes"] == 2
    assert json.loads((out / "eval_info.json").read_text())["overall"]["n_episodes"] == 2
    rows = rrd_entity_rows(rrd)
    assert rows["/world/point_cloud"] == 10  # 2 episodes x 5 steps
    assert rows["/world/policy/heatmap"] == 4  # replans at steps 0 and 4 of each episode
    texts = [t[0] for t in rrd_column(rrd, "/log", "TextLog:text")]
    assert texts[0].startswith("episode 0: 5 steps") and texts[1].startswith("episode 1: 5 steps")
    successes = [bool(x) for task in info["per_task"] for x in task["metrics"]["successes"]]
    assert texts[2].endswith(f"per-episode success {successes}")
