"""Decorations drawn into an ``MjvScene`` on top of the model: tubes, lines, spheres.

:class:`Style` holds their colours and sizes; :func:`add_sphere`, :func:`add_tube` and
:func:`add_polyline` append geoms (SI metres) to a scene after ``mjv_updateScene`` (geoms
that do not fit in ``scene.maxgeom`` are dropped); :func:`arc_keep`, :func:`subsample_idx`
and :func:`polyline_ok` decimate long polylines to a bounded number of segments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

_EYE3 = np.eye(3).reshape(-1)
_ZERO3 = np.zeros(3)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_LINE = int(mujoco.mjtGeom.mjGEOM_LINE)
_CAT_DECOR = int(mujoco.mjtCatBit.mjCAT_DECOR)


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


# --- geoms appended to a scene ------------------------------------------------------------------


def next_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom | None:
    """The next free geom of ``scene`` (counted as used), or None when the scene is full."""
    s = scene
    if s.ngeom >= s.maxgeom:
        return None
    g = s.geoms[s.ngeom]
    s.ngeom += 1
    return g


def add_sphere(scene: mujoco.MjvScene, center_m: np.ndarray, radius_m: float, rgba: Sequence[float],
               emission: float = 0.0) -> None:
    """Append a sphere (centre [m], radius [m]) to ``scene``."""
    g = next_geom(scene)
    if g is None:
        return
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius_m, 0.0, 0.0]),
                        np.asarray(center_m, dtype=float), _EYE3, np.asarray(rgba, dtype=np.float32))
    g.emission = emission
    g.category = mujoco.mjtCatBit.mjCAT_DECOR


def add_tube(scene: mujoco.MjvScene, points_m: np.ndarray, radius_m: float, rgba: Sequence[float],
             emission: float = 0.0) -> None:
    """Append a tube of capsules through consecutive ``points_m`` (K × 3, m) to ``scene``."""
    pts = np.asarray(points_m, dtype=float)
    col = np.asarray(rgba, dtype=np.float32)
    if len(pts) < 2:
        return
    # Zero-length pieces are skipped (one vectorised test: np.allclose per piece cost more
    # than the GL draw of the capsule).
    keep = np.flatnonzero(np.any(np.abs(pts[1:] - pts[:-1]) > 1e-9, axis=1))
    _add_connectors(scene, _CAPSULE, radius_m, pts, keep, col, emission)


def add_polyline(scene: mujoco.MjvScene, points_m: np.ndarray, width_px: float, rgba: Sequence[float]) -> None:
    """Append a line strip (K × 3, m; NaN rows break the strip) ``width_px`` pixels wide to ``scene``."""
    pts = np.asarray(points_m, dtype=float)
    col = np.asarray(rgba, dtype=np.float32)
    if len(pts) < 2:
        return
    ok = np.all(np.isfinite(pts), axis=1)
    keep = np.flatnonzero(ok[:-1] & ok[1:])
    _add_connectors(scene, _LINE, width_px, pts, keep, col, None)


def _add_connectors(scene: mujoco.MjvScene, kind: int, size: float, pts: np.ndarray, keep: np.ndarray,
                    col: np.ndarray, emission: float | None) -> None:
    """Append connector geoms ``pts[j] → pts[j + 1]`` for ``j`` in ``keep`` (as many as fit)."""
    geoms, n, room = scene.geoms, scene.ngeom, scene.maxgeom - scene.ngeom
    for j in keep[:room]:
        g = geoms[n]
        n += 1
        mujoco.mjv_initGeom(g, kind, _ZERO3, _ZERO3, _EYE3, col)
        mujoco.mjv_connector(g, kind, size, pts[j], pts[j + 1])
        if emission is not None:
            g.emission = emission
        g.category = _CAT_DECOR
    scene.ngeom = n


# --- polyline decimation ------------------------------------------------------------------------


def subsample_idx(n: int, k: int) -> np.ndarray:
    """Up to ``k`` indices into ``range(n)``, evenly spaced (all of them when ``n <= k``)."""
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))


def arc_keep(points: np.ndarray, max_segments: int) -> np.ndarray:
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


def polyline_ok(points: np.ndarray, max_segments: int) -> np.ndarray:
    """Subsample a NaN-padded polyline to at most ``max_segments`` segments (NaN gaps kept)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    return pts[subsample_idx(len(pts), max_segments + 1)]
