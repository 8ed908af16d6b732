"""The truth: the environment (obstacles, target, disturbances), the clearance judge, contact episodes."""
