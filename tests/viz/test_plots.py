"""Training-log parsing, success aggregation and the two figures."""

import math

import numpy as np
import pytest

from lerobot_hep.viz import plots

# Two lines as lerobot-train 0.6.1 prints them (captured from a real run), with tqdm's carriage-return redraws.
REAL_LOG = (
    "Training:  25%|##5       | 3/12 [00:20<00:59,  6.66s/step]INFO 2026-12-14 05:14:33 ot_train.py:641 step:3 "
    "smpl:6 ep:0 epch:0.07 loss:13.149 grdn:129.266 lr:4.0e-07 updt_s:6.636 data_s:0.045 smp/s:0 loss_high:11.994 "
    "loss_low:1.155 keypose_error_m:0.090\n\rTraining:  33%|###3      | 4/12 [00:20<00:34,  4.27s/step]\r"
    "Training:  50%|#####     | 6/12 [00:27<00:24,  4.09s/step]INFO 2026-12-14 05:14:40 ot_train.py:641 step:6 "
    "smpl:12 ep:0 epch:0.13 loss:13.208 grdn:115.419 lr:1.0e-06 updt_s:2.457 data_s:0.048 smp/s:1 "
    "loss_high:12.074 loss_low:1.134 keypose_error_m:0.096\nINFO ... ot_train.py:687 Checkpoint policy after step 6\n"
)


def log_line(step_text, loss):
    return (f"INFO 2026-01-01 00:00:00 ot_train.py:641 step:{step_text} smpl:1K ep:3 epch:1.00 loss:{loss:.3f} "
            f"grdn:1.000 lr:1.0e-04 updt_s:0.100 data_s:0.010 loss_high:{loss / 2:.3f} loss_low:{loss / 2:.3f}")


def test_parse_real_lerobot_log():
    rows = plots.parse_train_log(REAL_LOG)
    assert [r["step"] for r in rows] == [3, 6]
    assert rows[0]["loss"] == 13.149 and rows[0]["loss_high"] == 11.994 and rows[0]["loss_low"] == 1.155
    assert rows[1]["keypose_error_m"] == 0.096 and rows[1]["grad_norm"] == 115.419 and rows[1]["lr"] == 1e-06
    assert rows[1]["samples_per_s"] == 1.0 and rows[1]["update_s"] == 2.457


def test_abbreviated_steps_are_restored():
    # log_freq 250: lerobot prints 750, 1K (1000), 1K (1250), 2K (1500), 2K (1750), 2K (2000), then a resume at 5K
    shown = ["750", "1K", "1K", "2K", "2K", "2K", "5K"]
    text = "\n".join(log_line(s, 1.0 / (i + 1)) for i, s in enumerate(shown))
    steps = [r["step"] for r in plots.parse_train_log(text)]
    assert steps == [750, 1000, 1250, 1500, 1750, 2000, 5000]
    assert [r["step"] for r in plots.parse_train_log(text, log_freq=250)] == steps


def test_load_training_rows_from_output_dir(tmp_path):
    out = tmp_path / "hep_cpu"
    out.mkdir()
    with pytest.raises(FileNotFoundError, match="tee"):
        plots.load_training_rows(out)
    (tmp_path / "hep_cpu.log").write_text(REAL_LOG)
    assert [r["step"] for r in plots.load_training_rows(out)] == [3, 6]
    rows = [{"step": 1, "loss": 2.0}]
    assert plots.load_training_rows(rows) == rows


def png_shape(path):
    from matplotlib.image import imread

    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    return imread(path).shape


def test_plot_training_curves(tmp_path):
    rows = [{"step": s, "loss": 3 * math.exp(-s / 400) + 0.2, "loss_high": 2 * math.exp(-s / 300) + 0.05,
             "loss_low": math.exp(-s / 900) + 0.15, "keypose_error_m": 0.08 * math.exp(-s / 500) + 0.01}
            for s in range(50, 2001, 50)]
    png = plots.plot_training_curves(rows, tmp_path / "curves.png")
    assert png.stat().st_size > 20_000
    h, w, _ = png_shape(png)
    assert w > 1.5 * h  # the keypose-error panel sits next to the losses
    log = tmp_path / "run.log"
    log.write_text(REAL_LOG)
    assert plots.plot_training_curves(log, tmp_path / "from_log.png").stat().st_size > 10_000


def test_wilson_interval_and_aggregation():
    lo, hi = plots.wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert plots.wilson_interval(0, 50)[0] == 0.0 and plots.wilson_interval(50, 50)[1] == 1.0
    rows = [
        {"task": "pick_lift", "method": "hep", "demos": 10, "success": 0.6, "episodes": 50, "seed": 0},
        {"task": "pick_lift", "method": "hep", "demos": 10, "success": 0.8, "episodes": 50, "seed": 1},
        {"task": "pick_lift", "method": "diffusion", "demos": 10, "success": 0.2, "ci_low": 0.1, "ci_high": 0.35},
        {"task": "pick_lift", "method": "diffusion", "demos": 50, "success": 0.4},
    ]
    agg = plots.aggregate_success(rows)
    hep = agg[("pick_lift", "hep", 10)]
    assert hep["success"] == pytest.approx(0.7) and hep["n_rows"] == 2
    assert (hep["ci_low"], hep["ci_high"]) == pytest.approx(plots.wilson_interval(70, 100))
    diff10 = agg[("pick_lift", "diffusion", 10)]
    assert (diff10["ci_low"], diff10["ci_high"]) == (0.1, 0.35)
    assert agg[("pick_lift", "diffusion", 50)]["ci_low"] == 0.4  # a single row without interval: a point


def test_plot_success_vs_demos(tmp_path):
    rng = np.random.default_rng(0)
    rows = [{"task": t, "method": m, "demos": d, "success": float(np.clip(b + 0.004 * d + rng.normal(0, 0.05), 0, 1)),
             "episodes": 50}
            for t in ("pick_lift", "push_button", "open_drawer") for m, b in (("hep", 0.6), ("diffusion", 0.15))
            for d in (1, 10, 50)]
    png = plots.plot_success_vs_demos(rows, tmp_path / "success.png", title="test")
    assert png.stat().st_size > 30_000
    h, w, _ = png_shape(png)
    assert w > h  # 3 task panels + the mean panel on a 3-column grid
    with pytest.raises(ValueError):
        plots.plot_success_vs_demos([], tmp_path / "empty.png")


def test_plot_success_by_method(tmp_path):
    rows = [{"task": t, "method": m, "demos": 10, "success": s, "episodes": 50}
            for t in ("reach_target", "pick_lift") for m, s in (("hep", 0.6), ("hep_no_ft", 0.2), ("diffusion", 0.1))]
    rows = rows[:-1]  # no diffusion row on pick_lift: its bar is left empty, marked "–"
    png = plots.plot_success_by_method(rows, tmp_path / "bars.png", methods=["hep", "hep_no_ft", "diffusion"])
    assert png.stat().st_size > 10_000
    h, w, _ = png_shape(png)
    assert w > h  # two panels side by side
    with pytest.raises(ValueError):
        plots.plot_success_by_method([], tmp_path / "empty.png")
