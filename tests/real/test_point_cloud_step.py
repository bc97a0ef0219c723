"""The RGB-D fusion processor step on a synthetic camera above a flat table: clouds, seeding, errors, saving."""

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import PolicyProcessorPipeline, TransitionKey, create_transition

from lerobot_hep.pointcloud import OBS_POINT_CLOUD, intrinsics_from_fovy
from lerobot_hep.real.calibration import Calibration, CalibrationError, CameraCalibration, save_calibration
from lerobot_hep.real.point_cloud_step import RGBDPointCloudProcessorStep
from lerobot_hep.real.to_point_cloud import frame_point_cloud

H, W, N = 24, 32, 32
WS_MIN, WS_MAX = (0.3, -0.2, -0.02), (0.7, 0.2, 0.38)
COLOUR = (0.2, 0.4, 0.6)
# 1 m above the table (z = 0) at (0.5, 0, 1), looking straight down: OpenCV x -> base -y, y -> base -x, z -> base -z
CAM_TO_BASE = np.array([[0.0, -1, 0, 0.5], [-1, 0, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]])


@pytest.fixture
def calibration_file(tmp_path):
    k = intrinsics_from_fovy(45.0, H, W)
    calib = Calibration({"111": CameraCalibration("111", "front", CAM_TO_BASE, k, (H, W))})
    return str(save_calibration(calib, tmp_path / "extrinsics.json"))


def fusion(path, **kw):
    return RGBDPointCloudProcessorStep(calibration_path=path, workspace_min=WS_MIN, workspace_max=WS_MAX, num_points=N,
                                       **kw)


def table_batch(batch_size=2, depth_mm=1000.0, cameras=("front",)):
    """Observation of ``batch_size`` frames: every camera sees the table 1 m away, uniformly coloured."""
    obs = {"observation.state": torch.zeros(batch_size, 10)}
    for name in cameras:
        obs[f"observation.images.{name}"] = torch.tensor(COLOUR).view(1, 3, 1, 1).expand(batch_size, 3, H, W).clone()
        obs[f"observation.images.{name}_depth"] = torch.full((batch_size, 1, H, W), depth_mm)
    return obs


def run(step, obs, index):
    transition = create_transition(observation=obs, complementary_data={"index": torch.tensor(index)})
    return step(transition)[TransitionKey.OBSERVATION]


def test_fuses_the_table_per_frame_with_the_frame_index_as_seed(calibration_file):
    step = fusion(calibration_file)
    obs = table_batch(3)
    out = run(step, obs, [5, 9, 5])
    cloud = out[OBS_POINT_CLOUD]
    assert cloud.shape == (3, N, 6) and cloud.dtype == torch.float32
    assert set(out) == {"observation.state", OBS_POINT_CLOUD}  # the images are consumed
    torch.testing.assert_close(cloud[..., 2], torch.zeros(3, N), atol=1e-6, rtol=0)  # on the table
    torch.testing.assert_close(cloud[..., 3:], torch.tensor(COLOUR).expand(3, N, 3))
    lo, hi = torch.tensor(WS_MIN), torch.tensor(WS_MAX)
    assert bool(((cloud[..., :3] >= lo) & (cloud[..., :3] <= hi)).all())
    # a pixel covers 3.5 cm of table, about 130 fall in the box: farthest-point sampling spreads 32 over all of it
    extent = cloud[..., :2].amax(1) - cloud[..., :2].amin(1)
    assert bool((extent > 0.3).all())
    assert torch.equal(cloud[0], cloud[2]) and not torch.equal(cloud[0], cloud[1])  # same index, same points
    images = {k: v[1] for k, v in obs.items() if k.startswith("observation.images.")}
    expected = frame_point_cloud(images, 9, ["front"], step.calibration, N, WS_MIN, WS_MAX, depth_unit="mm")
    assert torch.equal(cloud[1], expected)  # the converter's function, frame 9
    metres = run(fusion(calibration_file, depth_unit="m"), table_batch(3, depth_mm=1.0), [5, 9, 5])
    assert torch.equal(metres[OBS_POINT_CLOUD], cloud)


