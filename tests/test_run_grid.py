"""benchmarks/run_grid.py's bookkeeping: row labels, the report's tables and the generalization section."""

import importlib.util
import json
import os
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

spec = importlib.util.spec_from_file_location("run_grid", Path(__file__).parents[1] / "benchmarks" / "run_grid.py")
run_grid = importlib.util.module_from_spec(spec)
spec.loader.exec_module(run_grid)


def row(task, method, demos, success, train_range="full", steps=400, seed=0, train_wall_s=None):
    lo, hi = max(0.0, success - 0.1), min(1.0, success + 0.1)
    return {"task": task, "method": method, "demos": demos, "success": success, "seed": seed, "episodes": 50,
            "train_steps": steps, "wall_s": 60.0, "train_wall_s": train_wall_s, "ci_low": lo, "ci_high": hi,
            "train_range": train_range}


def curve(task, method, step, success, train_wall_s, steps=2000):
    return {"task": task, "demos": 10, "method": method, "seed": 0, "rev": "abc", "step": step, "train_steps": steps,
            "train_wall_s": train_wall_s, "eval_wall_s": 30.0, "success": success, "ci_low": success - 0.1,
            "ci_high": success + 0.1, "episodes": 50}


UR5E_TASKS = run_grid.SUITES["sim"].tasks


def test_train_range_labels():
    assert run_grid.train_range(None, None) == "full"
    assert run_grid.train_range("0,90", None) == "yaw0:90"
    assert run_grid.train_range("0,90", "0.4,-0.1,0.5,0.1") == "yaw0:90+xy0.4:-0.1:0.5:0.1"


def test_report_tables_means_and_generalization(tmp_path):
    hep_all = [row(t, "hep", 10, s) for t, s in zip(UR5E_TASKS, (0.8, 0.6, 0.7, 0.7, 0.7, 0.7), strict=True)]
    rows = [*hep_all, row("reach_target", "diffusion", 10, 0.2), row("reach_target", "hep", 10, 0.5, "yaw0:90"),
            {k: v for k, v in row("pick_lift", "diffusion", 10, 0.4).items() if k != "train_range"},  # old rows
            row("push-v3", "hep", 10, 0.9), row("push-v3", "diffusion", 10, 0.1)]
    run_grid.report(tmp_path, rows)
    md = (tmp_path / "grid.md").read_text()
    ur5e, rest = md.split("## UR5e suite")[1].split("## Meta-World")
    metaworld, general = rest.split("## Generalization")
    hep = next(line for line in ur5e.splitlines() if line.startswith("| hep |"))
    assert "0.80 [0.70, 0.90]" in hep and hep.rstrip(" |").endswith("0.700")  # mean over the suite's six tasks
    diffusion = next(line for line in ur5e.splitlines() if line.startswith("| diffusion |"))
    assert diffusion.rstrip(" |").endswith("–")  # two of six tasks: no mean
    assert "push-v3" not in ur5e and "reach_target" not in metaworld  # each suite has its own table and mean
    assert next(line for line in metaworld.splitlines() if line.startswith("| hep |")).rstrip(" |").endswith("–")
    # DP3's published numbers under their own protocol, over every task they cover
    assert "| DP3 (published) | 0.51 | 0.24 | 1.00 | 1.00 | 0.99 | 0.748 |" in metaworld  # push-v3 first: it has rows
    assert "drawer-open-v3 @10" in metaworld and "top-5" in metaworld
    assert "| reach_target | yaw0:90 | 10 | 400 | hep | 0.50 [0.40, 0.60] | 0.80 |" in general
    assert f"{len(rows)} rows" in md
    assert (tmp_path / "success_vs_demos.png").stat().st_size > 0
    assert (tmp_path / "success_vs_demos_metaworld.png").stat().st_size > 0
    assert (tmp_path / "success_by_method.png").stat().st_size > 0


