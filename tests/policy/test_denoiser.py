"""Equivariant conditional 1-D U-Net: C_N equivariance with fixed noise and step, horizons, ablations; the sampling
shortcuts (matrix-product convolutions, frozen graphs) against the training path."""

import math

import pytest
import torch
import torch.nn.functional as F

from lerobot_hep.policy import denoiser as denoiser_module
from lerobot_hep.policy.denoiser import (
    GEMM_MAX_ROWS,
    ConditionalUnet1D,
    Conv1d,
    ConvTranspose1d,
    EquivariantConditionalUnet1D,
    conv1d_as_matmul,
    conv_transpose1d_as_matmul,
)
from lerobot_hep.policy.geometry import POSE10, XYZ_GRIPPER

DIMS = (16, 32, 64)
OBS_FIELDS = 6


def _model(n, layout=POSE10, horizon=18, n_cond=3, mode="eval"):
    torch.manual_seed(0)
    m = EquivariantConditionalUnet1D(n, layout, horizon, n_cond, OBS_FIELDS, down_dims=DIMS, step_embed_dim=32)
    return m.train(mode == "train")


def _inputs(n, layout=POSE10, batch=3, horizon=18, n_cond=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    sample = torch.randn(batch, horizon, layout.dim, generator=g)
    cond = torch.randn(batch, n_cond, layout.dim, generator=g)
    obs = torch.randn(batch, OBS_FIELDS * n, generator=g)
    return sample, torch.tensor([0, 17, 99])[:batch], cond, obs


def _rotate(layout, n, k, sample, cond, obs, roll=None):
    """Group element g_k: poses rotated by 2 pi k / n, each regular field of obs shifted by k (or ``roll``)."""
    angle = 2 * math.pi * k / n
    obs = obs.reshape(obs.shape[0], -1, n).roll(k if roll is None else roll, -1).flatten(1)
    return layout.rotate_z(sample, angle), layout.rotate_z(cond, angle), obs


@pytest.mark.parametrize("layout", [POSE10, XYZ_GRIPPER], ids=lambda layout: layout.name)
@pytest.mark.parametrize("mode", ["eval", "train"])
def test_c4_equivariance(box, layout, mode):
    model = _model(4, layout, mode=mode)
    sample, t, cond, obs = _inputs(4, layout)
    with torch.no_grad():
        out = model(sample, t, cond, obs)
        assert out.shape == sample.shape
        for k in (1, 2, 3):
            s, c, o = _rotate(layout, 4, k, sample, cond, obs)
            assert box.rel_err(model(s, t, c, o), layout.rotate_z(out, 2 * math.pi * k / 4)) < 1e-4


def test_non_equivariant_inputs_fail(box):
    """The check can fail: shifting the obs fields the wrong way, or not rotating the condition, breaks it."""
    model = _model(4)
    sample, t, cond, obs = _inputs(4)
    with torch.no_grad():
        expect = POSE10.rotate_z(model(sample, t, cond, obs), math.pi / 2)
        s, c, o = _rotate(POSE10, 4, 1, sample, cond, obs, roll=-1)
        assert box.rel_err(model(s, t, c, o), expect) > 0.01
        s, c, o = _rotate(POSE10, 4, 1, sample, cond, obs)
        assert box.rel_err(model(s, t, cond, o), expect) > 0.01
        assert box.rel_err(model(s, t, c, o), POSE10.rotate_z(expect, math.pi)) > 0.1  # wrong output direction


@pytest.mark.parametrize("n,k", [(8, 1), (8, 3), (2, 1), (3, 1)])
def test_other_cyclic_groups(box, n, k):
    model = _model(n)
    sample, t, cond, obs = _inputs(n)
    with torch.no_grad():
        out = model(sample, t, cond, obs)
        s, c, o = _rotate(POSE10, n, k, sample, cond, obs)
        assert box.rel_err(model(s, t, c, o), POSE10.rotate_z(out, 2 * math.pi * k / n)) < 1e-4


def test_no_equivariance_ablation_runs_plain(box):
    model = _model(1)
    sample, t, cond, obs = _inputs(1)
    with torch.no_grad():
        out = model(sample, t, cond, obs)
        rotated = model(POSE10.rotate_z(sample, math.pi / 2), t, POSE10.rotate_z(cond, math.pi / 2), obs)
    assert out.shape == sample.shape and obs.shape[1] == OBS_FIELDS
    assert box.rel_err(rotated, POSE10.rotate_z(out, math.pi / 2)) > 0.01


@pytest.mark.parametrize("horizon", [16, 18, 7])
def test_horizons_and_timestep_forms(horizon):
    model = _model(4, horizon=horizon, n_cond=0)
    sample, _, _, obs = _inputs(4, horizon=horizon)
    with torch.no_grad():
        scalar = model(sample, 17, None, obs)
        vector = model(sample, torch.full((3,), 17.0), None, obs)
    assert scalar.shape == (3, horizon, 10)
    assert torch.allclose(scalar, vector)
    assert model.padded_horizon % 4 == 0 and model.padded_horizon >= horizon
    with pytest.raises(ValueError):
        model(sample[:, :-1], 17, None, obs)


def test_batch_elements_are_independent_and_gradients_flow():
    """GroupNorm only (no BatchNorm): each sample (and each folded group copy) is processed on its own."""
    model = _model(4, mode="train")
    sample, t, cond, obs = _inputs(4)
    out = model(sample, t, cond, obs)
    single = model(sample[1:2], t[1:2], cond[1:2], obs[1:2])
    assert torch.allclose(out[1:2], single, atol=1e-5)
    out.square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())


