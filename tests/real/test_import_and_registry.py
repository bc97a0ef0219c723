"""Plugin registration without heavy imports, and LeRobot's factories find the classes by convention."""

import json
import subprocess
import sys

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
