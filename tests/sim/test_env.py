"""Gymnasium env contract, LeRobot env config and lerobot-eval's observation preprocessing."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

import gymnasium as gym  # noqa: E402

import lerobot_hep.sim  # noqa: E402,F401  (registers the gym ids)


@pytest.fixture(scope="module")
def env(small_image):
    e = gym.make("hep_sim/pick_lift-v0", num_points=256, observation_height=small_image[0],
                 observation_width=small_image[1], visualization_height=48, visualization_width=64)
    yield e
    e.close()


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")  # absolute poses are not in [-1, 1]
def test_gymnasium_env_checker(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped, skip_render_check=False)


def test_observation_contents(env, small_image):
    obs, info = env.reset(seed=7)
    assert obs["point_cloud"].shape == (256, 6) and obs["point_cloud"].dtype == np.float32
    assert obs["agent_pos"].shape == (10,)
    assert obs["pixels"]["front"].shape == (*small_image, 3) and obs["pixels"]["front"].dtype == np.uint8
    assert info["is_success"] is False and info["episode_seed"] == 7
    # agent_pos is pose10 of the home TCP: (0.45, 0, 0.30), pointing down, gripper open.
    assert np.allclose(obs["agent_pos"], [0.45, 0, 0.3, 1, 0, 0, -1, 0, 0, 0], atol=2e-3)
    assert env.unwrapped._max_episode_steps == 80 and env.unwrapped.metadata["render_fps"] == 10
    assert env.unwrapped.task_description == "pick up the red block and lift it"
    # Same seed -> same cloud.
    obs2, _ = env.reset(seed=7)
    assert np.array_equal(obs["point_cloud"], obs2["point_cloud"])


def test_expert_through_env_succeeds_and_terminates(env):
    env.reset(seed=1)
    expert = env.unwrapped.make_expert()
    for _ in range(80):
        obs, reward, terminated, truncated, info = env.step(expert.act())
        if terminated or truncated:
            break
    assert terminated and info["is_success"] and reward == 1.0


def test_lerobot_config_vector_env_and_preprocess(small_image):
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    import lerobot_hep.sim.config  # noqa: F401  registers --env.type=hep_sim

    cfg = make_env_config("hep_sim", task="push_button", num_points=128, observation_height=small_image[0],
                          observation_width=small_image[1])
    feats = env_to_policy_features(cfg)
    assert feats["action"].shape == (10,) and feats["observation.state"].shape == (10,)
    assert feats["observation.point_cloud"].shape == (128, 6)
    assert feats["observation.images.front"].shape == (3, *small_image)
    vec = make_env(cfg, n_envs=2, use_async_envs=False)["hep_sim"][0]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        assert vec.call("_max_episode_steps")[0] == 50
        assert list(vec.call("task_description")) == ["push the red button"] * 2
        batch = preprocess_observation(obs)
        assert batch["observation.point_cloud"].shape == (2, 128, 6)
        assert batch["observation.state"].shape == (2, 10)
        assert batch["observation.images.front"].shape == (2, 3, *small_image)
        assert not np.array_equal(obs["point_cloud"][0], obs["point_cloud"][1])  # different seeds
        obs, reward, term, trunc, info = vec.step(obs["agent_pos"])  # hold still
        assert info["is_success"].shape == (2,) and not info["is_success"].any()
    finally:
        vec.close()
    with pytest.raises(ValueError, match="unknown task"):
        make_env_config("hep_sim", task="nope")


def test_config_import_is_light():
    code = ("import sys, lerobot_hep.sim.config, lerobot_hep.sim; "
            "assert 'mujoco' not in sys.modules and 'lerobot_hep.sim.scene' not in sys.modules; "
            "import gymnasium as gym; assert 'hep_sim/open_drawer-v0' in gym.registry")
    subprocess.run([sys.executable, "-c", code], check=True)
