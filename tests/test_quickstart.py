"""The README's main job, end to end at toy size: demos -> lerobot-train -> lerobot-eval -> plot + recording."""

import json
import os
import re
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_quickstart_runs_every_stage_and_resumes(tmp_path):
    out = tmp_path / "qs"
    cmd = [sys.executable, "-m", "lerobot_hep.quickstart", "--task", "reach_target", "--episodes", "2", "--steps", "4",
           "--eval-episodes", "1", "--eval-batch-size", "1", "--output", str(out)]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    match = re.search(r"success rate: ([\d.]+)% \((\d+)/(\d+)\)", proc.stdout)
    assert match and match.group(3) == "1"
    info = json.loads((out / "eval" / "eval_info.json").read_text())["overall"]
    assert float(match.group(1)) == info["pc_success"]
    for name in ("training_curves.png", "rollout.rrd"):
        assert (out / name).stat().st_size > 1000, name
    assert json.loads((out / "train/checkpoints/last/training_state/training_step.json").read_text())["step"] == 4
    # A rerun finds every stage done and only redraws the training curves.
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "lerobot-train" not in again.stdout and "lerobot_hep.envs.generate" not in again.stdout
    assert "lerobot-eval" not in again.stdout and "lerobot_hep.viz.visualize" not in again.stdout
