"""DP3Policy: a DP3-style point-cloud diffusion policy (Ze et al., RSS 2024) for ``--policy.type=dp3``.

    f_t    = Linear+LN( maxpool_points( MLP_LN(cloud_t[..., :3 or 6]) ) )     per observation step t, (B, 64)
    cond   = concat_t [f_t, state_t]                                          (B, n_obs_steps * (64 + D_s))
    chunk  = DDIM/DDPM sampling with DiffusionConditionalUnet1d(chunk_k, k, cond)   (B, horizon, D_a)

The denoiser is LeRobot's conditional 1-D U-Net (diffusion policy) and the schedulers are diffusers'; only the
point encoder is written here. See ``configuration_dp3.py`` for the settings that differ from DP3's paper.
"""

from __future__ import annotations

from collections import deque
from types import SimpleNamespace

import torch
import torch.nn.functional as F  # noqa: N812
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from lerobot.policies.diffusion.modeling_diffusion import DiffusionConditionalUnet1d
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from ...pointcloud import OBS_POINT_CLOUD
from .configuration_dp3 import DP3Config


class DP3PointEncoder(nn.Module):
    """DP3's point encoder: per-point (Linear, LayerNorm, ReLU) layers, max over points, Linear + LayerNorm.

    ``(..., N, C)`` points -> ``(..., out_dim)``.
    """

    def __init__(self, in_channels: int, widths: tuple[int, ...], out_dim: int):
        super().__init__()
        layers, width = [], in_channels
        for w in widths:
            layers += [nn.Linear(width, w), nn.LayerNorm(w), nn.ReLU()]
            width = w
        self.mlp = nn.Sequential(*layers)
        self.projection = nn.Sequential(nn.Linear(width, out_dim), nn.LayerNorm(out_dim))

    def forward(self, points: Tensor) -> Tensor:
        return self.projection(self.mlp(points).amax(dim=-2))


