"""escnn's ``R3Conv`` with faster CPU paths: the same values, computed by whichever kernels are faster here.

On CPU, oneDNN's backward pass of ``conv3d`` on the policy's grids (16^3, a few dozen channels, batch 16) costs 4-5
times its forward pass on some CPUs and about 1.5 times on others. For a stride-1, undilated, ungrouped convolution
both gradients are themselves convolutions that oneDNN's forward kernels run near peak:

* ``grad_input  = conv_transpose3d(grad_output, weight)`` (the adjoint of the convolution);
* ``grad_weight = conv3d(input^T, grad_output^T)^T``, ``^T`` swapping the batch and channel axes: the weight gradient
  correlates each input channel with each output channel over the batch and the grid, which is a convolution whose
  "batch" is the input channels and whose "kernel" is the output gradient.

Which backward is faster depends on the CPU: the CPU preset's training step ran about 1.3 times as fast with these
forward-kernel gradients on one 2-core machine and about 1.3 times as slow on another (``benchmarks/bench_policy.py
--baseline``). A third path converts the input and the filter to channels-last (NDHWC) copies, for which oneDNN has
other forward and backward kernels: on the 16^3 grid's 16-channel convolutions they took less than half the time of
the default layout's. So :func:`conv3d` times the three once per convolution shape, the first time it meets that
shape with gradients, and keeps the fastest (:func:`training_kernel`; the CPU preset's model has 9 such shapes, and
its first training step takes about 2 s longer).

Without gradients (inference), one more CPU detail: PyTorch's dispatch sends a 3-D convolution of a single sample
to its native im2col kernel instead of oneDNN unless ``C * D * H`` exceeds 20,480, and on the policy's grids that
kernel is 2-3 times slower than oneDNN's. Planning one observation at a time (a robot; ``bench_policy.py``'s chunk
latency) is that case, so :func:`conv3d` calls oneDNN directly without gradients: the CPU preset's high level then
runs about 2.5 times as fast at batch 1 (``bench_policy.py --baseline``, ``keypose_ms``).

With gradients, one more: oneDNN hands back the input's gradient in channels-last layout whichever kernel ran, while
the ReLU and batch-norm outputs it meets on its way back are contiguous, and PyTorch's elementwise backward kernels
are several times slower on operands of mixed layouts (``threshold_backward`` on a 16^3 grid: 6.7 ms against 0.5 ms).
So :func:`conv3d` makes that gradient contiguous once (:func:`contiguous_grad`).

Values agree with PyTorch's to float rounding (tests compare them), so equivariance and checkpoints are untouched;
CUDA and other convolution settings (padding modes, strides, dilation, groups) use escnn's own path.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from escnn import nn as enn
from torch import Tensor

from .kernel_timing import fastest, needs_grad, random_like, signature
from .mixed_precision import Float32Expansion


class _Conv3dForwardGradients(torch.autograd.Function):
    """``F.conv3d(x, weight, bias, padding=padding)`` (stride 1, no dilation, one group), gradients as convolutions."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int, int]) -> Tensor:
        ctx.save_for_backward(x, weight)
        ctx.padding, ctx.has_bias = padding, bias is not None
        return F.conv3d(x, weight, bias, padding=padding)

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b, _ = ctx.needs_input_grad
        grad_x = grad_w = grad_b = None
        if need_x:
            grad_x = F.conv_transpose3d(grad_out, weight, padding=ctx.padding)
        if need_w:
            grad_w = F.conv3d(x.transpose(0, 1), grad_out.transpose(0, 1), padding=ctx.padding).transpose(0, 1)
        if need_b and ctx.has_bias:
            grad_b = grad_out.sum((0, 2, 3, 4))
        return grad_x, grad_w, grad_b, None


def conv3d_forward_gradients(x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int, int]) -> Tensor:
    """``F.conv3d(x, weight, bias, padding=padding)`` (stride 1) whose backward pass runs as two forward
    convolutions (module doc)."""
    return _Conv3dForwardGradients.apply(x, weight, bias, padding)


