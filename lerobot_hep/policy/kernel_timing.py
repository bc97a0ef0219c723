"""The faster of equivalent kernels, timed once per shape on the machine at hand.

Which CPU kernel wins for a training-size convolution differs between CPUs of one family and between float32 and
bfloat16 autocast (oneDNN's backward kernels, its bfloat16 paths for short sequences): a choice fixed in the code
would be slower somewhere. :func:`fastest` times the candidates the first time it meets a shape and keeps the
winner for the process, so every later call of that shape costs a dictionary lookup. The candidates compute the
same values (to float rounding; their tests compare them), so the choice never changes what a model learns beyond
rounding.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

_CHOICES: dict[tuple, int] = {}  # (key..., cpu autocast on) -> index of the fastest candidate


def needs_grad(input: Tensor, weight: Tensor) -> bool:
    """Whether autograd records a call on ``input`` and ``weight``: gradients are on and one of them requires one.

    Only such calls have a backward pass worth timing; a frozen model (the EMA that plans) called with gradients
    enabled takes the no-grad kernels.
    """
    return torch.is_grad_enabled() and (input.requires_grad or weight.requires_grad)


def fastest(key: tuple, make_candidates: Callable[[], Sequence[Callable[[], Tensor]]]) -> int:
    """Index of the fastest of ``make_candidates()`` for ``key`` (shapes, dtypes and flags of one call).

    Each candidate computes an output from inputs it holds (random tensors of the call's shapes:
    :func:`random_like`); a candidate's time is the best of 3 forward and backward passes
    (``out.float().sum().backward()``). Timed the first time ``key`` is seen under the current CPU autocast state,
    then cached for the process; ``make_candidates`` is only called then. The timing inputs are drawn on a fork of
    the CPU generator, so a seeded run draws the same random numbers whether or not a shape was timed.
    """
    key = (*key, torch.is_autocast_enabled("cpu"))
    if key not in _CHOICES:

        def best_of_3(candidate: Callable[[], Tensor]) -> float:
            times = []
            for _ in range(3):
                start = time.perf_counter()
                candidate().float().sum().backward()
                times.append(time.perf_counter() - start)
            return min(times)

        with torch.enable_grad(), torch.random.fork_rng(devices=[]):
            times = [best_of_3(candidate) for candidate in make_candidates()]
        _CHOICES[key] = times.index(min(times))
    return _CHOICES[key]


def random_like(t: Tensor | None) -> Tensor | None:
    """A random tensor with ``t``'s shape, dtype, device and ``requires_grad`` (None for None): timing inputs."""
    if t is None:
        return None
    return torch.randn(t.shape, dtype=t.dtype, device=t.device).requires_grad_(t.requires_grad)


def signature(*tensors: Tensor | None) -> tuple:
    """Shapes, dtypes and ``requires_grad`` flags of ``tensors``: the part of a :func:`fastest` key they make."""
    return tuple(None if t is None else (tuple(t.shape), t.dtype, t.requires_grad) for t in tensors)
