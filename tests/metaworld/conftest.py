import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

SMALL_IMAGE = (60, 80)  # renders fast on 2 cores; still ~1,000 cloud points per camera inside the box
N_POINTS = 256


@pytest.fixture(scope="session")
def small_image():
    return SMALL_IMAGE
