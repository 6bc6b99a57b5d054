"""harpy_cp_planner."""
