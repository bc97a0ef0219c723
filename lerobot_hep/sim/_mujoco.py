"""Import mujoco for headless use: ``MUJOCO_GL=egl`` unless a backend was chosen (must precede ``import mujoco``;
mujoco then sets ``PYOPENGL_PLATFORM`` to match). Use ``MUJOCO_GL=osmesa`` where EGL is missing.

Also the exit hook shared by everything that owns ``mujoco.Renderer`` objects (the UR5e scene, the Meta-World
wrapper): their GL contexts are freed before mujoco's own EGL teardown runs at interpreter exit.
"""

import atexit
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["close_at_exit", "mujoco", "register_exit_hook"]

_LIVE: weakref.WeakSet = weakref.WeakSet()
_HOOKED = False


def close_at_exit(obj) -> None:
    """Call ``obj.close()`` at exit (if still alive) once :func:`register_exit_hook` has run."""
    _LIVE.add(obj)


def register_exit_hook() -> None:
    """Register the closing hook; call it right after creating the first ``mujoco.Renderer``, i.e. after
    ``mujoco.egl`` registered its own teardown, so ours runs first (atexit is LIFO)."""
    global _HOOKED
    if not _HOOKED:
        atexit.register(_close_all)
        _HOOKED = True


def _close_all() -> None:
    for obj in list(_LIVE):
        obj.close()
