"""Errors of the graph script that the CLI reports as one line (kept free of heavy imports)."""


class GraphError(RuntimeError):
    """The graph could not start or stopped advancing."""
