"""A structured tetrahedral mesh of the tissue block (mm, world frame).

Each of the ``n^3`` hexahedral cells is split into the six Kuhn tetrahedra around its main diagonal,
so the mesh is conforming and every tetrahedron is positively oriented. The same vertices and
tetrahedra feed the reduced model's correction table, the finite-element reference and the MuJoCo
flex reference, so the two references solve the same discrete problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccs_mj.needle.deformable.params import FACES

# The six monotone paths 000 -> 111 through the cube's corners (bit 0: x, bit 1: y, bit 2: z).
_KUHN = ((0, 1, 3, 7), (0, 1, 5, 7), (0, 2, 3, 7), (0, 2, 6, 7), (0, 4, 5, 7), (0, 4, 6, 7))


@dataclass(frozen=True)
class BlockMesh:
    """Vertices ``points`` (nv, 3) [mm], tetrahedra ``tets`` (ne, 4) (vertex indices, positive volume),
    the grid shape ``cells`` (cells per axis) and the block's corners [mm]."""

    points: np.ndarray
    tets: np.ndarray
    cells: tuple[int, int, int]
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @property
    def spacing(self) -> np.ndarray:
        """Cell size per axis [mm]."""
        return (np.asarray(self.hi) - np.asarray(self.lo)) / np.asarray(self.cells)

    def face_vertices(self, faces: tuple[str, ...]) -> np.ndarray:
        """Sorted indices of the vertices on any of ``faces`` (names from ``FACES``)."""
        on = np.zeros(len(self.points), bool)
        tol = 1e-9 * float(np.max(np.subtract(self.hi, self.lo)))
        for f in faces:
            ax = FACES.index(f) // 2
            val = self.hi[ax] if f.endswith("+") else self.lo[ax]
            on |= np.abs(self.points[:, ax] - val) <= tol
        return np.flatnonzero(on)

    def grid_index(self, i: int, j: int, k: int) -> int:
        """Vertex index of grid node (i, j, k) (x slowest, z fastest)."""
        _, ny, nz = self.cells
        return (i * (ny + 1) + j) * (nz + 1) + k


def block_mesh(lo: tuple[float, float, float], hi: tuple[float, float, float],
               cells: int | tuple[int, int, int]) -> BlockMesh:
    """The Kuhn tetrahedral mesh of the box ``lo``..``hi`` [mm] with ``cells`` cells per axis."""
    n = (cells,) * 3 if isinstance(cells, int) else tuple(int(c) for c in cells)
    if min(n) < 1:
        raise ValueError(f"block mesh needs >= 1 cell per axis, got {n}")
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    axes = [np.linspace(lo_a[a], hi_a[a], n[a] + 1) for a in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    nx, ny, nz = n
    i, j, k = (g.ravel() for g in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    corners = np.empty((len(i), 8), np.int64)
    for c in range(8):
        di, dj, dk = c & 1, (c >> 1) & 1, (c >> 2) & 1
        corners[:, c] = ((i + di) * (ny + 1) + (j + dj)) * (nz + 1) + (k + dk)
    tets = np.concatenate([corners[:, list(p)] for p in _KUHN])
    d = points[tets[:, 1:]] - points[tets[:, :1]]
    neg = np.linalg.det(d) < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    return BlockMesh(points, tets, n, tuple(lo_a), tuple(hi_a))
