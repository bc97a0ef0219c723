"""Plugin registration without heavy imports, LeRobot's factories find the classes by convention, and the real
robot path does not depend on the simulator."""

import ast
import json
import subprocess
import sys
from pathlib import Path

CODE = """
import json, sys
import lerobot_hep.real
from lerobot.robots.config import RobotConfig
from lerobot.teleoperators.config import TeleoperatorConfig
heavy = [m for m in ("mujoco", "pyrealsense2", "rtde_control", "rtde_receive", "pyspacemouse") if m in sys.modules]
print(json.dumps({"heavy": heavy, "robot": "ur5e" in RobotConfig.get_known_choices(),
                  "teleop": "spacemouse" in TeleoperatorConfig.get_known_choices()}))
"""


def test_registers_configs_without_device_sdks_or_mujoco():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    assert res == {"heavy": [], "robot": True, "teleop": True}


def test_lerobot_factories_build_the_plugins(tmp_path):
    from lerobot.robots.utils import make_robot_from_config
    from lerobot.teleoperators.utils import make_teleoperator_from_config

    from lerobot_hep.real.config_spacemouse import SpaceMouseConfig
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.pose import POSE10_KEYS

    robot = make_robot_from_config(UR5eConfig(backend="sim", calibration_dir=tmp_path))
    teleop = make_teleoperator_from_config(SpaceMouseConfig(backend="sim", calibration_dir=tmp_path))
    assert type(robot).__name__ == "UR5e" and type(teleop).__name__ == "SpaceMouse"
    assert list(teleop.action_features) == list(robot.action_features) == list(POSE10_KEYS)
    feats = robot.observation_features
    assert [k for k, v in feats.items() if v is float] == list(POSE10_KEYS)
    assert feats["front"] == (96, 128, 3) and feats["front_depth"] == (96, 128, 1)
    assert len(robot.cameras) == 3 and not robot.is_connected  # features known before connect (lerobot-record)


# lerobot_hep/__init__.py registers the sim env config too, so the parent package is replaced by a bare namespace:
# what is left in sys.modules is what lerobot_hep.real itself imports.
NO_SIM_CODE = """
import importlib, importlib.util, json, pkgutil, sys, types
spec = importlib.util.find_spec("lerobot_hep")
stub = types.ModuleType("lerobot_hep")
stub.__path__ = list(spec.submodule_search_locations)
stub.__version__ = "0"
sys.modules["lerobot_hep"] = stub
import lerobot_hep.real
names = sorted(m.name for m in pkgutil.iter_modules(lerobot_hep.real.__path__) if m.name != "sim_backends")
for name in names:
    importlib.import_module("lerobot_hep.real." + name)
from lerobot_hep.real.config_ur5e import UR5eConfig
from lerobot_hep.real.ur5e import UR5e
robot = UR5e(UR5eConfig(backend="rtde", workspace_min=(0.3, -0.2, 0.05), workspace_max=(0.6, 0.2, 0.4),
                        max_linear_speed=0.1, max_angular_speed=0.5))
sim = lambda: sorted(m for m in sys.modules if m == "lerobot_hep.sim" or m.startswith("lerobot_hep.sim."))
after_rtde = sim()
box = UR5eConfig(backend="sim").workspace_max
print(json.dumps({"modules": names, "after_rtde": after_rtde, "after_sim": sim(), "sim_box": box}))
"""


def test_real_path_imports_nothing_from_the_simulator():
    out = subprocess.run([sys.executable, "-c", NO_SIM_CODE], capture_output=True, text=True, check=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    assert {"config_ur5e", "cell", "safety", "ur5e", "backends", "to_point_cloud", "rollout"} <= set(res["modules"])
    assert res["after_rtde"] == []  # every module imported and an rtde robot built: no lerobot_hep.sim
    assert "lerobot_hep.sim.constants" in res["after_sim"]  # backend="sim" looks the scene's box up, lazily
    assert res["sim_box"] == [0.78, 0.32, 0.45]


# The only places outside sim_backends.py that may import lerobot_hep.sim (all inside backend == "sim" paths).
SIM_IMPORTS_ALLOWED = {("backends.py", "make_backends"), ("config_ur5e.py", "sim_default_limits")}


def _sim_imports(tree: ast.AST):
    """(enclosing function or None, line) of every import of lerobot_hep.sim in ``tree``."""
    found = []

    def visit(node, func):
        for child in ast.iter_child_nodes(node):
            name = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            if isinstance(child, ast.Import):
                if any(a.name == "lerobot_hep.sim" or a.name.startswith("lerobot_hep.sim.") for a in child.names):
                    found.append((func, child.lineno))
            elif isinstance(child, ast.ImportFrom):
                mod = child.module or ""
                absolute = child.level == 0 and (mod == "lerobot_hep" and any(a.name == "sim" for a in child.names)
                                                 or mod == "lerobot_hep.sim" or mod.startswith("lerobot_hep.sim."))
                relative = child.level == 2 and (mod == "sim" or mod.startswith("sim.")
                                                 or not mod and any(a.name == "sim" for a in child.names))
                if absolute or relative:
                    found.append((func, child.lineno))
            visit(child, name)

    visit(tree, None)
    return found


def test_only_sim_code_paths_import_the_simulator():
    root = Path(__file__).resolve().parents[2] / "lerobot_hep" / "real"
    seen = set()
    for path in sorted(root.glob("*.py")):
        if path.name == "sim_backends.py":
            continue
        for func, line in _sim_imports(ast.parse(path.read_text())):
            assert func is not None, f"{path.name}:{line} imports lerobot_hep.sim at module level"
            assert (path.name, func) in SIM_IMPORTS_ALLOWED, f"{path.name}:{line} imports lerobot_hep.sim in {func}()"
            seen.add((path.name, func))
    assert seen == SIM_IMPORTS_ALLOWED  # the check itself finds the known lazy imports
