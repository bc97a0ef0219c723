"""The package is a LeRobot plugin that stays light to import (every LeRobot CLI imports it)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_hep.presets import preset_path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("escnn", "mujoco", "pyrealsense2", "rtde_control", "rtde_receive", "pyspacemouse", "rerun")


def run_python(code: str, cwd=None) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_lerobot_discovers_the_plugin_without_heavy_imports():
    out = run_python(
        "import json, sys\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "register_third_party_plugins()\n"
        "from lerobot.configs import PreTrainedConfig\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "from lerobot.processor import ProcessorStepRegistry\n"
        f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "lazy = [m for m in ('lerobot_hep.baselines.dp3.modeling_dp3',\n"
        "  'lerobot.policies.diffusion.modeling_diffusion') if m in sys.modules]\n"
        "print(json.dumps({'heavy': heavy + lazy, 'policy': 'hep' in PreTrainedConfig.get_known_choices(),\n"
        "  'dp3': 'dp3' in PreTrainedConfig.get_known_choices(),\n"
        "  'env': 'hep_sim' in EnvConfig.get_known_choices(),\n"
        "  'step': 'hep_point_cloud_processor' in ProcessorStepRegistry.list()}))\n"
    )
    result = json.loads(out.strip().splitlines()[-1])
    assert result == {"heavy": [], "policy": True, "dp3": True, "env": True, "step": True}


def test_lerobot_train_help_lists_hep_and_dp3():
    proc = subprocess.run([sys.executable, "-m", "lerobot.scripts.lerobot_train", "--help"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "hep" in proc.stdout and "dp3" in proc.stdout


def test_presets_ship_inside_the_package(tmp_path):
    """Found through importlib.resources from any directory; the checkout's ``configs/`` links to the same files."""
    out = run_python("import json\nfrom lerobot_hep.presets import preset_names, preset_path\n"
                     "print(json.dumps({n: str(preset_path(n)) for n in preset_names()}))", cwd=tmp_path)
    paths = {name: Path(p) for name, p in json.loads(out.strip().splitlines()[-1]).items()}
    assert set(paths) == {"hep_cpu", "hep_metaworld_cpu"}
    for name, path in paths.items():
        assert json.loads(path.read_text())["policy"]["type"] == "hep"
        assert (REPO / "configs" / f"{name}.json").samefile(path)
        assert preset_path(f"{name}.json") == preset_path(name)
    with pytest.raises(FileNotFoundError, match="hep_cpu"):
        preset_path("hep_gpu")


def test_preset_workspace_boxes_are_their_suites():
    """The presets' boxes are the suites' (JSON cannot import the constants, so this keeps them one value)."""
    from lerobot_hep.metaworld import constants as metaworld
    from lerobot_hep.pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN
    from lerobot_hep.policy.configuration_hep import HEPConfig

    for preset, expected in (("hep_cpu", (UR5E_WORKSPACE_MIN, UR5E_WORKSPACE_MAX)),
                             ("hep_metaworld_cpu", (metaworld.WORKSPACE_MIN, metaworld.WORKSPACE_MAX))):
        fields = json.loads(preset_path(preset).read_text())["policy"]
        box = tuple(tuple(fields.get(k, getattr(HEPConfig, k))) for k in ("workspace_min", "workspace_max"))
        assert box == expected, preset


def test_the_presets_differ_only_in_their_suite():
    """One set of learning settings for both suites: the Meta-World preset differs from the UR5e one only in its
    action layout and workspace box."""
    ur5e, metaworld = (json.loads(preset_path(name).read_text()) for name in ("hep_cpu", "hep_metaworld_cpu"))
    suite_fields = {"action_layout", "workspace_min", "workspace_max"}
    differ = {k for k in ur5e["policy"].keys() | metaworld["policy"].keys()
              if ur5e["policy"].get(k) != metaworld["policy"].get(k)}
    assert differ == suite_fields
    assert {k: v for k, v in ur5e.items() if k != "policy"} == {k: v for k, v in metaworld.items() if k != "policy"}
