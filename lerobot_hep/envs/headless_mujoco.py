"""Headless MuJoCo rendering shared by the envs: the ``mujoco`` import with a GL backend chosen, and a cache of
renderers whose GL contexts are freed before mujoco's own EGL teardown at interpreter exit.

``MUJOCO_GL=egl`` unless a backend was chosen (it must be set before ``import mujoco``; mujoco then sets
``PYOPENGL_PLATFORM`` to match). Use ``MUJOCO_GL=osmesa`` where EGL is missing. Import ``mujoco`` from here (or
import this module before a library that imports mujoco, e.g. metaworld).
"""

from __future__ import annotations

import atexit
import os
import weakref
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["RendererCache", "mujoco"]

_LIVE: weakref.WeakSet = weakref.WeakSet()  # caches still holding GL contexts
_HOOKED = False


class RendererCache:
    """``mujoco.Renderer`` objects of one model, one per image size ``(H, W)``, made on first use.

    Args:
        model: the ``MjModel`` to render. Its offscreen multisampling is switched off (``vis.quality.offsamples =
            0``): :meth:`rgbd` reads colour and depth from one render pass, and a multisampled depth buffer resolves
            to other values than the single-sample pass ``mujoco.Renderer`` draws for depth (so RGB has no
            anti-aliasing; depth is what ``mujoco.Renderer`` gives).
        configure: called with each new renderer (e.g. to switch scene flags such as shadows off).

    ``close()`` frees every context; it also runs at interpreter exit, before mujoco's EGL teardown (which would
    otherwise find live contexts and print errors).
    """

    def __init__(self, model, configure: Callable[[mujoco.Renderer], None] | None = None):
        model.vis.quality.offsamples = 0  # before any renderer (and its framebuffer) is made
        self.model = model
        self._configure = configure
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        _LIVE.add(self)

    def get(self, size: tuple[int, int]) -> mujoco.Renderer:
        """The renderer for images of ``size`` ``(H, W)``."""
        size = (int(size[0]), int(size[1]))
        renderer = self._renderers.get(size)
        if renderer is None:
            renderer = mujoco.Renderer(self.model, *size)
            if self._configure is not None:
                self._configure(renderer)
            self._renderers[size] = renderer
            _register_exit_hook()
        return renderer

    def rgb(self, data, camera: str, size: tuple[int, int]) -> np.ndarray:
        """RGB (H, W, 3) uint8 seen by ``camera`` in state ``data`` (row 0 = top of the OpenGL image)."""
        renderer = self.get(size)
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()

    def rgbd(self, data, camera: str, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and metric planar depth (H, W) float32 of ``camera``, from one render pass.

        ``mujoco.Renderer`` renders twice for these (colour, then depth with reflections and skybox off); reading
        both buffers of one pass gives the same images at about half the cost (tests compare them), except that
        where a skybox is drawn, background pixels read its distance (tens of metres) instead of the far plane's.
        Depth is converted from the reversed-Z buffer as ``mujoco.Renderer`` does for a perspective camera.
        """
        renderer = self.get(size)
        renderer.update_scene(data, camera=camera)
        if renderer.scene.camera[0].orthographic:
            raise ValueError(f"camera {camera!r} is orthographic: rgbd() back-projects perspective cameras only")
        rgb = np.empty((renderer.height, renderer.width, 3), dtype=np.uint8)
        zbuffer = np.empty((renderer.height, renderer.width), dtype=np.float32)
        if renderer._gl_context:
            renderer._gl_context.make_current()
        mujoco.mjr_render(renderer._rect, renderer.scene, renderer._mjr_context)
        mujoco.mjr_readPixels(rgb, zbuffer, renderer._rect, renderer._mjr_context)
        extent = self.model.stat.extent
        near, far = np.float32(self.model.vis.map.znear * extent), np.float32(self.model.vis.map.zfar * extent)
        # mujoco.Renderer's conversion: float32 frustum coefficients, reversed Z, the division in float64
        c = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        d = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        depth = (d / (zbuffer.astype(np.float64) + c)).astype(np.float32)
        return np.flipud(rgb).copy(), np.flipud(depth).copy()  # GL rows run bottom-up

    def close(self) -> None:
        """Free the GL contexts (the cache makes new ones if used again)."""
        for renderer in self._renderers.values():
            try:
                renderer.close()
            except Exception:  # noqa: BLE001  GL already torn down at interpreter exit: nothing left to free
                pass
        self._renderers.clear()

    def __del__(self):
        self.close()


def _register_exit_hook() -> None:
    # Registered after the first renderer exists, i.e. after mujoco.egl registered its own teardown: atexit runs
    # hooks last-in first-out, so ours frees the contexts first.
    global _HOOKED
    if not _HOOKED:
        atexit.register(_close_all)
        _HOOKED = True


def _close_all() -> None:
    for cache in list(_LIVE):
        cache.close()
