"""The control node of a real-time in-process graph on an executor and a thread of its own.

In one process every callback runs under Python's global interpreter lock. On one executor a marker
drawing or a recorder batch (up to about 2 ms) that starts just before a tick's timer delays the tick
by its whole length. With the control node on its own executor in its own thread, the tick's timer
wakes that thread, which asks for the lock; Python hands it over within the switch interval
(:data:`SWITCH_INTERVAL_S`, set for the length of the run), so a tool's callback delays a tick by at
most that much.
"""

from __future__ import annotations

import sys
import threading

from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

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

    def start(self) -> None:
        self._running = True
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.node.context.ok():
            self._executor.spin_once(timeout_sec=SPIN_SLICE_S)

    def stop(self) -> None:
        """Stop spinning and hand the node back (not destroyed); restores the switch interval."""
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._executor.remove_node(self.node)
        self._executor.shutdown(timeout_sec=5.0)
        sys.setswitchinterval(self._switch_interval)
