"""Parameters of the deformable tissue block (mm, s, N, kPa; density in kg/m^3).

Defaults are for liver, linear elastic, small strain:

* shear modulus mu ~ 1.8 kPa: magnetic resonance elastography of healthy human liver reports a mean
  shear stiffness of about 2 kPa (Yin et al. 2007, Clin. Gastroenterol. Hepatol. 5:1207-1213: 2.20 kPa
  in normal livers at 60 Hz, an upper bound of the quasi-static modulus);
* Poisson's ratio nu = 0.45: soft tissue is nearly incompressible, and finite-element models of needle
  insertion commonly take nu between 0.45 and 0.49; 0.45 rather than 0.49 because linear tetrahedra lock
  volumetrically as nu -> 0.5, which would make the finite-element references too stiff at any
  resolution this project can afford;
* Young's modulus E = 2 mu (1 + nu) = 5.2 kPa (within the 5-6 kPa of the literature range above);
* density 1060 kg/m^3 (soft tissue, about water's).

The block is the scenario's workspace by default; ``held_faces`` names the faces fixed in space
(``"x-"`` is the face at ``block_min_mm[0]``, ``"x+"`` the one at ``block_max_mm[0]``, ...). The needle
enters through ``x-`` in the shipped scenarios, so the default holds the other five faces: the organ
embedded in the body, free where the needle enters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

FACES: tuple[str, ...] = ("x-", "x+", "y-", "y+", "z-", "z+")
# Resolution bound of the MuJoCo flex reference (cells per axis): a full-DOF 12^3 block has 6591 vertex
# bodies (19773 dofs) and steps at a few Hz; anything finer is a typo or a wrong unit.
FLEX_MAX_CELLS = 12
# Resolution bound of the reduced model's boundary-correction table (cells per axis of the block mesh).
TABLE_MAX_CELLS = 24


@dataclass(frozen=True)
class DeformableTissueParams:
    """One linear-elastic tissue block.

    Attributes
    ----------
    young_kpa: Young's modulus E [kPa], > 0. Default 5.2 (liver; see the module docstring).
    poisson: Poisson's ratio nu, in (-1, 0.5). Default 0.45.
    damping: stiffness-proportional (Rayleigh) damping of the flex reference [s], >= 0: the viscous
        stress is ``damping`` times the elastic stress rate (MuJoCo's ``elasticity/damping``). Default 0.01.
    density: mass density [kg/m^3], > 0. Default 1060.
    block_min_mm, block_max_mm: the block's corners in the world frame [mm]; default the scenarios'
        workspace (0, -100, -100) to (200, 100, 100).
    held_faces: the faces fixed in space, a non-empty tuple of distinct names from ``FACES``.
    kelvinlet_radius_mm: regularisation radius eps of the Kelvinlets [mm], > 0: each coupling force is
        spread over a ball of about this radius (the needle's contact, of the order of its diameter).
    table_cells: cells per axis of the mesh on which the reduced model's held-face correction is
        tabulated, 2..TABLE_MAX_CELLS.
    flex_cells: cells per axis of the MuJoCo flex reference, 1..FLEX_MAX_CELLS.
    """

    young_kpa: float = 5.2
    poisson: float = 0.45
    damping: float = 0.01
    density: float = 1060.0
    block_min_mm: tuple[float, float, float] = (0.0, -100.0, -100.0)
    block_max_mm: tuple[float, float, float] = (200.0, 100.0, 100.0)
    held_faces: tuple[str, ...] = ("x+", "y-", "y+", "z-", "z+")
    kelvinlet_radius_mm: float = 2.0
    table_cells: int = 10
    flex_cells: int = 6

    def __post_init__(self) -> None:
        def num(key: str, lo: float, hi: float, lo_open: bool, hi_open: bool, fix: str) -> float:
            v = getattr(self, key)
            if isinstance(v, bool | str | bytes) or not isinstance(v, int | float):
                raise ValueError(f"deformable tissue parameter {key!r} must be a number, got {v!r}")
            v = float(v)
            bad_lo = v <= lo if lo_open else v < lo
            bad_hi = v >= hi if hi_open else v > hi
            if not math.isfinite(v) or bad_lo or bad_hi:
                raise ValueError(f"deformable tissue parameter {key!r} = {v!r} is not physical: {fix}")
            object.__setattr__(self, key, v)
            return v

        num("young_kpa", 0.0, 1e6, True, False, "Young's modulus must be finite and > 0 kPa (liver: about 5 kPa)")
        num("poisson", -1.0, 0.5, True, True,
            "Poisson's ratio must be in (-1, 0.5); 0.5 is incompressible, which linear elasticity cannot "
            "represent (soft tissue: 0.45-0.49)")
        num("damping", 0.0, 1e3, False, False, "damping must be finite and >= 0 s")
        num("density", 0.0, 1e5, True, False, "density must be finite and > 0 kg/m^3 (soft tissue: about 1060)")
        num("kelvinlet_radius_mm", 0.0, 1e3, True, False, "the regularisation radius must be > 0 mm (about 1-3)")
        for key in ("block_min_mm", "block_max_mm"):
            v = getattr(self, key)
            try:
                t = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"deformable tissue parameter {key!r} must be 3 numbers [mm], got {v!r}") from None
            if len(t) != 3 or not all(math.isfinite(x) for x in t):
                raise ValueError(f"deformable tissue parameter {key!r} must be 3 finite numbers [mm], got {v!r}")
            object.__setattr__(self, key, t)
        if not all(a < b for a, b in zip(self.block_min_mm, self.block_max_mm, strict=True)):
            raise ValueError(f"deformable tissue block: block_min_mm {list(self.block_min_mm)} must be below "
                             f"block_max_mm {list(self.block_max_mm)} on every axis")
        faces = self.held_faces
        if isinstance(faces, str) or not all(isinstance(f, str) for f in faces):
            raise ValueError(f"deformable tissue parameter 'held_faces' must be a list of face names from "
                             f"{list(FACES)}, got {faces!r}")
        faces = tuple(faces)
        unknown = [f for f in faces if f not in FACES]
        if unknown or not faces or len(set(faces)) != len(faces):
            raise ValueError(f"deformable tissue parameter 'held_faces' = {list(faces)}: give one or more distinct "
                             f"names from {list(FACES)} (a block held nowhere has no equilibrium under a load)")
        object.__setattr__(self, "held_faces", faces)
        for key, hi in (("table_cells", TABLE_MAX_CELLS), ("flex_cells", FLEX_MAX_CELLS)):
            v = getattr(self, key)
            lo = 2 if key == "table_cells" else 1
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"deformable tissue parameter {key!r} = {v!r}: must be an integer in [{lo}, {hi}] "
                                 f"(cells per axis; {hi} is the documented maximum, see docs/tissue.md)")

    @property
    def shear_kpa(self) -> float:
        """Shear modulus mu = E / (2 (1 + nu)) [kPa]."""
        return self.young_kpa / (2.0 * (1.0 + self.poisson))

    @property
    def lame_kpa(self) -> float:
        """First Lame parameter lambda = E nu / ((1 + nu)(1 - 2 nu)) [kPa]."""
        return self.young_kpa * self.poisson / ((1.0 + self.poisson) * (1.0 - 2.0 * self.poisson))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DeformableTissueParams:
        """Build from a mapping of field names; missing fields keep their defaults.

        Raises ``ValueError`` naming an unknown key or a non-physical value and its fix.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"deformable tissue parameters must be a mapping, got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        for k in d:
            if k not in names:
                raise ValueError(f"unknown deformable tissue parameter {k!r} (expected one of {sorted(names)})")
        return cls(**dict(d))


LIVER = DeformableTissueParams()
