"""harpy check-driver over real DDS: it passes on the sim node in realtime mode (the console script,
a process of its own, checked through the `harpy` CLI) and on the driver template, and names the
one failure of each fake driver (tests/fake_drivers.py: the template's fake bus, published with
rclpy's message objects, with one deliberate mistake each).

Recordings are 1.5 s of wall time (0.5 s of commands, 0.6 s after them for the 50 ms watchdog);
the thresholds are wide (rates +-20 %, see harpy_bringup.driver_check), since realtime rates jitter
on this shared 2-core machine.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from driver_qos import default_file_args
from fake_drivers import FakeDriver
from harpy_bringup.driver_check import FAIL, PASS
from harpy_bringup.driver_check_node import default_expectations, run_check
from harpy_driver_template.driver_node import DriverNode
from harpy_msgs_py.contract import EFFORT_ARRAY_TOPIC, JOINT_COMMANDS, THRUSTER_COMMAND
from ros_helpers import poll_until

pytestmark = pytest.mark.serial      # rates and jitter of the wall clock

DURATION_S = 1.5
BIN = Path(sys.executable).parent


def _assert_passes(report) -> None:
    assert report.passed, report.table()
    # Warnings are allowed only where this machine's load shows (arrivals late or lost).
    assert {check.name for check in report.checks if check.status != PASS} <= {'jitter', 'rate'}, report.table()


def test_the_sim_in_realtime_mode_passes(tmp_path, domain_id):
    sim = subprocess.Popen([str(BIN / 'harpy-sim-node'),
                            *default_file_args('sim_node.yaml', '-p', 'mode:=realtime')],
                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        out = tmp_path / 'report.json'
        result = subprocess.run([str(BIN / 'harpy'), 'check-driver', '--duration', '2', '--json', str(out)],
                                capture_output=True, text=True, timeout=60)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=10)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(out.read_text())
    assert report['passed'] and report['failed'] == []
    statuses = {check['name']: check['status'] for check in report['checks']}
    assert {name for name, status in statuses.items() if status != PASS} <= {'jitter', 'rate'}, result.stdout
    # The sim's watchdog is command_timeout (50 ms of sim time) plus about a tick.
    watchdog = next(check for check in report['checks'] if check['name'] == 'watchdog')
    assert 0.05 <= watchdog['values']['safe_after_s'] < 0.07
    assert 'harpy_sim' in result.stdout


def test_the_driver_template_passes(ros_context):
    driver = DriverNode(context=ros_context, cli_args=default_file_args('driver_template.yaml'))
    try:
        report = run_check(DURATION_S, default_expectations(), context=ros_context, extra_nodes=[driver])
    finally:
        driver.destroy_node()
    _assert_passes(report)
    assert 'harpy_driver' in report.check('topics').reason


def test_the_driver_template_takes_the_ros2_control_effort_array(ros_context):
    """With joint_command_input: effort_array the template listens to the ros2_control form: checked
    with the commands in that form it passes; with /joint_commands (which reach nobody) the command
    path fails and says so, and the watchdog check cannot see a command taken."""
    driver = DriverNode(context=ros_context, cli_args=default_file_args(
        'driver_template.yaml', '-p', 'joint_command_input:=effort_array'))
    try:
        as_array = run_check(DURATION_S, default_expectations(effort_topic=EFFORT_ARRAY_TOPIC),
                             context=ros_context, extra_nodes=[driver], effort_topic=EFFORT_ARRAY_TOPIC)
        as_joint_state = run_check(DURATION_S, default_expectations(), context=ros_context, extra_nodes=[driver])
    finally:
        driver.destroy_node()
    _assert_passes(as_array)
    assert 'command_effort' in as_joint_state.failed
    assert 'effort does not follow the command' in as_joint_state.check('command_effort').reason


def test_the_driver_template_matches_best_effort_command_publishers(ros_context):
    """Commands are per tick: the template keeps the newest (depth 1) on a best-effort reader, as
    the real-time sim does, so a best-effort command publisher (which a reliable reader never
    matches) reaches it too."""
    driver = DriverNode(context=ros_context, cli_args=default_file_args('driver_template.yaml'))
    source = Node('best_effort_commander', context=ros_context)
    try:
        best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                 reliability=ReliabilityPolicy.BEST_EFFORT)
        publishers = [source.create_publisher(JointState, JOINT_COMMANDS.name, best_effort),
                      source.create_publisher(Float64MultiArray, THRUSTER_COMMAND.name, best_effort)]
        poll_until(lambda: all(pub.get_subscription_count() == 1 for pub in publishers),
                   'the driver to match the best-effort command publishers')
        for subscription in driver.subscriptions:
            if subscription.topic_name in (JOINT_COMMANDS.name, THRUSTER_COMMAND.name):
                assert subscription.qos_profile.depth == 1
    finally:
        source.destroy_node()
        driver.destroy_node()


FAULT_CASES = {
    # fault: (the check that must fail, words its reason must contain, sensor_qos of the nodes)
    'joint_order': ('joint_names', 'wrong order', None),
    'deg_gyro': ('imu_gyro_units', 'deg/s', None),
    'rate_100hz': ('rate', 'expected 500 Hz', None),
    'stamps_back': ('stamps', 'went back', None),
    'best_effort': ('qos', 'best_effort', 'reliable'),
    'no_watchdog': ('watchdog', 'no watchdog', None),
}


def test_a_correct_fake_driver_passes(ros_context):
    driver = FakeDriver('none', context=ros_context)
    try:
        report = run_check(DURATION_S, default_expectations(), context=ros_context, extra_nodes=[driver])
    finally:
        driver.destroy_node()
    _assert_passes(report)


@pytest.mark.parametrize('fault', sorted(FAULT_CASES))
def test_each_fake_driver_fails_with_its_reason(ros_context, fault):
    check_name, words, sensor_qos = FAULT_CASES[fault]
    driver = FakeDriver(fault, context=ros_context)
    try:
        report = run_check(DURATION_S, default_expectations(sensor_qos), context=ros_context,
                           extra_nodes=[driver])
    finally:
        driver.destroy_node()
    check = report.check(check_name)
    assert check.status == FAIL, report.table()
    assert words in check.reason, check.reason
    if fault == 'rate_100hz':
        assert check.values['/joint_states']['rate_hz'] == pytest.approx(100.0, rel=0.2)
    # The checker is specific: nothing else fails (the 100 Hz driver also has stamps 10 ms apart,
    # which only the rate check judges).
    assert report.failed == (check_name,), report.table()


def test_best_effort_matches_the_nodes_default_configuration(ros_context):
    """The same best-effort driver against the nodes' own parameter files (sensor_qos: best_effort):
    a best-effort subscription matches it, so the QoS check passes."""
    driver = FakeDriver('best_effort', context=ros_context)
    try:
        report = run_check(DURATION_S, default_expectations(), context=ros_context, extra_nodes=[driver])
    finally:
        driver.destroy_node()
    assert report.check('qos').status == PASS, report.table()


def test_no_driver_fails_every_data_check_without_crashing(ros_context):
    report = run_check(DURATION_S, default_expectations(), wait_s=1.0, context=ros_context)
    assert not report.passed
    assert 'no publisher' in report.check('topics').reason
    assert 'no /joint_states' in report.check('joint_names').reason
