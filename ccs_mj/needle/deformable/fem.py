"""Linear elasticity on linear tetrahedra, assembled here (numpy/scipy only): the solver of the
reduced model's correction table, checked against the independent scikit-fem reference in tests.

Units: mm, N, N/mm^2 (= MPa; 1 kPa = 1e-3 N/mm^2). Degrees of freedom are interleaved per vertex
(u_x, u_y, u_z of vertex 0, then vertex 1, ...).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ccs_mj.needle.deformable.mesh import BlockMesh

_DENSE_MAX = 6000  # free dofs up to which the stiffness is factorised densely (288 MB)


def stiffness(mesh: BlockMesh, young_kpa: float, poisson: float) -> sp.csr_matrix:
    """Global stiffness matrix [N/mm] of ``mesh`` for isotropic linear elasticity."""
    E = young_kpa * 1e-3
    mu = E / (2 * (1 + poisson))
    lam = E * poisson / ((1 + poisson) * (1 - 2 * poisson))
    P = mesh.points[mesh.tets]                       # (ne, 4, 3)
    J = (P[:, 1:] - P[:, :1]).transpose(0, 2, 1)     # columns: edges from vertex 0
    vol = np.linalg.det(J) / 6.0
    Jinv = np.linalg.inv(J)
    dref = np.array([[-1.0, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    G = np.einsum("aj,ejk->eak", dref, Jinv)         # grad of shape fn a: (ne, 4, 3)
    # K_ab,ij = V (lam g_a,i g_b,j + mu g_a,j g_b,i + mu delta_ij g_a . g_b)
    Ke = (lam * np.einsum("eai,ebj->eaibj", G, G) + mu * np.einsum("eaj,ebi->eaibj", G, G)
          + mu * np.einsum("eak,ebk,ij->eaibj", G, G, np.eye(3))) * vol[:, None, None, None, None]
    dofs = (3 * mesh.tets[:, :, None] + np.arange(3)).reshape(len(mesh.tets), 12)
    rows = np.repeat(dofs, 12, axis=1).ravel()
    cols = np.tile(dofs, (1, 12)).ravel()
    n = 3 * len(mesh.points)
    return sp.coo_matrix((Ke.reshape(-1), (rows, cols)), shape=(n, n)).tocsr()


def boundary_lumped_area(mesh: BlockMesh) -> np.ndarray:
    """Lumped surface area (nv, 6) [mm^2] of each vertex on each face of the block (``FACES`` order; 0 off
    the face): a third of each boundary triangle's area goes to each of its vertices."""
    faces = np.concatenate([mesh.tets[:, [1, 2, 3]], mesh.tets[:, [0, 2, 3]],
                            mesh.tets[:, [0, 1, 3]], mesh.tets[:, [0, 1, 2]]])
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = faces[cnt[inv.ravel()] == 1]
    p = mesh.points[outer]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    ax = np.argmax(np.abs(nrm), axis=1)
    centre = p.mean(axis=1)[np.arange(len(p)), ax]
    mid = 0.5 * (np.asarray(mesh.lo) + np.asarray(mesh.hi))[ax]
    face = 2 * ax + (centre > mid)
    out = np.zeros((len(mesh.points), 6))
    np.add.at(out, (outer.ravel(), np.repeat(face, 3)), np.repeat(area / 3.0, 3))
    return out


@dataclass(frozen=True)
class HeldSolver:
    """A factorised stiffness with the held vertices' dofs prescribed: ``solve`` returns the full
    displacement (n_dofs, k) [mm] for nodal forces ``f`` (n_dofs, k) [N] and held values ``u_held``
    (n_held_dofs, k) [mm] (zero if omitted), and ``reaction`` the forces the held dofs exert [N]."""

    K: sp.csr_matrix
    free: np.ndarray
    held: np.ndarray
    lu: Callable[[np.ndarray], np.ndarray]

    def solve(self, f: np.ndarray, u_held: np.ndarray | None = None) -> np.ndarray:
        f = np.asarray(f, float).reshape(self.K.shape[0], -1)
        u = np.zeros_like(f)
        rhs = f[self.free]
        if u_held is not None:
            u[self.held] = np.asarray(u_held, float).reshape(len(self.held), -1)
            rhs = rhs - self.K[self.free][:, self.held] @ u[self.held]
        u[self.free] = self.lu(rhs)
        return u

    def reaction(self, u: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Forces [N] on the held dofs (the supports' push on the tissue) at displacement ``u``."""
        u = np.asarray(u, float).reshape(self.K.shape[0], -1)
        return (self.K @ u - np.asarray(f, float).reshape(u.shape))[self.held]


def held_solver(K: sp.csr_matrix, held_vertices: np.ndarray) -> HeldSolver:
    """Factorise ``K`` with the dofs of ``held_vertices`` prescribed."""
    held = (3 * np.asarray(held_vertices)[:, None] + np.arange(3)).ravel()
    mask = np.ones(K.shape[0], bool)
    mask[held] = False
    free = np.flatnonzero(mask)
    Kff = K[free][:, free]
    if len(free) <= _DENSE_MAX:
        # many right-hand sides (the correction table): a dense Cholesky back-substitutes them all at
        # BLAS speed, where SuperLU solves column by column
        c = sla.cho_factor(Kff.toarray())
        return HeldSolver(K, free, held, lambda b: sla.cho_solve(c, b))
    lu = spla.splu(Kff.tocsc())
    return HeldSolver(K, free, held, lu.solve)


def point_load_vector(mesh: BlockMesh, points_mm: np.ndarray, forces_n: np.ndarray) -> np.ndarray:
    """Consistent nodal forces (n_dofs,) [N] of point forces at ``points_mm``: each force is shared among
    the vertices of the tetrahedron containing its point by the barycentric weights (the P1 load)."""
    pts = np.atleast_2d(np.asarray(points_mm, float))
    fs = np.atleast_2d(np.asarray(forces_n, float))
    f = np.zeros(3 * len(mesh.points))
    for x, F in zip(pts, fs, strict=True):
        tet, w = locate(mesh, x)
        for a in range(4):
            f[3 * tet[a]:3 * tet[a] + 3] += w[a] * F
    return f


def locate(mesh: BlockMesh, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tetrahedron (4 vertex indices) containing ``x`` [mm] and the barycentric weights of ``x``."""
    lo, h = np.asarray(mesh.lo), mesh.spacing
    c = np.clip(np.floor((np.asarray(x) - lo) / h).astype(int), 0, np.asarray(mesh.cells) - 1)
    nx, ny, nz = mesh.cells
    cell = (c[0] * ny + c[1]) * nz + c[2]
    ncell = nx * ny * nz
    best = None
    for t in range(6):
        tet = mesh.tets[t * ncell + cell]
        P = mesh.points[tet]
        w = np.linalg.solve(np.vstack([P.T, np.ones(4)]), np.append(x, 1.0))
        if best is None or w.min() > best[1].min():
            best = (tet, w)
    return best
