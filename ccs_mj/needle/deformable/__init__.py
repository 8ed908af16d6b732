"""Deformable tissue: a linear-elastic block loaded by the needle (docs/tissue.md).

* ``params``: the block and its material (``DeformableTissueParams``, liver defaults ``LIVER``);
* ``kelvinlet``: the default model, quasi-static and reduced (``KelvinletTissue``);
* ``reference``: the independent finite-element solve (scikit-fem, the ``fem`` extra);
* ``flex``: the dynamic reference, a MuJoCo flexcomp in its own MjModel (``FlexTissue``);
* ``mesh`` / ``fem``: the block's tetrahedral mesh and the linear elasticity the table is solved with.

Not yet part of the co-simulation loop: the robot sees the tissue through ``ccs_mj.needle.tissue`` only.
"""

from ccs_mj.needle.deformable.params import FACES, FLEX_MAX_CELLS, LIVER, TABLE_MAX_CELLS, DeformableTissueParams

__all__ = ["FACES", "FLEX_MAX_CELLS", "LIVER", "TABLE_MAX_CELLS", "DeformableTissueParams"]
