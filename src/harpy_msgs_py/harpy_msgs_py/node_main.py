"""Shared ``main()`` for the stack's nodes: init, build, spin, clean stop, clear start-up errors.

Executor: rclpy's EventsExecutor (several times the message rate of the SingleThreadedExecutor that
``rclpy.spin`` uses), always spun with a finite deadline. In rclpy 7.1.6 (the wheel in .venv) an
EventsExecutor call without a timeout -- ``spin()``, ``spin_once()``, ``spin_until_future_complete``
without ``timeout_sec``, and so also ``rclpy.spin(node, executor)`` -- waits on its events queue
until ``steady_clock::time_point::max()``. The wheel is built without ``pthread_cond_clockwait``, so
libstdc++ converts that steady deadline to the system clock; the conversion overflows into the past
and the wait returns at once, for ever: a busy loop that holds the queue's mutex. The DDS threads
that enqueue arriving messages, the thread that fires timers and rclpy's signal thread then starve
on that mutex: timers stop firing, messages stop arriving, Ctrl-C is ignored (the lockstep graph
stood still at t = 0). A finite deadline is one real timed wait, so the node spins in slices of
``SPIN_SLICE_S``.

Ctrl-C / SIGTERM: rclpy's own handler shuts the context down from its signal thread while a callback
may still be publishing on the main thread (``RCLError: publisher's context is invalid``, exit 1).
Here the signal only asks the spin loop to stop; the node is destroyed and the context shut down
after the last callback has returned, and the process exits 0.

``HARPY_EXECUTOR=single`` in the environment selects the SingleThreadedExecutor instead.

CPU affinity: every node started this way has a read-only parameter ``cpu_affinity`` ('' = any CPU;
e.g. '1' or '0,1'): all threads of its process, DDS threads included, are pinned to those CPUs.

Real-time priority: and a read-only parameter ``realtime_priority`` (0, the default: the normal
scheduler; 1-99: every thread of its process, DDS threads included, under SCHED_FIFO at that
priority, so it runs as soon as a message or timer wakes it instead of waiting for the time slice of
whatever else runs). As ros2_control's controller manager does, a system that does not allow it (no
CAP_SYS_NICE, rtprio limit 0) gets a warning naming the fix, and the node runs on normally.

BLAS threads: and a read-only parameter ``blas_threads`` (default 1; 0 = the libraries' own
default, one thread per CPU): the thread count of the BLAS/LAPACK libraries loaded in the process
(numpy's and scipy's OpenBLAS), set once the node is built (why: :mod:`harpy_msgs_py.blas_threads`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from harpy_msgs_py.blas_threads import limit_blas_threads
from harpy_msgs_py.model import ModelConfigError
from harpy_msgs_py.params import ParamSpec, ParameterConfigError, declare_parameters

START_UP_ERRORS = (ModelConfigError, ParameterConfigError)
EXECUTOR_ENV = 'HARPY_EXECUTOR'
EXECUTORS = ('events', 'single')
SPIN_SLICE_S = 0.1
"""Deadline of one spin call. Messages and timers are dispatched as they come whatever its length;
it bounds how long an idle node takes to notice a stop request."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


MAX_CPUS = 8192
"""The Linux kernel's largest CPU count (CONFIG_NR_CPUS); a longer range is a typo."""


def parse_cpus(text: str) -> set[int]:
    """CPU numbers of ``text`` ('0', '0,1', '0-3'; '' = none), each one this process may use."""
    cpus: set[int] = set()
    for part in filter(None, (item.strip() for item in text.split(','))):
        first, dash, last = part.partition('-')
        try:
            low = int(first)
            high = int(last) if dash else low
        except ValueError:
            raise ValueError(f"cpu_affinity: {part!r} is not a CPU number or range like '0-1'") from None
        if high < low:
            raise ValueError(f"cpu_affinity: {part!r} is an empty range (write it low-high, like '0-1')")
        if high - low >= MAX_CPUS:
            raise ValueError(f'cpu_affinity: {part!r} spans more CPUs than Linux supports ({MAX_CPUS})')
        cpus.update(range(low, high + 1))
    unavailable = sorted(cpus - os.sched_getaffinity(0))
    if unavailable:
        raise ValueError(f'cpu_affinity: CPUs {unavailable} are not available '
                         f'(available: {sorted(os.sched_getaffinity(0))})')
    return cpus


def _cpus_text(value: object) -> str:
    """The parameter's value as CPU text: ``-p cpu_affinity:=1`` (like ``cpu_affinity: 1`` in a
    parameter file) arrives as an integer, '0,1' and '0-1' as strings."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if isinstance(value, str):
        return value
    raise ValueError(f"cpu_affinity: expected CPUs such as '1' or '0,1', got {value!r}")


def _cpus_problem(value: object) -> str | None:
    try:
        parse_cpus(_cpus_text(value))
    except ValueError as error:
        return str(error)
    return None


class _AnyTypeSpec(ParamSpec):
    """A parameter whose override may have any type (its check decides): a single CPU given on
    the command line is typed as an integer by ROS, not as the string default's type."""

    def descriptor(self):
        descriptor = super().descriptor()
        descriptor.dynamic_typing = True
        return descriptor


AFFINITY = _AnyTypeSpec('cpu_affinity', '', "CPUs of this node's process, e.g. '1' or '0,1' ('' = any); "
                        'every thread, DDS threads included, is pinned', check=_cpus_problem,
                        read_only=True)


