"""The built-in scenario files (``ccs-mj scenarios``), loaded by name."""
