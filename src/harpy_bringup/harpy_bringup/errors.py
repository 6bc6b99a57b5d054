"""Errors of the graph script and the studies that the CLI reports as one line (kept free of heavy
imports)."""


class GraphError(RuntimeError):
    """The graph could not start or stopped advancing."""


class StudyError(ValueError):
    """A study cannot run as asked (e.g. options the direct loop does not have)."""
