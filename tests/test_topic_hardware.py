"""The control node on the topics hardware interface (harpy_control.topic_hardware) over real DDS:
beside the sim node it reproduces the direct loop; its default parameter file matches best-effort
and reliable drivers; bad sensor messages are rejected and counted and never reach a command; the
IMU's age limit; the ros2_control effort array; no /sim/ topic. Expectations: the direct loop (the
same cores composed without ROS), the contract, and the DDS matching rules."""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_control.control_node import ControlNode
from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import imu_to_msg, joint_state_to_msg
from harpy_msgs_py.names import JOINT_NAMES
from harpy_msgs_py.samples import ImuSample, JointStateSample
from harpy_sim_node.sim_node import build_sim_node

from driver_qos import default_file_args, driver_qos
from ros_helpers import assert_console_script_refuses, repeat_until, spin_for, wait_for

TICK_NS = 2_000_000


def _node(context, *extra_args, **overrides):
    """The control node as a user starts it beside a driver: its parameter file, plus ``overrides``."""
    return ControlNode(context=context, cli_args=default_file_args('control_node.yaml', *extra_args),
                       parameter_overrides=[Parameter(name, value=value) for name, value in overrides.items()])


def _standing(model, stamp_ns, position=None):
    """The standing robot's joint state and a level, resting IMU sample at ``stamp_ns``."""
    q = np.array(model.standing_joint_positions if position is None else position, dtype=float)
    return (JointStateSample(stamp_ns, q, np.zeros(6), np.zeros(6)),
            ImuSample(stamp_ns, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 0.0, 9.81])))


class Driver(Node):
    """A stand-in driver: publishes sensors with ``reliability`` and records the commands."""

    def __init__(self, context, reliability='reliable', effort_topic=None):
        super().__init__('fake_topic_driver', context=context)
        qos = driver_qos(reliability)
        self.joints = self.create_publisher(JointState, contract.JOINT_STATES.name, qos)
        self.imu = self.create_publisher(Imu, contract.IMU.name, qos)
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.commands, self.efforts = [], []
        contract.JOINT_COMMANDS.subscribe(self, lambda data: self.commands.append(wire.decode_joint_command(data)),
                                          qos=deep, raw=True)
        if effort_topic:
            self.create_subscription(Float64MultiArray, effort_topic,
                                     lambda data: self.efforts.append(wire.decode_effort_array(data)), deep, raw=True)

    def send(self, joints, imu) -> None:
        self.imu.publish(imu_to_msg(imu))
        self.joints.publish(joint_state_to_msg(joints))


@contextmanager
def _rig(context, reliability='reliable', effort_topic=None, **overrides):
    """The control node (its parameter file plus ``overrides``) and a matched driver on one executor."""
    control = _node(context, **overrides)
    driver = Driver(context, reliability, effort_topic)
    executor = SingleThreadedExecutor(context=context)
    for node in (control, driver):
        executor.add_node(node)
    try:
        wait_for(executor, lambda: driver.joints.get_subscription_count() == 1
                 and driver.imu.get_subscription_count() == 1, 'the driver matched')
        yield control, driver, executor
    finally:
        executor.shutdown()
        driver.destroy_node()
        control.destroy_node()


