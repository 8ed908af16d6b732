"""Planners from other libraries behind the planning protocol (OMPL)."""
