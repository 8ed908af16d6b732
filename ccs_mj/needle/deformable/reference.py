"""The independent finite-element reference: linear elasticity on the block's tetrahedral mesh,
solved with scikit-fem (optional extra ``fem``: ``pip install 'ccs-mj[fem]'``).

Linear (P1) or quadratic (P2) tetrahedra on ``BlockMesh``; the held faces are fixed (u = 0), the
others traction-free; point forces enter as consistent nodal loads (each basis function's value at the
load point times the force). Units: mm, N, N/mm^2 inside; results in mm and N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccs_mj.core.errors import UserError
from ccs_mj.needle.deformable.mesh import BlockMesh, block_mesh
from ccs_mj.needle.deformable.params import FACES, DeformableTissueParams


def _skfem():
    try:
        import skfem
        from skfem.models.elasticity import lame_parameters, linear_elasticity
    except ImportError:
        raise UserError("the finite-element tissue reference needs scikit-fem: pip install 'ccs-mj[fem]'") from None
    return skfem, linear_elasticity, lame_parameters


@dataclass(frozen=True)
class FESolution:
    """A solved load case: displacement ``displacement(points)`` [mm], the nodal ``reaction_n`` at the held
    faces (sum of the supports' forces on the tissue, (3,) [N]) and the mesh."""

    mesh: BlockMesh
    basis: object
    u: np.ndarray

    reaction_n: np.ndarray

    def displacement(self, points_mm: np.ndarray) -> np.ndarray:
        """Displacement (n, 3) [mm] at ``points_mm`` (n, 3) [mm] (inside the block)."""
        pts = np.atleast_2d(np.asarray(points_mm, float))
        return np.array([self.basis.probes(x[:, None]) @ self.u for x in pts])

    def nodal_displacement(self) -> np.ndarray:
        """Displacement (nv, 3) [mm] at the mesh vertices."""
        return self.u[self.basis.nodal_dofs].T


def fe_solve(params: DeformableTissueParams, load_points_mm: np.ndarray, forces_n: np.ndarray,
             cells: int | None = None, order: int = 1, mesh: BlockMesh | None = None) -> FESolution:
    """Solve the block of ``params`` under point ``forces_n`` (m, 3) [N] at ``load_points_mm`` (m, 3) [mm].

    ``mesh`` (default: ``block_mesh`` of ``cells`` per axis, default ``params.flex_cells``); ``order`` 1
    (linear tetrahedra, the flex reference's discretisation) or 2 (quadratic, for converged solutions).
    """
    skfem, linear_elasticity, lame_parameters = _skfem()
    if mesh is None:
        mesh = block_mesh(params.block_min_mm, params.block_max_mm, cells or params.flex_cells)
    el = {1: skfem.ElementTetP1, 2: skfem.ElementTetP2}[order]()
    m = skfem.MeshTet(np.ascontiguousarray(mesh.points.T), np.ascontiguousarray(mesh.tets.T))
    ib = skfem.Basis(m, skfem.ElementVector(el))
    K = skfem.asm(linear_elasticity(*lame_parameters(params.young_kpa * 1e-3, params.poisson)), ib)
    lo, hi = np.asarray(mesh.lo), np.asarray(mesh.hi)
    tol = 1e-9 * float(np.max(hi - lo))

    def held(x: np.ndarray) -> np.ndarray:
        on = np.zeros(x.shape[1:], bool)
        for f in params.held_faces:
            ax = FACES.index(f) // 2
            on |= np.abs(x[ax] - (hi[ax] if f.endswith("+") else lo[ax])) <= tol
        return on

    D = ib.get_dofs(held).all()
    f = np.zeros(ib.N)
    for y, F in zip(np.atleast_2d(load_points_mm), np.atleast_2d(forces_n), strict=True):
        f += ib.probes(np.asarray(y, float)[:, None]).T @ np.asarray(F, float)
    u = skfem.solve(*skfem.condense(K, f, D=D))
    r = (K @ u - f)[D]
    comp = np.zeros(ib.N, int)
    comp[ib.nodal_dofs] = np.arange(3)[:, None]
    if order == 2:
        comp[ib.edge_dofs] = np.arange(3)[:, None]
    reaction = np.array([r[comp[D] == j].sum() for j in range(3)])
    return FESolution(mesh, ib, u, reaction)
