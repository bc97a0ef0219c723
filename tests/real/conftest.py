import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

SMALL = dict(sim_image_height=48, sim_image_width=64)
PYTHON = sys.executable


@pytest.fixture
def make_robot(tmp_path):
    """Factory for sim UR5e robots (small images, bare scene unless told), disconnected at teardown."""
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.ur5e import UR5e

    robots = []

    def make(**kw):
        cfg = UR5eConfig(backend="sim", calibration_dir=Path(tmp_path / "calib"), **{"sim_task": "", **SMALL, **kw})
        r = UR5e(cfg)
        robots.append(r)
        return r

    yield make
    for r in robots:
        r.disconnect()
