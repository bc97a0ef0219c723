"""Pre- and post-processing pipelines of HEP (``make_hep_pre_post_processors``, found by LeRobot's factory).

Input:  rename -> add batch dim -> [RGB-D fusion] -> point-cloud step (validate, crop to the workspace, fixed size)
        -> device -> normalize.  Output: unnormalize -> cpu.
The RGB-D fusion step (``hep_rgbd_point_cloud_processor``) is there only with ``point_cloud_calibration_path``: it
builds ``observation.point_cloud`` from a recording's colour and depth images. It reads the camera calibration, so
it lives in ``lerobot_hep.real`` (``point_cloud_step.py``), which registers it; this module finds it by name and
never imports the robot package.
The standard steps keep their registry names (``rename_observations_processor``, ``device_processor``,
``normalizer_processor``, ``unnormalizer_processor``) so lerobot-eval and fine-tuning overrides find them.

Normalization keeps the T(3) x SO(2) symmetry (docs/design.md, "Equivariance-safe normalization"): positions and
rotation entries stay as they are (metric; Frame Transfer centres positions on the keypose inside the model and
``translation_scale`` scales them, one scalar for all axes), only the invariant gripper entry is min-max scaled to
[-1, 1] from the dataset stats. A per-axis min-max on x and y would break rotation equivariance, so
``HEPConfig.normalization_mapping`` accepts only the MEAN_STD mapping these stats are built for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import ACTION, OBS_STATE

from ..pointcloud import OBS_POINT_CLOUD, crop_to_workspace, sample_points
from .configuration_hep import HEPConfig

RGBD_POINT_CLOUD_STEP = "hep_rgbd_point_cloud_processor"  # registry name of lerobot_hep.real's RGB-D fusion step


@ProcessorStepRegistry.register(name="hep_point_cloud_processor")
@dataclass
class HEPPointCloudProcessorStep(ObservationProcessorStep):
    """Turn whatever cloud arrives into the ``(B, num_points, 6)`` tensor the model expects.

    Accepts ``(N, 6)`` (one observation from a robot or env), ``(B, N, 6)`` (a batch) or ``(B, T, N, 6)`` (a batch of
    observation histories, as the dataset delivers them for ``n_obs_steps > 1``; returned as
    ``(B, T, num_points, 6)``). Points outside the workspace are dropped and the rest
    resampled (without replacement when possible) to ``num_points``. Raises ``ValueError`` naming the problem for
    a missing key, a wrong shape, NaN/inf values, or a cloud with no point inside the workspace.
    Cropping and resampling commute with rotations about the workspace axis and with translations
    (in distribution: the random subset is drawn independently of coordinates).
    """

    workspace_min: tuple[float, float, float]
    workspace_max: tuple[float, float, float]
    num_points: int
    key: str = OBS_POINT_CLOUD

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        if self.key not in observation:
            raise ValueError(f"observation has no point cloud '{self.key}' (keys: {sorted(observation)})")
        cloud = torch.as_tensor(observation[self.key])
        if cloud.dim() == 2:
            cloud = cloud.unsqueeze(0)
        if cloud.dim() not in (3, 4) or cloud.shape[-1] != 6:
            raise ValueError(
                f"'{self.key}' must have shape (N, 6), (B, N, 6) or (B, T, N, 6) [xyz, rgb], got {tuple(cloud.shape)}"
            )
        leading = cloud.shape[:-2]
        cloud = cloud.float().flatten(0, -3)  # (B * T, N, 6)
        bad = ~torch.isfinite(cloud).all(dim=-1)
        if bad.any():
            raise ValueError(f"'{self.key}' contains {int(bad.sum())} points with NaN or inf values")
        lo = torch.tensor(self.workspace_min, dtype=cloud.dtype, device=cloud.device)
        hi = torch.tensor(self.workspace_max, dtype=cloud.dtype, device=cloud.device)
        inside = ((cloud[..., :3] >= lo) & (cloud[..., :3] <= hi)).all(dim=-1)
        if not (cloud.shape[1] == self.num_points and bool(inside.all())):  # the sim already delivers this
            out = []
            for b, points in enumerate(cloud):
                kept = crop_to_workspace(points, self.workspace_min, self.workspace_max)
                if kept.shape[0] == 0:
                    raise ValueError(
                        f"'{self.key}' (cloud {b} of the flattened batch) has no point inside the workspace "
                        f"{self.workspace_min}..{self.workspace_max}: check the camera extrinsics and the crop box"
                    )
                out.append(sample_points(kept, self.num_points, method="random"))
            cloud = torch.stack(out)
        observation = dict(observation)
        observation[self.key] = cloud.reshape(*leading, *cloud.shape[-2:])
        return observation

    def get_config(self) -> dict[str, Any]:
        return asdict(self)

    def transform_features(self, features):
        return features


def equivariant_normalization_stats(
    dataset_stats: dict[str, dict[str, Any]] | None, config: HEPConfig
) -> dict[str, dict[str, torch.Tensor]] | None:
    """MEAN_STD stats for state and action that leave xyz and rotation untouched and min-max the gripper.

    Returns ``{key: {"mean": (D,), "std": (D,)}}`` for ``observation.state`` and ``action`` (other keys, the point
    cloud included, are not normalized). ``None`` when no stats are given (``from_pretrained`` restores them).
    """
    if dataset_stats is None:
        return None
    out = {}
    g = config.layout.gripper_index
    for key in (OBS_STATE, ACTION):
        if key not in dataset_stats:
            raise ValueError(f"dataset stats have no entry for '{key}' (have {sorted(dataset_stats)})")
        lo = torch.as_tensor(dataset_stats[key]["min"], dtype=torch.float32).flatten()
        hi = torch.as_tensor(dataset_stats[key]["max"], dtype=torch.float32).flatten()
        mean, std = torch.zeros(config.layout.dim), torch.ones(config.layout.dim)
        half = float(hi[g] - lo[g]) / 2
        mean[g], std[g] = float(hi[g] + lo[g]) / 2, half if half > 1e-6 else 1.0
        out[key] = {"mean": mean, "std": std}
    return out


def make_hep_pre_post_processors(
    config: HEPConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Build HEP's pipelines (see the module docstring for the step order and the normalization)."""
    rgbd_fusion = None
    if config.point_cloud_calibration_path:
        rgbd_fusion = ProcessorStepRegistry.get(RGBD_POINT_CLOUD_STEP)(
            calibration_path=config.point_cloud_calibration_path,
            workspace_min=tuple(config.workspace_min),
            workspace_max=tuple(config.workspace_max),
            num_points=config.num_points,
            depth_unit=config.point_cloud_depth_unit,
        )
    return point_cloud_policy_pipelines(config, equivariant_normalization_stats(dataset_stats, config), rgbd_fusion)


def point_cloud_policy_pipelines(config, stats: dict | None, rgbd_fusion: ProcessorStep | None = None) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default steps around :class:`HEPPointCloudProcessorStep` (crop + resample to ``config.num_points``
    in ``config``'s workspace box), normalizing with ``stats``; shared by every point-cloud policy of this plugin.
    ``rgbd_fusion``, when given, runs just before it and builds the cloud from RGB-D images."""
    steps = make_default_policy_processor_steps(config, stats)
    point_cloud = HEPPointCloudProcessorStep(
        workspace_min=tuple(config.workspace_min),
        workspace_max=tuple(config.workspace_max),
        num_points=config.num_points,
    )
    fusion = [rgbd_fusion] if rgbd_fusion is not None else []
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, *fusion, point_cloud, steps.to_device,
                     steps.normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
