"""benchmarks/run_grid.py's bookkeeping: row labels, the report's tables and the generalization section."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

spec = importlib.util.spec_from_file_location("run_grid", Path(__file__).parents[1] / "benchmarks" / "run_grid.py")
run_grid = importlib.util.module_from_spec(spec)
spec.loader.exec_module(run_grid)


def row(task, method, demos, success, train_range="full"):
    lo, hi = max(0.0, success - 0.1), min(1.0, success + 0.1)
    return {"task": task, "method": method, "demos": demos, "success": success, "seed": 0, "episodes": 50,
            "train_steps": 400, "wall_s": 60.0, "ci_low": lo, "ci_high": hi, "train_range": train_range}


def test_train_range_labels():
    assert run_grid.train_range(None, None) == "full"
    assert run_grid.train_range("0,90", None) == "yaw0:90"
    assert run_grid.train_range("0,90", "0.4,-0.1,0.5,0.1") == "yaw0:90+xy0.4:-0.1:0.5:0.1"


def test_report_tables_means_and_generalization(tmp_path):
    rows = [row("reach_target", "hep", 10, 0.8), row("pick_lift", "hep", 10, 0.6),
            row("reach_target", "diffusion", 10, 0.2), row("reach_target", "hep", 10, 0.5, "yaw0:90"),
            {k: v for k, v in row("pick_lift", "diffusion", 10, 0.4).items() if k != "train_range"},  # old rows
            row("push-v3", "hep", 10, 0.9), row("push-v3", "diffusion", 10, 0.1)]
    run_grid.report(tmp_path, rows)
    md = (tmp_path / "grid.md").read_text()
    ur5e, rest = md.split("## UR5e suite")[1].split("## Meta-World")
    metaworld, general = rest.split("## Generalization")
    hep = next(line for line in ur5e.splitlines() if line.startswith("| hep |"))
    assert "0.80 [0.70, 0.90]" in hep and hep.rstrip(" |").endswith("0.70")  # mean over the suite's two tasks
    diffusion = next(line for line in ur5e.splitlines() if line.startswith("| diffusion |"))
    assert diffusion.rstrip(" |").endswith("0.30")
    assert "push-v3" not in ur5e and "reach_target" not in metaworld  # each suite has its own table and mean
    assert next(line for line in metaworld.splitlines() if line.startswith("| hep |")).rstrip(" |").endswith("0.90")
    assert "| reach_target | yaw0:90 | 10 | hep | 0.50 [0.40, 0.60] | 0.80 |" in general
    assert "7 rows" in md
    assert (tmp_path / "success_vs_demos.png").stat().st_size > 0
    assert (tmp_path / "success_vs_demos_metaworld.png").stat().st_size > 0
    assert (tmp_path / "success_by_method.png").stat().st_size > 0


def test_report_leaves_out_empty_columns(tmp_path):
    rows = [row("reach_target", "hep", 10, 0.8), row("pick_lift", "hep", 10, 0.6), row("reach_target", "hep", 1, 0.1)]
    run_grid.report(tmp_path, rows)
    header = next(line for line in (tmp_path / "grid.md").read_text().splitlines() if line.startswith("| method |"))
    assert "reach_target @1 |" in header and "pick_lift @1 |" not in header and "pick_lift @10 |" in header


def test_suite_of_tasks_and_refusals(tmp_path):
    assert run_grid.suite_of("slide_block").name == "sim" and run_grid.suite_of("drawer-open-v3").name == "metaworld"
    with pytest.raises(ValueError, match="unknown task 'reach'"):
        run_grid.suite_of("reach")
    with pytest.raises(SystemExit, match="unknown task"):
        run_grid.main(["--tasks", "reach_target,nope", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="not Meta-World's"):
        run_grid.main(["--tasks", "push-v3", "--object-yaw-range", "0,90", "--out", str(tmp_path)])


def test_dp3_rows_crop_to_the_suite_box():
    sim_preset = run_grid.preset_path(run_grid.SUITES["sim"].preset)
    mw_preset = run_grid.preset_path(run_grid.SUITES["metaworld"].preset)
    assert run_grid.method_args("dp3", sim_preset) == run_grid.DP3  # HEP's default box, which DP3Config shares
    mw = run_grid.method_args("dp3", mw_preset)
    assert "--policy.workspace_min=[-0.35,0.35,-0.02]" in mw and "--policy.workspace_max=[0.35,1.05,0.5]" in mw
    assert run_grid.method_args("hep_no_ft", sim_preset) == [f"--config_path={sim_preset}",
                                                              "--policy.use_frame_transfer=false"]
