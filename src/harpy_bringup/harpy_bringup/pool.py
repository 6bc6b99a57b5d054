"""Run a study's independent cases on a pool of worker processes, or on a Dask cluster (no rclpy).

A :class:`Case` is plain data: a label, the case function as ``'module:function'`` and its
parameters (numbers, strings, booleans, lists, dicts). A worker imports the function and calls it as
``function(params, domain_id)``; it returns the case's result (anything picklable). A new study
plugs in by writing such a function and building its cases; :func:`run_cases` does the rest.

Isolation: a case that runs the ROS graph (``needs_graph``) gets a ROS domain of its own for its
whole run, leased from :data:`DOMAIN_IDS` through an exclusive lock file per domain id, so no two
cases on one machine share a domain, whichever study, pool or cluster worker runs them; discovery
is kept to localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). A case that needs no graph
(the direct loop) leases nothing. Each :class:`CaseOutcome` says which it used and where it ran.

Determinism: a case's result depends only on its parameters (fixed seeds, lockstep sim time), so
the pool returns the same results as a serial run, in the cases' order, whatever the number of
workers; ``tests/test_pool.py`` checks that.

Workers: ``workers`` local processes (default: one per core), started with ``spawn`` so that no
ROS or PyBullet state is inherited; ``--workers 1`` is the serial run, in one worker process.
With ``cluster`` (a Dask scheduler address such as ``tcp://10.0.0.5:8786``) the cases go to that
cluster's workers instead; they need the project's venv (``make venv``) and one thread each
(``--nthreads 1``), since a domain lease sets the process's ROS_DOMAIN_ID.
"""

from __future__ import annotations

import fcntl
import importlib
import multiprocessing
import os
import socket
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from harpy_msgs_py.blas_threads import limit_blas_threads

DOMAIN_IDS = tuple(range(200, 231))
"""ROS domain ids the cases lease (200-230: above the test suite's 100-199 and the usual low ids,
below Fast DDS's port limit of 232). At most this many graph cases run at once on one machine."""

DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'harpy-ros-domains'
DISCOVERY_RANGE = 'LOCALHOST'
CLUSTER_CONNECT_TIMEOUT_S = 20.0
"""How long to try reaching a Dask scheduler before giving up, s."""


class PoolError(RuntimeError):
    """The pool cannot run the study (bad worker count, no free ROS domain, cluster unreachable)."""


@dataclass(frozen=True)
class Case:
    """One independent run of a study, as plain data."""

    label: str
    function: str
    """``'module:function'``, called as ``function(params, domain_id)`` in a worker."""
    params: Mapping[str, Any]
    needs_graph: bool
    """True: the case runs the ROS graph and gets a ROS domain of its own (else domain_id is None)."""


@dataclass(frozen=True)
class CaseOutcome:
    """What one case gave: its result or the error that stopped it, and where it ran."""

    label: str
    value: Any
    error: str | None
    ran_on: str
    """'graph, ROS domain N (localhost only)' or 'direct loop (no ROS)', then host and process."""
    wall_time_s: float

    @property
    def ok(self) -> bool:
        return self.error is None


ProgressCallback = Callable[[int, int, int, CaseOutcome], None]
"""Called as progress(done, failed, total, outcome) after each case (done counts failed ones)."""


