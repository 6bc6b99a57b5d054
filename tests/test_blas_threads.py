"""limit_blas_threads: numpy's and scipy's OpenBLAS on the threads asked for, undone on request."""

from __future__ import annotations

import numpy  # noqa: F401  (loads numpy's OpenBLAS, which these tests limit)
import pytest
import scipy.linalg  # noqa: F401  (and scipy's)

from harpy_msgs_py.blas_threads import limit_blas_threads
from ros_helpers import blas_thread_counts


def test_blas_runs_on_the_threads_asked_for_until_restored():
    before = blas_thread_counts()
    assert len(before) >= 2                             # numpy's and scipy's OpenBLAS
    limit = limit_blas_threads(1)
    try:
        assert blas_thread_counts() == (1,) * len(before)
    finally:
        limit.restore_original_limits()
    assert blas_thread_counts() == before


def test_zero_blas_threads_leaves_the_libraries_alone_and_a_negative_count_is_refused():
    before = blas_thread_counts()
    assert limit_blas_threads(0) is None
    assert blas_thread_counts() == before
    with pytest.raises(ValueError, match='blas_threads'):
        limit_blas_threads(-1)
