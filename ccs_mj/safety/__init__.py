"""Safety: the clearance supervisor and the supervised wrapper (dwell, retraction) around any commander."""
