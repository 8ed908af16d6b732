"""ccs-mj: co-simulation of a CCS steerable bevel-tip needle robot in MuJoCo."""

__version__ = "0.1.0"
