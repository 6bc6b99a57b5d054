"""Finiteness checks: the raising pair names the value and the shape, the test never raises."""

import math

import numpy as np
import pytest

from harpy_msgs_py.finite import all_finite, finite_array, finite_float


def test_finite_float_and_array_raise_naming_the_value():
    assert finite_float('x', 2) == 2.0 and isinstance(finite_float('x', np.float32(1.5)), float)
    with pytest.raises(ValueError, match='thrust must be finite'):
        finite_float('thrust', math.nan)
    np.testing.assert_array_equal(finite_array('p', [1, 2, 3], (3,)), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match='p: expected shape'):
        finite_array('p', [1.0, 2.0], (3,))
    with pytest.raises(ValueError, match='p must be finite'):
        finite_array('p', [1.0, math.inf])


def test_all_finite_tests_without_raising():
    assert all_finite(np.zeros(3), [1.0, 2.0])
    assert not all_finite(np.zeros(3), [math.nan])
    assert not all_finite([math.inf, -math.inf])   # inf - inf would be nan; |inf| + |inf| is inf
    assert not all_finite(['a'])
    assert not all_finite([[1.0], [1.0, 2.0]])     # ragged
    largest = np.finfo(float).max
    assert all_finite(np.full(6, largest), [-largest, largest])     # finite, though their sum is not
    for size in (6, 65, 1000):                      # checked in Python and, beyond 64, by numpy
        values = np.zeros((size, 3))
        values[-1, -1] = math.nan
        assert all_finite(values[:-1]) and not all_finite(np.zeros(2), values)


def test_finite_array_checks_every_entry_of_small_and_large_arrays():
    # Small arrays are checked entry by entry in Python, large ones by numpy: both must catch a
    # single NaN or inf anywhere (any shape) and accept the largest finite floats.
    for size in (3, 6, 64, 65, 1000):
        values = np.full((size, 2), np.finfo(float).max)
        assert finite_array('v', values, (size, 2)) is not None
        for bad in (math.nan, math.inf, -math.inf):
            for index in (0, size // 2, size - 1):
                corrupted = values.copy()
                corrupted[index, 1] = bad
                with pytest.raises(ValueError, match='v must be finite'):
                    finite_array('v', corrupted)
