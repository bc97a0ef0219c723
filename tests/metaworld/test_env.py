"""The Meta-World wrapper: gymnasium contract, observations, absolute -> delta actions, Meta-World's own experts and
success criterion, the ``hep_metaworld`` LeRobot env config, and clear errors on bad inputs."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("metaworld")

import gymnasium as gym  # noqa: E402

import lerobot_hep.metaworld  # noqa: E402,F401  (registers the gym ids)
from lerobot_hep.envs.demos import run_expert_episode  # noqa: E402
from lerobot_hep.metaworld import constants as C  # noqa: E402
from lerobot_hep.metaworld.env import HEPMetaWorldEnv  # noqa: E402

from .conftest import N_POINTS  # noqa: E402

CHOSEN_TASKS = C.TASK_NAMES  # every registered task


def make(task="reach-v3", small=(60, 80), **kw):
    return HEPMetaWorldEnv(task, num_points=N_POINTS, observation_height=small[0], observation_width=small[1],
                           visualization_height=48, visualization_width=64, **kw)


@pytest.fixture(scope="module")
def env(small_image):
    e = gym.make("hep_metaworld/reach-v3-v0", num_points=N_POINTS, observation_height=small_image[0],
                 observation_width=small_image[1], visualization_height=48, visualization_width=64)
    yield e
    e.close()


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")  # absolute targets are not in [-1, 1]
def test_gymnasium_env_checker(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped, skip_render_check=False)


def test_observation_contents(env, small_image):
    obs, info = env.reset(seed=3)
    cloud = obs["point_cloud"]
    assert cloud.shape == (N_POINTS, 6) and cloud.dtype == np.float32
    lo, hi = np.array(C.WORKSPACE_MIN), np.array(C.WORKSPACE_MAX)
    assert (cloud[:, :3] >= lo).all() and (cloud[:, :3] <= hi).all()
    assert (cloud[:, 3:] >= 0).all() and (cloud[:, 3:] <= 1).all()
    assert cloud[:, 2].max() > 0.05  # not only the table top: the arm / goal stand out of it
    assert obs["agent_pos"].shape == (4,) and obs["agent_pos"].dtype == np.float32
    raw = env.unwrapped.raw_observation
    np.testing.assert_allclose(obs["agent_pos"][:3], raw[:3], atol=1e-6)  # Meta-World's hand position
    assert obs["agent_pos"][3] == pytest.approx(0.0, abs=0.02)  # gripper open at reset
    assert obs["pixels"]["corner2"].shape == (*small_image, 3) and obs["pixels"]["corner2"].dtype == np.uint8
    assert info == {"is_success": False, "episode_seed": 3}
    assert env.unwrapped._max_episode_steps == 500 and env.unwrapped.metadata["render_fps"] == 80
    assert env.unwrapped.task_description == "reach the red goal"
    # Same seed -> same episode; another seed -> another goal.
    obs2, _ = env.reset(seed=3)
    assert np.array_equal(obs["point_cloud"], obs2["point_cloud"])
    goal3 = env.unwrapped.raw_observation[36:39].copy()
    env.reset(seed=4)
    assert not np.allclose(goal3, env.unwrapped.raw_observation[36:39])


def test_absolute_target_becomes_metaworld_delta_and_is_reached():
    e = make()
    try:
        e.reset(seed=0)
        mocap = e.mocap_position()
        # Conversion: (target - mocap) / action_scale, clipped; gripper effort 2 g - 1.
        target = np.array([*(mocap + [0.004, -0.007, 0.002]), 1.0])
        np.testing.assert_allclose(e.absolute_to_delta(target), [0.4, -0.7, 0.2, 1.0], atol=1e-9)
        far = np.array([*(mocap + [0.1, -0.05, 0.0]), 0.25])
        np.testing.assert_allclose(e.absolute_to_delta(far), [1.0, -1.0, 0.0, -0.5], atol=1e-9)
        np.testing.assert_allclose(e.delta_to_absolute(e.absolute_to_delta(target)), target, atol=1e-6)
        # A target within one step is commanded exactly.
        e.step(target)
        np.testing.assert_allclose(e.mocap_position(), target[:3], atol=1e-9)
        # A target 8 cm away (x, y, z) is reached by the hand, not just the mocap, after the moves and a settle.
        goal = np.array([*(e.state_vector()[:3] + [0.08, 0.06, -0.05]), 0.0])
        for _ in range(25):
            obs, *_ = e.step(goal)
        np.testing.assert_allclose(e.mocap_position(), goal[:3], atol=1e-9)
        np.testing.assert_allclose(obs["agent_pos"][:3], goal[:3], atol=0.005)
        # Closing the gripper reads as closing in agent_pos.
        for _ in range(15):
            obs, *_ = e.step(np.array([*goal[:3], 1.0]))
        assert obs["agent_pos"][3] > 0.5
    finally:
        e.close()


@pytest.mark.parametrize("task", CHOSEN_TASKS)
def test_scripted_expert_succeeds_by_metaworlds_criterion(task):
    e = make(task, pixel_cameras="", terminate_on_success=False)
    try:
        ep = run_expert_episode(e, 0)  # one episode per task (the generate tests record more seeds)
        assert ep.success, f"{task}: expert failed in {len(ep)} steps"
        assert len(ep) < e._max_episode_steps  # stopped by the expert (done), not by the step limit
        assert ep.state.shape == (len(ep), 4) and ep.action.shape == (len(ep), 4)
        raw = e._raw  # the wrapper's flag is Meta-World's own evaluation of the final state
        _, metaworld_info = raw.evaluate_state(raw._last_stable_obs, e.absolute_to_delta(ep.action[-1]))
        assert bool(metaworld_info["success"]) and e.success
        assert ep.keyframe_steps and ep.keyframe_steps[-1] == len(ep) - 1
        e.reset(seed=0)  # and it is not "success" before anything happened
        _, metaworld_info = e._raw.evaluate_state(e.raw_observation, np.zeros(4))
        assert not metaworld_info["success"] and not e.success
    finally:
        e.close()


def test_lerobot_config_vector_env_and_preprocess(small_image):
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    cfg = make_env_config("hep_metaworld", task="button-press-topdown-v3", num_points=128,
                          observation_height=small_image[0], observation_width=small_image[1])
    feats = env_to_policy_features(cfg)
    assert feats["action"].shape == (4,) and feats["observation.state"].shape == (4,)
    assert feats["observation.point_cloud"].shape == (128, 6)
    assert feats["observation.images.corner2"].shape == (3, *small_image)
    vec = make_env(cfg, n_envs=2, use_async_envs=False)["hep_metaworld"][0]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        assert vec.call("_max_episode_steps")[0] == 500
        assert list(vec.call("task_description")) == ["press the button down"] * 2
        batch = preprocess_observation(obs)
        assert batch["observation.point_cloud"].shape == (2, 128, 6)
        assert batch["observation.state"].shape == (2, 4)
        assert batch["observation.images.corner2"].shape == (2, 3, *small_image)
        assert not np.array_equal(obs["point_cloud"][0], obs["point_cloud"][1])  # different seeds
        obs, reward, term, trunc, info = vec.step(obs["agent_pos"])  # hold still
        assert info["is_success"].shape == (2,) and not info["is_success"].any()
    finally:
        vec.close()


def test_bad_inputs_raise_clear_errors():
    from lerobot.envs.factory import make_env_config

    with pytest.raises(ValueError, match="unknown task 'pick-place-v2'"):
        HEPMetaWorldEnv("pick-place-v2")
    with pytest.raises(ValueError, match="unknown task"):
        make_env_config("hep_metaworld", task="nope")
    with pytest.raises(ValueError, match="unknown camera 'front'"):
        HEPMetaWorldEnv("reach-v3", cameras="corner,front")
    with pytest.raises(ValueError, match="unknown camera"):
        make_env_config("hep_metaworld", pixel_cameras="front")
    e = make()
    try:
        e.reset(seed=0)
        with pytest.raises(ValueError, match=r"shape \(4,\)"):
            e.step(np.zeros(10))
        with pytest.raises(ValueError, match="finite"):
            e.step(np.array([0.0, 0.6, np.nan, 0.0]))
    finally:
        e.close()
    with pytest.raises(ValueError, match="unknown suite"):
        from lerobot_hep.envs.generate import generate

        generate("reach-v3", 1, "/nonexistent/x", suite="nope")


def test_import_is_light():
    code = ("import sys, lerobot_hep, lerobot_hep.metaworld.config; "
            "heavy = [m for m in ('metaworld', 'mujoco', 'escnn') if m in sys.modules]; assert not heavy, heavy; "
            "import gymnasium as gym; assert 'hep_metaworld/drawer-open-v3-v0' in gym.registry; "
            "from lerobot.envs.configs import EnvConfig; assert 'hep_metaworld' in EnvConfig.get_known_choices()")
    subprocess.run([sys.executable, "-c", code], check=True)
