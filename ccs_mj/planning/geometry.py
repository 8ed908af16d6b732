"""Circular-arc geometry of planner segments (EQUATIONS.md §6).

All lengths in mm, curvature in 1/mm, angles in rad, vectors in the world frame W
(origin at the entry point, x = insertion depth). Every function broadcasts over leading
axes so that the planner can steer from many tree nodes to one point in a single call.

A segment starts at ``p`` with unit tangent ``t`` and reaches the point ``q``:

    d = q − p,  ρ = 2|t×d|/|d|²,  φ = 2·atan2(|t×d|, t·d),  L = φ/ρ
    n = (d − (t·d)t)/|·| (principal normal at p),  b = t×n (bending-plane normal)
    p(s) = p + sin(ρs)/ρ · t + (1 − cos ρs)/ρ · n,   t(s) = cos(ρs) t + sin(ρs) n
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_EPS = 1e-12


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (faster than ``np.cross`` for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a · b over the last axis."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@dataclass(frozen=True, eq=False)
class Arcs:
    """Arcs from N start states to one point (arrays with leading shape N).

    ``rho`` [1/mm], ``phi`` [rad], ``length`` [mm], ``td`` = t·d [mm] (forward iff > 0),
    ``normal`` (N,3) principal normal at the start, ``binormal`` (N,3) = t × n,
    ``end_tangent`` (N,3). Straight (t×d = 0) arcs have ρ = 0 and an arbitrary normal.
    """

    rho: np.ndarray
    phi: np.ndarray
    length: np.ndarray
    td: np.ndarray
    normal: np.ndarray
    binormal: np.ndarray
    end_tangent: np.ndarray


def steer(p: np.ndarray, t: np.ndarray, q: np.ndarray) -> Arcs:
    """The arcs tangent to ``t`` at ``p`` (…,3) that pass through ``q`` (…,3) (EQUATIONS §6)."""
    d = q - p
    dd = dot(d, d)
    td = dot(t, d)
    perp = d - td[..., None] * t
    s = np.sqrt(dot(perp, perp))  # = |t × d|
    safe = np.maximum(s, _EPS)
    rho = 2.0 * s / np.maximum(dd, _EPS)
    half = np.arctan2(s, td)
    phi = 2.0 * half
    length = np.where(s > _EPS, dd * half / safe, np.sqrt(dd))
    n = perp / safe[..., None]
    b = cross(t, n)
    dhat = d / np.sqrt(np.maximum(dd, _EPS))[..., None]
    tq = 2.0 * dot(t, dhat)[..., None] * dhat - t
    return Arcs(rho, phi, length, td, n, b, tq)


def arc_metric(P: np.ndarray, T: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ρ, t·d, L) of the arcs from nodes (N,3) to ``q`` — the cheap part of :func:`steer`."""
    d = q - P
    dd = dot(d, d)
    td = dot(T, d)
    s = np.sqrt(np.maximum(dd - td * td, 0.0))  # |t × d| for unit t
    rho = 2.0 * s / np.maximum(dd, _EPS)
    length = np.where(s > _EPS, dd * np.arctan2(s, td) / np.maximum(s, _EPS), np.sqrt(dd))
    return rho, td, length


def steer1(p: np.ndarray, t: np.ndarray, q: np.ndarray) -> tuple | None:
    """Scalar :func:`steer` for one arc: (ρ, φ, L, t·d, n, b, t_q), or None if straight/degenerate."""
    px, py, pz = p.tolist()
    tx, ty, tz = t.tolist()
    qx, qy, qz = q.tolist()
    dx, dy, dz = qx - px, qy - py, qz - pz
    dd = dx * dx + dy * dy + dz * dz
    td = tx * dx + ty * dy + tz * dz
    ex, ey, ez = dx - td * tx, dy - td * ty, dz - td * tz
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    if s <= _EPS or dd <= _EPS:
        return None
    rho = 2.0 * s / dd
    half = math.atan2(s, td)
    ex, ey, ez = ex / s, ey / s, ez / s
    b = (ty * ez - tz * ey, tz * ex - tx * ez, tx * ey - ty * ex)
    k = 2.0 * td / dd
    tq = (k * dx - tx, k * dy - ty, k * dz - tz)
    return rho, 2.0 * half, dd * half / s, td, np.array((ex, ey, ez)), np.array(b), np.array(tq)


def arc_points(p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, s: np.ndarray) -> np.ndarray:
    """Points p(s) (M,3) of one arc at arc lengths ``s`` (M,) [mm]."""
    a = rho * s
    if rho > _EPS:
        c1, c2 = np.sin(a) / rho, (1.0 - np.cos(a)) / rho
    else:
        c1, c2 = s, np.zeros_like(s)
    return p + c1[:, None] * t + c2[:, None] * n


def arc_end(p: np.ndarray, t: np.ndarray, n: np.ndarray, rho: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """(position, unit tangent) at arc length ``s`` [mm] along one arc."""
    a = rho * s
    if rho > _EPS:
        pos = p + (np.sin(a) / rho) * t + ((1.0 - np.cos(a)) / rho) * n
    else:
        pos = p + s * t
    tan = np.cos(a) * t + np.sin(a) * n
    return pos, tan / np.linalg.norm(tan)


def sinusoid_max(A: np.ndarray, B: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Exact max of A·cos(a) + B·sin(a) over a ∈ [0, φ] (φ ≤ 2π); broadcasts.

    Every linear functional u·t(s) of the tangent and every coordinate of p(s) has this
    form, so angle and workspace bounds are checked exactly, not by sampling.
    """
    end = A * np.cos(phi) + B * np.sin(phi)
    m = np.maximum(A, end)
    astar = np.mod(np.arctan2(B, A), 2.0 * np.pi)
    return np.where(astar <= phi, np.hypot(A, B), m)


def rotation_angle(b1: np.ndarray, b2: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Needle rotation Δψ = atan2(t·(b1×b2), b1·b2) [rad] from plane b1 to plane b2 about t."""
    return np.arctan2(dot(t, cross(b1, b2)), dot(b1, b2))


def tip_axes(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y_t, z_t) of the tip frame R = Rz(γ)Ry(β) whose x_t is the unit tangent ``t``."""
    sb = -t[..., 2]
    cb = np.sqrt(np.maximum(0.0, 1.0 - sb * sb))
    gamma = np.arctan2(t[..., 1], t[..., 0])
    cg, sg = np.cos(gamma), np.sin(gamma)
    y_t = np.stack([-sg, cg, np.zeros_like(cg)], axis=-1)
    z_t = np.stack([cg * sb, sg * sb, cb], axis=-1)
    return y_t, z_t


def plane_angle(t: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Stylet angle θ = atan2(n·y_t, −n·z_t) [rad] of bending direction ``n`` (EQUATIONS §6 ideal map)."""
    y_t, z_t = tip_axes(np.asarray(t, float))
    return np.arctan2(dot(n, y_t), -dot(n, z_t))
