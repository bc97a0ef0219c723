"""What a paper-scale HEP run (64^3 grid, C8, batch 16, 100k steps) needs: FLOPs, memory, and expected time.

Measured on this model, on any device (a CPU is enough):
  * parameters, and the bytes of weights + gradients + AdamW moments;
  * training FLOPs per sample: one forward + backward of ``HEPModel.compute_loss`` under
    ``torch.utils.flop_counter.FlopCounterMode`` (convolutions and matmuls; escnn's R3Conv runs ``conv3d`` on its
    expanded filter, so it is counted);
  * activation bytes per sample: every tensor autograd saves for the backward pass, de-duplicated by storage
    (``torch.autograd.graph.saved_tensors_hooks``), which is what a GPU must hold at the peak of a step.
Projected: memory at ``--batch`` = states + batch x activations (+ 20 % allocator slack), and time for ``--steps``
at ``--tflops`` sustained fp32 throughput (an assumption, printed with the result; ``--measure`` on a GPU times real
steps instead). ``--json`` writes the figures.

    .venv/bin/python benchmarks/paper_scale.py                       # estimate from the CPU
    .venv/bin/python benchmarks/paper_scale.py --device cuda --measure   # on a GPU: also time and peak memory
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from bench_policy import hep_config, random_cloud  # benchmarks/, the script's directory
from lerobot_hep.policy.modeling_hep import HEPModel


def training_inputs(config, batch: int, device: str):
    cloud = random_cloud(batch, config.num_points, config, device)
    states = torch.randn(batch, config.n_state_history, 10, device=device) * 0.05
    states[..., :3] += torch.tensor([0.5, 0.0, 0.2], device=device)
    actions = states[:, -1:].repeat(1, config.horizon, 1)
    return cloud, states, actions, states[:, -1, :3].clone()


def saved_activation_bytes(model: HEPModel, inputs) -> int:
    """Bytes of the distinct storages autograd keeps for backward during one ``compute_loss``."""
    storages: dict[int, int] = {}

    def pack(t: torch.Tensor):
        storage = t.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
        return t

    params = {p.untyped_storage().data_ptr() for p in model.parameters()}
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        high, low, _ = model.compute_loss(*inputs)
    (high + low).backward()
    return sum(n for ptr, n in storages.items() if ptr not in params)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--batch", type=int, default=16, help="training batch (the paper's 16)")
    p.add_argument("--steps", type=int, default=100_000, help="training steps (the paper's 100k)")
    p.add_argument("--tflops", type=float, default=20.0,
                   help="assumed sustained fp32 TFLOP/s of the GPU for the time projection")
    p.add_argument("--measure", action="store_true", help="also time real steps and read peak memory (GPU)")
    p.add_argument("--json", type=Path)
    a = p.parse_args()
    torch.manual_seed(0)
    config = hep_config("paper", a.device)
    model = HEPModel(config).to(a.device).train()
    n_params = sum(p.numel() for p in model.parameters())
    state_bytes = 4 * n_params * 4  # fp32 weights, gradients, AdamW exp_avg and exp_avg_sq

    one = training_inputs(config, 1, a.device)
    with FlopCounterMode(display=False) as counter:
        high, low, _ = model.compute_loss(*one)
        (high + low).backward()
    flops = counter.get_total_flops()
    model.zero_grad()
    act = saved_activation_bytes(model, training_inputs(config, 2, a.device)) / 2  # per sample, BatchNorm needs B>1
    memory = 1.2 * (state_bytes + a.batch * act)
    seconds = flops * a.batch * a.steps / (a.tflops * 1e12)
    out = {
        "config": {"grid_size": config.grid_size, "group_order": config.group_order, "num_points": config.num_points,
                   "horizon": config.horizon, "batch": a.batch, "steps": a.steps},
        "params_M": n_params / 1e6, "train_gflops_per_sample": flops / 1e9,
        "activation_MiB_per_sample": act / 2**20, "projected_memory_GiB": memory / 2**30,
        "assumed_tflops": a.tflops, "projected_hours": seconds / 3600,
    }
    if a.measure:
        inputs = training_inputs(config, a.batch, a.device)
        optimizer = torch.optim.AdamW(model.parameters(), lr=config.optimizer_lr)
        if a.device == "cuda":
            torch.cuda.reset_peak_memory_stats()
        times = []
        for i in range(6):
            if a.device == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            high, low, _ = model.compute_loss(*inputs)
            optimizer.zero_grad()
            (high + low).backward()
            optimizer.step()
            if a.device == "cuda":
                torch.cuda.synchronize()
            if i:  # the first step pays for kernel selection
                times.append(time.perf_counter() - start)
        step_s = sorted(times)[len(times) // 2]
        out.update(measured_step_s=step_s, measured_hours=step_s * a.steps / 3600)
        if a.device == "cuda":
            out["measured_peak_memory_GiB"] = torch.cuda.max_memory_allocated() / 2**30
    for key, value in out.items():
        print(f"{key:28s} {value}")
    if a.json:
        a.json.write_text(json.dumps({"device": a.device, **out}, indent=2) + "\n")


if __name__ == "__main__":
    main()