def test_rows_name_their_machine_and_each_table_lists_its_machines(tmp_path):
    import torch

    here = run_grid.machine()  # what run_row and learning_curve.py write into each row
    assert f"{os.cpu_count()} cores, {torch.backends.cpu.get_cpu_capability()}" in here
    rows = [{**row("pick_lift", "hep", 10, 0.9), "machine": here}, {**row("pick_lift", "hep", 10, 0.8, seed=1),
            "machine": here}, row("reach_target", "hep", 10, 0.5),  # from before rows named their machine
            {**row("reach_target", "hep", 10, 0.6, "yaw0:45"), "machine": "Xeon, 2 cores, AVX512, bfloat16"}]
    run_grid.report(tmp_path, rows)
    md = (tmp_path / "grid.md").read_text()
    assert f"machines: {here} (2 rows); not recorded (1 row)." in md.split("## Generalization")[0]
    assert "Machines: Xeon, 2 cores, AVX512, bfloat16 (1 row)." in md.split("## Generalization")[1]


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
    from lerobot_hep.presets import preset_path

    sim_preset = preset_path(run_grid.SUITES["sim"].preset)
    mw_preset = preset_path(run_grid.SUITES["metaworld"].preset)
    assert run_grid.method_args("dp3", sim_preset, "pick_lift") == run_grid.DP3  # HEP's box, which DP3Config shares
    mw = run_grid.method_args("dp3", mw_preset, "push-v3")
    assert "--policy.workspace_min=[-0.35,0.35,-0.02]" in mw and "--policy.workspace_max=[0.35,1.05,0.5]" in mw
    assert run_grid.method_args("hep_no_ft", sim_preset, "pick_lift") == [
        f"--config_path={sim_preset}", "--policy.use_amp=false", "--policy.use_frame_transfer=false"]