def test_beside_the_sim_node_the_loop_reproduces_the_direct_loop(ros_context):
    # The sim node in lockstep and the control node over its topics: the same physics and cores as
    # the direct loop, the sensors and commands through their messages (float64 on the wire, no
    # change of frame), so the commands agree to round-off, tick for tick.
    duration_s = 1.0
    reference = run_direct_loop(DirectLoopConfig(duration_s=duration_s))
    control = _node(ros_context, mode='lockstep', sensor_qos='reliable', use_sim_time=True)
    listener = Driver(ros_context)
    sim = build_sim_node(context=ros_context, parameter_overrides={'min_subscribers': 1,
                                                                   'end_time_s': duration_s})
    executor = EventsExecutor(context=ros_context)
    for node in (control, listener, sim):
        executor.add_node(node)
    try:
        wait_for(executor, lambda: len(listener.commands) >= reference.t.size, 'every tick commanded', timeout=60.0)
        assert sim.lockstep_timeouts == 0
    finally:
        executor.shutdown()
        for node in (sim, listener, control):
            node.destroy_node()
    got = listener.commands[:reference.t.size]
    assert [command.stamp_ns for command in got] == [round(t * 1e9) for t in reference.t]
    np.testing.assert_allclose([command.effort for command in got], reference.joint_torque, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize('reliability', ['best_effort', 'reliable'])
def test_the_default_parameter_file_matches_best_effort_and_reliable_drivers(ros_context, model, reliability):
    # Real time (the file's default): each joint state is answered at once with the newest IMU
    # sample, and the command carries the joint state's stamp.
    with _rig(ros_context, reliability) as (control, driver, executor):
        assert control.get_parameter('hardware').value == 'topics'
        assert control.get_parameter('sensor_qos').value == 'best_effort'
        stamps = iter(range(TICK_NS, 10_000 * TICK_NS, TICK_NS))
        sent = []

        def tick():
            stamp = next(stamps)
            driver.send(*_standing(model, stamp))
            sent.append(stamp)
        repeat_until(executor, tick, lambda: driver.commands, "a command for the driver's sensors")
        assert {command.stamp_ns for command in driver.commands} <= set(sent)
        assert all(np.all(np.isfinite(command.effort)) for command in driver.commands)


def test_bad_sensor_messages_are_rejected_counted_and_never_commanded(ros_context, model):
    with _rig(ros_context) as (control, driver, executor):
        _, imu = _standing(model, TICK_NS)
        bad_joints = [JointState(name=list(JOINT_NAMES), position=[math.nan] + [0.0] * 5, velocity=[0.0] * 6,
                                 effort=[0.0] * 6),
                      JointState(name=['left_elbow', *JOINT_NAMES[1:]], position=[0.0] * 6, velocity=[0.0] * 6,
                                 effort=[0.0] * 6),
                      JointState(name=list(JOINT_NAMES[:5]), position=[0.0] * 5, velocity=[0.0] * 5,
                                 effort=[0.0] * 5)]
        bad_imu = imu_to_msg(imu)
        bad_imu.orientation.w = 2.0
        # Real time keeps the newest sample only (best effort, depth 1): one bad message at a time,
        # again until it is rejected.
        for publisher, msg, reason in [(driver.joints, bad_joints[0], 'not_finite'),
                                       (driver.joints, bad_joints[1], 'unknown_joint'),
                                       (driver.joints, bad_joints[2], 'missing_joint'),
                                       (driver.imu, bad_imu, None)]:
            before = sum(control.rejected.values())
            repeat_until(executor, lambda: publisher.publish(msg), lambda: sum(control.rejected.values()) > before,
                         f'the rejection of {reason or "a non-unit quaternion"}')
            if reason is not None:
                assert control.rejected[f'{contract.JOINT_STATES.name}/{reason}'] >= 1, control.rejected
        spin_for(executor, 0.2)
        assert driver.commands == []            # nothing was paired from them
        values = control.diagnostics_values()
        assert values['rejected_total'] == sum(control.rejected.values())
        assert any(contract.IMU.name in key for key in control.rejected)


def test_an_imu_sample_older_than_max_imu_age_gives_no_command(ros_context, model):
    with _rig(ros_context, max_imu_age_s=0.01) as (_, driver, executor):
        driver.imu.publish(imu_to_msg(_standing(model, TICK_NS)[1]))
        spin_for(executor, 0.1)
        driver.joints.publish(joint_state_to_msg(_standing(model, TICK_NS + 20_000_000)[0]))   # 20 ms later
        spin_for(executor, 0.3)
        assert driver.commands == []
        driver.imu.publish(imu_to_msg(_standing(model, TICK_NS + 22_000_000)[1]))
        spin_for(executor, 0.1)
        driver.joints.publish(joint_state_to_msg(_standing(model, TICK_NS + 24_000_000)[0]))   # 2 ms later
        wait_for(executor, lambda: driver.commands, 'the command for a fresh pair')
        assert [command.stamp_ns for command in driver.commands] == [TICK_NS + 24_000_000]


def test_the_effort_array_carries_the_joint_torques_in_contract_order(ros_context, model):
    with _rig(ros_context, effort_topic=contract.EFFORT_ARRAY_TOPIC, joint_command_output='both') as (
            _, driver, executor):
        stamps = iter(range(TICK_NS, 10_000 * TICK_NS, TICK_NS))
        repeat_until(executor, lambda: driver.send(*_standing(model, next(stamps))),
                     lambda: driver.commands and driver.efforts, 'both command forms')
        wait_for(executor, lambda: len(driver.efforts) >= len(driver.commands), 'the array of each command')
        # Each array is its command's effort, in JOINT_NAMES order (the stamped form is by name).
        np.testing.assert_array_equal(driver.efforts[0], driver.commands[0].effort)


def test_the_loop_over_topics_uses_no_simulation_topic(ros_context):
    control = _node(ros_context)
    try:
        topics = {name for name, _ in control.get_subscriber_names_and_types_by_node(control.get_name(), '/')}
        topics |= {name for name, _ in control.get_publisher_names_and_types_by_node(control.get_name(), '/')}
    finally:
        control.destroy_node()
    assert {contract.JOINT_STATES.name, contract.IMU.name, contract.JOINT_COMMANDS.name,
            contract.THRUSTER_COMMAND.name} <= topics
    assert not [topic for topic in topics if topic.startswith('/sim/')], topics


def test_the_console_script_exits_2_with_one_line_on_a_bad_parameter():
    assert_console_script_refuses('harpy-control', 'leg.swing_frequency_rad_s', '-1.0')
