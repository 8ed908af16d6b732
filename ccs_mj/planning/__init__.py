"""Motion planning for the CCS needle (paper §3, Algorithms 1-2), split the OMPL way."""