def test_a_cloud_that_is_there_passes_and_features_are_replaced(calibration_file):
    step = fusion(calibration_file)
    obs = {**table_batch(1), OBS_POINT_CLOUD: torch.zeros(1, 7, 6)}
    out = run(step, obs, [0])
    assert out.keys() == obs.keys() and all(out[k] is obs[k] for k in obs)  # untouched (deployment: the robot fused it)
    feats = {PipelineFeatureType.OBSERVATION: {
        "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, H, W)),
        "observation.images.front_depth": PolicyFeature(FeatureType.VISUAL, (1, H, W)),
        "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, H, W)),  # no depth: not fused, kept
        "observation.state": PolicyFeature(FeatureType.STATE, (10,))}}
    out = step.transform_features(feats)[PipelineFeatureType.OBSERVATION]
    assert sorted(out) == ["observation.images.wrist", OBS_POINT_CLOUD, "observation.state"]
    assert tuple(out[OBS_POINT_CLOUD].shape) == (N, 6)


def test_the_saved_step_loads_without_the_calibration_file(calibration_file, tmp_path):
    """A checkpoint's pipeline on the robot PC: the file is read only when a frame needs fusing."""
    pipeline = PolicyProcessorPipeline(steps=[fusion(calibration_file, seed=3)], name="policy_preprocessor")
    pipeline.save_pretrained(tmp_path / "ckpt")
    (tmp_path / "extrinsics.json").unlink()
    loaded = PolicyProcessorPipeline.from_pretrained(tmp_path / "ckpt", "policy_preprocessor.json")
    (step,) = loaded.steps
    assert isinstance(step, RGBDPointCloudProcessorStep) and step.seed == 3 and step.num_points == N
    live = {"observation.state": torch.zeros(1, 10), OBS_POINT_CLOUD: torch.ones(1, N, 6)}
    assert torch.equal(loaded({**live, "index": torch.tensor([0])})[OBS_POINT_CLOUD], torch.ones(1, N, 6))
    with pytest.raises(CalibrationError, match="extrinsics.json does not exist"):
        loaded({**table_batch(1), "index": torch.tensor([0])})


def test_errors_name_the_camera_or_the_frame(calibration_file):
    step = fusion(calibration_file)
    with pytest.raises(CalibrationError, match=r"\['left'\] of the recording have no entry in calibration file .*"
                                               r"extrinsics.json \(calibrated cameras: \['front'\]\)"):
        run(step, table_batch(1, cameras=("front", "left")), [0])
    nan = table_batch(2)
    nan["observation.images.front_depth"][1] = float("nan")
    with pytest.raises(ValueError, match=r"frame 8, camera 'front': no depth pixel in \[0.1, 3.0\] m \(decoded depth "
                                         r"all NaN\)"):
        run(step, nan, [7, 8])
    with pytest.raises(ValueError, match=r"frame 4, camera 'front'.*\(decoded depth 1..1 mm\).*another unit than 'mm'"):
        run(step, table_batch(1, depth_mm=1.0), [4])  # metres read as millimetres
    far = RGBDPointCloudProcessorStep(calibration_file, (2.0, -0.2, -0.02), (2.4, 0.2, 0.38), N)
    with pytest.raises(ValueError, match=r"frame 3 \(cameras \['front'\]\): .*empty point cloud after cropping"):
        run(far, table_batch(1), [3])
    with pytest.raises(ValueError, match="needs each frame's dataset 'index'"):
        step(create_transition(observation=table_batch(1)))
    with pytest.raises(ValueError, match="neither 'observation.point_cloud' nor an RGB \\+ depth camera pair"):
        run(step, {"observation.state": torch.zeros(1, 10)}, [0])
    with pytest.raises(ValueError, match="depth_unit must be one of"):
        fusion(calibration_file, depth_unit="cm")
