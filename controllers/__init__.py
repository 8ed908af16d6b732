"""Controllers: joint-space PD (low level) and chained-form full-state feedback (high level)."""
