"""Speed of HEP's building blocks and of the whole policy, with LeRobot's diffusion policy as the baseline.

Prints, for the CPU preset (lerobot_hep/configs/hep_cpu.json) and the paper config (HEPConfig defaults):
  voxelization ms for 4k / 16k / 64k points, training ms per sample (batch 16: what lerobot-train does per step:
  train(), forward, backward, gradient clipping, AdamW step), its floating-point work (torch's FlopCounterMode) and
  the GFLOP/s that makes beside a dense float32 matrix product's on the same device (how near the step is to
  compute-bound),
  the high level alone (cloud -> keypose, batch 1) and inference ms per chunk with DDPM-100 and with the fast sampler
  (DDIM-10),
and the same training / inference figures for LeRobot's ``diffusion`` policy (its default network, one 120x160
camera + 10-D state, no pretrained backbone download), measured in the same process, then the ratios.

    .venv/bin/python benchmarks/bench_policy.py                 # CPU preset + diffusion baseline
    .venv/bin/python benchmarks/bench_policy.py --paper         # also the paper config (slow on a CPU)
    .venv/bin/python benchmarks/bench_policy.py --device cuda --paper
    .venv/bin/python benchmarks/bench_policy.py --baseline fb01b45    # HEP's CPU preset against that commit's code
    .venv/bin/python benchmarks/bench_policy.py --amp           # also training under bfloat16 autocast (use_amp)
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_policy.py --baseline fb01b45 --clock cpu   # beside other runs

``--baseline REV`` checks ``REV`` out as a git worktree and times HEP's CPU preset on both trees in alternating
subprocesses (``--pairs`` of them, each tree importing its own ``lerobot_hep``), then prints the medians and the
ratios baseline / this tree (higher = this tree faster). Both trees run in the same sitting on the same cores, so the
ratios hold even where the machine's absolute speed differs. ``--clock cpu`` times this process's CPU time instead
of the wall clock (one thread only): while other processes share the cores, the wall clock also counts the time the
scheduler gave to them, the CPU time does not (what they take from the caches and the memory bus still shows).
``--no-train`` leaves the training step out (planning figures only: about a third of a run's time, so three times
the pairs in the same minutes where a planning change is measured on a noisy machine).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_policy.py --baseline fb01b45 --clock cpu --no-train --pairs 9

``--variant NAME='--policy.KEY=VALUE ...'`` (repeatable; the form learning_curve.py's variants take) times the CPU
preset with those ``HEPConfig`` settings against the plain preset in this one process: each config's training step
as lerobot-train runs it (bfloat16 autocast where the preset's ``use_amp`` holds on this CPU), its high level alone
and a chunk with its sampler, over ``--pairs`` rounds in alternating order; it prints the medians and the ratios
variant / preset. Where a change is a setting, this resolves a few percent that separate processes on a shared
machine scatter.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_policy.py --clock cpu --pairs 6 \
        --variant yaw4='--policy.keypose_yaw_symmetry=4' \
        --variant yaw4_c8='--policy.keypose_yaw_symmetry=4 --policy.group_order=8'
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import time
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from torch.utils.flop_counter import FlopCounterMode

from baseline import THIS_TREE, print_ratios, run_alternating, write_figures
from lerobot_hep.policy.configuration_hep import HEPConfig
from lerobot_hep.policy.voxelize import voxelize
from lerobot_hep.presets import preset_path

CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
clock = CLOCKS["wall"]  # --clock: what timed() reads


def timed(fn, repeats: int, device: str, warmup: bool = True) -> float:
    """Median seconds of ``fn()`` over ``repeats`` runs (after one warm-up run), on :data:`clock`."""
    if warmup:
        fn()
    times = []
    for _ in range(repeats):
        if device == "cuda":
            torch.cuda.synchronize()
        start = clock()
        fn()
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(clock() - start)
    return statistics.median(times)


def dense_matmul_gflop_s(device: str, repeats: int, n: int = 1024) -> float:
    """Float32 GFLOP/s of one ``n x n`` matrix product on ``device``: the throughput a compute-bound step could reach
    on these cores, the reference for ``train_gflop_s``."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    return 2 * n**3 / 1e9 / timed(lambda: a @ b, 4 * repeats, device)


