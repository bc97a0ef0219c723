"""bfloat16 autocast for escnn layers: LeRobot's ``--policy.use_amp=true`` on HEP.

``lerobot-train`` and ``lerobot-eval`` run a policy under ``torch.autocast`` when ``use_amp`` is set (bfloat16 on a
CPU). escnn builds each equivariant layer's filter from its basis coefficients on every training forward
(``expand_parameters``) and writes the expanded blocks into a float32 buffer; under autocast the einsum that
computes a block returns bfloat16 and that write fails. The layers here expand their filters in float32 with
autocast off; the convolution or linear map itself then runs under autocast like any PyTorch layer's (bfloat16
inputs and filters, float32 parameters and gradients).

Filters and activations are rounded to bfloat16's 8 significant bits, so a rotated input gives the rotated output
to bfloat16 precision rather than float32's. On CPUs with AMX (Xeon 4th generation on) oneDNN
runs bfloat16 3-D convolutions of training batches several times faster than float32, and with AVX512-BF16 (AMD Zen
4 on) faster too; without either it emulates bfloat16 and is slower, which is why ``HEPConfig`` turns the CPU
presets' ``use_amp`` off there. ``benchmarks/bench_policy.py --amp`` measures both on the machine at hand.

Planning on a CPU stays float32 even under autocast (:func:`float32_on_cpu`): at batch 1 the float32 paths (oneDNN
called directly, the frozen denoiser graph) are faster than bfloat16's, and planning keeps its tested equality with
the training path and its equivariance to 1e-5.
"""

from __future__ import annotations

import functools

import torch
from escnn import nn as enn


class Float32Expansion:
    """Mixin for escnn modules with ``expand_parameters``: the expansion runs in float32 with autocast off."""

    def expand_parameters(self):
        with torch.autocast(self.weights.device.type, enabled=False):
            return super().expand_parameters()


class Linear(Float32Expansion, enn.Linear):
    """``escnn.nn.Linear`` that works under bfloat16 autocast (module doc); the same values without it."""


def float32_on_cpu(method):
    """Decorator: run ``method`` with CPU autocast off (module doc); CUDA autocast is left as it is."""

    @functools.wraps(method)
    def float32_method(*args, **kwargs):
        with torch.autocast("cpu", enabled=False):
            return method(*args, **kwargs)

    return float32_method
