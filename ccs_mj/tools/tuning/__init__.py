"""Joint-gain tuning: the rig and the ``ccs-mj tune`` command."""
