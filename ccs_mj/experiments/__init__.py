"""Experiments: the sweep engine and shipped sweeps, Table 2, the planner, sensing and suite experiments.

``ccs_mj.experiments`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.experiments.table2`` for one release, with a DeprecationWarning.
"""

from ccs_mj import _forward_names

__getattr__ = _forward_names(__name__, __file__, "ccs_mj.experiments.table2")
