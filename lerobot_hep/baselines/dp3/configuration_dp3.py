"""DP3Config: the ``--policy.type=dp3`` configuration of a DP3-style baseline.

DP3-style, not DP3: the architecture of 3D Diffusion Policy (Ze et al., RSS 2024) on this plugin's data
(``observation.point_cloud`` ``(N, 6)``, ``observation.state``, ``action``), built from LeRobot's 1-D conditional
U-Net and diffusers' schedulers. DP3's settings kept: 2 observation steps, horizon 16, 8 executed actions, a per-point
MLP 64-128-256 with LayerNorm, max-pool, projection to 64 with LayerNorm, FiLM (scale and bias) conditioning, DDIM
with 100 training and 10 sampling steps, ``sample`` prediction, min-max normalization of state and action, AdamW at
1e-4 (betas 0.95/0.999, weight decay 1e-6), cosine schedule with 500 warm-up steps.

Where this differs from DP3 (also listed in ``docs/dp3.md``):

- ``down_dims`` (64, 128, 256) for CPUs; DP3 uses (512, 1024, 2048).
- The normalized state enters the U-Net condition directly; DP3 first passes it through an MLP (64, 64).
- The point cloud is cropped to the workspace box and randomly resampled to ``num_points`` by HEP's processor step,
  and xyz stays metric; DP3 crops and farthest-point samples offline and min-max normalizes the cloud per axis.
- With ``use_rgb`` the same encoder reads 6 channels; DP3's colour encoder is wider (64-128-256-512).
- The loss ignores actions padded past an episode's end (``action_is_pad``); no EMA of the weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from ...pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN, check_point_cloud_feature, check_workspace_box
from ...policy.configuration_hep import AdamWWarmupCosinePresets


@PreTrainedConfig.register_subclass("dp3")
@dataclass
class DP3Config(AdamWWarmupCosinePresets, PreTrainedConfig):
    """DP3-style point-cloud diffusion policy (see the module docstring for what differs from the paper).

    Inputs: ``observation.point_cloud`` ``(N, 6)`` (xyz metres in the robot-base frame, rgb in [0, 1]) and
    ``observation.state`` ``(D_s,)``; output ``action`` ``(D_a,)``.
    """

    # --- Temporal structure (DP3's) ----------------------------------------------------------------------------------
    n_obs_steps: int = 2  # observation steps conditioning the denoiser (current one included)
    horizon: int = 16  # actions per denoised chunk, starting at the oldest observation step
    n_action_steps: int = 8  # actions executed per chunk, starting at the current step

    # --- Point cloud -----------------------------------------------------------------------------------------------
    num_points: int = 1024  # points per cloud after cropping (DP3 uses 512 or 1024)
    use_rgb: bool = False  # False: xyz only (DP3's default); True: xyz + rgb per point
    workspace_min: tuple[float, float, float] = UR5E_WORKSPACE_MIN  # lower corner of the crop box (metres)
    workspace_max: tuple[float, float, float] = UR5E_WORKSPACE_MAX  # upper corner of the crop box (metres)

    # --- Point encoder (DP3's) ---------------------------------------------------------------------------------------
    encoder_widths: tuple[int, ...] = (64, 128, 256)  # per-point MLP widths, each Linear + LayerNorm + ReLU
    encoder_out_dim: int = 64  # max-pooled feature projected to this size (Linear + LayerNorm)

    # --- Denoiser: LeRobot's DiffusionConditionalUnet1d --------------------------------------------------------------
    down_dims: tuple[int, ...] = (64, 128, 256)  # U-Net channels per level (DP3: 512, 1024, 2048)
    kernel_size: int = 5  # 1-D convolution kernel
    n_groups: int = 8  # GroupNorm groups
    diffusion_step_embed_dim: int = 128  # sinusoidal timestep embedding size
    use_film_scale_modulation: bool = True  # FiLM scale and bias (DP3's "film"); False: bias only

    # --- Diffusion (diffusers schedulers) ---------------------------------------------------------------------------
    noise_scheduler_type: str = "DDIM"  # "DDIM" (DP3's) or "DDPM"
    num_train_timesteps: int = 100  # diffusion steps in training
    num_inference_steps: int = 10  # sampling steps
    beta_schedule: str = "squaredcos_cap_v2"  # diffusers beta schedule
    prediction_type: str = "sample"  # "sample" (DP3's) or "epsilon"
    clip_sample: bool = True  # clip denoised samples to +-clip_sample_range
    clip_sample_range: float = 1.0  # min-max normalized actions lie in [-1, 1]

    # --- Normalization: state and action min-max per dimension; the cloud has no stats, so stays metric -------------
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    # --- Optimisation presets (DP3's) ------------------------------------------------------------------------------
    optimizer_lr: float = 1e-4  # AdamW learning rate
    optimizer_betas: tuple[float, float] = (0.95, 0.999)  # AdamW betas
    optimizer_eps: float = 1e-8  # AdamW epsilon
    optimizer_weight_decay: float = 1e-6  # AdamW weight decay
    optimizer_grad_clip_norm: float = 10.0  # gradient-norm clipping (LeRobot's default; DP3 does not clip)
    scheduler_name: str = "cosine"  # diffusers schedule after warm-up
    scheduler_warmup_steps: int = 500  # linear warm-up steps

    def __post_init__(self):
        super().__post_init__()
        if self.n_obs_steps < 1:
            raise ValueError(f"n_obs_steps must be >= 1, got {self.n_obs_steps}")
        if not 1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"n_action_steps must be in [1, horizon - n_obs_steps + 1 = {self.horizon - self.n_obs_steps + 1}], "
                f"got {self.n_action_steps}"
            )
        if self.horizon % 2 ** (len(self.down_dims) - 1):
            raise ValueError(
                f"horizon={self.horizon} must be divisible by 2^(len(down_dims)-1)={2 ** (len(self.down_dims) - 1)} "
                "(one 2x downsampling per U-Net level)"
            )
        check_workspace_box(self.workspace_min, self.workspace_max)
        if self.noise_scheduler_type not in ("DDPM", "DDIM"):
            raise ValueError(f"noise_scheduler_type must be 'DDPM' or 'DDIM', got {self.noise_scheduler_type!r}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be 'epsilon' or 'sample', got {self.prediction_type!r}")

    # --- LeRobot contract --------------------------------------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def validate_features(self) -> None:
        """Check the point cloud, state and action features, naming the one that is missing or ill-shaped."""
        check_point_cloud_feature(self.input_features, "DP3")
        state = self.input_features.get(OBS_STATE)
        if state is None or state.type is not FeatureType.STATE or len(state.shape) != 1:
            raise ValueError(f"DP3 needs a 1-D '{OBS_STATE}' input feature; got inputs {sorted(self.input_features)}")
        action = self.output_features.get(ACTION)
        if action is None or len(action.shape) != 1:
            raise ValueError(f"DP3 needs a 1-D '{ACTION}' output feature; got outputs {sorted(self.output_features)}")

    @property
    def point_channels(self) -> int:
        """Channels per point the encoder reads: 3 (xyz) or 6 (xyz + rgb)."""
        return 6 if self.use_rgb else 3
