"""harpy_bringup."""