def test_plain_unet_shapes():
    unet = ConditionalUnet1D(8, 5, down_dims=(16, 32), step_embed_dim=16)
    assert unet(torch.randn(2, 12, 8), torch.tensor([1, 2]), torch.randn(2, 5)).shape == (2, 12, 8)


@pytest.mark.parametrize("transposed,cin,cout,k,stride,pad,length", [
    (False, 8, 16, 5, 1, 2, 20), (False, 16, 16, 3, 2, 1, 10), (False, 12, 6, 1, 1, 0, 5), (False, 4, 4, 3, 2, 1, 7),
    (True, 8, 8, 4, 2, 1, 5), (True, 16, 8, 4, 2, 1, 10), (True, 6, 4, 3, 1, 0, 7), (True, 4, 6, 5, 3, 2, 4),
])
@pytest.mark.parametrize("bias", [True, False])
def test_conv_as_matmul_is_the_torch_convolution(box, transposed, cin, cout, k, stride, pad, length, bias):
    ours, torchs = ((conv_transpose1d_as_matmul, F.conv_transpose1d) if transposed else (conv1d_as_matmul, F.conv1d))
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4, cin, length, generator=g)
    w = torch.randn(*((cin, cout) if transposed else (cout, cin)), k, generator=g)
    b = torch.randn(cout, generator=g) if bias else None
    expect = torchs(x, w, b, stride, pad)
    got = ours(x, w, b, stride, pad)
    assert got.shape == expect.shape and box.rel_err(got, expect) < 1e-5
    # the check can fail: taps in the wrong order (or overlapped the other way round), input channels mixed up
    if k > 1:
        assert box.rel_err(ours(x, w.flip(-1), b, stride, pad), expect) > 0.1
    if not transposed:
        assert box.rel_err(ours(x, w.roll(1, 1), b, stride, pad), expect) > 0.1


@pytest.mark.parametrize("transposed", [False, True])
def test_conv_module_agrees_on_both_paths(box, transposed):
    """No grad and few rows: the matrix product; many rows: nn.Conv1d / nn.ConvTranspose1d. Same values."""
    conv, length = (ConvTranspose1d(8, 8, 4, 2, 1), 10) if transposed else (Conv1d(8, 16, 5, padding=2), 20)
    reference = F.conv_transpose1d if transposed else F.conv1d
    for batch in (4, GEMM_MAX_ROWS):  # few rows, then over the limit
        x = torch.randn(batch, 8, length)
        with torch.no_grad():
            fast = conv(x)
        assert box.rel_err(fast, reference(x, conv.weight, conv.bias, conv.stride, conv.padding)) < 1e-5
        assert box.rel_err(fast, conv(x).detach()) < 1e-5


