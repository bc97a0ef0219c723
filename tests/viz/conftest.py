"""Shared fixtures: a tiny synthetic LeRobot dataset and a tiny (untrained) HEP checkpoint made from it."""

import os
import warnings

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
warnings.filterwarnings("ignore", message=".*py3nj.*")


def pytest_configure(config):
    config.addinivalue_line("filterwarnings", "ignore:.*block_diag.*:DeprecationWarning")
    config.addinivalue_line("filterwarnings", "ignore:.*py3nj.*:UserWarning")
    config.addinivalue_line("filterwarnings", "ignore:.*load_recording is deprecated.*")


@pytest.fixture(scope="session")
def dataset_root(tmp_path_factory):
    from tests.policy.synthetic_data import make_dataset

    root = tmp_path_factory.mktemp("viz_data") / "synthetic"
    make_dataset(root, episodes=2, num_points=256)
    return root


@pytest.fixture(scope="session")
def checkpoint(dataset_root, tmp_path_factory):
    """``pretrained_model``-style dir (config, weights, processors) of a tiny HEP policy, 4 actions per chunk."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hep.policy.modeling_hep import HEPPolicy
    from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors
    from tests.policy.test_policy import make_config

    out = tmp_path_factory.mktemp("viz_ckpt") / "pretrained_model"
    config = make_config(n_action_steps=4)
    stats = LeRobotDataset("local/hep_synthetic", root=dataset_root).meta.stats
    torch.manual_seed(0)
    policy = HEPPolicy(config).eval()
    pre, post = make_hep_pre_post_processors(config, stats)
    for part in (policy, pre, post):
        part.save_pretrained(out)
    return out
