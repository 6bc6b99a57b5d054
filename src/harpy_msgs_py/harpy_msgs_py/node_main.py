"""Shared ``main()`` for the stack's nodes: init, build, spin, clean shutdown, clear start-up errors.

Executor: rclpy's EventsExecutor (about 7 x the message rate of the SingleThreadedExecutor that
``rclpy.spin`` uses), always spun with a finite deadline. In rclpy 7.1.6 (the wheel in .venv) every
EventsExecutor call without a timeout -- ``spin()``, ``spin_once()``, ``spin_until_future_complete``
without ``timeout_sec``, and so ``rclpy.spin(node, executor)`` -- waits on its events queue until
``steady_clock::time_point::max()``. The wheel's libstdc++ (built without
``pthread_cond_clockwait``) converts that steady deadline to the system clock, the conversion
overflows into the past, and the wait returns at once, forever: a busy loop that holds the queue's
mutex. The DDS threads that enqueue new messages, the thread that fires timers and rclpy's signal
thread (Ctrl-C) then starve on that mutex: timers stop firing, messages stop arriving, SIGINT is
ignored. A finite deadline takes the working path (one real timed wait), so the node spins in
slices of ``SPIN_SLICE_S`` until its context is shut down.

``HARPY_EXECUTOR=single`` in the environment selects the SingleThreadedExecutor instead.
"""

from __future__ import annotations

import os
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

from harpy_msgs_py.model import ModelConfigError
from harpy_msgs_py.params import ParameterConfigError

START_UP_ERRORS = (ModelConfigError, ParameterConfigError)
EXECUTOR_ENV = 'HARPY_EXECUTOR'
EXECUTORS = ('events', 'single')
SPIN_SLICE_S = 0.5
"""Deadline of one EventsExecutor spin call. Messages and timers are dispatched as they come
whatever its length; it only bounds how long a missed stop request could go unnoticed."""


def executor_name() -> str:
    """The executor chosen by ``HARPY_EXECUTOR`` (default ``events``)."""
    name = os.environ.get(EXECUTOR_ENV, '').strip().lower() or 'events'
    if name not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV} must be one of {", ".join(EXECUTORS)}, got {name!r}')
    return name


def spin_node(node: Node, name: str = 'events') -> None:
    """Spin ``node`` until its context is shut down (Ctrl-C, SIGTERM, ``rclpy.shutdown``).

    Raises :class:`ExternalShutdownException` (or ``KeyboardInterrupt``) when it ends that way.
    """
    context = node.context
    if name == 'single':
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            executor.spin()
        finally:
            executor.shutdown()
        return
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    never = Future()
    try:
        # Never without a timeout: see the module docstring.
        while context.ok():
            executor.spin_until_future_complete(never, timeout_sec=SPIN_SLICE_S)
        raise ExternalShutdownException()
    finally:
        # Unregisters the executor's rcl callbacks before the node's entities are destroyed.
        executor.shutdown(timeout_sec=5.0)


def run_node(build: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Run the node made by ``build`` until Ctrl-C or shutdown; return the process exit code.

    A bad robot model or parameter file (or ``HARPY_EXECUTOR`` value) stops start-up with one line
    naming the problem (exit 2).
    """
    try:
        name = executor_name()
    except ValueError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    rclpy.init(args=list(args) if args is not None else sys.argv)
    node = None
    try:
        node = build()
        spin_node(node, name)
    except START_UP_ERRORS as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
