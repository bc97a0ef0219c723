"""benchmarks/bench_policy.py's --variant mode: its settings parse as HEPConfig fields, bad ones are named, and the
timers it alternates run the variant's own model (no timing is asserted)."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

BENCH = Path(__file__).parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))  # bench_policy imports baseline as a sibling script
spec = importlib.util.spec_from_file_location("bench_policy", BENCH / "bench_policy.py")
bench_policy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench_policy)


def test_a_variant_is_a_name_and_the_flags_learning_curve_takes():
    pytest.importorskip("matplotlib")  # learning_curve's plots
    assert bench_policy.variant_settings("c8_yaw=--policy.group_order=8 --policy.keypose_yaw_symmetry=4") == (
        "c8_yaw", {"group_order": 8, "keypose_yaw_symmetry": 4})
    assert bench_policy.variant_settings("ddim=--policy.noise_scheduler_type=DDIM --policy.unet_widths=[4,8,8]") == (
        "ddim", {"noise_scheduler_type": "DDIM", "unet_widths": (4, 8, 8)})
    for bad in ("c8", "c8=", "c8=group_order=8", "=--policy.group_order=8"):
        with pytest.raises(SystemExit, match="a variant is NAME="):
            bench_policy.variant_settings(bad)
    with pytest.raises(SystemExit, match=r"variant steps: its flags set HEPConfig fields"):
        bench_policy.variant_settings("steps=--steps=3")
    with pytest.raises(SystemExit, match=r"variant typo: HEPConfig refused --policy.group_ordr=8"):
        bench_policy.variant_settings("typo=--policy.group_ordr=8")
    with pytest.raises(SystemExit, match=r"variant c0: HEPConfig refused --policy.group_order=0: group_order must be"):
        bench_policy.variant_settings("c0=--policy.group_order=0")


def test_a_setting_hep_config_refuses_is_named_with_its_variant():
    with pytest.raises(SystemExit, match="variant typo: .*group_ordr"):
        bench_policy.compare_variants({"typo": {"group_ordr": 8}}, rounds=1, batch=2, repeats=1, device="cpu")
    with pytest.raises(SystemExit, match="variant c0: group_order must be >= 1"):
        bench_policy.compare_variants({"c0": {"group_order": 0}}, rounds=1, batch=2, repeats=1, device="cpu")


def test_the_timers_train_and_plan_the_variants_model():
    """One training step changes the variant's weights; planning afterwards runs in eval mode and traces the
    denoiser once: a second chunk with no step between reuses that graph."""
    from lerobot_hep.policy.modeling_hep import HEPModel

    config = bench_policy.hep_config("cpu", "cpu", group_order=8, keypose_yaw_symmetry=4, num_points=256,
                                     use_amp=False)
    torch.manual_seed(0)
    model = HEPModel(config)
    assert model.high_encoder.gspace.fibergroup.order() == 8  # the variant's own model
    timers = bench_policy.hep_timers(model, config, "cpu", batch=2)
    assert set(timers) == {"train_ms_per_sample", "keypose_ms", "chunk_ms"} and timers["train_ms_per_sample"][1] == 2
    before = [p.detach().clone() for p in model.parameters()]
    timers["train_ms_per_sample"][0]()
    assert model.training and any(not torch.equal(a, p) for a, p in zip(before, model.parameters(), strict=True))
    timers["chunk_ms"][0]()
    assert not model.training
    graphs = dict(model.denoiser._graphs)
    timers["keypose_ms"][0]()
    timers["chunk_ms"][0]()
    assert graphs and model.denoiser._graphs == graphs  # not traced again
