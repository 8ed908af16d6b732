"""Whole-needle clearance: the tip and the inserted shaft against moving spherical obstacles.

Units: mm, s; world frame W. The needle in tissue follows the leader: the shaft lies where the
tip has been. It is kept as a polyline of the tip's past positions, one point per
``spacing_mm`` of travel (0.1 mm: the chord of an arc of curvature κ ≤ 0.02 mm⁻¹ between two
points deviates from the arc by κ·spacing²/8 < 3e-5 mm), broken where a disturbance made the
tip jump (the jump is not needle). Clearance = distance from an obstacle's surface to the
needle's surface: |centre − nearest needle point| − radius − needle radius.

Incremental, because a full-shaft check every tick costs more than the loop: each obstacle i
moves at most ``max_speed[i]`` mm/s (2πA/T for eq. 23), so a clearance d computed exactly at t0
is at least d − v_max (t − t0) later. Only shaft segments that can ever come within the
obstacle's reach (|segment − p0| ≤ r + A + needle radius + ``exact_below_mm``) are candidates,
and the exact distance to them is recomputed only when that bound falls below
``exact_below_mm``. So every shaft clearance reported below ``exact_below_mm`` is exact, and one
above it is a lower bound (never an over-estimate).
"""

from __future__ import annotations

import math

import numba
import numpy as np

EXACT_BELOW_MM = 2.0  # shaft clearances below this are exact; above it, lower bounds


def shaft_text(value: float) -> str:
    """A min shaft clearance for a table: exact below :data:`EXACT_BELOW_MM`, else "≥ 2" (a bound)."""
    if not math.isfinite(value):
        return "–" if math.isnan(value) else f"≥ {EXACT_BELOW_MM:g}"
    return f"{value:.2f}" if value < EXACT_BELOW_MM else f"≥ {EXACT_BELOW_MM:g}"


def row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norms along the last axis: ``np.linalg.norm(x, axis=-1)`` bit for bit (the same
    ``sqrt(add.reduce(x * x))``), without its per-call argument handling (the per-tick path)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


@numba.njit(cache=True, nogil=True)
def _segment_distance(cx: float, cy: float, cz: float, ax: float, ay: float, az: float, bx: float, by: float,
                      bz: float) -> float:
    """Distance from the point c to the segment a–b [mm] (the one formula; sums in the order x, y, z)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    den = abx * abx + aby * aby + abz * abz
    s = ((cx - ax) * abx + (cy - ay) * aby + (cz - az) * abz) / den if den > 0.0 else 0.0
    s = min(max(s, 0.0), 1.0)
    dx, dy, dz = ax + s * abx - cx, ay + s * aby - cy, az + s * abz - cz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.vectorize(cache=True)
def _segment_distance_v(cx: float, cy: float, cz: float, ax: float, ay: float, az: float, bx: float, by: float,
                        bz: float) -> float:
    return _segment_distance(cx, cy, cz, ax, ay, az, bx, by, bz)


def point_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to segments ``a``–``b`` (all (..., 3), broadcasting) [mm]."""
    c, a, b = (np.asarray(v, float) for v in (c, a, b))
    return _segment_distance_v(c[..., 0], c[..., 1], c[..., 2], a[..., 0], a[..., 1], a[..., 2],
                               b[..., 0], b[..., 1], b[..., 2])


