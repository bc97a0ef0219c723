"""lerobot_hep.dataset_queries: LeRobot 0.6.1's delta_timestamps queries, answered from one-column views, return
exactly what LeRobot's own code returns (tensors, padding, episode-filtered indices, video timestamps)."""

import os
import pickle
import subprocess
import sys
from types import SimpleNamespace

import pytest
import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hep import dataset_queries

from .policy.synthetic_data import make_dataset

DELTAS = {"observation.point_cloud": [-0.1, 0.0], "observation.state": [-0.1, 0.0],
          "action": [0.1 * i for i in range(-1, 15)]}  # DP3's windows at 10 fps, past the episodes' ends


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synthetic"
    make_dataset(root, episodes=3, num_points=32)
    return root


@pytest.fixture
def lerobot_queries():
    """LeRobot's own methods for the test, the module's installed state restored after it."""
    installed = {name: DatasetReader.__dict__.get(name) for name in dataset_queries._REPLACED}
    dataset_queries.uninstall()
    yield
    for name, method in installed.items():
        if method is not None:
            setattr(DatasetReader, name, method)


def picks(ds) -> list[int]:
    """The items compared: both ends of the dataset (windows padded past an episode's ends) and its middle."""
    return sorted({0, 1, len(ds) // 2, len(ds) - 2, len(ds) - 1})


def items(root, episodes=None):
    ds = LeRobotDataset("local/hep_synthetic", root=root, delta_timestamps=DELTAS, episodes=episodes)
    return ds, [ds[i] for i in picks(ds)]


def assert_same_items(expected: list[dict], got: list[dict]) -> None:
    """Same keys, tensors equal with equal dtypes, other values equal."""
    for want, have in zip(expected, got, strict=True):
        assert set(want) == set(have)
        for key, value in want.items():
            if isinstance(value, torch.Tensor):
                assert value.dtype == have[key].dtype and torch.equal(value, have[key]), key
            else:
                assert value == have[key], key


@pytest.mark.parametrize("episodes", [None, [1, 2]])
def test_same_items_as_lerobot(root, episodes, lerobot_queries):
    _, expected = items(root, episodes)
    assert dataset_queries.install()
    _, got = items(root, episodes)
    assert_same_items(expected, got)
    assert got[-1]["action_is_pad"][-1] and not got[0]["action_is_pad"][1]  # windows cross the episode's end


CHILD = """
import pickle, sys
from lerobot.datasets.dataset_reader import DatasetReader
ds, picks = pickle.load(open(sys.argv[1], "rb"))  # unpickling alone must install the fast queries
items = [ds[i] for i in picks]
pickle.dump((DatasetReader._query_hf_dataset.__module__, items), open(sys.argv[2], "wb"))
"""


def test_a_spawned_process_gets_the_fast_queries(root, tmp_path, lerobot_queries):
    """LeRobot's DataLoader workers are spawned interpreters that never import the plugin: unpickling the dataset
    there must install the queries, and they must return what LeRobot's own code returns in this process."""
    ds, expected = items(root)
    assert dataset_queries.install()
    (tmp_path / "in.pkl").write_bytes(pickle.dumps((ds, picks(ds))))
    subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "in.pkl"), str(tmp_path / "out.pkl")], check=True,
                   env={**os.environ, "HF_HUB_OFFLINE": "1"})
    module, got = pickle.loads((tmp_path / "out.pkl").read_bytes())
    assert module == "lerobot_hep.dataset_queries"
    assert_same_items(expected, got)
    dataset_queries.uninstall()
    assert "__reduce_ex__" not in DatasetReader.__dict__  # LeRobot's class inherits object's pickling again


def test_video_timestamps_as_lerobot(root, lerobot_queries):
    ds, _ = items(root, [1, 2])
    reader = ds.reader
    # a stand-in with one "video" key: both versions read its frames' timestamps from the same rows
    fake = SimpleNamespace(_meta=SimpleNamespace(video_keys=["observation.images.front", "observation.images.top"]),
                           hf_dataset=reader.hf_dataset, _absolute_to_relative_idx=reader._absolute_to_relative_idx)
    first = int(reader.hf_dataset[0]["index"])
    query = {"observation.images.front": [first + 3, first + 4, first + 5]}
    want = DatasetReader._get_query_timestamps(fake, 0.7, query)
    assert dataset_queries._get_query_timestamps(fake, 0.7, query) == want
    assert want["observation.images.top"] == [0.7] and len(want["observation.images.front"]) == 3


def test_other_lerobot_versions_are_left_alone(monkeypatch, lerobot_queries):
    import lerobot

    monkeypatch.setattr(lerobot, "__version__", "0.7.0")
    assert not dataset_queries.install()
    assert DatasetReader.__dict__["_query_hf_dataset"] is not dataset_queries._query_hf_dataset