def random_cloud(batch: int, n: int, config: HEPConfig, device: str) -> torch.Tensor:
    lo, hi = torch.tensor(config.workspace_min), torch.tensor(config.workspace_max)
    xyz = lo + torch.rand(batch, n, 3) * (hi - lo)
    return torch.cat([xyz, torch.rand(batch, n, 3)], -1).to(device)


def hep_config(preset: str, device: str, **overrides) -> HEPConfig:
    fields = {}
    if preset == "cpu":
        fields = json.loads(preset_path("hep_cpu").read_text())["policy"]
        fields.pop("type")
    fields.update(device=device, **overrides)
    n = fields.get("num_points", 4096)
    return HEPConfig(
        input_features={
            "observation.point_cloud": PolicyFeature(FeatureType.STATE, (n, 6)),
            "observation.state": PolicyFeature(FeatureType.STATE, (10,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))},
        **fields,
    )


def hep_training_step(model, config: HEPConfig, device: str, batch: int):
    """``step(amp=False)``: one training step of ``model`` on a random batch, what lerobot-train's update_policy does
    around the policy (train(), forward, backward, gradient clipping, the preset's AdamW step)."""
    cloud = random_cloud(batch, config.num_points, config, device)
    states = torch.randn(batch, config.n_state_history, 10, device=device) * 0.05
    states[..., :3] += torch.tensor([0.5, 0.0, 0.2], device=device)
    actions = states[:, -1:].repeat(1, config.horizon, 1)
    keypose = states[:, -1, :3]
    # a --baseline tree may predate the yaw head: pass its target only where the config has one
    yaw = [torch.rand(batch, device=device) * 6.28] if getattr(config, "keypose_yaw_symmetry", 0) else []
    optimizer_preset = config.get_optimizer_preset()  # this tree's: lerobot-train builds the same
    optimizer = optimizer_preset.build(model.parameters())

    def step(amp: bool = False):
        model.train()
        with torch.autocast(device, dtype=torch.bfloat16, enabled=amp):
            high, low, _ = model.compute_loss(cloud, states, actions, keypose, *yaw)
        (high + low).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), optimizer_preset.grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()

    return step


