"""Train from an RGB-D recording without converting it: the processor step that fuses ``observation.point_cloud``.

    lerobot-train --policy.type=hep --dataset.repo_id=lab/ur5e_pick --dataset.root=data/ur5e_pick \
        --policy.point_cloud_calibration_path=calib/extrinsics.json

With ``HEPConfig.point_cloud_calibration_path`` set, HEP's preprocessor (``make_hep_pre_post_processors``) puts
this step, found by its registry name ``hep_rgbd_point_cloud_processor``, before the crop/resample step. For every
frame of the batch it runs :func:`lerobot_hep.real.to_point_cloud.frame_point_cloud`, the converter's function,
with the frame's dataset ``index`` as sampling seed, so it yields the converter's cloud for that frame.

Why a processor step and not a dataset wrapper: lerobot-train builds its dataset itself from ``--dataset.*`` and
gives a plugin no hook to wrap it, but it builds the preprocessor through the policy's factory; the step is also
saved with the checkpoint's pipeline, so the fusion settings travel with the model. The cost: preprocessors run in
the training process on the collated batch, not in the DataLoader workers, so the fusion is serial and adds its
per-frame time to every step (``benchmarks/bench_rgbd_point_cloud.py`` measures it); the offline converter pays it
once.

The step lives here, not in ``lerobot_hep.policy``, because it reads the camera calibration (``calibration.py``)
and the policy package never imports the robot package; importing ``lerobot_hep`` (as every LeRobot CLI does)
imports this module and registers the step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property
from typing import Any

import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry, TransitionKey

from lerobot_hep.pointcloud import METRES_PER_DEPTH_UNIT, OBS_POINT_CLOUD, rgbd_camera_names, rgbd_image_keys
from lerobot_hep.policy.processor_hep import RGBD_POINT_CLOUD_STEP

from .calibration import Calibration, load_calibration
from .to_point_cloud import MAX_DEPTH_M, MIN_DEPTH_M, check_cameras_calibrated, frame_point_cloud


@ProcessorStepRegistry.register(name=RGBD_POINT_CLOUD_STEP)
@dataclass
class RGBDPointCloudProcessorStep(ObservationProcessorStep):
    """Replace a batch's RGB-D camera images by the ``(B, num_points, 6)`` cloud fused from them.

    Input observation: per camera ``<name>`` ``observation.images.<name>`` ``(B, 3, H, W)`` RGB in [0, 1] and
    ``observation.images.<name>_depth`` ``(B, 1, H, W)`` depth in ``depth_unit``, plus the frames' dataset
    ``index`` ``(B,)`` in the complementary data (the step runs after LeRobot's batching step). Output: the same
    observation with those images removed and ``observation.point_cloud`` ``(B, num_points, 6)`` (base frame,
    metres; rgb in [0, 1]) added. An observation that already has a cloud passes unchanged (deployment: the robot
    fuses the live cloud itself). The calibration file is read at the first batch that needs it, so a checkpoint's
    pipeline loads on a machine without it.
    """

    calibration_path: str  # camera extrinsics + intrinsics JSON (calibration.py), cameras matched by name
    workspace_min: tuple[float, float, float]  # crop box, robot-base frame, metres
    workspace_max: tuple[float, float, float]
    num_points: int  # points per fused cloud (farthest-point sampled)
    depth_unit: str = "mm"  # unit of the decoded depth images: lerobot-train's --dataset.depth_output_unit
    seed: int = 0  # sampling seed, combined with each frame's index (the converter's --seed)
    min_depth: float = MIN_DEPTH_M  # metres; nearer depth pixels are invalid
    max_depth: float = MAX_DEPTH_M  # metres; farther depth pixels are dropped

    def __post_init__(self):
        if not self.calibration_path:
            raise ValueError(f"{RGBD_POINT_CLOUD_STEP} needs a calibration_path (the camera extrinsics JSON)")
        if self.depth_unit not in METRES_PER_DEPTH_UNIT:
            raise ValueError(f"depth_unit must be one of {sorted(METRES_PER_DEPTH_UNIT)}, got {self.depth_unit!r}")
        self.workspace_min, self.workspace_max = tuple(self.workspace_min), tuple(self.workspace_max)

    @cached_property
    def calibration(self) -> Calibration:
        return load_calibration(self.calibration_path)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        if OBS_POINT_CLOUD in observation:
            return observation
        cameras = rgbd_camera_names(observation)
        if not cameras:
            raise ValueError(f"observation has neither '{OBS_POINT_CLOUD}' nor an RGB + depth camera pair "
                             f"(keys: {sorted(observation)})")
        check_cameras_calibrated(cameras, self.calibration, f"calibration file {self.calibration_path}")
        keys = [key for name in cameras for key in rgbd_image_keys(name)]
        images = {key: torch.as_tensor(observation[key]) for key in keys}
        for key, image in images.items():
            if image.dim() != 4:
                raise ValueError(f"'{key}' must be a batch (B, C, H, W), got shape {tuple(image.shape)}")
        index = (self.transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}).get("index")
        if index is None:
            raise ValueError(f"{RGBD_POINT_CLOUD_STEP} needs each frame's dataset 'index' (it seeds the frame's "
                             "sampling, as in the converter); the batch has none")
        clouds = [frame_point_cloud({key: image[b] for key, image in images.items()}, int(i), cameras,
                                    self.calibration, self.num_points, self.workspace_min, self.workspace_max,
                                    self.seed, self.depth_unit, self.min_depth, self.max_depth)
                  for b, i in enumerate(torch.as_tensor(index).reshape(-1).tolist())]
        out = {key: value for key, value in observation.items() if key not in images}
        out[OBS_POINT_CLOUD] = torch.stack(clouds)
        return out

    def get_config(self) -> dict[str, Any]:
        return asdict(self)

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        observation = dict(features.get(PipelineFeatureType.OBSERVATION, {}))
        for name in rgbd_camera_names(observation):
            for key in rgbd_image_keys(name):
                observation.pop(key)
        observation[OBS_POINT_CLOUD] = PolicyFeature(FeatureType.STATE, (self.num_points, 6))
        return {**features, PipelineFeatureType.OBSERVATION: observation}