@numba.njit(cache=True, nogil=True)
def _points_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (M,) of the points ``c`` (M, 3) to the one segment ``a``–``b`` (3,)."""
    out = np.empty(c.shape[0])
    for i in range(c.shape[0]):
        out[i] = _segment_distance(c[i, 0], c[i, 1], c[i, 2], a[0], a[1], a[2], b[0], b[1], b[2])
    return out


@numba.njit(cache=True, nogil=True)
def _min_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """min over the segments a[j]–b[j] (n, 3) of the distance from the point ``c`` (3,) (NaN propagates)."""
    m = math.inf
    for j in range(a.shape[0]):
        d = _segment_distance(c[0], c[1], c[2], a[j, 0], a[j, 1], a[j, 2], b[j, 0], b[j, 1], b[j, 2])
        if d != d:
            return d
        m = min(m, d)
    return m


class ShaftMonitor:
    """Tip and shaft clearance of one run, updated tick by tick (see the module docstring).

    ``p0`` (M, 3) centres of oscillation, ``radius`` (M,), ``amplitude`` (M,) and ``max_speed``
    (M,) [mm/s] of the obstacles; ``needle_radius`` [mm].
    """

    def __init__(self, p0: np.ndarray, radius: np.ndarray, amplitude: np.ndarray, max_speed: np.ndarray,
                 needle_radius: float, *, spacing_mm: float = 0.1, exact_below_mm: float = EXACT_BELOW_MM) -> None:
        self.p0 = np.asarray(p0, float).reshape(-1, 3)
        self.radius = np.asarray(radius, float).reshape(-1)
        self.reach = self.radius + np.asarray(amplitude, float).reshape(-1) + needle_radius + exact_below_mm
        self.vmax = np.asarray(max_speed, float).reshape(-1)
        self.needle_r = float(needle_radius)
        self.spacing = float(spacing_mm)
        self.exact_below = float(exact_below_mm)
        m = len(self.radius)
        self._last: np.ndarray | None = None  # last shaft point
        self._last_l: list[float] = []  # ... as floats (the per-tick distance test)
        self._seg_a: list[list[np.ndarray]] = [[] for _ in range(m)]  # candidate segments per obstacle
        self._seg_b: list[list[np.ndarray]] = [[] for _ in range(m)]
        self._arr: list[tuple[np.ndarray, np.ndarray] | None] = [None] * m  # stacked candidates (cache)
        # per obstacle, as Python floats (the per-tick bound is scalar arithmetic)
        self._d = [math.inf] * m  # centre-to-shaft distance at _t0 (or a lower bound then)
        self._t0 = [0.0] * m
        self._r, self._v = self.radius.tolist(), self.vmax.tolist()

    # -- the shaft ------------------------------------------------------------------------------

    def advance(self, tip: np.ndarray, t: float, centers: np.ndarray) -> None:
        """The tip moved to ``tip`` by insertion: extend the shaft when it travelled ``spacing``."""
        p = np.asarray(tip, float)
        pl = p.tolist()
        if self._last is None:
            self._last, self._last_l = p.copy(), pl
            return
        if math.dist(pl, self._last_l) < self.spacing:  # floats: the same distance, faster
            return
        self._add_segment(self._last, p, t, centers)
        self._last, self._last_l = p.copy(), pl

    def jump(self, before: np.ndarray, after: np.ndarray, t: float, centers: np.ndarray) -> None:
        """A disturbance moved the tip from ``before`` to ``after``: close the shaft at ``before``, restart."""
        if self._last is not None and math.dist(before, self._last) > 0.0:
            self._add_segment(self._last, np.asarray(before, float), t, centers)
        self._last = np.asarray(after, float).copy()
        self._last_l = self._last.tolist()

    def _add_segment(self, a: np.ndarray, b: np.ndarray, t: float, centers: np.ndarray) -> None:
        a, b = a.copy(), b.copy()
        near = _points_segment_distance(self.p0, a, b) <= self.reach
        if not near.any():
            return
        d_now = _points_segment_distance(np.asarray(centers, float)[near], a, b)
        for j, i in enumerate(np.flatnonzero(near)):
            self._seg_a[i].append(a)
            self._seg_b[i].append(b)
            self._arr[i] = None
            # the bound at t0 stays valid for the old segments; fold the new one in at its own time
            old = self._d[i] - self._v[i] * (t - self._t0[i])
            self._d[i] = min(old, float(d_now[j]))
            self._t0[i] = t

    # -- clearances ---------------------------------------------------------------------------

    def shaft_clearance(self, t: float, centers: np.ndarray) -> np.ndarray:
        """(M,) clearance of the shaft to each obstacle at ``centers`` (M, 3): exact below ``exact_below_mm``."""
        out = np.empty(len(self.radius))
        for i in range(len(self.radius)):
            if not self._seg_a[i]:
                out[i] = math.inf
                continue
            bound = self._d[i] - self._v[i] * (t - self._t0[i]) - self._r[i] - self.needle_r
            if bound >= self.exact_below:
                out[i] = bound
                continue
            if self._arr[i] is None:
                self._arr[i] = (np.array(self._seg_a[i]), np.array(self._seg_b[i]))
            a, b = self._arr[i]
            d = _min_segment_distance(np.asarray(centers[i], float), a, b)
            self._d[i], self._t0[i] = d, t
            out[i] = d - self._r[i] - self.needle_r
        return out

    def tip_clearance(self, tip: np.ndarray, centers: np.ndarray) -> np.ndarray:
        """(M,) clearance of the tip point to each obstacle [mm] (compiled: the per-tick path)."""
        return _tip_clearance(np.asarray(tip, float), np.asarray(centers, float), self.radius, self.needle_r)


@numba.njit(cache=True, nogil=True)
def array_min(a: np.ndarray) -> float:
    """``float(a.min(initial=inf))`` of a 1-d array (NaN propagates), without NumPy's per-call overhead."""
    m = math.inf
    for x in a:
        if x != x:
            return x
        if x < m:
            m = x
    return m


@numba.njit(cache=True, nogil=True)
def _tip_clearance(tip: np.ndarray, centers: np.ndarray, radius: np.ndarray, needle_r: float) -> np.ndarray:
    """|centre − tip| − radius − needle radius per obstacle (M,), summed x, y, z like :func:`row_norms`."""
    out = np.empty(centers.shape[0])
    for i in range(centers.shape[0]):
        dx, dy, dz = centers[i, 0] - tip[0], centers[i, 1] - tip[1], centers[i, 2] - tip[2]
        out[i] = math.sqrt(dx * dx + dy * dy + dz * dz) - radius[i] - needle_r
    return out
