"""The CPU convolution paths give autograd's values: outputs, input, weight and bias gradients, whichever backward
this machine's timing picks."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from escnn import gspaces
from escnn import nn as enn

from lerobot_hep.policy import conv3d as conv3d_module
from lerobot_hep.policy import kernel_timing
from lerobot_hep.policy.conv3d import TRAINING_KERNELS, R3Conv, conv3d, training_kernel


def _grads(fn, x, weight, bias, grad_out):
    x, weight, bias = (t.detach().clone().requires_grad_() for t in (x, weight, bias))
    out = fn(x, weight, bias)
    out.backward(grad_out)
    return out.detach(), x.grad, weight.grad, bias.grad


@pytest.mark.parametrize(("kernel", "padding", "grid"), [(3, 1, 6), (1, 0, 4), (4, 0, 4), (3, 0, 5)])
def test_conv3d_matches_autograd(kernel, padding, grid):
    g = torch.Generator().manual_seed(kernel * 10 + padding)
    x = torch.randn(3, 5, grid, grid, grid, generator=g)
    weight = torch.randn(7, 5, kernel, kernel, kernel, generator=g)
    bias = torch.randn(7, generator=g)
    out_side = grid + 2 * padding - kernel + 1
    grad_out = torch.randn(3, 7, out_side, out_side, out_side, generator=g)
    ref = _grads(lambda a, w, b: F.conv3d(a, w, b, padding=padding), x, weight, bias, grad_out)
    pad = (padding,) * 3
    paths = [lambda a, w, b, kernel=kernel: kernel(a, w, b, pad) for kernel in TRAINING_KERNELS.values()]
    for fn in (*paths, lambda a, w, b: conv3d(a, w, b, padding)):
        ours = _grads(fn, x, weight, bias, grad_out)
        for name, a, b in zip(("output", "grad_input", "grad_weight", "grad_bias"), ours, ref, strict=True):
            assert a.shape == b.shape, name
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-4 * b.abs().max().item()), name


@pytest.mark.parametrize("kernel", list(TRAINING_KERNELS))
def test_the_input_gradient_comes_back_contiguous_whichever_kernel_runs(monkeypatch, kernel):
    """oneDNN returns channels-last input gradients; conv3d hands the layers before it a contiguous one, with the
    same values."""
    monkeypatch.setattr(kernel_timing, "_CHOICES", {})
    monkeypatch.setattr(conv3d_module, "training_kernel", lambda *_: kernel)  # this kernel, without timing
    g = torch.Generator().manual_seed(3)
    leaf = torch.randn(2, 4, 6, 6, 6, generator=g, requires_grad=True)
    weight = torch.randn(3, 4, 3, 3, 3, generator=g, requires_grad=True)
    bias = torch.randn(3, generator=g, requires_grad=True)
    grad_out = torch.randn(2, 3, 6, 6, 6, generator=g)
    seen = {}
    x = leaf * 1.0  # a layer's output, not a leaf: autograd passes its gradient on in whatever layout it gets
    x.register_hook(lambda grad: seen.setdefault("grad", grad))
    conv3d(x, weight, bias, 1).backward(grad_out)
    assert not kernel_timing._CHOICES  # the chosen kernel ran, nothing was timed
    assert seen["grad"].is_contiguous()
    expect = F.conv_transpose3d(grad_out, weight.detach(), padding=1)
    assert torch.allclose(seen["grad"], expect, rtol=1e-4, atol=1e-4 * expect.abs().max().item())

def test_the_backward_choice_is_timed_once_per_shape(monkeypatch):
    monkeypatch.setattr(kernel_timing, "_CHOICES", {})
    x = torch.randn(2, 4, 6, 6, 6, requires_grad=True)
    weight, bias = torch.randn(3, 4, 3, 3, 3, requires_grad=True), torch.randn(3, requires_grad=True)
    assert training_kernel(x, weight, bias, (1, 1, 1)) in TRAINING_KERNELS and len(kernel_timing._CHOICES) == 1
    conv3d(x, weight, bias, 1).sum().backward()  # same shapes: no second timing
    conv3d(x[:1], weight, bias, 1).sum().backward()  # a new batch size is a new shape
    assert len(kernel_timing._CHOICES) == 2
    assert set(kernel_timing._CHOICES.values()) <= set(range(len(TRAINING_KERNELS)))


@pytest.mark.parametrize("layer", ["conv3d", "conv1d"])
def test_a_frozen_layer_runs_with_gradients_enabled(monkeypatch, layer):
    """Gradients on, but nothing requires one (a loaded policy with frozen weights, called outside no_grad): the
    no-grad path, with nothing to time (the timing runs backward passes); the output is the plain convolution's."""
    from lerobot_hep.policy.denoiser import Conv1d

    monkeypatch.setattr(kernel_timing, "_CHOICES", {})
    if layer == "conv3d":
        x, weight, bias = torch.randn(2, 4, 6, 6, 6), torch.randn(3, 4, 3, 3, 3), torch.randn(3)
        out, expect = conv3d(x, weight, bias, 1), F.conv3d(x, weight, bias, padding=1)
    else:
        conv = Conv1d(8, 16, 5, padding=2).requires_grad_(False)
        x = torch.randn(4, 8, 10)
        out, expect = conv(x), F.conv1d(x, conv.weight, conv.bias, padding=2)
    assert torch.is_grad_enabled() and not out.requires_grad and not kernel_timing._CHOICES
    assert torch.allclose(out, expect, atol=1e-5)


