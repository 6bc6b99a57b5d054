"""numba argument types of the cores' compiled kernels, given at decoration so that each kernel is
compiled (or loaded from its disk cache) when its module is imported, i.e. at node start-up, and
never on a control tick. Inputs are read-only arrays (which accept writable ones too: message
buffers and recorded data may be read-only), outputs writable ones; any layout ('A')."""

from numba import types

IN1, IN2, IN3 = (types.Array(types.float64, ndim, 'A', readonly=True) for ndim in (1, 2, 3))
"""Read-only float64 arrays of 1, 2, 3 dimensions."""
OUT1, OUT2, OUT3 = (types.Array(types.float64, ndim, 'A') for ndim in (1, 2, 3))
"""Writable float64 arrays of 1, 2, 3 dimensions."""
INDICES = types.Array(types.int64, 1, 'A', readonly=True)
FLAGS = types.Array(types.boolean, 1, 'A', readonly=True)
FLOAT, INT, BOOL = types.float64, types.int64, types.boolean
