import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

SMALL_IMAGE = (96, 128)


@pytest.fixture(scope="session")
def small_image():
    return SMALL_IMAGE
