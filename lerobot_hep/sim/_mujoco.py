"""Import mujoco for headless use: ``MUJOCO_GL=egl`` unless a backend was chosen (must precede ``import mujoco``;
mujoco then sets ``PYOPENGL_PLATFORM`` to match). Use ``MUJOCO_GL=osmesa`` where EGL is missing."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["mujoco"]
