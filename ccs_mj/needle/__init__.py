"""The needle: bevel-tip kinematics and the kinematic loop, tissue forces, deformable tissue (mm, s)."""
