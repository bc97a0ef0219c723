"""Training straight from an RGB-D recording: the on-the-fly clouds equal the converter's, and lerobot-train runs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lerobot_hep.pointcloud import OBS_POINT_CLOUD

from .test_record_convert import record

REPO_ID = "local/ur5e_sim"
N = 256


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """One recorded sim episode (3 cameras 48 x 64, up to 30 frames) and the scene's exact calibration file."""
    from lerobot_hep.real.calibration import save_calibration
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.sim_backends import ground_truth_calibration
    from lerobot_hep.real.ur5e import UR5e

    base = tmp_path_factory.mktemp("rgbd")
    proc = record(base / "ds", episodes=1, episode_time_s=3)  # real time: a busy machine records fewer frames
    assert proc.returncode == 0, proc.stderr[-3000:]
    robot = UR5e(UR5eConfig(backend="sim", calibration_dir=base, sim_image_height=48, sim_image_width=64))
    with robot:
        calibration = save_calibration(ground_truth_calibration(robot.cameras), base / "extrinsics.json")
    return base / "ds", calibration


def lerobot_train_batches(root, batch_size):
    """The recording's batches as lerobot-train hands them to the preprocessor: uint8 RGB scaled to [0, 1], depth
    decoded in LeRobot's default unit (mm)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(REPO_ID, root=root, return_uint8=True)
    for batch in torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False):
        for key in dataset.meta.camera_keys:
            if batch[key].dtype == torch.uint8:
                batch[key] = batch[key].to(torch.float32) / 255.0
        yield dataset, batch


def test_on_the_fly_clouds_equal_the_converters(recording, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_hep.policy.configuration_hep import HEPConfig
    from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors
    from lerobot_hep.real.to_point_cloud import convert

    root, calibration = recording
    convert(root, tmp_path / "hep", calibration, N, src_repo_id=REPO_ID)
    converted = LeRobotDataset("local/ur5e_hep", root=tmp_path / "hep")

    def inferred_config(meta_features, **kw):  # make_policy's feature inference
        feats = dataset_to_policy_features(meta_features)
        config = HEPConfig(device="cpu", num_points=N, output_features={"action": feats.pop("action")},
                           input_features=feats, **kw)
        config.set_dataset_feature_metadata(meta_features)
        return config

    compared = 0
    for dataset, batch in lerobot_train_batches(root, batch_size=2):
        if compared == 0:
            config = inferred_config(dataset.meta.features, point_cloud_calibration_path=str(calibration))
            assert config.input_features == inferred_config(converted.meta.features).input_features
            preprocessor, _ = make_hep_pre_post_processors(config, dataset.meta.stats)
        clouds = preprocessor(batch)[OBS_POINT_CLOUD]
        reference = torch.stack([converted[int(i)][OBS_POINT_CLOUD] for i in batch["index"]])
        assert clouds.shape == reference.shape == (len(batch["index"]), N, 6)
        torch.testing.assert_close(clouds, reference, rtol=0, atol=0)  # bit for bit: same points, same order
        compared += len(batch["index"])
    # two batches at least: 3 s at 10 fps records 30 frames; 1.2 s gave 1 with five processes on two cores
    assert compared == converted.meta.total_frames >= 3
    assert float(reference[..., :3].std(1).min()) > 0.05  # real scene clouds, not a degenerate case


@pytest.mark.slow
def test_lerobot_train_two_steps_from_the_recording(recording, tmp_path):
    """lerobot-train --policy.point_cloud_calibration_path on the raw recording; the checkpoint's preprocessor
    fuses with the same settings."""
    from lerobot.processor import PolicyProcessorPipeline

    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from tests.policy.test_policy import SMALL

    root, calibration = recording
    config = tmp_path / "hep_tiny.json"
    policy = {k: list(v) if isinstance(v, tuple) else v for k, v in {**SMALL, "num_points": N}.items()}
    config.write_text(json.dumps({"policy": {"type": "hep", "push_to_hub": False, **policy}}))
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    train = subprocess.run([str(Path(sys.executable).with_name("lerobot-train")), f"--config_path={config}",
                            f"--dataset.repo_id={REPO_ID}", f"--dataset.root={root}",
                            f"--policy.point_cloud_calibration_path={calibration}", f"--output_dir={tmp_path / 'run'}",
                            "--steps=2", "--wandb.enable=false", "--num_workers=0", "--batch_size=2", "--log_freq=1",
                            "--save_freq=2"], capture_output=True, text=True, env=env, timeout=600)
    assert train.returncode == 0, train.stdout[-3000:] + train.stderr[-3000:]
    assert "loss_high" in train.stdout + train.stderr
    ckpt = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((ckpt / "config.json").read_text())
    assert saved["point_cloud_calibration_path"] == str(calibration)
    assert sorted(saved["input_features"]) == [OBS_POINT_CLOUD, "observation.state"]
    assert saved["input_features"][OBS_POINT_CLOUD]["shape"] == [N, 6]
    pre = PolicyProcessorPipeline.from_pretrained(ckpt, "policy_preprocessor.json")
    fusion = next(s for s in pre.steps if type(s).__name__ == "RGBDPointCloudProcessorStep")
    assert (fusion.calibration_path, fusion.num_points, fusion.depth_unit) == (str(calibration), N, "mm")