def pin_process(cpus: set[int]) -> None:
    """Pin every thread of this process (and so the threads it starts later) to ``cpus``."""
    for thread_id in os.listdir('/proc/self/task'):
        try:
            os.sched_setaffinity(int(thread_id), cpus)
        except ProcessLookupError:
            pass    # the thread ended meanwhile


DEFAULT_REALTIME_PRIORITY = 50
"""The priority ros2_control's controller manager asks for its control loop by default."""
REALTIME_PRIORITY = ParamSpec('realtime_priority', 0, "SCHED_FIFO priority of this node's process, 1-99 "
                              '(0 = the normal scheduler); every thread, DDS threads included',
                              minimum=0, maximum=99, read_only=True)


def set_realtime_priority(priority: int) -> str | None:
    """Put every thread of this process (and so the threads it starts later) under SCHED_FIFO at
    ``priority`` (1-99), or back under the normal scheduler (SCHED_OTHER) with 0. Returns None, or
    why the system refused (the same permission decides for every thread: then none changed)."""
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    for thread_id in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(thread_id), policy, os.sched_param(priority))
        except ProcessLookupError:
            pass    # the thread ended meanwhile
        except PermissionError as error:
            return (f'real-time priority {priority} refused ({error.strerror}): running on the normal '
                    'scheduler; allow it with an rtprio limit (e.g. "@realtime - rtprio 98" in '
                    '/etc/security/limits.conf, and the user in group realtime) or CAP_SYS_NICE')
    return None


def apply_realtime_priority(priority: int, logger) -> bool:
    """:func:`set_realtime_priority` (``priority`` 1-99) and one log line on ``logger`` (an rclpy
    logger): info when done, a warning naming the fix when refused. True when done."""
    problem = set_realtime_priority(priority)
    if problem is not None:
        logger.warning(problem)
        return False
    logger.info(f'real-time priority: SCHED_FIFO {priority}')
    return True


BLAS_THREADS = ParamSpec('blas_threads', 1, "Threads of the BLAS/LAPACK libraries in this node's process "
                         "(numpy's and scipy's OpenBLAS); 0 = the libraries' own default (one per CPU)",
                         minimum=0, maximum=MAX_CPUS, read_only=True)


def executor_name() -> str:
    """The executor chosen by ``HARPY_EXECUTOR`` (default ``events``)."""
    name = os.environ.get(EXECUTOR_ENV, '').strip().lower() or 'events'
    if name not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV} must be one of {", ".join(EXECUTORS)}, got {name!r}')
    return name


class StopRequest:
    """While active (main thread only), SIGINT and SIGTERM set :attr:`requested` and call
    :attr:`on_request` instead of raising KeyboardInterrupt or killing the process."""

    def __init__(self) -> None:
        self.requested = False
        self.on_request: Callable[[], None] | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> 'StopRequest':
        if threading.current_thread() is threading.main_thread():
            for number in STOP_SIGNALS:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, _number, _frame) -> None:
        # Python runs this on the main thread between two bytecodes, possibly inside a callback.
        self.requested = True
        if self.on_request is not None:
            self.on_request()

    def __exit__(self, *exc) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous.clear()


def spin_node(node: Node, stop: StopRequest, name: str = 'events') -> None:
    """Spin ``node`` until ``stop`` is requested or its context is shut down (then raises
    :class:`ExternalShutdownException`)."""
    context = node.context
    if name == 'single':
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            while not stop.requested:   # spin_once returns after each callback or the slice
                executor.spin_once(timeout_sec=SPIN_SLICE_S)
        finally:
            executor.shutdown()
        return
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    done = Future()

    def finish() -> None:
        if not done.done():
            done.set_result(None)       # stops the spin_until_future_complete in progress

    # A busy EventsExecutor only returns at its deadline once its queue is empty, so a stop request
    # is queued as a task; it runs after the callback in progress (the signal handler itself must
    # not touch the future: it may have interrupted the executor inside the future's lock).
    stop.on_request = lambda: executor.create_task(finish)
    try:
        # Never without a timeout: see the module docstring.
        while not stop.requested:
            executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
    finally:
        stop.on_request = None
        # Unregisters the executor's rcl callbacks before the node's entities are destroyed.
        executor.shutdown(timeout_sec=5.0)


def run_node(build: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Run the node made by ``build`` until Ctrl-C, SIGTERM or shutdown; return the exit code.

    A bad robot model or parameter file (or ``HARPY_EXECUTOR`` value) stops start-up with one line
    naming the problem (exit 2).
    """
    try:
        name = executor_name()
    except ValueError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    rclpy.init(args=list(args) if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    # Active until the process is done: a second Ctrl-C during clean-up is only another request.
    with StopRequest() as stop:
        try:
            node = build()
            process_params = declare_parameters(node, (AFFINITY, REALTIME_PRIORITY, BLAS_THREADS))
            limit_blas_threads(process_params[BLAS_THREADS.name])
            cpus = parse_cpus(_cpus_text(process_params[AFFINITY.name]))
            if cpus:
                pin_process(cpus)
                node.get_logger().info(f'pinned to CPUs {sorted(cpus)}')
            priority = process_params[REALTIME_PRIORITY.name]
            if priority:
                apply_realtime_priority(priority, node.get_logger())
            if not stop.requested:
                spin_node(node, stop, name)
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
