"""Import mujoco for headless use: choose EGL when no GL backend was set (must happen before ``import mujoco``)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"] if os.environ["MUJOCO_GL"] != "glfw" else "")
if not os.environ["PYOPENGL_PLATFORM"]:
    del os.environ["PYOPENGL_PLATFORM"]

import mujoco  # noqa: E402

__all__ = ["mujoco"]
