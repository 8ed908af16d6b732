"""Offscreen MuJoCo renderer: GL context, ``MjrContext``, framebuffer and ``MjvScene``.

:class:`OffscreenRenderer` is the same machinery as ``mujoco.Renderer``
(``mjv_updateScene`` → ``mjr_render`` → ``mjr_readPixels``), but picks the backend at
construction time (:mod:`ccs_mj.render.gl`), grows the offscreen framebuffer to the requested
size, lets callers append decoration geoms (:mod:`ccs_mj.render.decorations`; SI metres) and
projects world points to pixels with the camera the frame was rendered with
(:func:`ccs_mj.render.cameras.project_m`).

Pixel coordinates are ``(column, row)`` from the top-left corner, pixel centres at integers.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ccs_mj.core.errors import UserError  # noqa: E402
from ccs_mj.render import cameras, decorations, gl  # noqa: E402

# Largest framebuffer we ask for (every GL implementation we target supports 8192).
MAX_FRAMEBUFFER = 8192


def _bilinear_skybox(model: mujoco.MjModel, con: mujoco.MjrContext) -> None:
    """Sample the skybox cube map bilinearly instead of trilinearly (current GL context).

    The sky is seen at about its texture resolution, so the mipmaps change no pixel of a
    frame, but trilinear cube-map sampling costs software GL (llvmpipe) about 2 ms of a
    10-12 ms 640×480 frame.  Best effort: any GL error leaves MuJoCo's setting.
    """
    ids = [int(con.texture[i]) for i in range(model.ntex)
           if model.tex_type[i] == mujoco.mjtTexture.mjTEXTURE_SKYBOX and i < len(con.texture)]
    if not ids:
        return
    try:
        from OpenGL import GL

        for tex in ids:
            GL.glBindTexture(GL.GL_TEXTURE_CUBE_MAP, tex)
            GL.glTexParameteri(GL.GL_TEXTURE_CUBE_MAP, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR)
        GL.glBindTexture(GL.GL_TEXTURE_CUBE_MAP, 0)
    except Exception:  # pragma: no cover - PyOpenGL missing or a driver without cube maps
        pass


def _flush() -> None:
    """``glFlush``: start the rasterisation of what was drawn (best effort: without PyOpenGL the
    pixels are only drawn when they are read, the same pixels later)."""
    try:
        from OpenGL import GL

        GL.glFlush()
    except Exception:  # pragma: no cover - PyOpenGL missing
        pass


class OffscreenRenderer:
    """Offscreen renderer of an ``MjModel`` into ``uint8`` RGB arrays of ``height × width × 3``.

    ``grow_framebuffer=True`` (default) raises ``model.vis.global_.offwidth/offheight`` to the
    request when the model's offscreen buffer is smaller (this mutates ``model``'s visual
    settings only).  With ``False`` a too-small buffer raises :class:`UserError` saying the fix.
    Shadows and reflections are off by default (software GL renders a 640×480 frame in a few
    ms without them).  Use as ``with OffscreenRenderer(m, 640, 480) as r: ...``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 640,
        height: int = 480,
        *,
        max_geom: int = 10000,
        grow_framebuffer: bool = True,
        shadows: bool = False,
        reflections: bool = False,
    ) -> None:
        self._ctx: Any = None
        self._con: mujoco.MjrContext | None = None
        width, height = int(width), int(height)
        if width < 1 or height < 1:
            raise UserError(f"image size must be positive, got {width}x{height}")
        if width > MAX_FRAMEBUFFER or height > MAX_FRAMEBUFFER:
            raise UserError(f"image size {width}x{height} exceeds the largest offscreen framebuffer "
                            f"ccs-mj requests ({MAX_FRAMEBUFFER}x{MAX_FRAMEBUFFER}); use a smaller --width/--height")
        vis = model.vis.global_
        if width > vis.offwidth or height > vis.offheight:
            if not grow_framebuffer:
                raise UserError(
                    f"image size {width}x{height} exceeds the model's offscreen framebuffer "
                    f"{vis.offwidth}x{vis.offheight}: render smaller, or enlarge the buffer "
                    f"(model.vis.global_.offwidth/offheight, MjSpec spec.visual.global_.offwidth/offheight, "
                    f"or <visual><global offwidth=\"{max(width, vis.offwidth)}\" "
                    f"offheight=\"{max(height, vis.offheight)}\"/></visual> in the MJCF), "
                    f"or pass grow_framebuffer=True"
                )
            vis.offwidth = max(width, vis.offwidth)
            vis.offheight = max(height, vis.offheight)
        self.model = model
        self.width, self.height = width, height
        self._ctx, self.backend = gl.create_context(vis.offwidth, vis.offheight)
        try:
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        except Exception as exc:
            self.close()
            raise UserError(f"OpenGL context ({self.backend}) could not set up MuJoCo rendering: {exc}. "
                            + gl.INSTALL_HINT) from exc
        if self._con.offWidth < width or self._con.offHeight < height:
            got = f"{self._con.offWidth}x{self._con.offHeight}"
            self.close()
            raise UserError(f"the GL driver gave a {got} offscreen framebuffer for a {width}x{height} "
                            "request; use a smaller --width/--height")
        _bilinear_skybox(model, self._con)
        self.scene = mujoco.MjvScene(model, maxgeom=int(max_geom))
        self.option = mujoco.MjvOption()
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._buf = np.empty((height, width, 3), dtype=np.uint8)

    # context management
    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Free the MuJoCo render context and the GL context (idempotent)."""
        if self._con is not None:
            try:
                if self._ctx is not None:
                    self._ctx.make_current()
                self._con.free()
            finally:
                self._con = None
        if self._ctx is not None:
            try:
                self._ctx.free()
            finally:
                self._ctx = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # scene
    def update(self, data: mujoco.MjData, camera: mujoco.MjvCamera) -> None:
        """Rebuild the scene from ``data`` (positions must be computed) seen by ``camera``."""
        mujoco.mjv_updateScene(self.model, data, self.option, None, camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)

    @property
    def free_geoms(self) -> int:
        """How many more decoration geoms fit in the scene."""
        return int(self.scene.maxgeom - self.scene.ngeom)

    def _next_geom(self) -> mujoco.MjvGeom | None:
        return decorations.next_geom(self.scene)

    # decorations (appended after :meth:`update`, before :meth:`render`)
    def add_sphere(self, center_m: np.ndarray, radius_m: float, rgba: Sequence[float], emission: float = 0.0) -> None:
        """Append a sphere (centre [m], radius [m]) to the current scene."""
        decorations.add_sphere(self.scene, center_m, radius_m, rgba, emission)

    def add_tube(self, points_m: np.ndarray, radius_m: float, rgba: Sequence[float], emission: float = 0.0) -> None:
        """Append a tube of capsules through consecutive ``points_m`` (K × 3, m)."""
        decorations.add_tube(self.scene, points_m, radius_m, rgba, emission)

    def add_polyline(self, points_m: np.ndarray, width_px: float, rgba: Sequence[float]) -> None:
        """Append a line strip (K × 3, m; NaN rows break the strip) ``width_px`` pixels wide."""
        decorations.add_polyline(self.scene, points_m, width_px, rgba)

    # pixels
    def render(self) -> np.ndarray:
        """Render the current scene; returns a new ``height × width × 3`` uint8 array (top row first)."""
        self.submit()
        return self.read()

    def submit(self) -> None:
        """Issue the GL drawing of the current scene and flush it: a software GL rasterises it in its
        own threads from here on, while the caller goes on (e.g. builds the next scene: the scene is
        read here, not by :meth:`read`)."""
        if self._con is None:
            raise RuntimeError("render() after close()")
        self._ctx.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._con)
        _flush()

    def read(self) -> np.ndarray:
        """The pixels of the last :meth:`submit` (waits for them): a new ``height × width × 3`` uint8
        array, top row first."""
        if self._con is None:
            raise RuntimeError("render() after close()")
        self._ctx.make_current()
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._con)
        return self._buf[::-1].copy()

    def project_m(self, points_m: np.ndarray) -> np.ndarray:
        """Pixel ``(column, row)`` of world points [m] (… × 3) in the last updated scene's camera.

        Uses the scene's GL camera (position, forward, up, frustum) exactly as ``mjr_render``
        sets up the perspective: the horizontal half-extent follows the image aspect ratio.
        Points behind the camera give NaN.
        """
        return cameras.project_m(self.scene, self.width, self.height, points_m)