@contextmanager
def lease_domain(domain_ids: Sequence[int] = DOMAIN_IDS) -> Iterator[int]:
    """Hold the first free ROS domain id of ``domain_ids`` (an exclusive lock on its lock file)
    and export it as ROS_DOMAIN_ID, with localhost-only discovery, until the block ends."""
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for domain_id in domain_ids:
        handle = open(DOMAIN_LOCK_DIR / f'{domain_id}.lock', 'a+')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        previous = {name: os.environ.get(name) for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = DISCOVERY_RANGE
        try:
            yield domain_id
        finally:
            for name, value in previous.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise PoolError(f'no free ROS domain among {domain_ids[0]}-{domain_ids[-1]} on {socket.gethostname()} '
                    f'(lock files in {DOMAIN_LOCK_DIR}): too many graph cases at once')


def _function(name: str) -> Callable[[Mapping[str, Any], int | None], Any]:
    module_name, separator, function_name = name.partition(':')
    if not separator:
        raise PoolError(f"case function {name!r} is not of the form 'module:function'")
    return getattr(importlib.import_module(module_name), function_name)


def run_case(case: Case) -> CaseOutcome:
    """Run one case here (in a worker process); never raises: an error becomes the outcome's."""
    where = f'host {socket.gethostname()}, pid {os.getpid()}'
    start = time.monotonic()
    ran_on = 'direct loop (no ROS)'
    try:
        function = _function(case.function)
        # BLAS on one thread, as in the graph's processes (harpy_msgs_py.blas_threads): the
        # other worker processes have the other CPUs. Limited once the case's module has loaded
        # numpy and scipy, undone after (a Dask worker runs other work too).
        blas_limit = limit_blas_threads(1)
        try:
            if case.needs_graph:
                with lease_domain() as domain_id:
                    ran_on = f'graph, ROS domain {domain_id} (localhost only)'
                    value = function(case.params, domain_id)
            else:
                value = function(case.params, None)
        finally:
            blas_limit.restore_original_limits()
        error = None
    except Exception as exc:  # noqa: BLE001 - a failed case is reported, the study goes on
        value, error = None, f'{type(exc).__name__}: {exc}'
        if not str(exc):
            error += ' ' + traceback.format_exc(limit=2).strip().splitlines()[-1]
    return CaseOutcome(case.label, value, error, f'{ran_on}; {where}', time.monotonic() - start)


def default_workers() -> int:
    """One worker per core this process may run on."""
    if hasattr(os, 'sched_getaffinity'):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


def run_cases(cases: Sequence[Case], workers: int | None = None, cluster: str | None = None,
              progress: ProgressCallback | None = None) -> list[CaseOutcome]:
    """Run ``cases`` on ``workers`` local processes (default one per core), or on the Dask cluster
    at ``cluster``; return their outcomes in the order of ``cases``."""
    labels = [case.label for case in cases]
    if len(set(labels)) != len(labels):
        raise PoolError(f'case labels must be unique, got {labels}')
    if not cases:
        return []
    if cluster is not None:
        finished = _on_cluster(cases, cluster)
    else:
        count = default_workers() if workers is None else workers
        if count < 1:
            raise PoolError(f'workers must be >= 1, got {count}')
        finished = _on_processes(cases, min(count, len(cases)))
    outcomes: dict[str, CaseOutcome] = {}
    failed = 0
    for outcome in finished:
        outcomes[outcome.label] = outcome
        failed += not outcome.ok
        if progress is not None:
            progress(len(outcomes), failed, len(cases), outcome)
    return [outcomes[label] for label in labels]


def _on_processes(cases: Sequence[Case], workers: int) -> Iterator[CaseOutcome]:
    context = multiprocessing.get_context('spawn')
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as executor:
        futures = {executor.submit(run_case, case): case for case in cases}
        for future in as_completed(futures):
            yield _result(future, futures[future])


def connect_cluster(address: str):
    """A Dask ``distributed.Client`` of the scheduler at ``address``; PoolError when Dask is missing
    or the scheduler cannot be reached within CLUSTER_CONNECT_TIMEOUT_S."""
    try:
        from distributed import Client
    except ImportError as error:
        raise PoolError(f'--cluster needs Dask distributed (pinned in requirements.txt): {error}') from error
    try:
        return Client(address, timeout=f'{CLUSTER_CONNECT_TIMEOUT_S}s')
    except (OSError, TimeoutError, ValueError) as error:
        raise PoolError(f'cannot reach the Dask scheduler at {address}: {error}') from error


def _on_cluster(cases: Sequence[Case], address: str) -> Iterator[CaseOutcome]:
    from distributed import as_completed as cluster_completed
    with connect_cluster(address) as client:
        futures = {client.submit(run_case, case, pure=False, key=f'harpy-{case.label}-{os.getpid()}-{index}'): case
                   for index, case in enumerate(cases)}
        for future in cluster_completed(futures):
            yield _result(future, futures[future])


def _result(future: Any, case: Case) -> CaseOutcome:
    """The outcome of a finished future; a worker that died becomes a failed outcome."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - e.g. a worker process killed mid-case
        return CaseOutcome(case.label, None, f'worker lost: {type(exc).__name__}: {exc}', 'unknown', 0.0)
