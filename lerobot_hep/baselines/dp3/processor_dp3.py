"""Pre- and post-processing pipelines of the DP3-style baseline (``make_dp3_pre_post_processors``).

Input:  rename -> add batch dim -> HEP's point-cloud step (validate, crop to the workspace, fixed size) -> device
        -> normalize.  Output: unnormalize -> cpu.
The same steps and registry names as HEP's pipelines, so lerobot-eval and fine-tuning overrides work alike. Only
``observation.state`` and ``action`` get stats (min-max per dimension by default); the cloud stays metric.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
)
from lerobot.utils.constants import ACTION, OBS_STATE

from ...policy.processor_hep import point_cloud_policy_pipelines
from .configuration_dp3 import DP3Config


def make_dp3_pre_post_processors(
    config: DP3Config,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Build the pipelines (see the module docstring); ``dataset_stats`` None when ``from_pretrained`` restores them."""
    stats = None
    if dataset_stats is not None:
        missing = [key for key in (OBS_STATE, ACTION) if key not in dataset_stats]
        if missing:
            raise ValueError(f"dataset stats have no entry for {missing} (have {sorted(dataset_stats)})")
        stats = {key: dataset_stats[key] for key in (OBS_STATE, ACTION)}
    return point_cloud_policy_pipelines(config, stats)
