"""HEPPolicy: the LeRobot wrapper (queues, keyframe targets) around HEPModel (the two equivariant agents).

    t_high = argmax U-Net(StackedVoxels(cloud))                                      high level, paper eq. (1)
    a      = tau( denoise( tau(cloud, t_high), tau(states, t_high) ), -t_high )       low level,  paper eq. (2)

Every stage is T(3) x SO(2) equivariant (rotations about the workspace's vertical axis), so the whole policy is.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import NamedTuple

import torch
import torch.nn.functional as F
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from lerobot.datasets.io_utils import load_stats
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from ..pointcloud import OBS_POINT_CLOUD
from ..version import __version__
from .augmentation import random_scene_transforms, transform_scene
from .configuration_hep import HEPConfig
from .denoiser import EquivariantConditionalUnet1D
from .filter_bases import BASIS_BUFFER, keep_own_bases_if_the_checkpoint_has_none, own_filter_bases
from .frame_transfer import frame_transfer, inverse_frame_transfer
from .geometry import pose10_yaw
from .keyframes import KeyframeTable
from .keypose_ensemble import consensus_keypose, ensemble_placements, place_copies, return_keyposes
from .keypose_yaw import KeyposeYawHead, keypose_pose, keypose_yaw_loss, nearest_equivalent_yaw, vector_yaw, vectors_at
from .mixed_precision import float32_on_cpu
from .module_hash import use_identity_hashing
from .processor_hep import equivariant_normalization_stats
from .stacked_voxel import StackedVoxelEncoder
from .unet3d import EquivariantGridEncoder, EquivariantUNet3D
from .voxelize import voxel_center, voxel_index, voxelize


class HEPPolicy(PreTrainedPolicy):
    """Hierarchical Equivariant Policy (Zhao et al., ICML 2025) for ``lerobot-train --policy.type=hep``."""

    config_class = HEPConfig
    name = "hep"

    def __init__(self, config: HEPConfig, dataset_stats=None, dataset_meta=None, **kwargs):
        """
        Args:
            config: the policy configuration.
            dataset_stats: the training dataset's stats; training targets taken from the episode table are
                normalized with them exactly as the preprocessor normalizes the batch.
            dataset_meta: the training dataset's metadata; its ``root`` is where the episode table is read.
        """
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = HEPModel(config)
        self.ema = WeightEMA(self.model) if config.use_ema else None
        self.register_load_state_dict_pre_hook(_match_ema_to_config)
        self._dataset_root: Path | None = Path(dataset_meta.root) if getattr(dataset_meta, "root", None) else None
        self._target_stats = equivariant_normalization_stats(dataset_stats, config)
        self._keyframes: KeyframeTable | None = None
        self.reset()

    # --- LeRobot API -------------------------------------------------------------------------------------------------
    def get_optim_params(self):
        return self.model.parameters()

    def update(self) -> None:
        """Fold the weights just trained into the EMA (``use_ema``); lerobot-train calls this after each step."""
        if self.ema is not None:
            if not (self.training and self.ema.training):
                raise RuntimeError("HEPPolicy.update() averages training weights: call it in train mode")
            self.ema.update(self.model)

    @property
    def planner(self) -> HEPModel:
        """The weights that plan: the EMA with ``use_ema`` once it has been updated (lerobot-train updates it every
        step; a training loop that never calls :meth:`update` keeps planning with its trained weights), else the
        trained model."""
        return self.ema.module if self.ema is not None and int(self.ema.n_averaged) > 0 else self.model

    def reset(self):
        """Clear the state history and the action queue; call on ``env.reset()``."""
        self._queues = {
            OBS_STATE: deque(maxlen=self.config.n_state_history),
            ACTION: deque(maxlen=self.config.n_action_steps),
        }
        self._last_plan: KeyposePlan | None = None  # what the last chunk was planned from (the last_* properties)

    def use_keyframes_from(self, root: str | Path) -> None:
        """Train on the dataset at ``root`` (a LeRobot dataset root); lerobot-train sets this via ``dataset_meta``."""
        self._dataset_root, self._keyframes = Path(root), None

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Training loss ``L_high + L_low`` on a LeRobotDataset batch (its inputs: :meth:`training_inputs`)."""
        cloud, states, actions, keypose, keypose_yaw = self.training_inputs(batch)
        loss_high, loss_low, metrics = self.model.compute_loss(cloud, states, actions, keypose, keypose_yaw)
        loss = self.config.high_level_loss_weight * loss_high + loss_low
        return loss, {"loss_high": loss_high.item(), "loss_low": loss_low.item(), **metrics}

    def training_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor | None]:
        """What a training step learns from: ``(cloud (B, P, 6), states (B, n_state_history, D), actions (B, horizon,
        D), keypose (B, 3), keypose_yaw (B,) or None)``, augmented where the config says so.

        The batch provides the current point cloud and the frames' global ``index``; the state history, the action
        targets (next ``horizon`` actions, or the segment to the next keyframe in open loop) and the keypose come
        from the episode table (:class:`KeyframeTable`), normalized like the preprocessor normalizes the batch. The
        keypose yaw (the next keyframe's) comes only with ``keypose_yaw_symmetry``.
        """
        if "index" not in batch:
            raise ValueError("HEP's training targets need the dataset's 'index' column in the batch")
        table, c = self._keyframe_table(), self.config
        index, device = batch["index"], batch[OBS_POINT_CLOUD].device
        if c.control_mode == "open_loop":
            actions = table.open_loop_actions(index, c.horizon)
        else:
            actions = table.closed_loop_actions(index, c.horizon)
        states = self.dataset_state_history(index).to(device)
        actions = self._normalize(actions, ACTION).to(device)
        # the next keyframe's action: xyz (not rescaled by the normalizer: metric frames) and rotation
        keyframe_action = table.keypose_action(index).to(device)
        keypose = keyframe_action[:, :3]
        cloud = batch[OBS_POINT_CLOUD]
        if c.augment_yaw_deg > 0 or c.augment_shift_voxels > 0:
            cloud, (states, actions, keyframe_action), keypose = self._augment(
                cloud, [states, actions, keyframe_action[:, None]], keypose)
            keyframe_action = keyframe_action[:, 0]
        return cloud, states, actions, keypose, pose10_yaw(keyframe_action) if c.keypose_yaw_symmetry else None

    def dataset_state_history(self, index: Tensor) -> Tensor:
        """``(B, n_state_history, D)`` normalized states up to the training dataset's frames ``index`` (the first state
        repeated before an episode start): what training conditions on, where a batch's ``observation.state`` holds
        the current step only."""
        return self._normalize(self._keyframe_table().state_history(index, self.config.n_state_history), OBS_STATE)

    @torch.no_grad()
    @float32_on_cpu
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """``(B, n_action_steps, D)`` absolute actions (normalized gripper) for the observation in ``batch``.

        Uses the state history collected by :meth:`select_action` when there is one, otherwise the batch's
        ``observation.state`` (``(B, D)`` or ``(B, n_state_history, D)``). ``noise`` ``(B, horizon, D)`` fixes the
        initial diffusion sample (for reproducibility and equivariance tests).
        """
        cloud, states, planner = batch[OBS_POINT_CLOUD], self._states(batch), self.planner
        plan = planner.plan_keypose(cloud, states)
        actions, _ = planner.generate(cloud, states, noise=noise, keypose=plan.keypose, keypose_yaw=plan.yaw)
        self._last_plan = plan
        return actions[:, : self.config.n_action_steps]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One ``(B, D)`` action; a new chunk is predicted whenever the queue of ``n_action_steps`` runs empty."""
        self._queues = populate_queues(self._queues, {OBS_STATE: batch[OBS_STATE]})
        if len(self._queues[ACTION]) == 0:
            self._queues[ACTION].extend(self.predict_action_chunk(batch, noise=noise).transpose(0, 1))
        return self._queues[ACTION].popleft()

    @torch.no_grad()
    @float32_on_cpu
    def predict_keypose(self, batch: dict[str, Tensor]) -> Tensor:
        """``(B, 3)`` high-level keypose ``t_high`` in the robot-base frame (metres)."""
        return self.planner.plan_keypose(*self._high_level_inputs(batch)).keypose

    @torch.no_grad()
    @float32_on_cpu
    def keypose_heatmap(self, batch: dict[str, Tensor]) -> Tensor:
        """``(B, G, G, G)`` keypose probabilities over the workspace grid, indexed (x, y, z) (for visualization)."""
        return _heatmap(self.planner.keypose_logits(*self._high_level_inputs(batch)))

    @property
    def last_keypose(self) -> Tensor | None:
        """``(B, 3)`` t_high of the last chunk :meth:`predict_action_chunk` planned; None before the first plan after
        :meth:`reset`."""
        return None if self._last_plan is None else self._last_plan.keypose

    @property
    def last_keypose_yaw(self) -> Tensor | None:
        """``(B,)`` the keypose yaw (radians) of that plan; None without ``keypose_yaw_symmetry`` or before a plan."""
        return None if self._last_plan is None else self._last_plan.yaw

    @property
    def last_keypose_heatmap(self) -> Tensor | None:
        """The heatmap of that plan (its ``t_high`` is :attr:`last_keypose`); None before a plan."""
        return None if self._last_plan is None else _heatmap(self._last_plan.logits)

    # --- helpers -----------------------------------------------------------------------------------------------------
    def _high_level_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        """The cloud, and the state history where the high level reads it (``keypose_gripper_input``; with
        ``keypose_yaw_symmetry`` its current yaw picks the keypose yaw)."""
        c = self.config
        reads_states = c.keypose_gripper_input or c.keypose_yaw_symmetry > 0
        return batch[OBS_POINT_CLOUD], self._states(batch) if reads_states else None

    def _augment(self, cloud: Tensor, poses: list[Tensor], keypose: Tensor) -> tuple[Tensor, list[Tensor], Tensor]:
        """A random yaw about the workspace axis and sub-voxel shift per sample (augmentation.py); a sample whose
        keypose would leave the workspace grid keeps its scene as it is (its label would be clamped)."""
        c, lo, hi = self.config, self.model.workspace_min, self.model.workspace_max
        yaw, shift = random_scene_transforms(
            keypose.shape[0], c.augment_yaw_deg, c.augment_shift_voxels * self.model.voxel_size, keypose.device
        )
        out_cloud, out_poses, out_keypose = transform_scene(cloud, poses, keypose, c.layout,
                                                            self.model.workspace_center, yaw, shift)
        stay = ~((out_keypose >= lo) & (out_keypose < hi)).all(-1)
        for out, original in zip([out_cloud, *out_poses, out_keypose], [cloud, *poses, keypose], strict=True):
            out[stay] = original[stay]
        return out_cloud, out_poses, out_keypose

    def _states(self, batch: dict[str, Tensor]) -> Tensor:
        if len(self._queues[OBS_STATE]) > 0:
            return torch.stack(list(self._queues[OBS_STATE]), dim=1)
        if OBS_STATE not in batch:
            raise ValueError(f"HEP needs '{OBS_STATE}' in the batch: the low level reads the state history, and the "
                             "high level too with keypose_gripper_input")
        states = _state_history(batch[OBS_STATE])
        n = self.config.n_state_history
        if states.shape[1] < n:  # a single observation: repeat it, as the queues do at an episode start
            states = torch.cat([states[:, :1].expand(-1, n - states.shape[1], -1), states], dim=1)
        return states[:, -n:]

    def _keyframe_table(self) -> KeyframeTable:
        if self._keyframes is None:
            if self._dataset_root is None:
                raise ValueError(
                    "HEP builds its training targets from the training dataset: build the policy with "
                    "dataset_meta= (lerobot-train does) or call policy.use_keyframes_from(dataset_root)"
                )
            self._keyframes = KeyframeTable.from_dataset_root(self._dataset_root, **self.config.keyframe_table_options)
            # the saved config names the rule the targets were built with (a chosen one stays chosen on reuse)
            self.config.keyframe_still_tolerance = self._keyframes.rule.still_tolerance
            self.config.keyframe_max_gap = self._keyframes.rule.max_gap
            if self._target_stats is None:
                self._target_stats = equivariant_normalization_stats(load_stats(self._dataset_root), self.config)
        return self._keyframes

    def _normalize(self, poses: Tensor, key: str) -> Tensor:
        stats = self._target_stats[key]
        return (poses - stats["mean"]) / stats["std"]


class KeyposePlan(NamedTuple):
    """What the high level plans from one observation (:meth:`HEPModel.plan_keypose`)."""

    keypose: Tensor  # (B, 3) t_high, metres in the robot-base frame
    logits: Tensor  # (B, G, G, G) keypose logits of the scene as given
    yaw: Tensor | None  # (B,) keypose yaw (radians) with keypose_yaw_symmetry, else None


def _match_ema_to_config(policy: HEPPolicy, state_dict: dict, prefix: str, *_) -> None:
    """Load a checkpoint with or without an EMA into a policy with or without one, planning with what it holds.

    ``use_ema=False`` drops a stored EMA (the trained weights plan: e.g. to compare both from one run); a checkpoint
    written without an EMA gives the EMA its trained weights, rather than leaving it at its initialization.
    """
    ema, model = prefix + "ema.", prefix + "model."
    if policy.ema is None:
        for key in [k for k in state_dict if k.startswith(ema)]:
            del state_dict[key]
    elif not any(k.startswith(ema) for k in state_dict):
        for key in [k for k in state_dict if k.startswith(model)]:
            state_dict[ema + "module." + key[len(model):]] = state_dict[key]
        state_dict[ema + "n_averaged"] = torch.tensor(1, dtype=torch.long)


def _heatmap(logits: Tensor) -> Tensor:
    """``(B, G, G, G)`` logits -> probabilities (softmax over the whole grid)."""
    return logits.flatten(1).softmax(-1).reshape(logits.shape)


def _state_history(state: Tensor) -> Tensor:
    """``(B, D)`` or ``(B, T, D)`` -> ``(B, T, D)``."""
    return state.unsqueeze(1) if state.dim() == 2 else state


def make_noise_scheduler(config: HEPConfig) -> DDPMScheduler | DDIMScheduler:
    """The diffusers scheduler named by ``config.noise_scheduler_type`` (both share the training noise schedule)."""
    cls = DDIMScheduler if config.noise_scheduler_type == "DDIM" else DDPMScheduler
    return cls(
        num_train_timesteps=config.num_train_timesteps,
        beta_schedule=config.beta_schedule,
        clip_sample=config.clip_sample,
        clip_sample_range=config.clip_sample_range,
        prediction_type=config.prediction_type,
    )


# Buffers that hold learned state. A checkpoint also keeps escnn's sampled filter bases, which a machine's escnn may
# build differently (filter_bases.py), and the yaw head's ``frequency``, which marks that head's version
# (keypose_yaw.py); escnn's other buffers (index maps, bias expansions, the filters it expands in eval mode) are
# rebuilt from the architecture.
_LEARNED_BUFFERS = ("running_mean", "running_var", "num_batches_tracked")
_SAVED_BUFFERS = (*_LEARNED_BUFFERS, BASIS_BUFFER, "keypose_yaw_head.frequency")


def _refuse_version_0_1_checkpoints(module, state_dict, prefix, *_) -> None:
    """Name the writer of a checkpoint from lerobot-hep 0.1, whose U-Nets used escnn's ``IIDBatchNorm3d``.

    Its weights cannot be converted: 0.2 also changed what they mean (``InnerBatchNorm`` statistics, the keypose
    logit scale, the Gaussian keypose target), so loading them would silently change the policy's behaviour.
    """
    old = [k for k in state_dict if k.startswith(prefix) and k.endswith("regular_running_var")]
    if old:
        raise ValueError(
            f"this HEP checkpoint was written by lerobot-hep 0.1 (IIDBatchNorm3d U-Nets, e.g. '{old[0]}'); this is "
            f"lerobot-hep {__version__}, whose keypose head differs: retrain it, or load it in an environment with "
            "lerobot_policy_hep==0.1.0"
        )


class WeightEMA(nn.Module):
    """An exponential moving average of a :class:`HEPModel`'s weights (EquiDiff's EMA), held in a ``HEPModel``.

    After ``n`` updates the decay is ``min(ema_max_decay, 1 - (1 + n) ** -ema_power)`` (0 at the first update, which
    copies); batch-norm statistics are copied, not averaged, as EquiDiff does. (``torch.optim.swa_utils.AveragedModel``
    would deep-copy the model, which escnn's group objects do not support, so the copy is built from the config.)
    State: ``module.*`` (the averaged model) and ``n_averaged``.
    """

    def __init__(self, model: HEPModel) -> None:
        super().__init__()
        self.power, self.max_decay = model.config.ema_power, model.config.ema_max_decay
        self.module = HEPModel(model.config).train(model.training)
        self.module.load_state_dict(model.state_dict())
        self.module.requires_grad_(False)
        self.register_buffer("n_averaged", torch.tensor(0, dtype=torch.long))

    @torch.no_grad()
    def update(self, model: HEPModel) -> None:
        decay = min(self.max_decay, 1.0 - (1.0 + float(self.n_averaged)) ** -self.power)
        torch._foreach_lerp_(list(self.module.parameters()), list(model.parameters()), 1.0 - decay)
        ours = dict(self.module.named_buffers())
        for name, buffer in model.named_buffers():
            if name.endswith(_LEARNED_BUFFERS):
                ours[name].copy_(buffer)
        self.n_averaged += 1


class HEPModel(nn.Module):
    """The two agents. All positions are metres in the robot-base frame unless a docstring says otherwise.

    Checkpoints hold parameters, normalisation statistics and escnn's filter bases, identical in train and eval
    mode; loading weights while in eval mode re-expands escnn's cached filters (docs/design.md, "escnn's eval-mode
    filter cache").
    """

    def __init__(self, config: HEPConfig):
        super().__init__()
        self.config = config
        n, fields = config.effective_group_order, config.field_count
        self.register_buffer("workspace_min", torch.tensor(config.workspace_min, dtype=torch.float32), persistent=False)
        self.register_buffer("workspace_max", torch.tensor(config.workspace_max, dtype=torch.float32), persistent=False)
        ws_extent = self.workspace_max - self.workspace_min
        # The paper uses the same stacked-voxel architecture (separate weights) for both levels.
        stacked_voxels = lambda extent, grid, extra=3: StackedVoxelEncoder(  # noqa: E731
            group_order=n,
            out_fields=fields(config.voxel_feature_fields),
            hidden_fields=fields(config.pointnet_hidden_fields),
            extra_channels=extra,
            voxel_size=tuple((extent / grid).tolist()),
            stacked=config.use_stacked_voxels,
        )
        # rgb, and with keypose_gripper_input the gripper opening
        self.high_encoder = stacked_voxels(ws_extent, config.grid_size, 3 + int(config.keypose_gripper_input))
        self.high_unet = EquivariantUNet3D(self.high_encoder.out_type, widths=tuple(map(fields, config.unet_widths)))
        # beyond the paper: the keypose's yaw, read from the same features (keypose_yaw.py)
        m = config.keypose_yaw_symmetry
        self.keypose_yaw_head = KeyposeYawHead(self.high_unet.out_type, m) if m else None
        # Without Frame Transfer the low level sees the whole workspace around its centre instead of a local window.
        low_extent = torch.full((3,), config.local_window) if config.use_frame_transfer else ws_extent
        self.register_buffer("local_min", -low_extent / 2, persistent=False)
        self.register_buffer("local_max", low_extent / 2, persistent=False)
        self.low_encoder = stacked_voxels(low_extent, config.local_grid_size)
        self.low_grid_encoder = EquivariantGridEncoder(
            self.low_encoder.out_type,
            widths=tuple(map(fields, config.local_encoder_widths)),
            out_fields=fields(config.obs_feature_fields),
            grid_size=config.local_grid_size,
        )
        self.denoiser = EquivariantConditionalUnet1D(
            group_order=n,
            layout=config.layout,
            horizon=config.horizon,
            n_cond_poses=config.n_state_history + int(self.has_keypose_row),
            obs_feature_fields=fields(config.obs_feature_fields),
            down_dims=tuple(config.denoiser_down_dims),
            step_embed_dim=config.diffusion_step_embed_dim,
            kernel_size=config.kernel_size,
            n_groups=config.n_groups,
        )
        self.noise_scheduler = make_noise_scheduler(config)
        own_filter_bases(use_identity_hashing(self))
        self._persist_saved_buffers_only()
        self.register_load_state_dict_pre_hook(_refuse_version_0_1_checkpoints)
        self.register_load_state_dict_pre_hook(keep_own_bases_if_the_checkpoint_has_none)
        self.register_load_state_dict_post_hook(lambda module, _keys: module._refresh_cached_filters())

    @property
    def workspace_center(self) -> Tensor:
        """``(3,)`` centre of the workspace box: the grid's rotations turn about the vertical axis through it."""
        return (self.workspace_min + self.workspace_max) / 2

    @property
    def has_keypose_row(self) -> bool:
        """Whether the low level is conditioned on the keypose as one more pose row: without Frame Transfer (its
        position) and with ``keypose_yaw_symmetry`` (its position and yaw)."""
        return not self.config.use_frame_transfer or self.config.keypose_yaw_symmetry > 0

    @property
    def voxel_size(self) -> Tensor:
        """``(3,)`` a high-level voxel's edge per axis (metres)."""
        return (self.workspace_max - self.workspace_min) / self.config.grid_size

    def train(self, mode: bool = True) -> HEPModel:
        if all(module.training == mode for module in self.modules()):
            # escnn expands every filter anew on each train(False), in eval mode already too: new buffers, which
            # would also throw away the denoiser's frozen graph (a chunk traced again: about 0.8 s on a CPU), so a
            # policy.eval() before each chunk (a robot loop) costs nothing
            return self
        super().train(mode)  # escnn (re)builds its eval-mode filter buffers here
        self._persist_saved_buffers_only()
        return self

    def _persist_saved_buffers_only(self) -> None:
        for prefix, module in self.named_modules():
            for name in module._buffers:
                if f"{prefix}.{name}".endswith(_SAVED_BUFFERS):
                    module._non_persistent_buffers_set.discard(name)
                else:
                    module._non_persistent_buffers_set.add(name)

    def _refresh_cached_filters(self) -> None:
        if not self.training:
            self.train()
            self.eval()

    # --- high level ----------------------------------------------------------------------------------------------
    def keypose_logits(self, cloud: Tensor, states: Tensor | None = None) -> Tensor:
        """``(B, N, 6)`` cloud -> ``(B, G, G, G)`` invariant logits over the workspace grid, indexed (x, y, z): the
        first output of :meth:`high_level`."""
        return self.high_level(cloud, states)[0]

    def high_level(self, cloud: Tensor, states: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """``(B, N, 6)`` cloud -> ``(B, G, G, G)`` invariant logits over the workspace grid, indexed (x, y, z), and
        with ``keypose_yaw_symmetry`` the yaw head's ``(B, G, G, G, 2)`` frequency-m vectors (None without).

        ``states`` ``(B, n_state_history, D)``: the (normalized) state history, required with
        ``keypose_gripper_input``, whose current gripper opening, invariant under T(3) x SO(2), joins every point's
        colour as one more scalar (the stacked-voxel encoder's equivariance is untouched).
        Equivariant: rotating the cloud by 90 degrees about the workspace axis rotates the logit grid (and the vector
        grid, each vector turned by the same quarter). Shifting it by whole voxels shifts the grids only
        approximately: the U-Net's zero padding and 2x2x2 pooling see where the scene sits in the grid.
        """
        c = self.config
        if c.keypose_gripper_input:
            if states is None or states.dim() != 3 or states.shape[-1] != c.layout.dim:
                raise ValueError("keypose_gripper_input: keypose_logits needs the state history "
                                 f"(B, n_state_history={c.n_state_history}, {c.layout.dim}), got "
                                 f"{None if states is None else tuple(states.shape)}")
            gripper = states[:, -1, c.layout.gripper_index].to(cloud.dtype)
            cloud = torch.cat([cloud, gripper[:, None, None].expand(-1, cloud.shape[1], 1)], dim=-1)
        voxels = voxelize(cloud, self.workspace_min, self.workspace_max, c.grid_size, c.max_points_per_voxel)
        features = self.high_unet.decode(self.high_encoder(voxels))
        logits = c.keypose_logit_scale * self.high_unet.logits(features)
        return logits, None if self.keypose_yaw_head is None else self.keypose_yaw_head(features)

    def keypose(self, logits: Tensor) -> Tensor:
        """``(B, G, G, G)`` logits -> ``(B, 3)`` t_high: the argmax voxel centre, optionally refined.

        Refinement is a softmax-weighted mean of the voxel centres in the argmax's 3x3x3 neighbourhood: a local,
        symmetric operation, so it keeps the T(3) x SO(2) equivariance of the argmax.
        """
        g = self.config.grid_size
        flat = logits.flatten(1).argmax(-1)
        index = torch.stack([flat // (g * g), (flat // g) % g, flat % g], dim=-1)
        if not self.config.keypose_refinement:
            return voxel_center(index, self.workspace_min, self.workspace_max, g)
        offsets = torch.stack(
            torch.meshgrid(*[torch.arange(-1, 2, device=logits.device)] * 3, indexing="ij"), dim=-1
        ).reshape(-1, 3)
        neighbours = index.unsqueeze(1) + offsets  # (B, 27, 3)
        inside = ((neighbours >= 0) & (neighbours < g)).all(-1)
        clamped = neighbours.clamp(0, g - 1)
        b = torch.arange(logits.shape[0], device=logits.device).unsqueeze(1)
        values = logits[b, clamped[..., 0], clamped[..., 1], clamped[..., 2]].masked_fill(~inside, float("-inf"))
        weights = values.softmax(-1).unsqueeze(-1)
        centres = voxel_center(clamped, self.workspace_min, self.workspace_max, g)
        return (weights * centres).sum(1)

    def plan_keypose(self, cloud: Tensor, states: Tensor | None = None) -> KeyposePlan:
        """The t_high a plan starts from, the logits of the scene as given and the keypose yaw (:class:`KeyposePlan`).

        With ``keypose_ensemble`` > 1 the keypose is pooled over that many placements of the scene on the grid
        (keypose_ensemble.py; the logits and the yaw stay the unmoved scene's); 1 is :meth:`keypose` of the logits.
        Either way equivariant under quarter turns about the workspace axis.
        """
        logits, vectors = self.high_level(cloud, states)
        c = self.config
        if c.keypose_ensemble == 1:
            keypose = self.keypose(logits)
        else:
            center = self.workspace_center
            yaw, shift = ensemble_placements(c.keypose_ensemble, c.group_order, self.voxel_size)
            placed = place_copies(cloud, center, yaw.to(cloud.dtype), shift.to(cloud.dtype))
            placed_states = None if states is None else states.repeat_interleave(c.keypose_ensemble, 0)
            keyposes = return_keyposes(self.keypose(self.keypose_logits(placed, placed_states)), center, yaw, shift)
            keypose = consensus_keypose(keyposes, c.keypose_resolution)
        return KeyposePlan(keypose, logits, self.keypose_yaw(vectors, keypose, states))

    def keypose_yaw(self, vectors: Tensor | None, keypose: Tensor, states: Tensor | None) -> Tensor | None:
        """``(B,)`` the yaw the high level's ``vectors`` give at ``keypose``'s voxel, the equivalent one (modulo
        ``2 pi / keypose_yaw_symmetry``) nearest the current yaw of ``states`` (keypose_yaw.py); None without."""
        if vectors is None:
            return None
        if states is None:
            raise ValueError("keypose_yaw_symmetry: the keypose yaw is the candidate nearest the current one, so the "
                             "high level needs the state history")
        index = voxel_index(keypose, self.workspace_min, self.workspace_max, self.config.grid_size)
        m = self.config.keypose_yaw_symmetry
        phi = vector_yaw(vectors_at(vectors, index), m)
        return nearest_equivalent_yaw(phi, pose10_yaw(states[:, -1]).to(phi), m)

    # --- low level -----------------------------------------------------------------------------------------------
    def frame_origin(self, keypose: Tensor) -> Tensor:
        """``(B, 3)`` origin of the low level's frame: the keypose, or the workspace centre without Frame Transfer."""
        if self.config.use_frame_transfer:
            return keypose
        return self.workspace_center.expand_as(keypose)

    def to_low_frame(self, poses: Tensor, origin: Tensor) -> Tensor:
        """Absolute poses ``(B, T, D)`` -> keypose frame, positions divided by ``translation_scale``."""
        x = frame_transfer(poses, origin)
        x[..., :3] = x[..., :3] / self.config.translation_scale
        return x

    def from_low_frame(self, poses: Tensor, origin: Tensor) -> Tensor:
        """Exact inverse of :meth:`to_low_frame`."""
        x = poses.clone()
        x[..., :3] = x[..., :3] * self.config.translation_scale
        return inverse_frame_transfer(x, origin)

    def low_level_condition(
        self, cloud: Tensor, states: Tensor, keypose: Tensor, keypose_yaw: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Denoiser conditioning for the frame at ``keypose`` ``(B, 3)`` (and ``keypose_yaw`` ``(B,)``, required
        with ``keypose_yaw_symmetry``).

        Returns ``obs_features`` ``(B, F * N)`` (regular fields of the local voxel grid), ``cond_poses``
        ``(B, n_state_history [+1], D)`` in the low frame (:attr:`has_keypose_row`), and the frame origin ``(B, 3)``.
        """
        c = self.config
        if (keypose_yaw is None) != (c.keypose_yaw_symmetry == 0):
            raise ValueError(f"keypose_yaw_symmetry={c.keypose_yaw_symmetry}: the low level needs a keypose yaw "
                             "exactly when it is on")
        origin = self.frame_origin(keypose)
        local = frame_transfer(cloud, origin)
        voxels = voxelize(local, self.local_min, self.local_max, c.local_grid_size, c.max_points_per_voxel)
        obs_features = self.low_grid_encoder(self.low_encoder(voxels))
        cond_poses = self.to_low_frame(states, origin)
        if keypose_yaw is not None:  # the keypose as one more pose row: the current state moved there and turned
            row = keypose_pose(states[:, -1], keypose, keypose_yaw.to(states), c.layout)
            cond_poses = torch.cat([cond_poses, self.to_low_frame(row.unsqueeze(1), origin)], dim=1)
        elif not c.use_frame_transfer:  # the keypose as one more (rotation-free) pose row
            row = torch.zeros_like(cond_poses[:, :1])
            row[..., :3] = ((keypose - origin) / c.translation_scale).unsqueeze(1)
            cond_poses = torch.cat([cond_poses, row], dim=1)
        return obs_features, cond_poses, origin

    def high_level_loss(
        self, cloud: Tensor, keypose: Tensor, states: Tensor | None = None, keypose_yaw: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``L_high`` against the demonstrated keypose, the ``(B,)`` argmax errors (m) and, with
        ``keypose_yaw_symmetry``, the ``(B,)`` yaw errors (radians, modulo the symmetry) at its voxel (else None).

        ``L_high`` is the heatmap's cross-entropy: the target is the one-hot keypose voxel, or with
        ``keypose_target_sigma > 0`` a Gaussian over voxel centres around the continuous keypose (sigma in voxels):
        rotating or translating the scene moves it with the grid. With ``keypose_yaw_symmetry`` it adds
        ``keypose_yaw_loss_weight`` times the yaw loss at the demonstrated keypose's voxel against the demonstrated
        ``keypose_yaw`` ``(B,)`` (keypose_yaw.py).
        """
        c = self.config
        logits, vectors = self.high_level(cloud, states)
        loss = F.cross_entropy(logits.flatten(1).float(), self.keypose_target(keypose))  # float32 under autocast too
        with torch.no_grad():
            errors = (self.keypose(logits) - keypose).norm(dim=-1)
        if vectors is None:
            return loss, errors, None
        if keypose_yaw is None:
            raise ValueError("keypose_yaw_symmetry: the high level's loss needs the demonstrated keypose yaw")
        index = voxel_index(keypose, self.workspace_min, self.workspace_max, c.grid_size)
        yaw_loss, yaw_errors = keypose_yaw_loss(vectors_at(vectors, index), keypose_yaw, c.keypose_yaw_symmetry)
        return loss + c.keypose_yaw_loss_weight * yaw_loss, errors, yaw_errors

    def keypose_target(self, keypose: Tensor) -> Tensor:
        """``(B, 3)`` keypose -> class indices ``(B,)`` (one-hot target) or probabilities ``(B, G ** 3)``."""
        c, g = self.config, self.config.grid_size
        if c.keypose_target_sigma <= 0:
            index = voxel_index(keypose, self.workspace_min, self.workspace_max, g)
            return (index[:, 0] * g + index[:, 1]) * g + index[:, 2]
        axis = torch.arange(g, device=keypose.device)
        centres = voxel_center(
            torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3),
            self.workspace_min, self.workspace_max, g,
        )
        # (B, G^3) squared distance in voxels
        d2 = (((centres.unsqueeze(0) - keypose.unsqueeze(1)) / self.voxel_size) ** 2).sum(-1)
        return (-d2 / (2 * c.keypose_target_sigma**2)).softmax(-1)

    def low_level_loss(
        self, cloud: Tensor, states: Tensor, actions: Tensor, keypose: Tensor, keypose_yaw: Tensor | None = None
    ) -> Tensor:
        """Diffusion loss of the action chunk in the frame of the demonstrated keypose (and yaw; teacher forcing).

        With ``noise_draws_per_sample = K > 1`` each chunk is noised K times (each its own noise and diffusion step)
        against one encoding of its frame: K times the denoiser's work, the encoders' once.
        """
        c = self.config
        obs_features, cond_poses, origin = self.low_level_condition(cloud, states, keypose, keypose_yaw)
        clean = self.to_low_frame(actions, origin)
        if c.noise_draws_per_sample > 1:
            clean, cond_poses, obs_features = (
                x.repeat_interleave(c.noise_draws_per_sample, dim=0) for x in (clean, cond_poses, obs_features)
            )
        noise = torch.randn_like(clean)
        steps = torch.randint(0, c.num_train_timesteps, (clean.shape[0],), device=clean.device)
        noisy = self.noise_scheduler.add_noise(clean, noise, steps)
        pred = self.denoiser(noisy, steps, cond_poses, obs_features)
        return F.mse_loss(pred.float(), noise if c.prediction_type == "epsilon" else clean)

    def compute_loss(
        self, cloud: Tensor, states: Tensor, actions: Tensor, keypose: Tensor, keypose_yaw: Tensor | None = None
    ) -> tuple[Tensor, Tensor, dict[str, float]]:
        """Training losses with the demonstrated keypose as the frame (teacher forcing, paper section 4.4).

        Args:
            cloud: ``(B, N, 6)``; states: ``(B, n_state_history, D)``; actions: ``(B, horizon, D)`` absolute targets;
            keypose: ``(B, 3)`` demonstrated keypose translation; keypose_yaw: ``(B,)`` its yaw (radians), required
            with ``keypose_yaw_symmetry``.
        Returns:
            ``(L_high, L_low, metrics)``: ``keypose_error_m``, the argmax's mean error in metres, and with
            ``keypose_yaw_symmetry`` ``keypose_yaw_error_deg``, the yaw head's mean error at the demonstrated voxel.
        """
        loss_high, errors, yaw_errors = self.high_level_loss(cloud, keypose, states, keypose_yaw)
        metrics = {"keypose_error_m": float(errors.mean())}
        if yaw_errors is not None:
            metrics["keypose_yaw_error_deg"] = float(torch.rad2deg(yaw_errors).mean())
        return loss_high, self.low_level_loss(cloud, states, actions, keypose, keypose_yaw), metrics

    def generate(
        self, cloud: Tensor, states: Tensor, noise: Tensor | None = None, keypose: Tensor | None = None,
        keypose_yaw: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Sample a chunk: ``(B, horizon, D)`` absolute actions and the ``(B, 3)`` keypose they were planned from.

        ``keypose`` ``(B, 3)`` replaces the high level's prediction (e.g. a demonstrated keypose, to judge the low
        level alone); with ``keypose_yaw_symmetry``, ``keypose_yaw`` ``(B,)`` replaces the high level's yaw (without
        it, the high level's yaw at that keypose plans).
        """
        c = self.config
        if keypose is None:
            keypose, _, planned_yaw = self.plan_keypose(cloud, states)
            keypose_yaw = planned_yaw if keypose_yaw is None else keypose_yaw
        elif c.keypose_yaw_symmetry and keypose_yaw is None:
            keypose_yaw = self.keypose_yaw(self.high_level(cloud, states)[1], keypose, states)
        obs_features, cond_poses, origin = self.low_level_condition(cloud, states, keypose, keypose_yaw)
        shape = (cloud.shape[0], c.horizon, c.layout.dim)
        sample = noise.to(cloud) if noise is not None else torch.randn(shape, device=cloud.device, dtype=cloud.dtype)
        self.noise_scheduler.set_timesteps(c.num_inference_steps or c.num_train_timesteps)
        timesteps = self.noise_scheduler.timesteps
        films = self.denoiser.sampling_conditions(timesteps.long(), cond_poses, obs_features)
        for t, film in zip(timesteps, films, strict=True):
            pred = self.denoiser.plan(sample, film)
            sample = self.noise_scheduler.step(pred, t, sample).prev_sample
        return self.from_low_frame(sample, origin), keypose