def bench_hep(preset: str, device: str, batch: int, repeats: int, train: bool, amp: bool = False) -> dict:
    """Figures of one config; ``amp``: also the training step under bfloat16 autocast (LeRobot's
    ``--policy.use_amp=true``; HEP plans in float32 on a CPU either way), ``train_ms_per_sample_bf16``, timed after
    the float32 step in the same process (a ``--baseline`` tree older than HEP's autocast support,
    ``lerobot_hep.policy.mixed_precision``, is timed in float32 only)."""
    from lerobot_hep.policy.modeling_hep import HEPModel, make_noise_scheduler

    amp = amp and importlib.util.find_spec("lerobot_hep.policy.mixed_precision") is not None

    out: dict[str, float] = {}
    config = hep_config(preset, device)
    for n in (4096, 16384, 65536):
        cloud = random_cloud(1, n, config, device)
        out[f"voxelize_{n // 1024}k_ms"] = 1e3 * timed(
            lambda cloud=cloud: voxelize(cloud, config.workspace_min, config.workspace_max, config.grid_size,
                                         config.max_points_per_voxel), repeats, device)
    start = time.perf_counter()
    model = HEPModel(config).to(device)
    out["build_s"] = time.perf_counter() - start
    out["params_M"] = sum(p.numel() for p in model.parameters()) / 1e6
    if train:
        step = hep_training_step(model, config, device, batch)
        out["train_ms_per_sample"] = 1e3 * timed(step, max(1, repeats // 2), device) / batch
        with FlopCounterMode(display=False) as flops:  # after the timing: kernel choices are made and cached
            step()
        out["train_gflop_per_sample"] = flops.get_total_flops() / 1e9 / batch
        out["train_gflop_s"] = out["train_gflop_per_sample"] / out["train_ms_per_sample"] * 1e3
        out["matmul_gflop_s"] = dense_matmul_gflop_s(device, repeats)
        if amp:
            out["train_ms_per_sample_bf16"] = 1e3 * timed(lambda: step(amp=True), max(1, repeats // 2), device) / batch
    model.eval()
    cloud = random_cloud(1, config.num_points, config, device)
    states = torch.zeros(1, config.n_state_history, 10, device=device)
    with torch.no_grad():  # the high level alone: voxels -> U-Net -> keypose, once per chunk
        out["keypose_ms"] = 1e3 * timed(lambda: model.keypose(model.keypose_logits(cloud, states)), repeats,
                                        device)
    for name, sched, steps in (("ddpm100", "DDPM", 100), ("ddim10", "DDIM", 10)):
        fast = hep_config(preset, device, noise_scheduler_type=sched, num_inference_steps=steps)
        model.config, model.noise_scheduler = fast, make_noise_scheduler(fast)
        with torch.no_grad():
            out[f"chunk_{name}_ms"] = 1e3 * timed(lambda: model.generate(cloud, states), max(1, repeats // 2), device)
    return out


def bench_diffusion(device: str, batch: int, repeats: int, chunk_steps: tuple[int, ...]) -> dict:
    """LeRobot's diffusion policy with its default network on one 120x160 camera and a 10-D state."""
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    out: dict[str, float] = {}
    config = DiffusionConfig(
        device=device,
        pretrained_backbone_weights=None,  # nothing is downloaded
        input_features={
            "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, 120, 160)),
            "observation.state": PolicyFeature(FeatureType.STATE, (10,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (10,))},
        crop_shape=(112, 144),
    )
    policy = DiffusionPolicy(config).to(device)
    out["params_M"] = sum(p.numel() for p in policy.parameters()) / 1e6
    t = config.n_obs_steps
    batch_data = {
        "observation.images.front": torch.rand(batch, t, 3, 120, 160, device=device),
        "observation.state": torch.randn(batch, t, 10, device=device),
        "action": torch.randn(batch, config.horizon, 10, device=device),
        "action_is_pad": torch.zeros(batch, config.horizon, dtype=torch.bool, device=device),
    }
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)

    def step():  # as for HEP: lerobot-train's update_policy
        policy.train()
        loss, _ = policy.forward(batch_data)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optimizer.step()
        optimizer.zero_grad()

    out["train_ms_per_sample"] = 1e3 * timed(step, max(1, repeats // 2), device) / batch
    policy.eval()
    single = {k: v[:1] for k, v in batch_data.items() if k.startswith("observation")}
    with torch.no_grad():
        policy.predict_action_chunk(single)  # warm-up at the default 100 steps is skipped: one short call
        for steps in chunk_steps:
            policy.diffusion.num_inference_steps = steps
            out[f"chunk_{steps}steps_ms"] = 1e3 * timed(lambda: policy.predict_action_chunk(single), 1, device,
                                                         warmup=False)
    return out


def compare_with_baseline(rev: str, pairs: int, batch: int, repeats: int, device: str, amp: bool,
                          clock_name: str, train: bool = True) -> None:
    """Time the CPU preset on this tree and on ``rev``'s, alternating, and print the medians and the ratios; with
    ``amp`` also this tree under bfloat16 autocast against the baseline in float32; without ``train`` the planning
    figures only."""
    trained = ("train_ms_per_sample",) if train else ()
    sha, runs = run_alternating(__file__, rev, pairs, ["--hep-cpu-only", "--device", device, "--batch", str(batch),
                                                       "--repeats", str(repeats), "--clock", clock_name,
                                                       *(["--amp"] if amp else []), *([] if train else ["--no-train"])],
                                summary=(*trained, "keypose_ms", "chunk_ddim10_ms"))
    keys = (*trained, "keypose_ms", "chunk_ddim10_ms", "chunk_ddpm100_ms")
    ratios = print_ratios(f"HEP CPU preset, torch threads={torch.get_num_threads()}", sha, runs, keys)
    if train:
        print(f"  train samples/s ratio        {ratios['train_ms_per_sample']:.2f}")
    if amp and train:
        base = statistics.median(r["train_ms_per_sample"] for r in runs[f"baseline {sha}"])
        bf16 = statistics.median(r["train_ms_per_sample_bf16"] for r in runs[THIS_TREE])
        print(f"  this tree under bfloat16 autocast: train_ms_per_sample {bf16:.1f}, ratio to the baseline's float32 "
              f"{base / bf16:.2f}")


def variant_settings(spec: str) -> tuple[str, dict]:
    """``NAME='--policy.KEY=VALUE ...'``, the variant form of learning_curve.py and bench_eval.py (its flags are
    lerobot-train's) -> ``(NAME, {KEY: the value as HEPConfig parses it})``; SystemExit naming the problem."""
    import draccus

    from learning_curve import parse_variant  # here, not at import: a --baseline run imports another tree's package

    name, flags = parse_variant(spec)
    if not all(f.startswith("--policy.") for f in flags):
        raise SystemExit(f"variant {name}: its flags set HEPConfig fields (--policy.KEY=VALUE), got {flags}")
    keys = [f.removeprefix("--policy.").partition("=")[0] for f in flags]
    try:
        parsed = draccus.parse(config_class=HEPConfig, args=[f.replace("--policy.", "--", 1) for f in flags])
    except SystemExit:  # argparse has printed why (a field HEPConfig lacks, a value it cannot parse)
        raise SystemExit(f"variant {name}: HEPConfig refused {' '.join(flags)} (the parser's message above)") from None
    except draccus.utils.ParsingError as e:  # HEPConfig's own checks, raised from its __post_init__
        raise SystemExit(f"variant {name}: HEPConfig refused {' '.join(flags)}: {e.__cause__ or e}") from None
    return name, {key: getattr(parsed, key) for key in keys}


def hep_timers(model, config: HEPConfig, device: str, batch: int) -> dict:
    """``{figure: (fn, samples)}`` for :func:`compare_variants`: a training step as lerobot-train runs it (bfloat16
    autocast where the config's ``use_amp`` is on), the high level alone and a chunk with the config's sampler (eval
    mode, no gradients, batch 1)."""
    step = hep_training_step(model, config, device, batch)
    cloud = random_cloud(1, config.num_points, config, device)
    states = torch.zeros(1, config.n_state_history, 10, device=device)

    @torch.no_grad()
    def keypose():
        model.eval()  # after a training step; else a no-op (HEPModel.train)
        model.keypose(model.keypose_logits(cloud, states))

    @torch.no_grad()
    def chunk():
        model.eval()
        model.generate(cloud, states)

    return {"train_ms_per_sample": (lambda: step(amp=config.use_amp), batch), "keypose_ms": (keypose, 1),
            "chunk_ms": (chunk, 1)}


def compare_variants(variants: dict[str, dict], rounds: int, batch: int, repeats: int, device: str) -> dict:
    """Time the CPU preset and each variant of it (the preset with those settings) in this process, ``rounds``
    times in alternating order, and print the medians and the ratios variant / preset (higher = the variant
    slower). One process, so the ratios resolve changes of a few percent that subprocesses on a shared machine
    scatter. Returns the medians per config."""
    from lerobot_hep.policy.modeling_hep import HEPModel

    timers = {}
    for name, settings in {"cpu preset": {}, **variants}.items():
        try:
            config = hep_config("cpu", device, **settings)
        except (TypeError, ValueError) as e:
            raise SystemExit(f"variant {name}: {e}") from None
        timers[name] = hep_timers(HEPModel(config).to(device), config, device, batch)
    figures = {name: {key: [] for key in timer} for name, timer in timers.items()}
    for r in range(rounds):
        order = list(timers) if r % 2 == 0 else list(reversed(timers))
        for name in order:
            for key, (fn, per) in timers[name].items():
                figures[name][key].append(1e3 * timed(fn, max(1, repeats // 2), device) / per)
        print(f"round {r + 1}/{rounds}: " + ", ".join(f"{n} {figures[n]['train_ms_per_sample'][-1]:.1f}"
                                                      for n in timers), flush=True)
    medians = {name: {key: statistics.median(v) for key, v in keys.items()} for name, keys in figures.items()}
    base = medians["cpu preset"]
    print(f"\n[HEP CPU preset and its variants, ms, median of {rounds} alternating rounds in one process; "
          "(x): variant / preset, higher = the variant slower]")
    print(f"  {'':24s}" + "".join(f"{key:>28s}" for key in base))
    for name, values in medians.items():
        cells = "".join(f"{f'{v:.1f} ({v / base[k]:.2f}x)':>28s}" for k, v in values.items())
        print(f"  {name:24s}{cells}")
    for name, settings in variants.items():
        print(f"  {name}: {' '.join(f'{k}={json.dumps(v)}' for k, v in settings.items())}")
    return medians


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--paper", action="store_true", help="also benchmark the paper config (64^3, C8)")
    parser.add_argument("--paper-train", action="store_true", help="include paper-config training (GPU advised)")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--diffusion-chunk-steps", default="100,10", help="sampling steps timed for the baseline")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--baseline", metavar="REV", help="compare HEP's CPU preset with this git revision's code")
    parser.add_argument("--pairs", type=int, default=3, help="alternating baseline/this-tree runs for --baseline")
    parser.add_argument("--amp", action="store_true",
                        help="also time HEP's CPU preset training under bfloat16 autocast (--policy.use_amp=true)")
    parser.add_argument("--clock", choices=CLOCKS, default="wall",
                        help="wall time, or this process's CPU time (one thread on a CPU: figures that other "
                             "processes on the machine do not inflate)")
    parser.add_argument("--no-train", action="store_true", help="leave HEP's training step out: planning figures only")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME='--policy.KEY=VALUE ...'",
                        help="time the CPU preset with these HEPConfig settings against the plain preset, in this "
                             "process (repeatable); --pairs sets the rounds")
    parser.add_argument("--hep-cpu-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.clock == "cpu" and (args.device != "cpu" or torch.get_num_threads() != 1):
        parser.error(f"--clock cpu times one CPU thread (it adds up every thread's time); got device {args.device} "
                     f"with {torch.get_num_threads()} torch threads: set OMP_NUM_THREADS=1")
    global clock
    clock = CLOCKS[args.clock]
    torch.manual_seed(0)
    print(f"device={args.device} torch threads={torch.get_num_threads()}")
    if args.variant and args.baseline:
        parser.error("--variant compares settings on this tree, --baseline this tree with another: one at a time")
    if args.variant:
        medians = compare_variants(dict(map(variant_settings, args.variant)), args.pairs, args.batch,
                                   args.repeats, args.device)
        if args.json:
            write_figures(args.json, {f"{n}/{k}": v for n, keys in medians.items() for k, v in keys.items()})
        return
    if args.baseline:
        return compare_with_baseline(args.baseline, args.pairs, args.batch, args.repeats, args.device, args.amp,
                                     args.clock, train=not args.no_train)
    steps = tuple(int(s) for s in args.diffusion_chunk_steps.split(","))
    runs = {
        "hep_cpu": lambda: bench_hep("cpu", args.device, args.batch, args.repeats, train=not args.no_train,
                                     amp=args.amp),
        **({"hep_paper": lambda: bench_hep("paper", args.device, args.batch, args.repeats, train=args.paper_train)}
           if args.paper else {}),
        **({} if args.hep_cpu_only else {"diffusion": lambda: bench_diffusion(args.device, args.batch, args.repeats,
                                                                               steps)}),
    }
    results = {}
    for name, run in runs.items():  # print as soon as measured: the paper config takes minutes on a CPU
        results[name] = run()
        print(f"\n[{name}]", flush=True)
        for key, value in results[name].items():
            print(f"  {key:28s} {value:12.2f}", flush=True)
    hep = results["hep_cpu"]
    if "train_gflop_s" in hep:
        print(f"\n[float32 training step: {100 * hep['train_gflop_s'] / hep['matmul_gflop_s']:.0f} % of a dense "
              "float32 matrix product's throughput on this device (train_gflop_s / matmul_gflop_s)]")
    if "train_ms_per_sample_bf16" in hep:
        print("\n[ratio: float32 / bfloat16 autocast, CPU preset (higher = autocast faster)]")
        print(f"  train_ms_per_sample          {hep['train_ms_per_sample'] / hep['train_ms_per_sample_bf16']:12.2f}")
    if args.json:
        write_figures(args.json, results["hep_cpu"] if args.hep_cpu_only else {"device": args.device, **results})
    if args.hep_cpu_only:
        return
    base = results["diffusion"]
    print("\n[ratios: diffusion / hep_cpu (higher = HEP faster)]")
    if "train_ms_per_sample" in hep:
        print(f"  train_ms_per_sample          {base['train_ms_per_sample'] / hep['train_ms_per_sample']:12.2f}")
    if "chunk_100steps_ms" in base:
        print(f"  chunk DDPM-100 vs 100 steps  {base['chunk_100steps_ms'] / hep['chunk_ddpm100_ms']:12.2f}")
        print(f"  chunk HEP DDIM-10 vs 100     {base['chunk_100steps_ms'] / hep['chunk_ddim10_ms']:12.2f}")
    if "chunk_10steps_ms" in base:
        print(f"  chunk DDIM-10 vs 10 steps    {base['chunk_10steps_ms'] / hep['chunk_ddim10_ms']:12.2f}")


if __name__ == "__main__":
    main()