def conv3d_channels_last(x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int, int]) -> Tensor:
    """``F.conv3d(x, weight, bias, padding=padding)`` computed on channels-last copies of ``x`` and ``weight`` (oneDNN's
    NDHWC kernels, forward and backward), the output returned contiguous (escnn's layers view it as NCDHW)."""
    cl = torch.channels_last_3d
    return F.conv3d(x.to(memory_format=cl), weight.to(memory_format=cl), bias, padding=padding).contiguous()


class _ContiguousGrad(torch.autograd.Function):
    """Identity forward; backward returns the incoming gradient in contiguous layout."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        return grad.contiguous()


def contiguous_grad(x: Tensor) -> Tensor:
    """``x`` itself (a view) whose gradient reaches the layers before it contiguous, whatever layout the layer after
    it returns (module doc)."""
    return _ContiguousGrad.apply(x)


# The training paths of a CPU convolution, in the order training_kernel() numbers them.
TRAINING_KERNELS = {
    "onednn": lambda x, w, b, pad: F.conv3d(x, w, b, padding=pad),
    "forward_gradients": conv3d_forward_gradients,
    "channels_last": conv3d_channels_last,
}


def training_kernel(x: Tensor, weight: Tensor, bias: Tensor | None, padding: tuple[int, int, int]) -> str:
    """The fastest of :data:`TRAINING_KERNELS` (forward and backward) for these shapes on this machine
    (:func:`~.kernel_timing.fastest`: timed once per shape, then cached for the process)."""

    def candidates():
        a, w, b = (random_like(t) for t in (x, weight, bias))
        return [lambda kernel=kernel: kernel(a, w, b, padding) for kernel in TRAINING_KERNELS.values()]

    return list(TRAINING_KERNELS)[fastest(("conv3d", *signature(x, weight, bias), padding), candidates)]


def conv3d(x: Tensor, weight: Tensor, bias: Tensor | None = None, padding: int | tuple[int, int, int] = 0) -> Tensor:
    """``F.conv3d`` with stride 1: ``(B, C_in, D, H, W)`` x ``(C_out, C_in, k, k, k)`` -> ``(B, C_out, D', H', W')``.

    On CPU with gradients enabled this runs whichever of oneDNN's default kernels, the forward-convolution gradients
    and channels-last kernels is fastest for the shapes on this machine (:func:`training_kernel`), the input's
    gradient returned contiguous (:func:`contiguous_grad`); without gradients,
    float32 inputs go to oneDNN whatever their batch size (module doc). Otherwise, and under autocast (which casts
    ``F.conv3d``'s inputs itself), this is ``F.conv3d``.
    """
    pad = (padding,) * 3 if isinstance(padding, int) else tuple(padding)
    if x.device.type == "cpu" and not torch.is_autocast_enabled("cpu"):
        if needs_grad(x, weight):
            kernel = TRAINING_KERNELS[training_kernel(x, weight, bias, pad)]
            return kernel(contiguous_grad(x) if x.requires_grad else x, weight, bias, pad)
        if x.dtype == torch.float32 and torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled:
            return torch.mkldnn_convolution(x, weight, bias, pad, (1, 1, 1), (1, 1, 1), 1)
    return F.conv3d(x, weight, bias, padding=pad)


class R3Conv(Float32Expansion, enn.R3Conv):
    """``escnn.nn.R3Conv`` whose convolution is :func:`conv3d` (same filters, same values), and whose filter
    expansion also works under bfloat16 autocast (:mod:`.mixed_precision`).

    Only the plain case is rerouted: zero padding, stride 1, no dilation, one group. As in escnn, eval mode convolves
    with the expanded filter and bias cached by ``eval()`` (``filter``, ``expanded_bias``).
    """

    def forward(self, input: enn.GeometricTensor) -> enn.GeometricTensor:
        plain = self.padding_mode == "zeros" and self.groups == 1 and _all_ones(self.stride, self.dilation)
        if not plain:
            return super().forward(input)
        if input.type != self.in_type:
            raise ValueError("input GeometricTensor has the wrong field type for this convolution")
        filter_, bias = self.expand_parameters() if self.training else (self.filter, self.expanded_bias)
        return enn.GeometricTensor(conv3d(input.tensor, filter_, bias, self.padding), self.out_type)


def _all_ones(*values: int | tuple[int, ...]) -> bool:
    return all(v == 1 for value in values for v in (value if isinstance(value, tuple) else (value,)))
