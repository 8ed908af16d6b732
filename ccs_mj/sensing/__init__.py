"""What is measured and estimated: imaging, the tip EKF, obstacle-motion estimation, the sensed world model.

``ccs_mj.sensing`` was one module until its layer became this folder; its names are
forwarded to ``ccs_mj.sensing.sensing`` for one release, with a DeprecationWarning.
"""

from ccs_mj import _forward_names

__getattr__ = _forward_names(__name__, __file__, "ccs_mj.sensing.sensing")
