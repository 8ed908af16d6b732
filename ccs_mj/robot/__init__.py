"""The robot: the MuJoCo plant, the joint servo and the needle's loads (SI inside MuJoCo, mm at its edge)."""