@pytest.mark.parametrize("choice", [0, 1])
def test_conv1d_training_paths_give_autograd_values(box, monkeypatch, choice):
    """With gradients, the timed choice (forced here: 0 oneDNN, 1 the matrix product) gives nn.Conv1d's output and
    gradients of input, weight and bias."""
    monkeypatch.setattr(denoiser_module, "fastest", lambda key, make_candidates: choice)
    conv = Conv1d(8, 16, 5, padding=2)
    x = torch.randn(6, 8, 10, requires_grad=True)
    grad_out = torch.randn(6, 16, 10)
    conv(x).backward(grad_out)
    ours = [x.grad.clone(), conv.weight.grad.clone(), conv.bias.grad.clone()]
    x.grad = conv.weight.grad = conv.bias.grad = None
    F.conv1d(x, conv.weight, conv.bias, padding=2).backward(grad_out)
    for name, a, b in zip(("input", "weight", "bias"), ours, [x.grad, conv.weight.grad, conv.bias.grad], strict=True):
        assert box.rel_err(a, b) < 1e-5, name


def _plan(model, sample, t, cond, obs):
    return model.plan(sample, model.condition(t, cond, obs))


def test_plan_is_forward_on_the_training_path(box):
    """The frozen graph gives the eager, gradient-enabled forward's values, for every step (an input, not a constant)
    and every cached shape."""
    model = _model(4)
    sample, t, cond, obs = _inputs(4)
    for step in (t, torch.tensor([5, 50, 90])):
        with torch.no_grad():
            planned = _plan(model, sample, step, cond, obs)
        assert box.rel_err(planned, model(sample, step, cond, obs).detach()) < 1e-5
    assert len(model._graphs) == 1
    with torch.no_grad():
        single = _plan(model, sample[:1], 17, cond[:1], obs[:1])
    assert len(model._graphs) == 2
    assert box.rel_err(single, model(sample[:1], 17, cond[:1], obs[:1]).detach()) < 1e-5


@pytest.mark.parametrize("n_cond", [3, 0])
def test_sampling_conditions_are_each_steps_condition(box, n_cond):
    """One batched pass over a sampler's steps gives each step's conditioning, in the sampler's order."""
    model = _model(4, n_cond=n_cond)
    sample, _, cond, obs = _inputs(4, n_cond=n_cond)
    cond = cond if n_cond else None
    steps = torch.tensor([90, 50, 5])
    with torch.no_grad():
        films = model.sampling_conditions(steps, cond, obs)
        assert films.shape[:2] == (3, 3 * 4)
        for step, film in zip(steps, films, strict=True):
            assert box.rel_err(film, model.condition(step, cond, obs)) < 1e-5
        assert box.rel_err(films[0], films[1]) > 1e-3  # the step reaches the conditioning


def test_plan_follows_weight_changes(box):
    """Optimizer-style in-place updates, EMA-style foreach updates and load_state_dict all reach the graph: it is
    rebuilt, never stale."""
    model = _model(4)
    sample, t, cond, obs = _inputs(4)
    with torch.no_grad():
        before = _plan(model, sample, t, cond, obs)
        next(model.unet.parameters()).add_(0.5)
        after = _plan(model, sample, t, cond, obs)
        assert box.rel_err(after, before) > 1e-3
        assert box.rel_err(after, model(sample, t, cond, obs)) < 1e-5
        torch._foreach_lerp_(list(model.parameters()), [torch.zeros_like(p) for p in model.parameters()], 0.1)
        assert box.rel_err(_plan(model, sample, t, cond, obs), model(sample, t, cond, obs)) < 1e-5
        other = _model(4, mode="train")
        torch._foreach_mul_(list(other.parameters()), 1.5)
        other.eval()  # escnn expands its eval-mode filters, which the eval-mode state dict carries
        model.load_state_dict(other.state_dict())
        assert box.rel_err(_plan(model, sample, t, cond, obs), other(sample, t, cond, obs)) < 1e-5


def test_plan_without_condition_poses_and_in_train_mode(box):
    model = _model(4, n_cond=0)
    sample, t, _, obs = _inputs(4)
    with torch.no_grad():
        assert box.rel_err(_plan(model, sample, t, None, obs), model(sample, t, None, obs)) < 1e-5
        model.train()
        _plan(model, sample, t, None, obs)
    assert len(model._graphs) == 1  # train mode runs the eager forward (no new graph)
