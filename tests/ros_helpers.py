"""Helpers shared by the tests that spin real rclpy executors.

One way to wait, on the pattern of rclpy's ``spin_until_future_complete``: spin the executor one
callback at a time until the condition holds or the timeout passes. :func:`spin_until` says which
(for a test that asserts it, or that something does *not* happen); :func:`wait_for` fails the test
with what it waited for; :func:`spin_for` spins a fixed time (to let messages that must not arrive
have their chance).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from threadpoolctl import threadpool_info

WAIT_TIMEOUT_S = 20.0
"""How long a test waits for something that should happen, s: generous, since a slow or loaded
machine only makes the wait longer; a passing test never waits this long."""

_SPIN_PERIOD_S = 0.01


def spin_until(executor, predicate: Callable[[], bool], timeout: float = WAIT_TIMEOUT_S) -> bool:
    """Spin ``executor`` until ``predicate()`` holds (True) or ``timeout`` seconds pass (False)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        executor.spin_once(timeout_sec=_SPIN_PERIOD_S)
    return True


def wait_for(executor, predicate: Callable[[], bool], what: str = 'the condition',
             timeout: float = WAIT_TIMEOUT_S) -> None:
    """Spin ``executor`` until ``predicate()`` holds; fail the test naming ``what`` after ``timeout`` s."""
    assert spin_until(executor, predicate, timeout), f'timed out after {timeout:g} s waiting for {what}'


def spin_for(executor, seconds: float) -> None:
    """Spin ``executor`` for ``seconds`` of wall time."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=_SPIN_PERIOD_S)


def repeat_until(executor, action: Callable[[], None], predicate: Callable[[], bool],
                 what: str = 'the condition', timeout: float = WAIT_TIMEOUT_S, spins: int = 5) -> None:
    """Call ``action()`` and spin ``executor`` ``spins`` times, again and again, until ``predicate()``
    holds (for best-effort traffic, where one message may be lost); fail naming ``what`` after
    ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out after {timeout:g} s waiting for {what}'
        action()
        for _ in range(spins):
            executor.spin_once(timeout_sec=_SPIN_PERIOD_S)


def poll_until(predicate: Callable[[], bool], what: str = 'the condition',
               timeout: float = WAIT_TIMEOUT_S, period: float = 0.05) -> None:
    """Check ``predicate()`` every ``period`` s (no executor: a subprocess, the ROS graph's node
    list, a file) until it holds; fail naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out after {timeout:g} s waiting for {what}'
        time.sleep(period)


def fifo_allowed() -> bool:
    """Whether a child process of this one may take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio
    limit above 0)."""
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def blas_thread_counts() -> tuple[int, ...]:
    """Thread counts of the BLAS libraries loaded in this process (numpy's and scipy's OpenBLAS,
    once both are imported)."""
    return tuple(library['num_threads'] for library in threadpool_info() if library['user_api'] == 'blas')


def log_lines(node, store: list, logger_name: str) -> None:
    """Append to ``store`` the /rosout lines (rcl_interfaces/Log) of logger ``logger_name`` that
    ``node`` receives: reliable and transient local, as rcl publishes them, so that lines logged
    before the subscription matched arrive too."""
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_line(line: Log) -> None:
        if line.name == logger_name:
            store.append(line)
    node.create_subscription(Log, '/rosout', on_line, qos)


def assert_console_script_refuses(script_name: str, parameter: str, value: str) -> None:
    """The console script ``script_name`` of this venv, started with ``-p parameter:=value`` (a
    value its parameter descriptor refuses), exits with status 2 and one stderr line naming the
    parameter."""
    script = Path(sys.executable).with_name(script_name)
    done = subprocess.run([str(script), '--ros-args', '-p', f'{parameter}:={value}'],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert parameter in done.stderr and done.stderr.count('\n') == 1, done.stderr
