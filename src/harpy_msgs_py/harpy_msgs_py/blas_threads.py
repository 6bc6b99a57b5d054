"""BLAS/LAPACK on one thread in each process of the stack (no rclpy here: study workers use it too).

numpy and scipy each bring their own OpenBLAS, which starts a worker thread per further CPU. The
stack's matrices are small (12 x 12 in the filter, 80 x 40 in the QP): the worker adds nothing, and
after a call it takes it spins on another CPU for a while, where on the robot's two cores another
process's share of the real-time chain runs. Each node process (``node_main``'s ``blas_threads``
parameter), the in-process graph, the study workers and the bench's direct loop limit it through
threadpoolctl once numpy and scipy are loaded.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits


def limit_blas_threads(threads: int) -> threadpool_limits | None:
    """Run the BLAS/LAPACK libraries loaded so far (numpy's and scipy's OpenBLAS) on ``threads``
    threads (>= 1); 0 leaves them as they are and returns None. Returns the limit, whose
    ``restore_original_limits()`` undoes it."""
    if threads < 0:
        raise ValueError(f'blas_threads must be >= 0, got {threads}')
    return threadpool_limits(limits=threads, user_api='blas') if threads else None
