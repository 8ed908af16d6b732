"""The base layer: errors, units, run files (atomic writes, the recorder, their names), provenance, worker counts."""
