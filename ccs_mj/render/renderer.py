"""Offscreen MuJoCo rendering of the CCS scene and replay of run logs.

Two layers:

* :class:`OffscreenRenderer` — a context manager owning a GL context (chosen by
  :mod:`ccs_mj.render.gl`), an ``MjrContext`` and an ``MjvScene``; it is the same machinery
  as ``mujoco.Renderer`` (``mjv_updateScene`` → ``mjr_render`` → ``mjr_readPixels``), but picks
  the backend at construction time, grows the offscreen framebuffer to the requested size,
  lets callers append decoration geoms (tubes, spheres, lines; SI metres) and projects world
  points to pixels with the camera the frame was rendered with.
* :class:`RunReplay` — a run log (``log.npz`` + ``summary.json``, mm) replayed through the
  scene: joint positions (:func:`ccs_mj.model.to_si`), obstacle/target mocap bodies where
  they were, the needle shaft as a follow-the-leader tube along the tip path up to the time,
  the tracked trajectory and optional candidate trajectories as thin lines.

Units: everything public is in mm (world frame = needle frame, entry at the origin, +x
insertion, z up) except where a name ends in ``_m``; MuJoCo itself runs in metres.
Pixel coordinates are ``(column, row)`` from the top-left corner, pixel centres at integers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ccs_mj import model as ccs_model  # noqa: E402
from ccs_mj.errors import UserError  # noqa: E402
from ccs_mj.render import gl  # noqa: E402

CAMERAS = ("iso", "side", "top", "follow", "workspace")
# Geom group the replay moves geoms it replaces into (not shown by the default MjvOption).
HIDDEN_GROUP = 5
# Largest framebuffer we ask for (every GL implementation we target supports 8192).
MAX_FRAMEBUFFER = 8192
_M_PER_MM = 1.0e-3
_EYE3 = np.eye(3).reshape(-1)
_ZERO3 = np.zeros(3)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_LINE = int(mujoco.mjtGeom.mjGEOM_LINE)
_CAT_DECOR = int(mujoco.mjtCatBit.mjCAT_DECOR)


# --- the offscreen renderer ----------------------------------------------------------------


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
        s = self.scene
        if s.ngeom >= s.maxgeom:
            return None
        g = s.geoms[s.ngeom]
        s.ngeom += 1
        return g

    def add_sphere(self, center_m: np.ndarray, radius_m: float, rgba: Sequence[float], emission: float = 0.0) -> None:
        """Append a sphere (centre [m], radius [m]) to the current scene."""
        g = self._next_geom()
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius_m, 0.0, 0.0]),
                            np.asarray(center_m, dtype=float), _EYE3, np.asarray(rgba, dtype=np.float32))
        g.emission = emission
        g.category = mujoco.mjtCatBit.mjCAT_DECOR

    def add_tube(self, points_m: np.ndarray, radius_m: float, rgba: Sequence[float], emission: float = 0.0) -> None:
        """Append a tube of capsules through consecutive ``points_m`` (K × 3, m)."""
        pts = np.asarray(points_m, dtype=float)
        col = np.asarray(rgba, dtype=np.float32)
        if len(pts) < 2:
            return
        # Zero-length pieces are skipped (one vectorised test: np.allclose per piece cost more
        # than the GL draw of the capsule).
        keep = np.flatnonzero(np.any(np.abs(pts[1:] - pts[:-1]) > 1e-9, axis=1))
        capsule, decor = _CAPSULE, _CAT_DECOR
        s = self.scene
        geoms, n, room = s.geoms, s.ngeom, s.maxgeom - s.ngeom
        for j in keep[:room]:
            g = geoms[n]
            n += 1
            mujoco.mjv_initGeom(g, capsule, _ZERO3, _ZERO3, _EYE3, col)
            mujoco.mjv_connector(g, capsule, radius_m, pts[j], pts[j + 1])
            g.emission = emission
            g.category = decor
        s.ngeom = n

    def add_polyline(self, points_m: np.ndarray, width_px: float, rgba: Sequence[float]) -> None:
        """Append a line strip (K × 3, m; NaN rows break the strip) ``width_px`` pixels wide."""
        pts = np.asarray(points_m, dtype=float)
        col = np.asarray(rgba, dtype=np.float32)
        if len(pts) < 2:
            return
        ok = np.all(np.isfinite(pts), axis=1)
        keep = np.flatnonzero(ok[:-1] & ok[1:])
        line, decor = _LINE, _CAT_DECOR
        s = self.scene
        geoms, n, room = s.geoms, s.ngeom, s.maxgeom - s.ngeom
        for j in keep[:room]:
            g = geoms[n]
            n += 1
            mujoco.mjv_initGeom(g, line, _ZERO3, _ZERO3, _EYE3, col)
            mujoco.mjv_connector(g, line, width_px, pts[j], pts[j + 1])
            g.category = decor
        s.ngeom = n

    # pixels
    def render(self) -> np.ndarray:
        """Render the current scene; returns a new ``height × width × 3`` uint8 array (top row first)."""
        if self._con is None:
            raise RuntimeError("render() after close()")
        self._ctx.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._con)
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._con)
        return self._buf[::-1].copy()

    def project_m(self, points_m: np.ndarray) -> np.ndarray:
        """Pixel ``(column, row)`` of world points [m] (… × 3) in the last updated scene's camera.

        Uses the scene's GL camera (position, forward, up, frustum) exactly as ``mjr_render``
        sets up the perspective: the horizontal half-extent follows the image aspect ratio.
        Points behind the camera give NaN.
        """
        cams = self.scene.camera
        pos = 0.5 * (np.asarray(cams[0].pos) + np.asarray(cams[1].pos))
        fwd = np.asarray(cams[0].forward, dtype=float)
        up = np.asarray(cams[0].up, dtype=float)
        right = np.cross(fwd, up)
        c = cams[0]
        near, top, bottom = float(c.frustum_near), float(c.frustum_top), float(c.frustum_bottom)
        half_h = 0.5 * (top - bottom)
        half_w = half_h * self.width / self.height
        rel = np.asarray(points_m, dtype=float) - pos
        x, y, z = rel @ right, rel @ up, rel @ fwd
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (x * near / z - float(c.frustum_center)) / half_w
            v = (y * near / z - 0.5 * (top + bottom)) / half_h
        col = 0.5 * (u + 1.0) * self.width - 0.5
        row = 0.5 * (1.0 - v) * self.height - 0.5
        out = np.stack([col, row], axis=-1)
        out[z <= 0] = np.nan
        return out


# --- run data -------------------------------------------------------------------------------


def _arr(log: dict[str, np.ndarray], key: str, shape_tail: tuple[int, ...], n: int | None,
         required: bool = True) -> np.ndarray | None:
    if key not in log:
        if required:
            raise UserError(f"run log has no '{key}' array (got {', '.join(sorted(log))}); "
                            "was it written by 'ccs-mj run'?")
        return None
    a = np.asarray(log[key], dtype=float)
    if n is not None and a.shape[:1] != (n,):
        raise UserError(f"run log '{key}' has {a.shape[0] if a.ndim else 0} rows, expected {n} (one per 't')")
    if tuple(a.shape[1:1 + len(shape_tail)]) != shape_tail:
        raise UserError(f"run log '{key}' has shape {a.shape}, expected (N, {', '.join(map(str, shape_tail))})")
    return a


@dataclass(frozen=True, eq=False)
class RunData:
    """The parts of a run log the renderer uses (mm, s, rad; world = needle frame).

    ``t`` (N) [s]; ``tip`` (N×3) [mm]; ``joints`` (N×3) ``[s mm, δ mm, θ rad]``;
    ``target`` (N×3) [mm]; ``obstacles`` (N×M×3) [mm]; ``obstacle_radius`` (M) [mm];
    ``desired`` (N×3, NaN where none) [mm] or None; ``replan_t`` (R) [s].
    """

    t: np.ndarray
    tip: np.ndarray
    joints: np.ndarray
    target: np.ndarray
    obstacles: np.ndarray
    obstacle_radius: np.ndarray
    desired: np.ndarray | None = None
    replan_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    summary: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_log(cls, log: dict[str, np.ndarray], summary: dict[str, Any] | None = None) -> RunData:
        """Validate and wrap a ``load_log`` result; UserError names the bad array."""
        t = _arr(log, "t", (), None)
        if t.ndim != 1 or t.size == 0:
            raise UserError(f"run log 't' must be a non-empty 1-D array, got shape {t.shape}")
        if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
            raise UserError("run log 't' must be finite and non-decreasing")
        n = t.size
        tip = _arr(log, "tip", (), n)
        if tip.ndim != 2 or tip.shape[1] < 3:
            raise UserError(f"run log 'tip' has shape {tip.shape}, expected (N, 5): x, y, z [mm], beta, gamma")
        obstacles = _arr(log, "obstacles", (), n)
        if obstacles.ndim != 3 or obstacles.shape[2] != 3:
            raise UserError(f"run log 'obstacles' has shape {obstacles.shape}, expected (N, M, 3)")
        radius = np.asarray(log.get("obstacle_radius", np.zeros(obstacles.shape[1])), dtype=float).reshape(-1)
        if radius.size != obstacles.shape[1]:
            raise UserError(f"run log 'obstacle_radius' has {radius.size} values for {obstacles.shape[1]} obstacles")
        desired = _arr(log, "desired", (3,), n, required=False)
        if desired is not None and not np.any(np.isfinite(desired)):
            desired = None
        replan = np.asarray(log.get("replan_t", np.zeros(0)), dtype=float).reshape(-1)
        return cls(t=t, tip=tip[:, :3].copy(), joints=_arr(log, "joints", (3,), n),
                   target=_arr(log, "target", (3,), n), obstacles=obstacles, obstacle_radius=radius,
                   desired=desired, replan_t=replan[np.isfinite(replan)], summary=dict(summary or {}))

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def index_at(self, time_s: float | np.ndarray) -> np.ndarray | int:
        """Index of the last sample at or before ``time_s`` (clipped to the log)."""
        i = np.searchsorted(self.t, time_s, side="right") - 1
        return np.clip(i, 0, self.n - 1)

    def tracking_error(self) -> np.ndarray | None:
        """|tip − desired| per sample [mm] (NaN where no desired point), or None (computed once)."""
        return self._tracking_error

    @cached_property
    def _tracking_error(self) -> np.ndarray | None:
        if self.desired is None:
            return None
        return np.linalg.norm(self.tip - self.desired, axis=1)

    def replans_until(self, time_s: float) -> int:
        """Number of successful replans at or before ``time_s``."""
        return int(np.count_nonzero(self.replan_t <= time_s))


def load_run(run_dir: os.PathLike | str) -> RunData:
    """Read and validate a run directory (``log.npz`` + optional ``summary.json``)."""
    from ccs_mj.runlog import load_log

    log, summary = load_log(run_dir)
    return RunData.from_log(log, summary)


Tracked = list[tuple[float, np.ndarray]]  # (switch time [s], points P×3 [mm]) in time order


def load_trajectories(run_dir: os.PathLike | str) -> tuple[Tracked | None, np.ndarray | None]:
    """Optional trajectories of a closed-loop run dir: ``(tracked, candidates K×P×3 mm)``.

    ``trajectories.json`` (written by the closed loop): ``tracked`` — a list of trajectories
    with ``t_switch`` [s] and arc ``segments`` (each tracked from its switch time on) — and
    ``preop_candidates`` (segments).  ``trajectories.npz``: ``trajectory`` (or ``tracked`` /
    ``desired_path``, P×3 mm, tracked for the whole run) and ``candidates`` (K×P×3, NaN-padded).
    Missing files or keys give None; a malformed file raises UserError.
    """
    from pathlib import Path

    from ccs_mj.render.paths import padded, trajectory_points

    run_dir = Path(run_dir)
    js, nz = run_dir / "trajectories.json", run_dir / "trajectories.npz"
    if js.is_file():
        import json

        try:
            d = json.loads(js.read_text())
            tracked = [(float(tr.get("t_switch", 0.0)), trajectory_points(tr)) for tr in d.get("tracked", [])]
            cands = [trajectory_points(tr) for tr in d.get("preop_candidates", []) if tr.get("valid", True)]
        except (ValueError, AttributeError, TypeError) as exc:
            raise UserError(f"{js} is malformed ({exc})") from exc
        tracked = sorted((t, p) for t, p in tracked if len(p) > 1) if tracked else None
        return tracked or None, padded(cands) if cands else None
    if nz.is_file():
        with np.load(nz) as z:
            traj = next((np.asarray(z[k], float) for k in ("trajectory", "tracked", "desired_path") if k in z.files),
                        None)
            cand = np.asarray(z["candidates"], float) if "candidates" in z.files else None
        return ([(-math.inf, traj.reshape(-1, 3))] if traj is not None else None), cand
    return None, None


# --- drawing style, cameras --------------------------------------------------------------------


@dataclass(frozen=True)
class Style:
    """Colours (RGBA 0-1) and sizes of the decorations.

    Sizes ``None`` mean "automatic": the true needle radius or ``*_px`` pixels at the
    camera's distance from the workspace, whichever is larger (a 0.43 mm needle is well under
    a pixel in a workspace-wide view).
    """

    tip_rgba: tuple[float, float, float, float] = (1.0, 0.85, 0.1, 1.0)
    tip_emission: float = 0.6
    tip_radius_mm: float | None = None
    tip_px: float = 3.0
    shaft_rgba: tuple[float, float, float, float] = (0.88, 0.88, 0.95, 1.0)
    shaft_radius_mm: float | None = None
    shaft_px: float = 0.9
    cannula_rgba: tuple[float, float, float, float] = (0.75, 0.75, 0.82, 1.0)
    desired_rgba: tuple[float, float, float, float] = (0.1, 0.95, 1.0, 1.0)
    trajectory_rgba: tuple[float, float, float, float] = (0.25, 0.5, 1.0, 0.9)
    candidate_rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.85, 0.55)
    line_px: float = 2.0
    candidate_px: float = 1.0
    target_min_px: float = 4.0
    max_shaft_segments: int = 40  # capsules; the needle bends gently, 40 look smooth even up close
    max_line_segments: int = 100
    max_candidate_segments: int = 40
    max_candidates: int = 60
    # The scene's floor lies 0.85 m under the table top and only shows as a dark band below
    # it, but software GL pays about a third of a frame for it (an infinite plane is drawn as
    # a grid of quads): "none" (default) hides it, so the sky gradient fills the background;
    # "plain" draws it untextured; "textured" keeps the checker (costs as much as the rest).
    floor: str = "none"
    floor_rgba: tuple[float, float, float, float] = (0.17, 0.19, 0.22, 1.0)


def _fixed_camera(model: mujoco.MjModel, name: str) -> mujoco.MjvCamera:
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        raise UserError(f"the scene has no camera named {name!r}; use one of {', '.join(CAMERAS)}")
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cid
    return cam


@dataclass
class FollowCamera:
    """Free camera looking at the needle tip from a fixed direction (distance m, angles deg)."""

    distance_m: float = 0.09
    azimuth_deg: float = 120.0
    elevation_deg: float = -22.0

    def camera(self, lookat_m: np.ndarray) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = lookat_m
        cam.distance = self.distance_m
        cam.azimuth = self.azimuth_deg
        cam.elevation = self.elevation_deg
        return cam


# Free camera framing the 200 mm tissue workspace (x in [0, 200] mm), for figures and videos.
WORKSPACE_LOOKAT_M = np.array([0.095, 0.0, 0.0])
WORKSPACE_VIEW = FollowCamera(distance_m=0.30, azimuth_deg=105.0, elevation_deg=-38.0)


def check_camera(camera: str) -> str:
    """Validate a camera preset name (UserError listing the choices)."""
    if camera not in CAMERAS:
        raise UserError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    return camera


def _subsample_idx(n: int, k: int) -> np.ndarray:
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))


def _arc_keep(points: np.ndarray, max_segments: int) -> np.ndarray:
    """Indices of ``points`` spaced evenly in arc length (first and last kept)."""
    n = len(points)
    if n <= 2:
        return np.arange(n)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    step[~np.isfinite(step)] = 0.0
    s = np.concatenate([[0.0], np.cumsum(step)])
    if s[-1] <= 0:
        return np.array([0, n - 1])
    marks = np.linspace(0.0, s[-1], max_segments + 1)
    idx = np.searchsorted(s, marks, side="left").clip(0, n - 1)
    return np.unique(np.concatenate([[0], idx, [n - 1]]))


def _polyline_ok(points: np.ndarray, max_segments: int) -> np.ndarray:
    """Subsample a NaN-padded polyline to at most ``max_segments`` segments (NaN gaps kept)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    return pts[_subsample_idx(len(pts), max_segments + 1)]


