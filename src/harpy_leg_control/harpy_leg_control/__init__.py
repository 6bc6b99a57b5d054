"""harpy_leg_control."""
