"""The driver template's loop timing (harpy_driver_template.driver_node): command latency, late
cycles and overruns on /diagnostics, as the sim reports them, over real DDS with a controller
stand-in in the same process (answering each joint state with a joint command of its stamp).

Expectations come from causality, not from the driver's own output: no command means every cycle is
late and no latency; an answer given after a delay cannot arrive sooner than the delay, and a 2 ms
cycle answered 4 ms later is late every time (its torques are written 2 ms after its sensors).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from driver_qos import default_file_args
from harpy_driver_template.driver_node import DRIVER_NODE, DriverNode
from harpy_msgs_py import contract, wire
from harpy_msgs_py.log_throttle import DEADLINE_LOG_PERIOD_S
from harpy_msgs_py.samples import JointCommand, ThrusterCommand
from ros_helpers import log_lines, spin_for, wait_for

ANSWER_DELAY_S = 0.004
"""Twice the 2 ms bus cycle of config/driver_template.yaml."""


class _Controller(Node):
    """Answers the newest /joint_states with zero torques stamped with it, and zero thrust, after
    ``delay_s`` of wall time (the controllers' compute time), as the real-time leg controller
    answers the newest tick."""

    def __init__(self, delay_s: float, **kwargs) -> None:
        super().__init__('driver_timing_controller', **kwargs)
        self._delay_s = delay_s
        self._joint_pub = contract.JOINT_COMMANDS.publisher(self)
        self._thrust_pub = contract.THRUSTER_COMMAND.publisher(self)
        self.answered = 0
        contract.JOINT_STATES.subscribe(self, self._answer, qos=contract.latest_only(contract.SENSOR_QOS),
                                        raw=True)

    def _answer(self, data: bytes) -> None:
        stamp_ns = wire.decode_joint_state(data).stamp_ns
        if self._delay_s:
            time.sleep(self._delay_s)
        self._joint_pub.publish(wire.encode_joint_command(JointCommand(stamp_ns, np.zeros(6))))
        self._thrust_pub.publish(wire.encode_thruster_command(ThrusterCommand(np.zeros((2, 3)))))
        self.answered += 1


def _run(ros_context, delay_s: float | None, seconds: float,
         reports: list | None = None, log: list | None = None) -> dict[str, object]:
    """The driver's diagnostics values after ``seconds`` of cycles with a controller answering after
    ``delay_s`` (None: no controller); its /diagnostics statuses go to ``reports`` and its /rosout
    lines to ``log`` when given. A
    delayed controller spins in a thread of its own, so its compute time does not hold up the
    driver's bus cycles (as a controller process would not)."""
    executor = EventsExecutor(context=ros_context)   # as the nodes' mains spin
    driver = DriverNode(context=ros_context, cli_args=default_file_args('driver_template.yaml'))
    executor.add_node(driver)
    listener = Node('driver_timing_listener', context=ros_context)
    if reports is not None:
        contract.DIAGNOSTICS.subscribe(listener, lambda msg: reports.extend(msg.status))
    if log is not None:
        log_lines(listener, log, DRIVER_NODE)
    if reports is not None or log is not None:
        executor.add_node(listener)
    controller = None if delay_s is None else _Controller(delay_s, context=ros_context)
    controller_executor = SingleThreadedExecutor(context=ros_context)
    stop = threading.Event()
    thread = threading.Thread(target=lambda: _spin_until(controller_executor, stop))
    if controller is not None:
        (controller_executor if delay_s else executor).add_node(controller)
    try:
        thread.start()
        if controller is not None:
            wait_for(executor, lambda: controller.answered >= 10, 'the controller to answer')
        spin_for(executor, seconds)
        return driver.diagnostics_values()
    finally:
        listener.destroy_node()
        stop.set()
        thread.join()
        controller_executor.shutdown()
        executor.shutdown()
        driver.destroy_node()
        if controller is not None:
            controller.destroy_node()


def _spin_until(executor, stop: threading.Event) -> None:
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.01)


def test_without_commands_every_cycle_is_late_and_no_latency_is_measured(ros_context):
    values = _run(ros_context, None, 0.3)
    assert values['ticks'] > 0
    assert values['late_tick_fraction'] == 1.0
    assert values['command_latency_p50_ms'] is None and values['command_latency_p99_ms'] is None
    assert values['watchdog_joint'] is True


def test_a_report_of_cycles_without_commands_warns_that_the_loop_is_not_keeping_up(ros_context):
    # 2.3 s of cycles, one report a second (config/driver_template.yaml): every cycle of its window
    # is late (no command), so it warns with the figure and the limit of late_tick_limit (0.5 %);
    # the latency limit is one bus cycle (latency_p99_limit_ms 0: 2 ms at 500 Hz). Both reports
    # warn; the console stays quiet, since no controller has answered yet.
    reports: list = []
    log: list = []
    _run(ros_context, None, 2.3, reports, log)
    assert len(reports) >= 2 and all(status.level == DiagnosticStatus.WARN for status in reports)
    assert not [line for line in log if 'not keeping up' in line.msg]
    status = reports[0]
    values = {item.key: item.value for item in status.values}
    assert 'not keeping up since the last report: 100.0 % of the ticks late (limit 0.5 %)' in status.message
    assert float(values['window_late_tick_fraction']) == 1.0
    assert values['window_command_latency_p99_ms'] == 'None'
    assert float(values['late_tick_limit']) == 0.005 and float(values['latency_p99_limit_ms']) == 2.0


@pytest.mark.serial
def test_latency_is_never_below_the_answer_delay_and_a_slow_answer_makes_every_cycle_late(ros_context):
    # 2.5 s of cycles answered late: the reports at 1 s and 2 s warn; the console line comes for
    # the first window that began after the first answer, once within DEADLINE_LOG_PERIOD_S (10 s).
    log: list = []
    values = _run(ros_context, ANSWER_DELAY_S, 2.5, log=log)
    assert values['command_latency_p50_ms'] >= 1e3 * ANSWER_DELAY_S
    assert values['late_tick_fraction'] > 0.9
    warnings = [line for line in log if 'not keeping up since the last report' in line.msg]
    assert len(warnings) == 1 and warnings[0].level == Log.WARN
    assert 2.5 < DEADLINE_LOG_PERIOD_S


@pytest.mark.serial
def test_an_immediate_answer_arrives_within_the_cycle(ros_context):
    values = _run(ros_context, 0.0, 0.5)
    assert values['command_latency_p50_ms'] < 1e3 * ANSWER_DELAY_S / 2
    assert values['late_tick_fraction'] < 0.5
