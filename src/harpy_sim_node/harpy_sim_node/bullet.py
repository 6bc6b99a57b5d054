"""The pybullet module, imported once without the build-time banner it prints on the C stderr (so
command-line output stays clean; errors raised by the import still propagate)."""

from __future__ import annotations

import os


def _import_pybullet():
    """Import pybullet with the C stderr sent to /dev/null meanwhile."""
    saved = os.dup(2)
    try:
        with open(os.devnull, 'w') as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet as module
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return module


pybullet = _import_pybullet()
