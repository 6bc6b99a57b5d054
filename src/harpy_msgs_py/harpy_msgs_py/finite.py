"""Finiteness checks shared by the cores (numpy only, no ROS). Two contracts, two names:

- :func:`finite_float` and :func:`finite_array` *raise* ``ValueError`` naming the value: for inputs
  whose NaN or inf is the caller's error (model parameters, a planner's or estimator's inputs).
- :func:`all_finite` *tests* and never raises: for a control tick, whose caller answers bad input
  with a safe fallback command instead of an exception.

Incoming ROS messages are checked by :func:`harpy_msgs_py.convert.finite_array` instead, which raises
:class:`harpy_msgs_py.convert.MessageValidationError` carrying the rejection reason that nodes count.
"""

from __future__ import annotations

import math

import numpy as np


_SMALL_ARRAY = 64
"""Up to this many entries a Python loop over the floats checks finiteness faster than numpy's
ufunc and reduction (about 0.4 us instead of 1.8 us for the 3- to 6-vectors of a control tick)."""


def finite_float(name: str, value: float) -> float:
    """``value`` as a float; ``ValueError`` naming ``name`` if it is NaN or inf."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value}')
    return value


def finite_array(name: str, values, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``values`` as a float array (of ``shape`` when given); ``ValueError`` naming ``name`` for a
    wrong shape or any NaN or inf entry."""
    array = np.asarray(values, dtype=float)
    if shape is not None and array.shape != shape:
        raise ValueError(f'{name}: expected shape {shape}, got {array.shape}')
    if not (all(map(math.isfinite, array.ravel().tolist())) if array.size <= _SMALL_ARRAY
            else np.isfinite(array).all()):
        raise ValueError(f'{name} must be finite, contains NaN or inf: {array.tolist()}')
    return array


def all_finite(*arrays) -> bool:
    """True if every value of every array is a finite number (the largest floats included); False
    also for values that are no numbers at all (ragged or non-numeric input)."""
    isfinite = math.isfinite
    for values in arrays:
        if not (isinstance(values, np.ndarray) and values.dtype == np.float64):
            try:
                values = np.asarray(values, dtype=float)
            except (TypeError, ValueError):
                return False
        if values.size <= _SMALL_ARRAY:
            if not all(map(isfinite, values.ravel().tolist())):
                return False
        elif not np.isfinite(values).all():
            return False
    return True