def test_the_keypose_yaw_method_runs_where_its_yaw_is_a_direction_across_the_scene(tmp_path, capsys):
    """hep_keypose_yaw trains at the task's keyframe symmetry where it is 2 (slide_block's push, open_drawer's pull);
    the cube and button tasks (4) and tasks with no keyframe yaw get no such row: the grid skips them and names why,
    a direct call refuses."""
    from lerobot_hep.presets import preset_path

    pytest.importorskip("mujoco")
    preset = preset_path(run_grid.SUITES["sim"].preset)
    for task in ("slide_block", "open_drawer"):
        assert run_grid.method_args("hep_keypose_yaw", preset, task) == [
            f"--config_path={preset}", "--policy.use_amp=false", "--policy.keypose_yaw_loss_weight=0.2",
            "--policy.keypose_yaw_symmetry=2"]
    for task, m in (("stack_blocks", 4), ("pick_lift", 4), ("reach_target", 0)):
        with pytest.raises(ValueError, match=f"not run on '{task}', whose keyframe yaw symmetry {m} is not one"):
            run_grid.method_args("hep_keypose_yaw", preset, task)
    run_grid.main(["--tasks", "reach_target,stack_blocks,push-v3", "--methods", "hep_keypose_yaw", "--demos", "10",
                   "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    assert printed.count("the method does not apply to the task (method_applies), skipped") == 3, printed
    assert not (tmp_path / "data").exists() and not (tmp_path / "grid.jsonl").exists()  # nothing ran


def test_hep_s_rows_stand_in_where_the_keypose_yaw_method_does_not_apply(tmp_path):
    """hep_keypose_yaw turns its yaw head on where the keyframe yaw is a direction across the scene (m = 2); on the
    cube and button tasks (m = 4) and reach_target (no yaw) it trains as hep, so hep's row fills that cell (marked),
    also over a row of its own from before the rule (named, not counted), and the method gets a mean over the six
    tasks; a task it applies to but lacks stays missing."""
    pytest.importorskip("mujoco")
    hep = {t: 0.5 + 0.05 * i for i, t in enumerate(UR5E_TASKS)}
    applies = [t for t in UR5E_TASKS if run_grid.keypose_yaw_symmetry(t) == 2]
    assert sorted(applies) == ["open_drawer", "slide_block"]
    yaw = {t: 0.9 for t in applies}
    rows = ([row(t, "hep", 10, s) for t, s in hep.items()] + [row(t, "hep_keypose_yaw", 10, s) for t, s in yaw.items()]
            + [row("stack_blocks", "hep_keypose_yaw", 10, 0.1)])  # run before the rule
    run_grid.report(tmp_path, rows)
    md = (tmp_path / "grid.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| hep_keypose_yaw |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    for t in ("reach_target", "stack_blocks"):
        assert cells[1 + UR5E_TASKS.index(t)] == f"{hep[t]:.2f} [{hep[t] - 0.1:.2f}, {hep[t] + 0.1:.2f}] (hep's)"
    mean = (sum(yaw.values()) + sum(v for t, v in hep.items() if t not in yaw)) / 6
    assert cells[-1] == f"{mean:.3f}"
    assert "(hep's): the method does not apply" in md
    assert "Not counted, run before this rule: hep_keypose_yaw on stack_blocks @10: 0.10, 1 seed." in md
    text = run_grid.summary(rows)[0]
    assert f"reach_target {hep['reach_target']:.2f} (hep's)" in text and f"(mean {mean:.3f})" in text
    two_hep_seeds = rows + [row("reach_target", "hep", 10, hep["reach_target"], seed=1)]
    assert ", 2 seeds" not in run_grid.summary(two_hep_seeds)[0].split("hep_keypose_yaw")[1]  # hep's seeds, not its
    without_a_task = [r for r in rows if (r["task"], r["method"]) != ("slide_block", "hep_keypose_yaw")]
    assert "(5 of 6 tasks)" in run_grid.summary(without_a_task)[0].split("hep_keypose_yaw")[1]


def test_only_image_policies_get_pixel_cameras_rendered_in_evaluation():
    """HEP and DP3 read the cloud: their lerobot-eval runs render no pixel camera; the diffusion baseline keeps the
    suite's (and Meta-World keeps its episode length for every method)."""
    assert run_grid.eval_args("sim", "hep") == ["--env.pixel_cameras="]
    assert run_grid.eval_args("metaworld", "dp3") == [f"--env.episode_length={run_grid.MW_EPISODE_LENGTH}",
                                                      "--env.pixel_cameras="]
    assert run_grid.eval_args("metaworld", "diffusion") == [f"--env.episode_length={run_grid.MW_EPISODE_LENGTH}"]
    assert run_grid.eval_args("sim", "diffusion") == []


def test_budgets_get_their_own_tables_and_curves_end_rows_join_the_grid(tmp_path):
    (tmp_path / "grid.jsonl").write_text("\n".join(json.dumps(r) for r in (
        row("reach_target", "hep", 10, 0.3), row("pick_lift", "hep", 10, 0.9, steps=2000, train_wall_s=1800.0))))
    (tmp_path / "curves.jsonl").write_text("\n".join(json.dumps(r) for r in (
        curve("reach_target", "hep", 1000, 0.7, 900.0), curve("reach_target", "hep", 2000, 0.95, 1900.0),
        curve("reach_target", "hep/ddim10", 2000, 0.5, 1900.0),  # an eval variant: not a grid method
        curve("pick_lift", "hep", 2000, 0.1, 2000.0),  # covered by grid.jsonl's row: the grid row counts
        curve("reach_target", "ema_aug", 2000, 0.2, 1900.0),  # a --label variant: not a grid method
        curve("reach_target", "dp3", 1000, 0.4, 700.0), curve("reach_target", "dp3", 2000, 0.6, 1400.0),
        curve("reach_target", "dp3", 3000, 0.65, 2100.0, steps=3000))))
    rows = run_grid.all_rows(tmp_path)
    assert sorted((r["task"], r["method"], r["train_steps"], r["success"]) for r in rows) == [
        ("pick_lift", "hep", 2000, 0.9), ("reach_target", "dp3", 2000, 0.6), ("reach_target", "dp3", 3000, 0.65),
        ("reach_target", "hep", 400, 0.3), ("reach_target", "hep", 2000, 0.95)]
    run_grid.report(tmp_path, rows, run_grid.load_rows(tmp_path / "curves.jsonl"))
    md = (tmp_path / "grid.md").read_text()
    big, small = md.split("2,000 training steps")[1].split("400 training steps")
    assert "| hep | 0.90 [0.80, 1.00] | 0.95 [0.85, 1.05] | – |" in big and "0.30" in small and "0.95" not in small
    assert "| hep | 30 | 32 |" in big  # training minutes
    # equal time: dp3's last checkpoint within hep's 1,900 s is step 2,000 of the 2,000-step run (1,400 s)
    assert "| reach_target @10, s0 | 0.95 (2,000 steps, 32 min) | 0.60 (step 2,000, 23 min) |" in big
    lines = run_grid.summary(rows)
    assert lines[0] == ("- UR5e suite, 10 demos, 3,000 steps: dp3 reach_target 0.65 (1 of 6 tasks).")
    assert lines[1].startswith("- UR5e suite, 10 demos, 2,000 steps: hep pick_lift 0.90, reach_target 0.95 (2 of 6")


def test_the_newest_commits_curve_is_the_grid_row(tmp_path):
    """A baseline curve of older code (``learning_curve.py --rev``) appended after today's does not replace it."""
    import subprocess

    log = subprocess.run(["git", "-C", str(Path(__file__).parents[1]), "log", "-50", "--format=%h %ct"],
                         capture_output=True, text=True, check=True).stdout.split()
    commits = list(zip(log[::2], map(int, log[1::2]), strict=True))
    (new, new_t), (old, old_t) = commits[0], next(c for c in commits if c[1] < commits[0][1])  # an older second
    assert run_grid.commit_time(new) == new_t and run_grid.commit_time(old) == old_t
    assert run_grid.commit_time("deadbee") == 0 and run_grid.commit_time(None) == 0
    later = {**curve("reach_target", "hep", 2000, 0.5, 1800.0), "rev": old}
    (tmp_path / "curves.jsonl").write_text("\n".join(json.dumps(r) for r in (
        {**curve("reach_target", "hep", 2000, 0.9, 1900.0), "rev": new}, later,
        {**curve("pick_lift", "hep", 2000, 0.3, 1900.0), "rev": "deadbee"},  # git does not know either:
        {**curve("pick_lift", "hep", 2000, 0.4, 1900.0), "rev": "deadbef"})))  # the later row wins
    rows = {r["task"]: r for r in run_grid.curve_grid_rows(tmp_path / "curves.jsonl")}
    assert rows["reach_target"]["success"] == 0.9
    assert rows["pick_lift"]["success"] == 0.4


def test_grid_rows_train_in_float32_and_autocast_rows_are_listed_not_counted(tmp_path):
    """Every HEP method trains with the presets' autocast off (on any machine); a grid method's row trained under
    bfloat16 autocast (``use_amp``, read off its checkpoint's config) is no grid row, even the newest, and the report
    lists it as not counted."""
    for method in run_grid.HEP_METHODS:
        if method != "hep_keypose_yaw":
            assert "--policy.use_amp=false" in run_grid.method_args(method, Path("p.json"), "pick_lift")
    for saved, expected in (({"use_amp": True}, True), ({"use_amp": False}, False), ({}, False)):
        (tmp_path / "config.json").write_text(json.dumps({"type": "hep", **saved}))
        assert run_grid.trained_with_autocast(tmp_path) is expected
    (tmp_path / "grid.jsonl").write_text(json.dumps({**row("pick_lift", "hep", 10, 0.7, steps=2000), "use_amp": True}))
    (tmp_path / "curves.jsonl").write_text("\n".join(json.dumps(r) for r in (
        {**curve("reach_target", "hep", 2000, 0.9, 1900.0), "use_amp": False},
        {**curve("reach_target", "hep", 2000, 0.5, 1900.0), "use_amp": True, "rev": "fff"},  # later, under autocast
        curve("slide_block", "hep", 2000, 0.6, 1900.0))))  # no field: float32 (older rows, CPUs without bfloat16)
    rows = run_grid.all_rows(tmp_path)
    assert sorted((r["task"], r["success"]) for r in rows) == [("reach_target", 0.9), ("slide_block", 0.6)]
    run_grid.report(tmp_path, rows, run_grid.load_rows(tmp_path / "curves.jsonl"), run_grid.not_counted_rows(tmp_path))
    md = (tmp_path / "grid.md").read_text()
    assert ("Not counted: grid methods' rows trained under bfloat16 autocast" in md
            and "hep on reach_target @10, seed 0, 2,000 steps: 0.50 (rev fff)." in md
            and "hep on pick_lift @10, seed 0, 2,000 steps: 0.70" in md)  # grid.jsonl's too


def test_write_summary_replaces_only_its_block(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{run_grid.SUMMARY_BEGIN}\nold claim\n{run_grid.SUMMARY_END}\noutro\n")
    assert run_grid.write_summary(readme, [row("reach_target", "hep", 10, 0.5)])
    text = readme.read_text()
    assert "old claim" not in text and text.startswith("intro\n") and text.endswith("outro\n")
    assert "- UR5e suite, 10 demos, 400 steps: hep reach_target 0.50 (1 of 6 tasks)." in text
    (tmp_path / "other.md").write_text("no block")
    assert not run_grid.write_summary(tmp_path / "other.md", [])


def test_readme_results_are_the_committed_rows():
    """The README's grid paragraph is what the runner writes from grid.jsonl and curves.jsonl: no number drifts."""
    results = Path(__file__).parents[1] / "benchmarks" / "results"
    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split(run_grid.SUMMARY_BEGIN)[1].split(run_grid.SUMMARY_END)[0].strip("\n").splitlines()
    assert block == run_grid.summary(run_grid.all_rows(results)), \
        "README's grid summary is stale: run python benchmarks/run_grid.py --report-only"


def test_hep_methods_set_fields_the_policy_has():
    """Every HEP variant's flags parse into ``HEPConfig`` (a misspelt field would fail a 30-minute row at its start)."""
    draccus = pytest.importorskip("draccus")
    from lerobot_hep.policy.configuration_hep import HEPConfig

    for method, flags in run_grid.HEP_METHODS.items():
        args = [f.removeprefix("--policy.") for f in flags]
        config = draccus.parse(config_class=HEPConfig, args=[f"--{a}" for a in args])
        for a in args:
            key, _, value = a.partition("=")
            got = getattr(config, key)
            assert (float(got) == float(value)) if isinstance(got, float) else str(got).lower() == value, (method, a)


def test_rows_run_this_checkout_or_a_worktree_first_on_the_path(tmp_path):
    assert run_grid.checkout(tmp_path, None) == (run_grid.REPO, None)  # rev read per row, as the row starts
    path = run_grid.tree_env(tmp_path)["PYTHONPATH"].split(os.pathsep)
    assert path[0] == str(tmp_path)


def test_concurrent_runners_generate_the_demos_once(tmp_path, monkeypatch):
    """Two runners asking for the same demos at once: the second waits for the first's generation and reuses it."""
    import threading
    import time

    calls = []

    def generate(cmd, log):  # stands in for the generator subprocess: slow, and writes the dataset root
        calls.append(cmd)
        time.sleep(0.5)
        Path(cmd[cmd.index("--root") + 1]).mkdir(parents=True)

    monkeypatch.setattr(run_grid, "run_stage", generate)
    roots = []
    runners = [threading.Thread(target=lambda: roots.append(run_grid.demos_dataset(tmp_path, "pick_lift", 3)))
               for _ in range(2)]
    for t in runners:
        t.start()
    for t in runners:
        t.join()
    assert len(calls) == 1
    assert roots == [tmp_path / "data" / "pick_lift_3"] * 2 and roots[0].is_dir()
    assert (tmp_path / "data" / "pick_lift_3.done").exists()