# --- replay -----------------------------------------------------------------------------------


class RunReplay:
    """A run log replayed through the MuJoCo scene, frame by frame.

    ``trajectory`` (P×3 mm, or a time-ordered list of ``(t_switch s, P×3 mm)``: the one
    switched to last before the frame time) is drawn whole as a thin line (being tracked);
    the logged ``desired`` history up to the frame time as a brighter line; ``candidates``
    (K×P×3 mm, NaN-padded) as faint thin lines.  ``camera`` is one of :data:`CAMERAS`;
    ``msaa`` is the offscreen multisampling (0 = off, fastest on software GL; 4 = smoother).
    """

    def __init__(
        self,
        run: RunData,
        renderer_size: tuple[int, int] = (640, 480),
        camera: str = "iso",
        *,
        trajectory: np.ndarray | Tracked | None = None,
        candidates: np.ndarray | None = None,
        style: Style | None = None,
        follow: FollowCamera | None = None,
        msaa: int = 0,
    ) -> None:
        self.run = run
        self.style = style or Style()
        self.camera_name = check_camera(camera)
        self.follow = follow or FollowCamera()
        s = run.summary
        needle_d = float(s.get("needle_diameter_mm") or 0.432)
        target_r = float(s.get("target_radius_mm") or s.get("target_tolerance_mm") or 1.0)
        radii = np.where(run.obstacle_radius > 0, run.obstacle_radius, 1.0)
        obstacles0 = [(run.obstacles[0, i], float(radii[i])) for i in range(run.obstacles.shape[1])]
        target0 = run.target[0] if np.all(np.isfinite(run.target[0])) else np.zeros(3)
        self.sim = ccs_model.build_model(obstacles0, target0, target_r, needle_d)
        m = self.sim.model
        self._needle_r_m = 0.5 * needle_d * _M_PER_MM
        self._target_r_m = target_r * _M_PER_MM
        # The robot's straight cannula tube would poke straight through the tissue; the shaft
        # is drawn instead (straight from the cannula carriage to the entry, then the tip path).
        self._cannula_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "cannula_tube")
        for name in ("cannula_tube", "tip_geom"):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid >= 0:
                m.geom_group[gid] = HIDDEN_GROUP
        self._target_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target_geom")
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if self.style.floor not in ("plain", "textured", "none"):
            raise UserError(f"Style.floor must be 'plain', 'textured' or 'none', got {self.style.floor!r}")
        if floor >= 0 and self.style.floor == "plain":
            m.geom_matid[floor] = -1
            m.geom_rgba[floor] = self.style.floor_rgba
        elif floor >= 0 and self.style.floor == "none":
            m.geom_group[floor] = HIDDEN_GROUP
        # Render-speed settings of this (private) model copy: software GL pays per triangle
        # and per sample; a 16x8 capsule mesh and no MSAA keep a frame at a few ms.
        m.vis.quality.offsamples = int(msaa)
        m.vis.quality.numslices = 16
        m.vis.quality.numstacks = 8
        # Shadows stay off: a token shadow map instead of the scene's 4096² one (64 MB, about
        # 0.1 s of context set-up), and an offscreen buffer of exactly the frame size (the
        # scene asks for 1280×960; every frame clears the whole buffer).
        m.vis.quality.shadowsize = 16
        w, h = renderer_size
        m.vis.global_.offwidth, m.vis.global_.offheight = int(w), int(h)
        self.renderer = OffscreenRenderer(m, w, h)
        self._fixed = None if camera in ("follow", "workspace") else _fixed_camera(m, camera)
        # Precomputed decimations (indices into the log).
        self._shaft_keep = _arc_keep(run.tip, self.style.max_shaft_segments)
        self._desired_keep = (None if run.desired is None
                              else _subsample_idx(run.n, 4 * self.style.max_line_segments))
        if trajectory is None:
            self.tracked: Tracked = []
        elif isinstance(trajectory, np.ndarray):
            self.tracked = [(-math.inf, _polyline_ok(trajectory, self.style.max_line_segments))]
        else:
            self.tracked = sorted((float(t), _polyline_ok(p, self.style.max_line_segments)) for t, p in trajectory)
        self._tracked_t = np.array([t for t, _ in self.tracked])
        self.candidates = self._prep_candidates(candidates)
        self._px_m: float | None = None

    def _prep_candidates(self, candidates: np.ndarray | None) -> list[np.ndarray]:
        if candidates is None:
            return []
        c = np.asarray(candidates, float)
        if c.ndim == 2:
            c = c[None]
        if c.ndim != 3 or c.shape[2] != 3:
            raise UserError(f"candidates must be K x P x 3 (mm), got shape {c.shape}")
        c = c[: self.style.max_candidates]
        return [_polyline_ok(k, self.style.max_candidate_segments) for k in c]

    # context management
    def __enter__(self) -> RunReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.renderer.close()

    # state
    def pose(self, i: int) -> None:
        """Put the robot, obstacles, target and tip marker where they were at sample ``i``."""
        run, sim = self.run, self.sim
        d = sim.data
        q = run.joints[i]
        d.qpos[sim.qpos_adr] = ccs_model.to_si(np.where(np.isfinite(q), q, 0.0))  # NaN (partial log) -> home
        obs = run.obstacles[i]
        ccs_model.set_mocap(sim, tip_mm=run.tip[i] if np.all(np.isfinite(run.tip[i])) else None,
                            obstacles_mm=obs if obs.size and np.all(np.isfinite(obs)) else None,
                            target_mm=run.target[i] if np.all(np.isfinite(run.target[i])) else None)
        mujoco.mj_kinematics(sim.model, d)
        mujoco.mj_camlight(sim.model, d)

    def camera(self, i: int) -> mujoco.MjvCamera:
        """The MjvCamera of sample ``i`` (fixed preset, or the free follow camera)."""
        if self._fixed is not None:
            return self._fixed
        if self.camera_name == "workspace":
            return WORKSPACE_VIEW.camera(WORKSPACE_LOOKAT_M)
        return self.follow.camera(self.run.tip[i] * _M_PER_MM)

    def _pixel_m(self) -> float:
        """World size [m] of a pixel at the camera's distance from the workspace.

        Computed from the camera pose and fovy (needs :meth:`pose` first); fixed cameras
        measure from the midpoint of entry and initial target, the follow camera from the tip.
        """
        if self._px_m is not None and self.camera_name != "follow":
            return self._px_m
        m, d = self.sim.model, self.sim.data
        if self.camera_name == "workspace":
            dist, fovy = WORKSPACE_VIEW.distance_m, float(m.vis.global_.fovy)
        elif self._fixed is None:
            dist, fovy = self.follow.distance_m, float(m.vis.global_.fovy)
        else:
            cid = self._fixed.fixedcamid
            mid = 0.5 * (self.run.tip[0] + self.run.target[0]) * _M_PER_MM
            if not np.all(np.isfinite(mid)):
                mid = np.array([0.1, 0.0, 0.0])
            dist, fovy = float(np.linalg.norm(d.cam_xpos[cid] - mid)), float(m.cam_fovy[cid])
        self._px_m = 2.0 * dist * math.tan(math.radians(fovy) / 2.0) / self.renderer.height
        return self._px_m

    def tip_radius_m(self) -> float:
        st = self.style
        if st.tip_radius_mm is not None:
            return st.tip_radius_mm * _M_PER_MM
        return max(1.5 * self._needle_r_m, st.tip_px * self._pixel_m())

    def shaft_radius_m(self) -> float:
        st = self.style
        if st.shaft_radius_mm is not None:
            return st.shaft_radius_mm * _M_PER_MM
        return max(self._needle_r_m, st.shaft_px * self._pixel_m())

    def decorate(self, i: int) -> None:
        """Append the shaft, lines and tip marker of sample ``i`` to the renderer's scene."""
        r, run, st = self.renderer, self.run, self.style
        shaft_r = self.shaft_radius_m()
        # Straight cannula from the carriage to the entry point, while it is outside.
        entry = run.tip[0] * _M_PER_MM
        if self._cannula_geom >= 0:
            d = self.sim.data
            half = d.geom_xmat[self._cannula_geom].reshape(3, 3)[:, 2] * self.sim.model.geom_size[self._cannula_geom, 1]
            c = d.geom_xpos[self._cannula_geom]
            start = c - half if (c - half)[0] < (c + half)[0] else c + half  # rear end (insertion is +x)
            if start[0] < entry[0]:
                r.add_tube(np.stack([start, entry]), shaft_r, st.cannula_rgba)
        # Follow-the-leader shaft: the tip path up to now.
        keep = self._shaft_keep[: np.searchsorted(self._shaft_keep, i, side="right")]
        path = np.vstack([run.tip[keep], run.tip[i:i + 1]]) * _M_PER_MM
        r.add_tube(path, shaft_r, st.shaft_rgba)
        # Candidate and tracked trajectories.
        for c in self.candidates:
            r.add_polyline(c * _M_PER_MM, st.candidate_px, st.candidate_rgba)
        if self.tracked:
            k = int(np.searchsorted(self._tracked_t, run.t[i], side="right")) - 1
            if k >= 0:
                r.add_polyline(self.tracked[k][1] * _M_PER_MM, st.line_px, st.trajectory_rgba)
        if run.desired is not None and self._desired_keep is not None:
            k = self._desired_keep[: np.searchsorted(self._desired_keep, i, side="right")]
            hist = np.vstack([run.desired[k], run.desired[i:i + 1]])
            if len(hist) > st.max_line_segments:
                hist = hist[_subsample_idx(len(hist), st.max_line_segments)]
            r.add_polyline(hist * _M_PER_MM, st.line_px, st.desired_rgba)
            if np.all(np.isfinite(run.desired[i])):
                r.add_sphere(run.desired[i] * _M_PER_MM, 0.6 * self.tip_radius_m(), st.desired_rgba, 0.4)
        r.add_sphere(run.tip[i] * _M_PER_MM, self.tip_radius_m(), st.tip_rgba, st.tip_emission)

    def frame(self, i: int) -> np.ndarray:
        """Render sample ``i`` (H×W×3 uint8, no HUD)."""
        self.pose(i)
        self._grow_target()
        self.renderer.update(self.sim.data, self.camera(i))
        self.decorate(i)
        return self.renderer.render()

    def _grow_target(self) -> None:
        if self._target_geom < 0:
            return
        r = max(self._target_r_m, self.style.target_min_px * self._pixel_m())
        self.sim.model.geom_size[self._target_geom, 0] = r
        self.sim.model.geom_rbound[self._target_geom] = r

    def project_mm(self, points_mm: np.ndarray) -> np.ndarray:
        """Pixel ``(column, row)`` of world points [mm] in the last rendered frame's camera."""
        return self.renderer.project_m(np.asarray(points_mm, float) * _M_PER_MM)


def frame_times(t0: float, t1: float, n_frames: int) -> np.ndarray:
    """Evenly spaced frame times [s] from ``t0`` to ``t1`` inclusive (one frame: ``t1``)."""
    if n_frames <= 1:
        return np.array([t1], dtype=float)
    return np.linspace(t0, t1, n_frames)


def n_frames_for(duration_s: float, fps: float) -> int:
    """Frames of a ``duration_s`` video at ``fps`` (at least 1)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise UserError(f"video duration must be > 0 s, got {duration_s!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise UserError(f"fps must be > 0, got {fps!r}")
    return max(1, int(round(duration_s * fps)))
