"""Applications of the loop: assembly from a scenario, plugins, the run API, the Gym environment, progress."""
