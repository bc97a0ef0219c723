"""Demo generation: LeRobotDataset round trip, seeds, crash-safe output directory."""

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from lerobot_hep.envs.demos import run_expert_episode  # noqa: E402
from lerobot_hep.envs.generate import generate  # noqa: E402
from lerobot_hep.sim.env import HEPSimEnv  # noqa: E402


def test_dataset_round_trip(tmp_path, small_image):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "reach"
    (tmp_path / "reach.partial").mkdir()  # stale leftovers of an "interrupted" run are cleaned up
    generate("reach_target", 2, root, workers=1, num_points=128, seed=10, image_size=small_image, progress=False)
    assert root.exists() and not (tmp_path / "reach.partial").exists()
    meta = json.loads((root / "meta" / "hep_generation.json").read_text())
    seeds = [e["seed"] for e in meta["episodes"]]

    ds = LeRobotDataset("local/hep_sim_reach_target", root=root)
    assert ds.num_episodes == 2 and ds.fps == 10
    assert ds.meta.video_keys == ["observation.images.front"]

    env = HEPSimEnv("reach_target", num_points=128, observation_height=small_image[0],
                    observation_width=small_image[1], terminate_on_success=False)
    try:
        start = 0
        for ep_idx, seed in enumerate(seeds):
            ep = run_expert_episode(env, seed)  # replay the stored seed
            frames = [ds[start + t] for t in range(len(ep))]
            assert all(int(f["episode_index"]) == ep_idx for f in frames)
            assert int(frames[0]["episode_seed"]) == seed
            assert frames[0]["task"] == "reach the red ball"
            np.testing.assert_array_equal(np.stack([f["observation.point_cloud"].numpy() for f in frames]),
                                          ep.point_cloud)
            np.testing.assert_allclose(np.stack([f["observation.state"].numpy() for f in frames]), ep.state)
            np.testing.assert_allclose(np.stack([f["action"].numpy() for f in frames]), ep.action)
            video = np.stack([f["observation.images.front"].numpy() for f in frames])  # (T, 3, H, W) in [0, 1]
            original = ep.images["front"].transpose(0, 3, 1, 2) / 255.0
            assert np.abs(video - original).mean() < 0.05  # lossy video codec
            start += len(ep)
        assert start == len(ds)
    finally:
        env.close()

    with pytest.raises(FileExistsError):
        generate("reach_target", 1, root, workers=1, num_points=128, image_size=small_image, progress=False)


def test_restricted_placement_is_recorded_and_replays(tmp_path, small_image):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    region = (0.38, -0.12, 0.45, 0.0)
    root = tmp_path / "reach_corner"
    generate("reach_target", 1, root, workers=1, num_points=128, image_size=small_image, progress=False,
             spawn_region=region)
    meta = json.loads((root / "meta" / "hep_generation.json").read_text())
    assert meta["spawn_region"] == list(region) and meta["object_yaw_range"] is None
    cloud0 = LeRobotDataset("local/x", root=root)[0]["observation.point_cloud"].numpy()
    seed = meta["episodes"][0]["seed"]
    for restricted, same in ((region, True), (None, False)):
        env = HEPSimEnv("reach_target", num_points=128, observation_height=small_image[0],
                        observation_width=small_image[1], spawn_region=restricted)
        try:
            obs, _ = env.reset(seed=seed)
            assert np.array_equal(obs["point_cloud"], cloud0) == same
        finally:
            env.close()
    with pytest.raises(ValueError, match="inside"):  # refused before anything is written
        generate("reach_target", 1, tmp_path / "bad", workers=1, spawn_region=(0.1, -0.12, 0.45, 0.0))
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad.partial").exists()
