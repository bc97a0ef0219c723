"""HEPConfig: the ``--policy.type=hep`` configuration.

Which defaults are the paper's (ICML 2025, appendices "Training Detail" and "Voxelization Details"): the 64^3
workspace grid with at most 6 points per voxel, one point-cloud step and three history steps, the 18-step action
horizon (18 executed open-loop, 9 closed-loop), DDPM with 100 steps, AdamW at 1e-4 with weight decay 5e-4, batch 16
(lerobot-train's ``--batch_size``).

Which are this project's (the paper does not state them): C8, 4096 points, the network widths, the AdamW betas,
gradient clipping, the warm-up + cosine schedule, the noise draws per training chunk (``noise_draws_per_sample``,
1: docs/design.md), the keypose head's training (``keypose_logit_scale``,
``keypose_target_sigma``, ``keypose_gripper_input``;
``benchmarks/diagnose_keypose.py`` measures them), the EMA of the weights that plans (``use_ema``, EquiDiff's),
training-time scene augmentation (``augment_*``, off here, on in the CPU preset; ``benchmarks/learning_curve.py``
measured both), the planning-time keypose ensemble (``keypose_ensemble``, off: ``keypose_ensemble.py``) and the
keypose yaw learned by the high level (``keypose_yaw_symmetry``, off: ``keypose_yaw.py``). The
defaults are GPU settings; ``lerobot_hep/configs/hep_cpu.json`` is the small preset for CPUs, tests and the
quickstart, trained under bfloat16 autocast (LeRobot's ``use_amp``) where the CPU has bfloat16 arithmetic. Options
measured and removed are listed, with the commit whose code still runs each, in ``migrate_checkpoint.py``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch
from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig, DiffuserSchedulerConfig, OptimizerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from ..pointcloud import (
    METRES_PER_DEPTH_UNIT,
    OBS_POINT_CLOUD,
    UR5E_WORKSPACE_MAX,
    UR5E_WORKSPACE_MIN,
    check_point_cloud_feature,
    check_workspace_box,
    rgbd_camera_names,
    rgbd_image_keys,
)
from .geometry import POSE_LAYOUTS, PoseLayout
from .keyframes import KeyframeRule
from .keypose_ensemble import ENSEMBLE_SIZES

CONTROL_MODES = ("open_loop", "closed_loop")
# The one normalization HEP runs (docs/design.md, "Equivariance-safe normalization"). MEAN_STD is only the mechanism:
# processor_hep.equivariant_normalization_stats gives it mean 0 / std 1 for xyz and rotation and a min-max scaling
# for the gripper, and the point cloud (a STATE feature to LeRobot) gets no stats, so it passes through unchanged.
SUPPORTED_NORMALIZATION = {
    "VISUAL": NormalizationMode.IDENTITY,
    "STATE": NormalizationMode.MEAN_STD,
    "ACTION": NormalizationMode.MEAN_STD,
}


def cpu_has_native_bfloat16() -> bool:
    """Whether this CPU has bfloat16 arithmetic (AMX or AVX512-BF16, as torch detects them). Elsewhere oneDNN emulates
    bfloat16 and autocast trains slower than float32."""
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


@OptimizerConfig.register_subclass("adamw_fused")
@dataclass
class FusedAdamWConfig(AdamWConfig):
    """LeRobot's AdamW with PyTorch's ``fused`` option: one kernel over every parameter instead of a Python loop per
    tensor (the HEP CPU preset's 232 tensors: 38 -> 11 ms per step on one CPU thread). Same update to float rounding."""

    fused: bool | None = None  # torch.optim.AdamW's fused kernel (None: PyTorch's default, the per-tensor loop on CPU)


class AdamWWarmupCosinePresets:
    """lerobot-train's optimizer and schedule presets from a config's ``optimizer_*`` and ``scheduler_*`` fields
    (AdamW with gradient clipping, fused on CPU and CUDA; a diffusers schedule after linear warm-up), shared by this
    plugin's policies."""

    def get_optimizer_preset(self) -> FusedAdamWConfig:
        return FusedAdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
            fused=True if torch.device(self.device or "cpu").type in ("cpu", "cuda") else None,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        return DiffuserSchedulerConfig(name=self.scheduler_name, num_warmup_steps=self.scheduler_warmup_steps)


@PreTrainedConfig.register_subclass("hep")
@dataclass
class HEPConfig(AdamWWarmupCosinePresets, PreTrainedConfig):
    """Hierarchical Equivariant Policy. Every field has a one-line meaning; groups follow the paper's parts.

    Inputs: ``observation.point_cloud`` ``(N, 6)`` (xyz in metres in the robot-base frame, rgb in [0, 1]) and
    ``observation.state`` (current end-effector pose in ``action_layout``); output ``action`` (absolute target
    pose, same layout). See ``geometry.py`` for the exact layouts. A dataset of RGB-D images instead of clouds
    trains with ``point_cloud_calibration_path``: the preprocessor fuses the clouds
    (:meth:`set_dataset_feature_metadata`).
    """

    # --- Control -------------------------------------------------------------------------------------------------
    control_mode: str = "closed_loop"  # "closed_loop": next-keyframe target every chunk; "open_loop": keyframe segments
    n_obs_steps: int = 1  # point-cloud steps the policy sees (the paper uses the current cloud only)
    n_state_history: int = 3  # gripper-state history steps (current one included) conditioning the low level
    horizon: int = 18  # actions per denoised chunk
    n_action_steps: int | None = None  # actions executed per chunk; None: 18 open-loop, 9 closed-loop (paper)
    action_layout: str = "pose10"  # "pose10" [xyz, rot6d, gripper] or "xyz_gripper" for fixed-orientation robots

    # --- Point cloud and workspace (robot-base frame, metres) ------------------------------------------------------
    num_points: int = 4096  # points sampled from the cropped cloud per observation
    workspace_min: tuple[float, float, float] = UR5E_WORKSPACE_MIN  # lower corner of the high-level grid
    workspace_max: tuple[float, float, float] = UR5E_WORKSPACE_MAX  # upper corner; x and y extents must be equal
    point_cloud_calibration_path: str = ""  # camera extrinsics JSON: fuse clouds from RGB-D images ("": has clouds)
    point_cloud_depth_unit: str = "mm"  # depth unit of those images: lerobot-train's --dataset.depth_output_unit

    # --- High level: stacked voxels -> equivariant 3-D U-Net -> keypose heatmap --------------------------------------
    grid_size: int = 64  # voxels per axis of the workspace grid
    max_points_per_voxel: int = 6  # points kept per voxel by the stacked-voxel encoder (random subset)
    group_order: int = 8  # order N of the cyclic group C_N of rotations about z (escnn rot2dOnR3)
    voxel_feature_fields: int = 8  # regular fields produced per voxel by the stacked-voxel encoder
    pointnet_hidden_fields: int = 16  # regular fields in the hidden layer of the per-voxel PointNet
    unet_widths: tuple[int, ...] = (8, 16, 32)  # regular fields per U-Net level (one 2x downsampling per level)
    keypose_refinement: bool = True  # soft-argmax over the 3x3x3 neighbourhood of the argmax voxel (sub-voxel t_high)
    high_level_loss_weight: float = 1.0  # weight of L_high in L_high + L_low
    keypose_logit_scale: float = 10.0  # fixed gain on the head's logits: AdamW moves them 10x faster (1: plain head)
    keypose_target_sigma: float = 1.0  # width (voxels) of the Gaussian keypose target around t_n (0: one-hot voxel)
    keypose_gripper_input: bool = False  # the current gripper state as an invariant per-point input of the high level
    keypose_ensemble: int = 1  # planning only: placements of the scene t_high is pooled over (1: off; 8 or 16)
    keypose_yaw_symmetry: int = 0  # m > 0: the high level also learns the keypose yaw mod 360/m deg (keypose_yaw.py)
    keypose_yaw_loss_weight: float = 1.0  # weight of that yaw's loss (1 - cos(m (phi - psi))) beside L_high

    # --- Low level: Frame Transfer -> local stacked voxels -> equivariant diffusion ---------------------------------
    local_window: float = 0.3  # edge (metres) of the cube around t_high the low level sees
    local_grid_size: int = 32  # voxels per axis of that local cube
    local_encoder_widths: tuple[int, ...] = (8, 16, 32)  # regular fields per level of the local grid encoder
    obs_feature_fields: int = 32  # regular fields of the pooled local observation feature
    denoiser_down_dims: tuple[int, ...] = (128, 256, 512)  # channels per level of the 1-D U-Net (per group element)
    diffusion_step_embed_dim: int = 128  # sinusoidal timestep embedding size
    kernel_size: int = 5  # 1-D U-Net convolution kernel
    n_groups: int = 8  # GroupNorm groups in the 1-D U-Net
    translation_scale: float = 0.1  # metres that map to 1.0 in the keypose frame (keeps diffusion targets O(1))

    # --- Ablations (paper section 5.4) ------------------------------------------------------------------------------
    use_equivariance: bool = True  # False: same networks on the trivial group C1, widths multiplied by group_order
    use_frame_transfer: bool = True  # False: low level works in the workspace frame, the keypose is extra conditioning
    use_stacked_voxels: bool = True  # False: mean-pooled voxel features instead of the per-voxel PointNet

    # --- Training-time augmentation (augmentation.py) and the weights that plan -------------------------------------
    augment_yaw_deg: float = 0.0  # rotate each training scene about the workspace axis by U[-this, this] deg (0: off)
    augment_shift_voxels: float = 0.0  # shift each training scene by U[-this, this] voxels per axis (0: off)
    use_ema: bool = True  # plan with an exponential moving average of the weights (EquiDiff's); trained weights if off
    ema_power: float = 0.75  # EMA warm-up: decay after n updates is 1 - (1 + n) ** -ema_power (EquiDiff's)
    ema_max_decay: float = 0.9999  # cap on the EMA decay (EquiDiff's)

    # --- Diffusion (diffusers schedulers) ---------------------------------------------------------------------------
    noise_scheduler_type: str = "DDPM"  # "DDPM" (paper; stochastic, strided when fewer steps) or "DDIM" (deterministic)
    num_train_timesteps: int = 100  # diffusion steps in training
    num_inference_steps: int | None = None  # sampling steps; None: num_train_timesteps (DDPM: strided, 10 suffice)
    beta_schedule: str = "squaredcos_cap_v2"  # diffusers beta schedule
    prediction_type: str = "epsilon"  # "epsilon" or "sample"
    noise_draws_per_sample: int = 1  # noised copies of each training chunk for L_low, on one encoding of its frame
    clip_sample: bool = True  # clip denoised samples to +-clip_sample_range
    clip_sample_range: float = 5.0  # generous: keypose-frame targets far from the keypose exceed 1

    # --- Keyframe discovery (PerAct's rule; docs/design.md, "Keyframes") -------------------------------------------
    keyframe_gripper_threshold: float = 0.5  # gripper command above this is "closed"
    keyframe_still_tolerance: float = 2e-3  # metres per step below which the arm is at rest
    keyframe_make_consistent: bool = True  # demos split unlike: use an agreeing pause threshold, else the fallback gap
    keyframe_fallback_max_gap: int = 10  # steps between the keyframes added where no pause threshold gives sub-goals
    keyframe_stable_steps: int = 2  # steps the gripper must be unchanged before a pause counts
    keyframe_min_gap: int = 4  # steps after a keyframe in which a pause is not a new keyframe
    keyframe_max_gap: int = 0  # add a keyframe wherever this many steps pass without one (0: only as the fallback)

    # --- Normalization: fixed; only the gripper is scaled (SUPPORTED_NORMALIZATION; other mappings are refused) -----
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=lambda: dict(SUPPORTED_NORMALIZATION))

    # --- Optimisation presets --------------------------------------------------------------------------------------
    optimizer_lr: float = 1e-4  # AdamW learning rate (paper)
    optimizer_betas: tuple[float, float] = (0.95, 0.999)  # AdamW betas (this project's; EquiDiff's)
    optimizer_eps: float = 1e-8  # AdamW epsilon
    optimizer_weight_decay: float = 5e-4  # AdamW weight decay (paper)
    optimizer_grad_clip_norm: float = 10.0  # gradient-norm clipping (this project's)
    scheduler_name: str = "cosine"  # diffusers schedule after warm-up; decays to 0 at lerobot-train's --steps
    scheduler_warmup_steps: int = 500  # linear warm-up steps (this project's)

    def __post_init__(self):
        super().__post_init__()
        if self.use_amp and self.device == "cpu" and not cpu_has_native_bfloat16():
            # The CPU presets turn bfloat16 on for its speed; LeRobot turns AMP off where a device has none, and this
            # does the same where a CPU has no bfloat16 arithmetic, so a preset is never slower than float32.
            logging.warning("use_amp: this CPU has no bfloat16 arithmetic (neither AMX nor AVX512-BF16), where "
                            "autocast trains slower than float32; training in float32")
            self.use_amp = False
        if self.control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode must be one of {CONTROL_MODES}, got {self.control_mode!r}")
        if self.action_layout not in POSE_LAYOUTS:
            raise ValueError(f"action_layout must be one of {sorted(POSE_LAYOUTS)}, got {self.action_layout!r}")
        if dict(self.normalization_mapping) != SUPPORTED_NORMALIZATION:
            raise ValueError(
                f"HEP's normalization is fixed: normalization_mapping must be {_mapping_str(SUPPORTED_NORMALIZATION)}, "
                f"got {_mapping_str(self.normalization_mapping)}. Positions and rotation entries stay metric and only "
                "the gripper is min-max scaled (MEAN_STD with stats from equivariant_normalization_stats); a per-axis "
                "normalization of x and y would break the policy's rotation equivariance about z"
            )
        if self.n_action_steps is None:
            self.n_action_steps = self.horizon if self.control_mode == "open_loop" else self.horizon // 2
        if not 1 <= self.n_action_steps <= self.horizon:
            raise ValueError(f"n_action_steps must be in [1, horizon={self.horizon}], got {self.n_action_steps}")
        if self.n_obs_steps != 1:
            raise ValueError("HEP reads one point-cloud step (n_obs_steps=1); use n_state_history for gripper history")
        if self.n_state_history < 1:
            raise ValueError(f"n_state_history must be >= 1, got {self.n_state_history}")
        check_workspace_box(self.workspace_min, self.workspace_max)
        if self.point_cloud_depth_unit not in METRES_PER_DEPTH_UNIT:
            raise ValueError(
                f"point_cloud_depth_unit must be one of {sorted(METRES_PER_DEPTH_UNIT)}, "
                f"got {self.point_cloud_depth_unit!r}"
            )
        lo, hi = self.workspace_min, self.workspace_max
        if abs((hi[0] - lo[0]) - (hi[1] - lo[1])) > 1e-9:
            raise ValueError(
                "the workspace must be square in x and y (got extents "
                f"{hi[0] - lo[0]:.3f} x {hi[1] - lo[1]:.3f}) so that rotations about z map the grid onto itself"
            )
        if self.keypose_logit_scale <= 0:
            raise ValueError(f"keypose_logit_scale must be > 0, got {self.keypose_logit_scale}")
        if self.keypose_target_sigma < 0:
            raise ValueError(f"keypose_target_sigma must be >= 0 (0: one-hot target), got {self.keypose_target_sigma}")
        if not 0 <= self.augment_yaw_deg <= 180:
            raise ValueError(f"augment_yaw_deg must be in [0, 180] (180: the full circle), got {self.augment_yaw_deg}")
        if self.keypose_ensemble not in ENSEMBLE_SIZES:
            raise ValueError(f"keypose_ensemble must be one of {ENSEMBLE_SIZES} (1: off), got {self.keypose_ensemble}")
        if self.keypose_yaw_symmetry < 0:
            raise ValueError(f"keypose_yaw_symmetry must be >= 0 (0: off), got {self.keypose_yaw_symmetry}")
        if self.keypose_yaw_symmetry and self.action_layout != "pose10":
            raise ValueError(f"keypose_yaw_symmetry needs the pose10 layout (a rotation), got {self.action_layout!r}")
        m, n = self.keypose_yaw_symmetry, self.effective_group_order
        if m and n > 1 and m % n == 0:
            # the head's frequency-m vector does not turn under C_n's rotations (2 pi m / n is a whole turn)
            logging.warning(f"keypose_yaw_symmetry={m} on C{n}: the yaw head's frequency-{m} vector is invariant under "
                            f"the networks' {360 // n}-degree turns; on stack_blocks (m = 4) such a yaw stayed at "
                            "chance on C4 and was learned on C8 (benchmarks/results/diagnose/README.md): a "
                            f"group_order that does not divide {m}, e.g. {2 * m}, turns it")
        if self.augment_shift_voxels < 0:
            raise ValueError(f"augment_shift_voxels must be >= 0, got {self.augment_shift_voxels}")
        if self.ema_power <= 0 or not 0 <= self.ema_max_decay < 1:
            raise ValueError(
                f"need ema_power > 0 and 0 <= ema_max_decay < 1, got {self.ema_power} and {self.ema_max_decay}"
            )
        if self.group_order < 1:
            raise ValueError(f"group_order must be >= 1 (the order of C_N), got {self.group_order}")
        for name in ("grid_size", "local_grid_size"):
            widths = self.unet_widths if name == "grid_size" else self.local_encoder_widths
            size, levels = getattr(self, name), len(widths)
            if size % 2 ** (levels - 1):
                raise ValueError(f"{name}={size} must be divisible by 2^(levels-1)={2 ** (levels - 1)}")
        if self.noise_scheduler_type not in ("DDPM", "DDIM"):
            raise ValueError(f"noise_scheduler_type must be 'DDPM' or 'DDIM', got {self.noise_scheduler_type!r}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be 'epsilon' or 'sample', got {self.prediction_type!r}")
        if self.noise_draws_per_sample < 1:
            raise ValueError(f"noise_draws_per_sample must be >= 1, got {self.noise_draws_per_sample}")

    # --- Derived quantities ------------------------------------------------------------------------------------------
    @property
    def layout(self) -> PoseLayout:
        return POSE_LAYOUTS[self.action_layout]

    @property
    def effective_group_order(self) -> int:
        """Group the networks are built on: C_N, or C1 for the no-equivariance ablation."""
        return self.group_order if self.use_equivariance else 1

    def field_count(self, fields: int) -> int:
        """Regular fields for the chosen group; without equivariance the same channel budget in trivial fields."""
        return fields if self.use_equivariance else fields * self.group_order

    @property
    def keypose_resolution(self) -> float:
        """The largest edge (metres) of a high-level voxel: the resolution at which keypose labels are told apart."""
        return max((hi - lo) / self.grid_size for lo, hi in zip(self.workspace_min, self.workspace_max, strict=True))

    @property
    def keyframe_rule(self) -> KeyframeRule:
        return KeyframeRule(
            gripper_threshold=self.keyframe_gripper_threshold,
            still_tolerance=self.keyframe_still_tolerance,
            stable_steps=self.keyframe_stable_steps,
            min_gap=self.keyframe_min_gap,
            max_gap=self.keyframe_max_gap,
        )

    @property
    def keyframe_table_options(self) -> dict:
        """How training builds its keyframe table (``KeyframeTable.from_dataset_root(root, **options)``): the rule,
        the label resolution, and whether and how the rule may be made consistent across the demos."""
        return {
            "rule": self.keyframe_rule,
            "label_resolution": self.keypose_resolution,
            "make_consistent": self.keyframe_make_consistent,
            "fallback_max_gap": self.keyframe_fallback_max_gap,
        }

    # --- LeRobot contract --------------------------------------------------------------------------------------------
    # Training samples are single frames: the state history, action chunks and keyframe segments are gathered
    # from the episode table in HEPPolicy.forward (KeyframeTable), not fetched frame by frame by the dataset.
    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def set_dataset_feature_metadata(self, dataset_features: dict[str, dict]) -> None:
        """Fit the inputs to a dataset of RGB-D frames (LeRobot's ``make_policy`` calls this with the dataset's
        features after filling ``input_features`` from them).

        With ``point_cloud_calibration_path`` the RGB + depth image inputs of the dataset's cameras are replaced by
        ``observation.point_cloud`` ``(num_points, 6)``, which the preprocessor fuses from them (so the config is the
        one a converted dataset gives). Raises ``ValueError`` when the dataset has RGB-D cameras but neither point
        clouds nor a calibration path, has point clouds and a calibration path, or has no RGB-D camera to fuse, and
        ``FileNotFoundError`` for a calibration path that is not a file.
        """
        has_clouds = OBS_POINT_CLOUD in dataset_features
        cameras = rgbd_camera_names(dataset_features)
        path = self.point_cloud_calibration_path
        if not path:
            if cameras and not has_clouds and OBS_POINT_CLOUD not in self.input_features:
                raise ValueError(
                    f"the dataset has no '{OBS_POINT_CLOUD}' but RGB-D cameras {cameras}: set "
                    "--policy.point_cloud_calibration_path=<camera extrinsics JSON> to fuse the clouds while training, "
                    "or convert the dataset first (python -m lerobot_hep.real.to_point_cloud)"
                )
            return
        if has_clouds:
            raise ValueError(
                f"the dataset already has '{OBS_POINT_CLOUD}': leave point_cloud_calibration_path empty "
                f"(it is {path!r}) to train on its clouds"
            )
        if not cameras:
            raise ValueError(
                f"point_cloud_calibration_path is set but the dataset has no RGB + depth camera pair "
                f"(observation.images.<name> and observation.images.<name>_depth; features: {sorted(dataset_features)})"
            )
        if not Path(path).is_file():
            raise FileNotFoundError(f"point_cloud_calibration_path {path!r} is not a file")
        for name in cameras:
            for key in rgbd_image_keys(name):
                self.input_features.pop(key, None)
        self.input_features[OBS_POINT_CLOUD] = PolicyFeature(FeatureType.STATE, (self.num_points, 6))

    def validate_features(self) -> None:
        """Check the three features HEP needs, naming the one that is missing or ill-shaped."""
        dim = self.layout.dim
        check_point_cloud_feature(self.input_features, "HEP")
        state = self.input_features.get(OBS_STATE)
        if state is None or state.type is not FeatureType.STATE:
            raise ValueError(f"HEP needs '{OBS_STATE}' (end-effector pose, layout {self.action_layout}) as an input")
        if tuple(state.shape) != (dim,):
            raise ValueError(
                f"'{OBS_STATE}' must have shape ({dim},) for layout {self.action_layout}, got {tuple(state.shape)}"
            )
        action = self.output_features.get(ACTION)
        if action is None:
            raise ValueError(f"HEP needs an '{ACTION}' output feature; got outputs {sorted(self.output_features)}")
        if tuple(action.shape) != (dim,):
            raise ValueError(
                f"'{ACTION}' must have shape ({dim},) for layout {self.action_layout}, got {tuple(action.shape)}"
            )


def _mapping_str(mapping: dict) -> str:
    return "{" + ", ".join(f"{k}: {getattr(v, 'value', v)}" for k, v in mapping.items()) + "}"
