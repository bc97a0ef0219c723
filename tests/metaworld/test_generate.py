"""Meta-World demos through the shared generator (``--suite metaworld``): a LeRobotDataset with 4-D state / action
whose frames equal a replay of the stored seeds, and a short lerobot-train of HEP's Meta-World preset on it."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("metaworld")

from lerobot_hep.envs.demos import run_expert_episode  # noqa: E402
from lerobot_hep.envs.generate import generate  # noqa: E402
from lerobot_hep.metaworld.env import HEPMetaWorldEnv  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
N = 128


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, small_image):
    root = tmp_path_factory.mktemp("mw") / "reach"
    generate("reach-v3", 2, root, workers=1, num_points=N, seed=5, image_size=small_image, progress=False,
             suite="metaworld")
    return root


def test_dataset_round_trip(dataset, small_image):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    meta = json.loads((dataset / "meta" / "hep_generation.json").read_text())
    assert meta["suite"] == "metaworld" and meta["task"] == "reach-v3"
    assert meta["cameras"] == ["corner", "corner3", "topview"] and meta["video_cameras"] == ["corner2"]
    seeds = [e["seed"] for e in meta["episodes"]]
    ds = LeRobotDataset("local/hep_metaworld_reach-v3", root=dataset)
    assert ds.num_episodes == 2 and ds.fps == 80
    assert ds.meta.video_keys == ["observation.images.corner2"]
    assert ds.features["observation.state"]["shape"] == (4,) and ds.features["action"]["shape"] == (4,)
    assert ds.features["observation.state"]["names"] == ["x", "y", "z", "gripper"]
    assert ds.features["observation.point_cloud"]["shape"] == (N, 6)

    env = HEPMetaWorldEnv("reach-v3", num_points=N, observation_height=small_image[0],
                          observation_width=small_image[1], terminate_on_success=False)
    try:
        start = 0
        for ep_idx, seed in enumerate(seeds):
            ep = run_expert_episode(env, seed)  # replay the stored seed
            assert ep.success and len(ep) == meta["episodes"][ep_idx]["length"]
            frames = [ds[start + t] for t in range(len(ep))]
            assert all(int(f["episode_index"]) == ep_idx for f in frames)
            assert int(frames[0]["episode_seed"]) == seed and frames[0]["task"] == "reach the red goal"
            np.testing.assert_array_equal(np.stack([f["observation.point_cloud"].numpy() for f in frames]),
                                          ep.point_cloud)
            np.testing.assert_array_equal(np.stack([f["observation.state"].numpy() for f in frames]), ep.state)
            np.testing.assert_array_equal(np.stack([f["action"].numpy() for f in frames]), ep.action)
            video = np.stack([f["observation.images.corner2"].numpy() for f in frames])  # (T, 3, H, W) in [0, 1]
            assert np.abs(video - ep.images["corner2"].transpose(0, 3, 1, 2) / 255.0).mean() < 0.05  # lossy codec
            start += len(ep)
        assert start == len(ds)
    finally:
        env.close()
    with pytest.raises(ValueError, match="spawn_region is not an option of suite 'metaworld'"):
        generate("reach-v3", 1, dataset.parent / "bad", workers=1, suite="metaworld", spawn_region=(0, 0, 1, 1))
    with pytest.raises(ValueError, match="unknown task 'reach_target' for suite 'metaworld'"):
        generate("reach_target", 1, dataset.parent / "bad", workers=1, suite="metaworld")
    assert not (dataset.parent / "bad").exists()


@pytest.mark.slow
def test_lerobot_train_and_eval_hep_metaworld_preset(dataset, tmp_path, small_image):
    """Two steps of ``lerobot-train --config_path=configs/hep_metaworld_cpu.json`` (xyz_gripper, Meta-World box),
    then ``lerobot-eval --env.type=hep_metaworld`` of the checkpoint (a 4-step episode)."""
    train = Path(sys.executable).with_name("lerobot-train")
    out = tmp_path / "run"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [str(train), f"--config_path={REPO / 'configs' / 'hep_metaworld_cpu.json'}",
         "--dataset.repo_id=local/hep_metaworld_reach-v3", f"--dataset.root={dataset}", f"--output_dir={out}",
         f"--policy.num_points={N}", "--steps=2", "--batch_size=2", "--num_workers=0", "--log_freq=1",
         "--save_freq=2", "--wandb.enable=false"],
        capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    saved = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert saved["action_layout"] == "xyz_gripper" and saved["workspace_min"] == [-0.35, 0.35, -0.02]
    assert saved["input_features"]["observation.state"]["shape"] == [4]

    proc = subprocess.run(
        [str(train.with_name("lerobot-eval")), f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}",
         "--env.type=hep_metaworld", "--env.task=reach-v3", f"--env.num_points={N}", "--env.episode_length=4",
         f"--env.observation_height={small_image[0]}", f"--env.observation_width={small_image[1]}",
         "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu", f"--output_dir={tmp_path / 'eval'}"],
        capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    overall = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]
    assert int(overall["n_episodes"]) == 1 and 0.0 <= float(overall["pc_success"]) <= 100.0
