"""Scenarios: the TOML schema, the built-in files, dotted-key overrides, the suite generator.

``ccs_mj.scenario`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.scenario.schema`` for one release, with a DeprecationWarning.
"""

from ccs_mj import _forward_names

__getattr__ = _forward_names(__name__, __file__, "ccs_mj.scenario.schema")
