"""benchmarks/learning_curve.py's bookkeeping: training time from lerobot-train's log, argument checks, the plot."""

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

BENCH = Path(__file__).parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))  # learning_curve imports run_grid as a sibling script
spec = importlib.util.spec_from_file_location("learning_curve", BENCH / "learning_curve.py")
learning_curve = importlib.util.module_from_spec(spec)
spec.loader.exec_module(learning_curve)

LOG = """\
INFO step:25 smpl:400 ep:3 epch:0.84 loss:9.1 grdn:3.2 lr:2.4e-04 updt_s:1.000 data_s:0.100 loss_high:8.2 loss_low:0.9 keypose_error_m:0.08
Training:  3%|#  | 26/1000 [00:30<17:00]\rTraining:  3%|#  | 27/1000
INFO step:50 smpl:800 ep:6 epch:1.68 loss:5.0 grdn:2.0 lr:4.9e-04 updt_s:2.000 data_s:0.000 loss_high:4.5 loss_low:0.5 keypose_error_m:0.02
INFO step:25 smpl:400 ep:3 epch:0.84 loss:7.0 grdn:3.0 lr:2.4e-04 updt_s:9.000 data_s:0.000 loss_high:7.0 loss_low:0.1 keypose_error_m:0.05
INFO step:75 smpl:1K ep:9 epch:2.52 loss:4.0 grdn:1.0 lr:4.8e-04 updt_s:1.000 data_s:0.000 loss_high:3.9 loss_low:0.1 keypose_error_m:0.01
"""


def test_train_rows_accumulate_update_and_data_time(tmp_path):
    log = tmp_path / "train.log"
    log.write_text(LOG)
    rows = learning_curve.train_rows(log)
    assert [r["step"] for r in rows] == [25, 50, 75]  # the repeated step-25 line (a resume) is not counted twice
    assert [r["train_wall_s"] for r in rows] == [27.5, 77.5, 102.5]  # 25 * 1.1, + 25 * 2.0, + 25 * 1.0
    assert rows[1]["keypose_error_m"] == pytest.approx(0.02)
    assert learning_curve.train_rows(tmp_path / "missing.log") == []


@pytest.mark.parametrize(
    "argv, message",
    [(["--train-arg=--policy.optimizer_lr=1e-3"], "--label"), (["--steps", "1000", "--eval-every", "300"], "multiple"),
     (["--task", "no_such_task"], "unknown task"), (["--eval-variant", "policy.use_ema=false"], "NAME="),
     (["--eval-variant", "ddim=--policy.noise_scheduler_type=DDIM policy.num_inference_steps=10"], "NAME="),
     (["--eval-rev", "HEAD"], "--eval-variant")],
)
def test_bad_arguments_are_refused_before_anything_runs(tmp_path, argv, message):
    with pytest.raises(SystemExit, match=message):
        learning_curve.main([*argv, "--out", str(tmp_path)])
    assert not (tmp_path / "data").exists() and not (tmp_path / "runs").exists()


def test_a_bfloat16_row_is_refused_where_the_cpu_would_emulate_it(tmp_path, monkeypatch):
    monkeypatch.setattr(learning_curve, "cpu_has_native_bfloat16", lambda: False)
    with pytest.raises(SystemExit, match="no bfloat16 arithmetic"):
        learning_curve.main(["--label", "hep_amp", "--train-arg=--policy.use_amp=true", "--out", str(tmp_path)])
    assert not (tmp_path / "data").exists() and not (tmp_path / "runs").exists()


def test_curves_plot(tmp_path):
    from lerobot_hep.viz.plots import plot_learning_curves

    rows = [{"task": "reach_target", "demos": 10, "method": m, "seed": 0, "rev": "abc", "step": s,
             "train_wall_s": 60.0 * s / 250, "success": min(1.0, s / 1000 * k), "ci_low": 0.0, "ci_high": 1.0,
             "keypose_error_m": 0.1 / s * 250} for m, k in (("hep", 1.0), ("hep_lr", 2.0)) for s in (250, 500, 750)]
    png = plot_learning_curves(rows, tmp_path / "curves.png")
    assert png.stat().st_size > 10_000
    # one row of panels per (task, demos): a second task adds a row, so the figure grows in height, not in width
    from PIL import Image

    two = plot_learning_curves(rows + [{**r, "task": "push_button"} for r in rows], tmp_path / "two.png")
    (w1, h1), (w2, h2) = Image.open(png).size, Image.open(two).size
    assert w2 == w1 and 1.8 < h2 / h1 < 2.2
    with pytest.raises(ValueError, match="no learning-curve rows"):
        plot_learning_curves([], tmp_path / "empty.png")