class DP3Policy(PreTrainedPolicy):
    """DP3-style baseline: point-cloud encoder + LeRobot's conditional 1-D U-Net, trained as a diffusion model."""

    config_class = DP3Config
    name = "dp3"

    def __init__(self, config: DP3Config, **kwargs):
        """``kwargs`` (``dataset_stats``, ``dataset_meta`` from ``make_policy``) are unused: processors normalize."""
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.encoder = DP3PointEncoder(config.point_channels, tuple(config.encoder_widths), config.encoder_out_dim)
        state_dim = config.robot_state_feature.shape[0]
        # DiffusionConditionalUnet1d reads only these fields of its config.
        unet_config = SimpleNamespace(
            action_feature=config.action_feature,
            down_dims=tuple(config.down_dims),
            kernel_size=config.kernel_size,
            n_groups=config.n_groups,
            diffusion_step_embed_dim=config.diffusion_step_embed_dim,
            use_film_scale_modulation=config.use_film_scale_modulation,
            gradient_checkpointing=False,
        )
        self.unet = DiffusionConditionalUnet1d(
            unet_config, global_cond_dim=config.n_obs_steps * (config.encoder_out_dim + state_dim)
        )
        scheduler_cls = DDIMScheduler if config.noise_scheduler_type == "DDIM" else DDPMScheduler
        self.noise_scheduler = scheduler_cls(
            num_train_timesteps=config.num_train_timesteps,
            beta_schedule=config.beta_schedule,
            clip_sample=config.clip_sample,
            clip_sample_range=config.clip_sample_range,
            prediction_type=config.prediction_type,
        )
        self.reset()

    # --- LeRobot API -------------------------------------------------------------------------------------------------
    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        """Clear the observation and action queues; call on ``env.reset()``."""
        self._queues = {
            OBS_STATE: deque(maxlen=self.config.n_obs_steps),
            OBS_POINT_CLOUD: deque(maxlen=self.config.n_obs_steps),
            ACTION: deque(maxlen=self.config.n_action_steps),
        }

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Diffusion loss on a preprocessed dataset batch.

        Expects ``observation.point_cloud`` ``(B, n_obs_steps, N, 6)``, ``observation.state``
        ``(B, n_obs_steps, D_s)``, ``action`` ``(B, horizon, D_a)`` and optionally ``action_is_pad`` ``(B, horizon)``
        (padded steps are left out of the loss). Returns ``(loss, {"loss": float})``.
        """
        c = self.config
        actions = batch[ACTION]
        if actions.dim() != 3 or actions.shape[1] != c.horizon:
            raise ValueError(
                f"'{ACTION}' must be (B, horizon={c.horizon}, D) (the dataset's delta_timestamps from "
                f"action_delta_indices), got {tuple(actions.shape)}"
            )
        cond = self._global_condition(batch[OBS_POINT_CLOUD], batch[OBS_STATE])
        noise = torch.randn_like(actions)
        t = torch.randint(0, c.num_train_timesteps, (actions.shape[0],), device=actions.device)
        pred = self.unet(self.noise_scheduler.add_noise(actions, noise, t), t, global_cond=cond)
        loss = F.mse_loss(pred, actions if c.prediction_type == "sample" else noise, reduction="none")
        if "action_is_pad" in batch:
            mask = (~batch["action_is_pad"]).unsqueeze(-1).to(loss.dtype)
            loss = (loss * mask).sum() / (mask.sum() * loss.shape[-1]).clamp_min(1)
        else:
            loss = loss.mean()
        return loss, {"loss": loss.item()}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """``(B, n_action_steps, D_a)`` normalized actions, starting at the current step.

        Uses the observation history collected by :meth:`select_action` when there is one, otherwise the batch:
        ``observation.point_cloud`` ``(B, N, 6)`` / ``observation.state`` ``(B, D_s)`` (repeated to ``n_obs_steps``,
        as at an episode start) or with a time axis ``(B, n_obs_steps, ...)``. ``noise`` ``(B, horizon, D_a)`` fixes
        the initial diffusion sample.
        """
        c = self.config
        if len(self._queues[OBS_STATE]) > 0:
            cloud = torch.stack(list(self._queues[OBS_POINT_CLOUD]), dim=1)
            state = torch.stack(list(self._queues[OBS_STATE]), dim=1)
        else:
            cloud = _with_time_axis(batch[OBS_POINT_CLOUD], 3, c.n_obs_steps)
            state = _with_time_axis(batch[OBS_STATE], 2, c.n_obs_steps)
        cond = self._global_condition(cloud, state)
        sample = noise
        if sample is None:
            shape = (state.shape[0], c.horizon, c.action_feature.shape[0])
            sample = torch.randn(shape, device=state.device, dtype=state.dtype)
        self.noise_scheduler.set_timesteps(c.num_inference_steps)
        for t in self.noise_scheduler.timesteps:
            k = torch.full(sample.shape[:1], t, dtype=torch.long, device=sample.device)
            sample = self.noise_scheduler.step(self.unet(sample, k, global_cond=cond), t, sample).prev_sample
        start = c.n_obs_steps - 1
        return sample[:, start : start + c.n_action_steps]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One ``(B, D_a)`` action for ``(B, N, 6)`` / ``(B, D_s)`` observations; a new chunk whenever the queue of
        ``n_action_steps`` runs empty, conditioned on the last ``n_obs_steps`` observations."""
        self._queues = populate_queues(self._queues, {k: batch[k] for k in (OBS_POINT_CLOUD, OBS_STATE)})
        if len(self._queues[ACTION]) == 0:
            self._queues[ACTION].extend(self.predict_action_chunk(batch, noise=noise).transpose(0, 1))
        return self._queues[ACTION].popleft()

    # --- helpers -----------------------------------------------------------------------------------------------------
    def _global_condition(self, cloud: Tensor, state: Tensor) -> Tensor:
        """``(B, T, N, 6)`` clouds and ``(B, T, D_s)`` states -> ``(B, T * (encoder_out_dim + D_s))``."""
        c = self.config
        if cloud.dim() != 4 or state.dim() != 3 or cloud.shape[1] != c.n_obs_steps or state.shape[1] != c.n_obs_steps:
            raise ValueError(
                f"expected '{OBS_POINT_CLOUD}' (B, {c.n_obs_steps}, N, 6) and '{OBS_STATE}' (B, {c.n_obs_steps}, D), "
                f"got {tuple(cloud.shape)} and {tuple(state.shape)}"
            )
        features = self.encoder(cloud[..., : c.point_channels])  # (B, T, encoder_out_dim)
        return torch.cat([features, state], dim=-1).flatten(1)


def _with_time_axis(x: Tensor, single_dim: int, n: int) -> Tensor:
    """Repeat a single observation ``(B, ...)`` with ``single_dim`` dims to ``(B, n, ...)``; pass histories through."""
    return x.unsqueeze(1).expand(-1, n, *x.shape[1:]) if x.dim() == single_dim else x
