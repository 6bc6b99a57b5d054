"""harpy_sim_node."""
