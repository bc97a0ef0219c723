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
keep the values (docs/design.md, "CPU speed: workarounds in escnn and PyTorch paths"): small 1-D convolutions and
upsamplings run as one matrix product (:class:`Conv1d`, :class:`ConvTranspose1d`), and
:meth:`EquivariantConditionalUnet1D.plan` runs the denoiser as a frozen TorchScript graph, built per input shape and
rebuilt when a weight changes, on conditioning computed once for all steps.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from escnn import gspaces
from escnn import nn as enn
from escnn.group import Group
from torch import Tensor, nn

from .geometry import PoseLayout
from .kernel_timing import fastest, needs_grad, random_like, signature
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
    """``(batch,)`` diffusion steps from a scalar or a ``(batch,)`` tensor."""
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
        if not needs_grad(input, weight):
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


def conv_transpose1d_as_matmul(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int = 1,
                               padding: int = 0) -> Tensor:
    """``F.conv_transpose1d(x, weight, bias, stride, padding)`` as one matrix product and one overlap-add:
    ``(B, C_in, T)`` x ``(C_in, C_out, k)`` -> ``(B, C_out, (T - 1) stride - 2 padding + k)``. Each input step's
    ``C_out x k`` contributions come from ``(B T, C_in) @ (C_in, C_out k)``; ``F.fold`` adds the overlapping taps."""
    batch, channels, length = x.shape
    out_channels, k = weight.shape[1:]
    cols = x.transpose(1, 2).reshape(batch * length, channels) @ weight.reshape(channels, out_channels * k)
    cols = cols.reshape(batch, length, out_channels * k).transpose(1, 2)  # (B, C_out k, T), what fold reads
    out_length = (length - 1) * stride - 2 * padding + k
    out = F.fold(cols, (1, out_length), (1, k), padding=(0, padding), stride=(1, stride)).squeeze(2)
    return out if bias is None else out + bias[:, None]


