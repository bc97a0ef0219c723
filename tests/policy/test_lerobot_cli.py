"""`lerobot-train --policy.type=hep` through LeRobot's own CLI: plugin discovery, training, checkpoint, resume."""

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from .synthetic_data import make_dataset
from .test_policy import N_POINTS, SMALL

LEROBOT_TRAIN = Path(sys.executable).with_name("lerobot-train")


def train(*args):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([str(LEROBOT_TRAIN), *args], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout + proc.stderr


def tiny_dataset_and_config(tmp_path: Path, **policy_overrides) -> tuple[Path, Path]:
    """A 3-episode synthetic dataset and a ``--config_path`` JSON with the test-sized HEP policy."""
    root = tmp_path / "data"
    make_dataset(root, episodes=3, num_points=N_POINTS)
    policy = {k: list(v) if isinstance(v, tuple) else v for k, v in SMALL.items()}
    config = tmp_path / "hep_tiny.json"
    config.write_text(json.dumps({"policy": {"type": "hep", "push_to_hub": False, **policy, **policy_overrides}}))
    return root, config


@pytest.mark.slow
def test_train_checkpoint_and_resume(tmp_path):
    root, config = tiny_dataset_and_config(tmp_path)
    out = tmp_path / "run"
    common = ["--wandb.enable=false", "--num_workers=0", "--batch_size=2", "--log_freq=1", "--save_freq=2"]
    log = train(f"--config_path={config}", "--dataset.repo_id=local/hep_synthetic", f"--dataset.root={root}",
                f"--output_dir={out}", "--steps=2", *common)
    assert "loss_high" in log and "loss_low" in log
    last = out / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((last / "config.json").read_text())
    assert saved["type"] == "hep" and saved["grid_size"] == 16
    assert (last / "model.safetensors").exists()
    processors = {p.name for p in last.glob("policy_*processor*.json")}
    assert processors >= {"policy_preprocessor.json", "policy_postprocessor.json"}
    steps = json.loads((out / "checkpoints" / "last" / "training_state" / "training_step.json").read_text())
    assert steps["step"] == 2
    train(f"--config_path={last / 'train_config.json'}", "--resume=true", "--steps=4", *common)
    steps = json.loads((out / "checkpoints" / "last" / "training_state" / "training_step.json").read_text())
    assert steps["step"] == 4


@pytest.mark.slow
def test_two_process_training_through_accelerate(tmp_path):
    """LeRobot's multi-GPU path (`accelerate launch --multi_gpu lerobot-train`) with two CPU processes (gloo):
    DDP wraps HEP, each rank draws its own shard, rank 0 writes a checkpoint that loads back."""
    from lerobot_hep.policy.modeling_hep import HEPPolicy

    root, config = tiny_dataset_and_config(tmp_path)
    out = tmp_path / "run"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    accelerate = Path(sys.executable).with_name("accelerate")
    with socket.socket() as probe:  # a free rendezvous port: 29500 may be held by another run on this machine
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    # its own process group, so that a timeout or a failure takes both ranks down with the launcher
    proc = subprocess.Popen(
        [str(accelerate), "launch", "--multi_gpu", "--num_processes=2", "--num_machines=1", "--mixed_precision=no",
         "--dynamo_backend=no", f"--main_process_port={port}", str(LEROBOT_TRAIN), f"--config_path={config}",
         "--dataset.repo_id=local/hep_synthetic", f"--dataset.root={root}", f"--output_dir={out}", "--steps=3",
         "--save_freq=3", "--batch_size=2", "--num_workers=0", "--log_freq=1", "--wandb.enable=false"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    try:
        log, _ = proc.communicate(timeout=600)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    assert proc.returncode == 0, log[-4000:]
    assert "Effective batch size: 2 x 2 = 4" in log  # two ranks, not a silent single-process fallback
    assert "loss_high" in log and "loss_low" in log
    last = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((out / "checkpoints" / "last" / "training_state" / "training_step.json").read_text())["step"] == 3
    loaded = HEPPolicy.from_pretrained(last)
    assert all(torch.isfinite(p).all() for p in loaded.parameters())
