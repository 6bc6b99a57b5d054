"""The control node of a real-time in-process graph on an executor and a thread of its own.

In one process every callback runs under Python's global interpreter lock. On one executor a marker
drawing or a recorder batch (up to about 2 ms) that starts just before a tick's timer delays the tick
by its whole length. With the control node on its own executor in its own thread, the tick's timer
wakes that thread, which asks for the lock; Python hands it over within the switch interval
(:data:`SWITCH_INTERVAL_S`, set for the length of the run), so a tool's callback delays a tick by at
most that much. Under SCHED_FIFO the process shares one CPU (:meth:`LoopThread.share_one_cpu`), so
that no tool asks for the lock in the middle of a tick.

Measured (20 s real-time runs with a 1 N s push, host loop at full speed, alternating): on the shared
executor 38-60 % of the ticks late on a loaded host; on the loop's thread 0.10-0.32 % late, p99
0.78-1.10 ms; sharing one CPU 0.09-0.10 %, p99 0.70-0.79 ms.
"""

from __future__ import annotations

import os
import sys
import threading

from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from harpy_msgs_py.node_main import pin_process

SWITCH_INTERVAL_S = 0.0002
"""Python's thread switch interval during the run (its default is 5 ms): how long a tool callback
may keep the loop's thread waiting for the interpreter lock."""
SPIN_SLICE_S = 0.05
"""Deadline of one spin call (never without one: see :mod:`harpy_msgs_py.node_main`)."""


class LoopThread:
    """Spins ``node`` on an EventsExecutor in a daemon thread between :meth:`start` and :meth:`stop`."""

    def __init__(self, node: Node, context: Context) -> None:
        self.node = node
        self._executor = EventsExecutor(context=context)
        self._executor.add_node(node)
        self._running = False
        self._thread = threading.Thread(target=self._spin, name='harpy_control_loop', daemon=True)
        self._switch_interval = sys.getswitchinterval()
        self._affinity: set[int] | None = None

    def start(self) -> None:
        self._running = True
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.node.context.ok():
            self._executor.spin_once(timeout_sec=SPIN_SLICE_S)

    def share_one_cpu(self) -> None:
        """With the process under SCHED_FIFO: every thread on one CPU, and the calling thread (the
        tools' executor) back on the normal scheduler. While the loop's thread runs a tick it then
        holds that CPU, so the tools' thread cannot run and ask for the interpreter lock in the
        middle of the tick (on two CPUs it would, every switch interval); the tools run while the
        loop waits for its next tick. Undone by :meth:`stop`."""
        self._affinity = os.sched_getaffinity(0)
        pin_process({max(self._affinity)})
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_OTHER, os.sched_param(0))

    def stop(self) -> None:
        """Stop spinning and hand the node back (not destroyed); restores the switch interval."""
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._executor.remove_node(self.node)
        self._executor.shutdown(timeout_sec=5.0)
        sys.setswitchinterval(self._switch_interval)
        if self._affinity is not None:
            pin_process(self._affinity)