class ConvTranspose1d(nn.ConvTranspose1d):
    """``nn.ConvTranspose1d`` (same parameters) that runs no-grad CPU calls with at most :data:`GEMM_MAX_ROWS` input
    positions through :func:`conv_transpose1d_as_matmul`: for the U-Net's two upsamplings that made a frozen denoiser
    call at batch 1 about 7 % faster than oneDNN's transposed convolutions. With gradients, or with other options than
    zero padding, no output padding, no dilation and one group, this is ``nn.ConvTranspose1d``."""

    def forward(self, input: Tensor, output_size: list[int] | None = None) -> Tensor:
        if (needs_grad(input, self.weight) or input.device.type != "cpu" or input.dim() != 3 or output_size is not None
                or self.padding_mode != "zeros" or self.output_padding != (0,) or self.dilation != (1,)
                or self.groups != 1 or input.shape[0] * input.shape[-1] > GEMM_MAX_ROWS):
            return super().forward(input, output_size)
        return conv_transpose1d_as_matmul(input, self.weight, self.bias, self.stride[0], self.padding[0])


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
    """Two :class:`Conv1dBlock` with FiLM (per-channel scale and bias, ``cond_encoder(cond)``) after the first;
    residual."""

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel_size: int = 5, n_groups: int = 8) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            [Conv1dBlock(in_ch, out_ch, kernel_size, n_groups), Conv1dBlock(out_ch, out_ch, kernel_size, n_groups)]
        )
        self.out_ch = out_ch
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_ch))
        self.residual = Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        """``x (B, in_ch, T)``, ``film (B, 2 out_ch)`` (``cond_encoder`` of the conditioning) -> ``(B, out_ch, T)``."""
        out = self.blocks[0](x)
        scale, bias = film.unsqueeze(-1).chunk(2, dim=1)
        out = self.blocks[1](scale * out + bias)
        return out + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """FiLM-conditioned 1-D U-Net (Diffusion Policy design): ``(B, T, input_dim)`` -> ``(B, T, input_dim)``.

    ``T`` must be divisible by ``2 ** (len(down_dims) - 1)`` (the callers pad). Conditioning vector per sample:
    ``[step embedding, global_cond]``, which :meth:`condition` turns into every residual block's FiLM scale and bias
    before :meth:`denoise` reads the sample (a sampler computes them for all its steps at once).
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
                nn.ModuleList([block(2 * d_out, d_in), block(d_in, d_in), ConvTranspose1d(d_in, d_in, 4, 2, 1)])
            )
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   Conv1d(down_dims[0], input_dim, 1))
        self.downsampling = 2 ** (len(down_dims) - 1)
        self.film_widths = [2 * res.out_ch for res in self.residual_blocks()]  # condition()'s columns, per block

    def residual_blocks(self) -> list[ConditionalResidualBlock1D]:
        """The residual blocks in the order :meth:`denoise` runs them (the order of :meth:`condition`'s columns)."""
        return [*(res for level in self.down for res in level[:2]), *self.mid, *(res for level in self.up
                                                                               for res in level[:2])]

    def condition(self, timestep: Tensor, global_cond: Tensor) -> Tensor:
        """``timestep (B,)``, ``global_cond (B, global_cond_dim)`` -> ``(B, sum of 2 out_ch)``: the FiLM scales and
        biases of :meth:`residual_blocks`, concatenated."""
        cond = torch.cat([self.step_encoder(timestep), global_cond], dim=-1)
        return torch.cat([res.cond_encoder(cond) for res in self.residual_blocks()], dim=-1)

    def denoise(self, sample: Tensor, film: Tensor) -> Tensor:
        """``sample (B, T, input_dim)``, ``film (B, ...)`` from :meth:`condition` -> ``(B, T, input_dim)``."""
        films = iter(film.split(self.film_widths, dim=-1))
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, next(films)), next(films))
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, next(films))
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(res2(res1(x, next(films)), next(films)))
        return self.final(x).transpose(1, 2)

    def forward(self, sample: Tensor, timestep: Tensor, global_cond: Tensor) -> Tensor:
        """``sample (B, T, input_dim)``, ``timestep (B,)``, ``global_cond (B, global_cond_dim)``."""
        return self.denoise(sample, self.condition(timestep, global_cond))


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
        self._graphs: dict[tuple, Callable] = {}  # plan()'s frozen graphs, by input shapes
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
        """Predict the noise in ``sample``: :meth:`denoise` of :meth:`condition`.

        Args:
            sample: ``(B, T, layout.dim)`` noisy action chunk (``T == horizon``).
            timestep: ``(B,)`` or scalar diffusion step.
            cond_poses: ``(B, n_cond_poses, layout.dim)`` conditioning poses (``None`` or empty iff
                ``n_cond_poses == 0``).
            obs_features: ``(B, obs_feature_fields * N)`` regular fields (field-major, group element minor).

        Returns:
            ``(B, T, layout.dim)``.
        """
        return self.denoise(sample, self.condition(timestep, cond_poses, obs_features))

    def condition(self, timestep: Tensor | float | int, cond_poses: Tensor | None, obs_features: Tensor) -> Tensor:
        """What the denoiser reads besides the sample: ``(B N, film_dim)``, every residual block's FiLM scale and
        bias for each group element's copy (:meth:`ConditionalUnet1D.condition`). Arguments as :meth:`forward`.
        Under the rotation of :class:`EquivariantConditionalUnet1D` each sample's ``N`` rows are cyclically permuted."""
        B = obs_features.shape[0]
        timestep = _step_batch(timestep, B, obs_features.device)
        cond = [obs_features]
        if self.lift_cond is not None:
            poses = cond_poses.reshape(B, self.n_cond_poses * self.layout.dim)
            cond.append(self.lift_cond(enn.GeometricTensor(poses, self.cond_in_type)).tensor)
        cond = torch.cat([self._fold(c) for c in cond], dim=-1)  # (B N, obs_fields + cond_fields)
        return self.unet.condition(timestep.repeat_interleave(self.N), cond)

    def sampling_conditions(self, timesteps: Tensor, cond_poses: Tensor | None, obs_features: Tensor) -> Tensor:
        """:meth:`condition` for each of a sampler's ``(S,)`` steps, in one batched pass: ``(S, B N, film_dim)``."""
        S, B = len(timesteps), obs_features.shape[0]
        repeat = lambda x: x.repeat(S, *(1,) * (x.dim() - 1))  # noqa: E731  (s, b) rows, step-major
        film = self.condition(timesteps.to(obs_features.device).repeat_interleave(B),
                              None if cond_poses is None else repeat(cond_poses), repeat(obs_features))
        return film.reshape(S, B * self.N, -1)

    def denoise(self, sample: Tensor, film: Tensor) -> Tensor:
        """``sample (B, T, layout.dim)`` and ``film (B N, film_dim)`` from :meth:`condition` -> the predicted noise
        ``(B, T, layout.dim)``."""
        B, T, D = sample.shape
        if T != self.horizon or D != self.layout.dim:
            raise ValueError(f"sample must be (B, {self.horizon}, {self.layout.dim}), got {tuple(sample.shape)}")
        act = self.lift_action(enn.GeometricTensor(sample.reshape(B * T, D), self.pose_type)).tensor
        act = self._fold(act.reshape(B, T, -1))  # (B N, T, act_fields)
        if self.padded_horizon > T:  # repeat the last step so the stride-2 levels line up, cropped below
            act = F.pad(act.transpose(1, 2), (0, self.padded_horizon - T), mode="replicate").transpose(1, 2)
        out = self.unet.denoise(act, film)[:, :T]
        out = self._unfold(out).reshape(B * T, -1)
        return self.project(enn.GeometricTensor(out, self.act_type)).tensor.reshape(B, T, D)

    def plan(self, sample: Tensor, film: Tensor) -> Tensor:
        """:meth:`denoise` for sampling: in eval mode without gradients, a frozen TorchScript graph of it.

        A chunk calls the denoiser ten or more times on the same shapes, and on a CPU the eager forward's Python
        (about 300 module and tensor calls) costs a third of each call; the conditioning, the same at every step but
        for the step's embedding, comes in precomputed (:meth:`sampling_conditions`). The graph is traced once per
        input shape and rebuilt when any parameter or buffer changes (storage or version counter: optimizer steps,
        EMA updates, ``load_state_dict``, ``.to()``); its values are :meth:`denoise`'s to float rounding. In train
        mode, with gradients enabled or under autocast (a trace would freeze autocast's casts into the graph) this
        is :meth:`denoise`. Shapes and symmetry as :meth:`denoise`.
        """
        if self.training or torch.is_grad_enabled() or torch.is_autocast_enabled(sample.device.type):
            return self.denoise(sample, film)
        inputs = (sample, film)
        weights = self._weight_signature()
        if weights != self._graph_weights:
            self._graphs, self._graph_weights = {}, weights
        key = tuple((t.shape, t.dtype, t.device) for t in inputs)
        if key not in self._graphs:
            with warnings.catch_warnings():  # the shape checks the tracer warns about are what the key fixes
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                graph = torch.jit.trace_module(self, {"denoise": inputs}, check_trace=False)
                self._graphs[key] = torch.jit.freeze(graph, preserved_attrs=["denoise"]).denoise
        return self._graphs[key](*inputs)
