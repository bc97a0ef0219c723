"""The worked examples in examples/ run end to end at a tiny size (demos -> training in Python -> gym rollout)."""

import importlib.util
import re
from pathlib import Path

import pytest

pytest.importorskip("mujoco")
EXAMPLES = Path(__file__).parents[1] / "examples"


def example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_examples_generate_train_and_evaluate(tmp_path, capsys):
    demos, hep = tmp_path / "demos", tmp_path / "hep"
    example("1_generate_demos").main(["--task", "reach_target", "--episodes", "2", "--num-points", "256",
                                      "--root", str(demos)])
    out = capsys.readouterr().out
    assert "2 episodes" in out and "observation.point_cloud: float32 (256, 6)" in out
    assert re.search(r"episode 0: keyframes at steps \[\d+", out)

    example("2_train_hep").main(["--root", str(demos), "--steps", "2", "--batch-size", "4", "--output", str(hep)])
    assert {"config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"} <= {
        p.name for p in hep.iterdir()}

    example("3_evaluate_hep").main(["--policy", str(hep), "--task", "reach_target", "--episodes", "1", "--trace"])
    out = capsys.readouterr().out
    # the first chunk is planned at step 0, the next ones every n_action_steps (9 closed-loop) steps
    assert re.search(r"step   0: end effector at \[.*\] cm, planned t_high \[.*\] cm", out)
    assert re.search(r"step   9: end effector", out)
    assert float(re.search(r"differs by ([0-9.]+) mm", out).group(1)) < 0.01  # C4-equivariant keypose
    assert re.search(r"success rate on reach_target: [01]/1", out)
    # how far the episode got along the expert's script for its scene: reach_target's one keyframe, or none
    episode = re.search(r"\): (success|failure) after \d+ steps, ([01]) of 1 keyframes passed \(last: (reach|none); "
                        r"yaw off the expert's there by ([+-]\d+|-) deg\); tcp_to_target (\S+)", out)
    assert episode and (episode.group(2) == "1") == (episode.group(3) == "reach") == (episode.group(4) != "-")
    assert (float(episode.group(5)) < 0.02) == (episode.group(1) == "success")  # what the success test judged
    if episode.group(1) == "failure":
        assert f"failed episodes by the last keyframe passed: {episode.group(3)} 1" in out
