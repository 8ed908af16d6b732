"""The dynamic reference: the tissue block as a MuJoCo ``flexcomp`` (dim 3, full DOF) in its own MjModel.

The flex has the same vertices and tetrahedra as ``BlockMesh`` (``type="direct"``), the held faces'
vertices pinned to the world, MuJoCo's 3D flex elasticity (Saint Venant-Kirchhoff on linear
tetrahedra: the linear-elastic P1 problem of ``reference.fe_solve`` in the small-strain limit), its
stiffness-proportional ``damping``, lumped vertex masses of total ``density`` x volume, no gravity and
no contacts. It is stepped by MuJoCo's ``discrete`` integrator (implicit in the flex elasticity).

Supported MuJoCo versions: >= 4.0. MuJoCo 4.0.0 fixed the 3D elastic constants of non-interpolated
flexes (before it, the first Lame parameter was doubled); since 3.13 flex elasticity is integrated
implicitly only by ``integrator="discrete"``. On MuJoCo 3.x the reference refuses to build. The robot's
own model (and its Euler integrator) is separate and unchanged.

Units: the API takes mm, N, kPa, s; the MjModel is SI (m, N, Pa, kg).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ccs_mj.core.errors import UserError
from ccs_mj.needle.deformable import fem
from ccs_mj.needle.deformable.mesh import BlockMesh, block_mesh
from ccs_mj.needle.deformable.params import DeformableTissueParams

MIN_MUJOCO = (4, 0)


def _check_version() -> None:
    v = tuple(int(x) for x in mujoco.__version__.split(".")[:2])
    if v < MIN_MUJOCO:
        raise UserError(f"the flex tissue reference needs MuJoCo >= {MIN_MUJOCO[0]}.{MIN_MUJOCO[1]} (3D flex elastic "
                        f"constants and the discrete integrator), found {mujoco.__version__}: pip install -U mujoco")


def flex_xml(params: DeformableTissueParams, mesh: BlockMesh, timestep_s: float, damping_s: float) -> str:
    """The MJCF of the block as a flexcomp named ``tissue`` (vertex ``i``'s body: ``tissue_<i>``)."""
    held = mesh.face_vertices(params.held_faces)
    pts = " ".join(f"{v:.12g}" for v in (mesh.points * 1e-3).ravel())
    el = " ".join(str(int(i)) for i in mesh.tets.ravel())
    volume_m3 = float(np.prod(np.subtract(mesh.hi, mesh.lo))) * 1e-9
    return f"""<mujoco model="tissue">
  <option gravity="0 0 0" timestep="{timestep_s:.9g}" integrator="discrete"><flag energy="enable"/></option>
  <worldbody>
    <flexcomp name="tissue" type="direct" dim="3" dof="full" point="{pts}" element="{el}"
              mass="{params.density * volume_m3:.9g}" radius="{0.01 * float(np.min(mesh.spacing)) * 1e-3:.9g}">
      <contact contype="0" conaffinity="0" selfcollide="none"/>
      <edge equality="false"/>
      <elasticity young="{params.young_kpa * 1e3:.9g}" poisson="{params.poisson:.9g}" damping="{damping_s:.9g}"/>
      <pin id="{' '.join(str(int(i)) for i in held)}"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


@dataclass(frozen=True)
class FlexTissue:
    """A built flex block: ``model``, the body of each mesh vertex (``-1`` when pinned) and the mesh."""

    params: DeformableTissueParams
    mesh: BlockMesh
    model: mujoco.MjModel
    vertex_body: np.ndarray

    @classmethod
    def build(cls, params: DeformableTissueParams, mesh: BlockMesh | None = None, timestep_s: float = 2e-3,
              damping_s: float | None = None) -> FlexTissue:
        """Compile the flex of ``params`` on ``mesh`` (default ``params.flex_cells`` per axis); ``damping_s``
        overrides ``params.damping`` (a larger one settles a quasi-static solve sooner)."""
        _check_version()
        if mesh is None:
            mesh = block_mesh(params.block_min_mm, params.block_max_mm, params.flex_cells)
        damping = params.damping if damping_s is None else float(damping_s)
        model = mujoco.MjModel.from_xml_string(flex_xml(params, mesh, timestep_s, damping))
        body = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"tissue_{i}")
                         for i in range(len(mesh.points))])
        return cls(params, mesh, model, body)

    def apply_point_forces(self, data: mujoco.MjData, load_points_mm: np.ndarray, forces_n: np.ndarray) -> None:
        """Set ``data.xfrc_applied`` to point ``forces_n`` (m, 3) [N] at ``load_points_mm`` (m, 3) [mm], each
        shared among its tetrahedron's vertices by barycentric weight (the P1 consistent load; the
        share of a pinned vertex goes straight to the support)."""
        data.xfrc_applied[:] = 0.0
        f = fem.point_load_vector(self.mesh, load_points_mm, forces_n).reshape(-1, 3)
        free = self.vertex_body >= 0
        data.xfrc_applied[self.vertex_body[free], :3] = f[free]

    def displacement(self, data: mujoco.MjData) -> np.ndarray:
        """Displacement (nv, 3) [mm] of every mesh vertex (0 at pinned ones)."""
        u = np.zeros_like(self.mesh.points)
        free = self.vertex_body >= 0
        u[free] = data.xpos[self.vertex_body[free]] * 1e3 - self.mesh.points[free]
        return u

    def settle(self, load_points_mm: np.ndarray, forces_n: np.ndarray, tol_m_s: float = 1e-9,
               max_steps: int = 20000) -> tuple[np.ndarray, mujoco.MjData, int]:
        """Step from rest under constant point forces until every vertex is slower than ``tol_m_s``;
        returns the quasi-static displacement (nv, 3) [mm], the data and the steps taken. Raises
        ``RuntimeError`` if ``max_steps`` do not settle it."""
        d = mujoco.MjData(self.model)
        self.apply_point_forces(d, load_points_mm, forces_n)
        for k in range(1, max_steps + 1):
            mujoco.mj_step(self.model, d)
            if k >= 10 and float(np.max(np.abs(d.qvel))) < tol_m_s:
                return self.displacement(d), d, k
        raise RuntimeError(f"flex tissue did not settle within {max_steps} steps (max speed "
                           f"{float(np.max(np.abs(d.qvel))):.3g} m/s); raise the damping or max_steps")
