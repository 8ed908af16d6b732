"""Tools: the benchmark, the kernel warm-up and the joint-gain tuning rig."""
