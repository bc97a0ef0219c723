"""Equivariant conditional 1-D U-Net noise predictor over action chunks (EquiDiff's low-level denoiser).

The noisy action chunk and the conditioning poses are lifted from their pose field type (planar vectors ``irrep(1)``,
scalars ``trivial``; :class:`~lerobot_hep.policy.geometry.PoseLayout`) to regular fields of ``C_N`` by escnn linear
maps. A regular field is ``N`` numbers, one per group element, that a rotation by ``g_k`` cyclically shifts by ``k``;
so folding the group axis into the batch (``b t (c f) -> (b f) t c``) and running one ordinary FiLM-conditioned 1-D
U-Net with shared weights on every copy commutes with the rotation (the copies are merely permuted). The result is
folded back and projected to the pose field type: ``eps(g a, k, g o) = g eps(a, k, o)``.

``group_order=1``: the trivial group, a plain conditional U-Net (Diffusion Policy's ``ConditionalUnet1D``) with
linear input and output projections.

CPU inference, where a chunk is ten denoiser calls on a batch of ``B * N`` short sequences, takes two shortcuts that
keep the values (docs/design.md, "CPU speed: workarounds in escnn and PyTorch paths"): small 1-D convolutions run as
one matrix product (:class:`Conv1d`), and :meth:`EquivariantConditionalUnet1D.plan` runs the whole forward as a
frozen TorchScript graph, built per input shape and rebuilt when a weight changes.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from escnn import gspaces
from escnn import nn as enn
from escnn.group import Group
from torch import Tensor, nn

from .geometry import PoseLayout
from .kernel_timing import fastest, random_like, signature
from .mixed_precision import Linear
from .stacked_voxel import check_group_order, planar_vector_reps


def pose_field_type(group: Group, layout: PoseLayout, copies: int = 1) -> enn.FieldType:
    """escnn field type of ``copies`` consecutive pose vectors of ``layout`` on ``no_base_space(group)``."""
    space = gspaces.no_base_space(group)
    reps = []
    for field in layout.fields:
        reps += planar_vector_reps(group) if field == "vector" else [group.trivial_representation]
    return enn.FieldType(space, reps * copies)


def _step_batch(timestep: Tensor | float | int, batch: int, device: torch.device) -> Tensor:
    """``(batch,)`` diffusion steps from a scalar or a ``(batch,)`` tensor. A tensor passes through (``.to``), so a
    trace records it as an input rather than a constant."""
    step = timestep.to(device) if torch.is_tensor(timestep) else torch.tensor(timestep, device=device)
    return step.expand(batch) if step.dim() == 0 else step


# ----------------------------------------------------------------------------------------------------------------
# Diffusion Policy's conditional 1-D U-Net (Chi et al. 2023), written out (not imported from lerobot).

GEMM_MAX_ROWS = 256  # output positions (batch x length) up to which a no-grad CPU conv1d runs as one matrix product


def conv1d_as_matmul(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int = 1, padding: int = 0) -> Tensor:
    """``F.conv1d(x, weight, bias, stride, padding)`` as one matrix product: ``(B, C_in, T)`` x ``(C_out, C_in, k)``
    -> ``(B, C_out, T')``. The ``k`` taps are unfolded into the channels, ``(B T', C_in k) @ (C_in k, C_out)``."""
    batch, channels = x.shape[:2]
    k = weight.shape[-1]
    taps = F.pad(x, (padding, padding)).unfold(2, k, stride)  # (B, C_in, T', k)
    length = taps.shape[2]
    taps = taps.transpose(1, 2).reshape(batch * length, channels * k)
    flat_weight = weight.reshape(weight.shape[0], channels * k).t()
    out = taps @ flat_weight if bias is None else torch.addmm(bias, taps, flat_weight)
    return out.reshape(batch, length, -1).transpose(1, 2)


class Conv1d(nn.Conv1d):
    """``nn.Conv1d`` (same parameters) that runs CPU convolutions through :func:`conv1d_as_matmul` where that is faster.

    Without gradients (sampling: batch ``B * N`` of 4-8, length 5-20, 64-512 channels) oneDNN's 1-D convolution
    spends most of its time outside the arithmetic, and the single matrix product is 1.1-1.6x as fast up to
    :data:`GEMM_MAX_ROWS` output positions. With gradients (training batches) which is faster depends on the CPU and
    on bfloat16 autocast (oneDNN's bfloat16 kernels for length-5 sequences ran at a quarter of the matrix product's
    speed on a 2-core Xeon, its float32 ones faster than it), so each shape is timed once
    (:func:`~.kernel_timing.fastest`). Zero padding, no dilation, one group; the others are ``nn.Conv1d``'s.
    """

    def _conv_forward(self, input: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
        (k,), (stride,), (pad,) = self.kernel_size, self.stride, self.padding
        if (input.device.type != "cpu" or input.dim() != 3 or self.padding_mode != "zeros" or self.dilation != (1,)
                or self.groups != 1):
            return super()._conv_forward(input, weight, bias)
        if not torch.is_grad_enabled():
            rows = input.shape[0] * ((input.shape[-1] + 2 * pad - k) // stride + 1)
            if rows > GEMM_MAX_ROWS:
                return super()._conv_forward(input, weight, bias)
            return conv1d_as_matmul(input, weight, bias, stride, pad)

        def candidates():
            x, w, b = (random_like(t) for t in (input, weight, bias))
            return [lambda: F.conv1d(x, w, b, stride, pad), lambda: conv1d_as_matmul(x, w, b, stride, pad)]

        if fastest(("conv1d", *signature(input, weight, bias), stride, pad), candidates) == 1:
            return conv1d_as_matmul(input, weight, bias, stride, pad)
        return super()._conv_forward(input, weight, bias)


class SinusoidalPosEmb(nn.Module):
    """``(B,)`` diffusion steps -> ``(B, dim)`` sinusoidal embedding."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: Tensor) -> Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * (-math.log(10000.0) / (half - 1)))
        arg = t.float()[:, None] * freq[None]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    """``Conv1d -> GroupNorm -> Mish`` on ``(B, C, T)``, length kept."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, n_groups: int = 8) -> None:
        super().__init__(
            Conv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_ch),
            nn.Mish(),
        )


class ConditionalResidualBlock1D(nn.Module):
    """Two :class:`Conv1dBlock` with FiLM (per-channel scale and bias from ``cond``) after the first; residual."""

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel_size: int = 5, n_groups: int = 8) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            [Conv1dBlock(in_ch, out_ch, kernel_size, n_groups), Conv1dBlock(out_ch, out_ch, kernel_size, n_groups)]
        )
        self.out_ch = out_ch
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_ch))
        self.residual = Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        """``x (B, in_ch, T)``, ``cond (B, cond_dim)`` -> ``(B, out_ch, T)``."""
        out = self.blocks[0](x)
        scale, bias = self.cond_encoder(cond).unsqueeze(-1).chunk(2, dim=1)
        out = self.blocks[1](scale * out + bias)
        return out + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """FiLM-conditioned 1-D U-Net (Diffusion Policy design): ``(B, T, input_dim)`` -> ``(B, T, input_dim)``.

    ``T`` must be divisible by ``2 ** (len(down_dims) - 1)`` (the callers pad). Conditioning vector per sample:
    ``[step embedding, global_cond]``.
    """

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int,
        down_dims: Sequence[int] = (64, 128, 256),
        step_embed_dim: int = 128,
        kernel_size: int = 5,
        n_groups: int = 8,
    ) -> None:
        super().__init__()
        dims = [input_dim, *down_dims]
        self.step_encoder = nn.Sequential(
            SinusoidalPosEmb(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )
        cond_dim = step_embed_dim + global_cond_dim
        block = lambda i, o: ConditionalResidualBlock1D(i, o, cond_dim, kernel_size, n_groups)  # noqa: E731
        pairs = list(zip(dims[:-1], dims[1:], strict=True))
        self.down = nn.ModuleList()
        for i, (d_in, d_out) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(
                nn.ModuleList([block(d_in, d_out), block(d_out, d_out),
                               nn.Identity() if last else Conv1d(d_out, d_out, 3, stride=2, padding=1)])
            )
        self.mid = nn.ModuleList([block(dims[-1], dims[-1]), block(dims[-1], dims[-1])])
        self.up = nn.ModuleList()
        # as in Diffusion Policy: every up level upsamples, and the first level's skip is never read
        for d_in, d_out in reversed(pairs[1:]):
            self.up.append(
                nn.ModuleList([block(2 * d_out, d_in), block(d_in, d_in), nn.ConvTranspose1d(d_in, d_in, 4, 2, 1)])
            )
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   Conv1d(down_dims[0], input_dim, 1))
        self.downsampling = 2 ** (len(down_dims) - 1)

    def forward(self, sample: Tensor, timestep: Tensor, global_cond: Tensor) -> Tensor:
        """``sample (B, T, input_dim)``, ``timestep (B,)``, ``global_cond (B, global_cond_dim)``."""
        cond = torch.cat([self.step_encoder(timestep), global_cond], dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(res2(res1(x, cond), cond))
        return self.final(x).transpose(1, 2)


# ----------------------------------------------------------------------------------------------------------------


class EquivariantConditionalUnet1D(nn.Module):
    """``C_N``-equivariant noise predictor ``eps(a^k, k, cond_poses, obs_features)`` over action chunks.

    Args:
        group_order: ``N`` (1 = no equivariance; C2 and ``N >= 3`` supported).
        layout: pose layout of actions and conditioning poses (``layout.dim`` entries each).
        horizon: action chunk length ``T``; padded (edge replicate) internally to a multiple of
            ``2 ** (len(down_dims) - 1)`` and cropped back, so e.g. 18 works with three levels (18 -> 20).
        n_cond_poses: conditioning pose rows (e.g. gripper-state history; for the no-Frame-Transfer ablation also the
            keypose, as a pose row with zero rotation entries).
        obs_feature_fields: regular fields in ``obs_features`` (``EquivariantGridEncoder.out_fields``).
        down_dims: channels per U-Net level of the folded (per group element) U-Net.
        step_embed_dim: diffusion-step embedding width.
        kernel_size, n_groups: 1-D conv kernel and GroupNorm groups.
        act_fields: regular fields of the lifted action (the folded U-Net's input width); default ``down_dims[0]``.
        cond_fields: regular fields of the lifted conditioning poses; default ``down_dims[0]``.

    Equivariance: with ``sample`` and ``cond_poses`` rotated by ``layout.rotate_z(., 2 pi k / N)`` and every regular
    field of ``obs_features`` cyclically shifted by ``k`` (``.reshape(B, F, N).roll(k, -1)``), the output is
    ``layout.rotate_z(output, 2 pi k / N)``. Exact for every ``k`` (no grid involved).
    """

    def __init__(
        self,
        group_order: int,
        layout: PoseLayout,
        horizon: int,
        n_cond_poses: int,
        obs_feature_fields: int,
        down_dims: Sequence[int] = (64, 128, 256),
        step_embed_dim: int = 128,
        kernel_size: int = 5,
        n_groups: int = 8,
        act_fields: int | None = None,
        cond_fields: int | None = None,
    ) -> None:
        super().__init__()
        self.N = check_group_order(group_order)
        self.layout = layout
        self.horizon = int(horizon)
        self.n_cond_poses = int(n_cond_poses)
        self.obs_feature_fields = int(obs_feature_fields)
        act_fields = int(act_fields or down_dims[0])
        cond_fields = int(cond_fields or down_dims[0])
        self.group = gspaces.rot2dOnR3(self.N).fibergroup  # same group object as the 3-D encoders
        space = gspaces.no_base_space(self.group)
        regular = self.group.regular_representation

        self.pose_type = pose_field_type(self.group, layout)
        self.act_type = enn.FieldType(space, act_fields * [regular])
        self.lift_action = enn.SequentialModule(Linear(self.pose_type, self.act_type), enn.ReLU(self.act_type))
        if self.n_cond_poses > 0:
            self.cond_in_type = pose_field_type(self.group, layout, self.n_cond_poses)
            cond_type = enn.FieldType(space, cond_fields * [regular])
            self.lift_cond = enn.SequentialModule(Linear(self.cond_in_type, cond_type), enn.ReLU(cond_type))
        else:
            cond_fields, self.lift_cond = 0, None
        self.unet = ConditionalUnet1D(
            act_fields, self.obs_feature_fields + cond_fields, down_dims, step_embed_dim, kernel_size, n_groups
        )
        self.project = Linear(self.act_type, self.pose_type)
        step = self.unet.downsampling
        self.padded_horizon = -(-self.horizon // step) * step
        self._graphs: dict[tuple, torch.jit.ScriptModule] = {}  # plan()'s frozen graphs, by input shapes
        self._graph_weights: tuple | None = None  # (storage, version) of every parameter and buffer they were built on
        self._weight_slots: list[tuple[dict, str]] | None = None  # where those tensors live, found once per mode

    def train(self, mode: bool = True) -> EquivariantConditionalUnet1D:
        super().train(mode)  # escnn adds or drops its eval-mode buffers here
        self._weight_slots = None
        return self

    def _weight_signature(self) -> tuple:
        """``(storage, version)`` of every parameter and buffer, read from their modules' dicts: a module walk per
        call would cost about 0.4 ms, a tenth of a sampling step."""
        if self._weight_slots is None:
            self._weight_slots = [(tensors, name) for module in self.modules()
                                  for tensors in (module._parameters, module._buffers) for name in tensors]
        return tuple((t.data_ptr(), t._version) for tensors, name in self._weight_slots
                     if (t := tensors[name]) is not None)

    def _fold(self, x: Tensor) -> Tensor:
        """``(B, ..., F * N)`` regular fields -> ``(B * N, ..., F)``: group element into the batch."""
        *lead, c = x.shape
        x = x.reshape(*lead, c // self.N, self.N).movedim(-1, 1)  # (B, N, ..., F)
        return x.reshape(lead[0] * self.N, *lead[1:], c // self.N)

    def _unfold(self, x: Tensor) -> Tensor:
        """Inverse of :meth:`_fold`."""
        bn, *rest, f = x.shape
        x = x.reshape(bn // self.N, self.N, *rest, f).movedim(1, -1)
        return x.reshape(bn // self.N, *rest, f * self.N)

    def forward(self, sample: Tensor, timestep: Tensor | float | int, cond_poses: Tensor | None,
                obs_features: Tensor) -> Tensor:
        """Predict the noise in ``sample``.

        Args:
            sample: ``(B, T, layout.dim)`` noisy action chunk (``T == horizon``).
            timestep: ``(B,)`` or scalar diffusion step.
            cond_poses: ``(B, n_cond_poses, layout.dim)`` conditioning poses (``None`` or empty iff
                ``n_cond_poses == 0``).
            obs_features: ``(B, obs_feature_fields * N)`` regular fields (field-major, group element minor).

        Returns:
            ``(B, T, layout.dim)``.
        """
        B, T, D = sample.shape
        if T != self.horizon or D != self.layout.dim:
            raise ValueError(f"sample must be (B, {self.horizon}, {self.layout.dim}), got {tuple(sample.shape)}")
        timestep = _step_batch(timestep, B, sample.device)
        act = self.lift_action(enn.GeometricTensor(sample.reshape(B * T, D), self.pose_type)).tensor
        act = self._fold(act.reshape(B, T, -1))  # (B N, T, act_fields)
        if self.padded_horizon > T:  # repeat the last step so the stride-2 levels line up, cropped below
            act = F.pad(act.transpose(1, 2), (0, self.padded_horizon - T), mode="replicate").transpose(1, 2)
        cond = [obs_features]
        if self.lift_cond is not None:
            poses = cond_poses.reshape(B, self.n_cond_poses * D)
            cond.append(self.lift_cond(enn.GeometricTensor(poses, self.cond_in_type)).tensor)
        cond = torch.cat([self._fold(c) for c in cond], dim=-1)  # (B N, obs_fields + cond_fields)
        out = self.unet(act, timestep.repeat_interleave(self.N), cond)[:, :T]
        out = self._unfold(out).reshape(B * T, -1)
        return self.project(enn.GeometricTensor(out, self.act_type)).tensor.reshape(B, T, D)

    def plan(self, sample: Tensor, timestep: Tensor | float | int, cond_poses: Tensor | None,
             obs_features: Tensor) -> Tensor:
        """:meth:`forward` for sampling: in eval mode without gradients, a frozen TorchScript graph of it.

        A chunk calls the denoiser ten or more times on the same shapes, and on a CPU the eager forward's Python
        (about 300 module and tensor calls) costs a third of each call. The graph is traced once per input shape and
        rebuilt when any parameter or buffer changes (storage or version counter: optimizer steps, EMA updates,
        ``load_state_dict``, ``.to()``); its values are :meth:`forward`'s to float rounding. In train mode, with
        gradients enabled or under autocast (a trace would freeze autocast's casts into the graph) this is
        :meth:`forward`. Shapes and symmetry as :meth:`forward`.
        """
        if self.training or torch.is_grad_enabled() or torch.is_autocast_enabled(sample.device.type):
            return self(sample, timestep, cond_poses, obs_features)
        B = sample.shape[0]
        timestep = _step_batch(timestep, B, sample.device)
        if cond_poses is None:
            cond_poses = sample.new_zeros(B, 0, self.layout.dim)
        inputs = (sample, timestep, cond_poses, obs_features)
        weights = self._weight_signature()
        if weights != self._graph_weights:
            self._graphs, self._graph_weights = {}, weights
        key = tuple((t.shape, t.dtype, t.device) for t in inputs)
        if key not in self._graphs:
            with warnings.catch_warnings():  # the shape checks the tracer warns about are what the key fixes
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                self._graphs[key] = torch.jit.freeze(torch.jit.trace(self, inputs, check_trace=False))
        return self._graphs[key](*inputs)