def test_timing_a_shape_leaves_the_random_stream_alone(monkeypatch):
    """The candidates' random inputs come from a fork of the generator: a seeded run's draws do not depend on
    whether its first step timed a shape."""
    x = torch.randn(2, 4, 6, 6, 6, requires_grad=True)
    weight, bias = torch.randn(3, 4, 3, 3, 3, requires_grad=True), torch.randn(3, requires_grad=True)
    monkeypatch.setattr(kernel_timing, "_CHOICES", {})
    torch.manual_seed(5)
    training_kernel(x, weight, bias, (1, 1, 1))
    assert len(kernel_timing._CHOICES) == 1  # it did time
    after_timing = torch.rand(4)
    torch.manual_seed(5)
    assert torch.equal(after_timing, torch.rand(4))


@pytest.mark.parametrize("batch", [1, 2])
def test_conv3d_without_grad_matches_plain_conv(batch):
    """Inference (oneDNN at any batch size, where PyTorch would take its native kernel for one sample)."""
    g = torch.Generator().manual_seed(batch)
    x, weight, bias = torch.randn(batch, 16, 8, 8, 8, generator=g), torch.randn(8, 16, 3, 3, 3, generator=g), \
        torch.randn(8, generator=g)
    with torch.no_grad():
        ours, ref = conv3d(x, weight, bias, 1), F.conv3d(x, weight, bias, padding=1)
    assert ours.shape == ref.shape == (batch, 8, 8, 8, 8)
    assert torch.allclose(ours, ref, rtol=1e-5, atol=1e-5 * ref.abs().max().item())


def test_r3conv_trains_like_escnn():
    """Same weights, same input: our R3Conv and escnn's give the same output and parameter gradients."""
    gspace = gspaces.rot2dOnR3(4)
    in_type = enn.FieldType(gspace, 2 * [gspace.regular_repr])
    out_type = enn.FieldType(gspace, 3 * [gspace.regular_repr])
    torch.manual_seed(0)
    ours = R3Conv(in_type, out_type, 3, padding=1)
    theirs = enn.R3Conv(in_type, out_type, 3, padding=1)
    theirs.load_state_dict(ours.state_dict())
    x = torch.randn(2, in_type.size, 6, 6, 6)
    grad_out = torch.randn(2, out_type.size, 6, 6, 6)
    results = []
    for conv in (ours, theirs):
        inp = x.clone().requires_grad_()
        out = conv(enn.GeometricTensor(inp, in_type)).tensor
        out.backward(grad_out)
        results.append((out.detach(), inp.grad, *(p.grad for p in conv.parameters())))
    for a, b in zip(*results, strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-5 * b.abs().max().item())
    ours.eval(), theirs.eval()
    with torch.no_grad():
        assert torch.allclose(ours(enn.GeometricTensor(x, in_type)).tensor,
                              theirs(enn.GeometricTensor(x, in_type)).tensor, atol=1e-5)
