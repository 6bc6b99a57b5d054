"""The leg controller node over real rclpy/DDS: lockstep pairing of the four inputs by stamp, the
published commands equal the pure core's, gait state and thrust setpoint latched, rejections counted
on /diagnostics, parameters refused with a reason. Waits are on conditions (matches, messages)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (footstep_to_msg, joint_command_from_msg, joint_state_to_msg,
                                   odometry_to_msg, stamp_to_ns, stance_foot_from_msg,
                                   thruster_command_from_msg, vector_from_msg)
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ODOM_FRAME
from harpy_msgs_py.params import ParameterConfigError
from harpy_msgs_py.samples import BaseState, Footstep, JointStateSample

from harpy_leg_control.kinematics import foot_position, whole_body_com
from harpy_leg_control.leg_control import LegControlConfig, LegController
from harpy_leg_control.leg_controller_node import LegControllerNode

TICK_NS = 2_000_000


def inputs(model, stamp):
    """Standing still, upright, feet on the ground; footstep under the right hip."""
    q = np.array(model.standing_joint_positions, dtype=float)
    height = model.foot_radius - foot_position(model, 0, q[:3])[2]
    joints = JointStateSample(stamp, q, np.zeros(6), np.zeros(6))
    base = BaseState(stamp, np.array([0.0, 0.0, height]), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3),
                     np.zeros(3))
    com = BaseState(stamp, base.position + whole_body_com(model, q)[0], base.orientation, np.zeros(3),
                    np.zeros(3))
    footstep = Footstep(stamp, np.array([0.01, -0.1, 0.0]))
    return joints, base, com, footstep


class Rig:
    def __init__(self, context, **node_kwargs):
        self.node = LegControllerNode(context=context, **node_kwargs)
        self.probe = Node('leg_controller_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        def pub(topic):
            return self.probe.create_publisher(topic.msg_type, topic.name, topic.qos)
        self.pubs = {'joints': pub(contract.JOINT_STATES), 'odom': pub(contract.STATE_ESTIMATE),
                     'com': pub(contract.COM_ESTIMATE), 'footstep': pub(contract.FOOTSTEP)}
        self.received = {name: [] for name in
                         ('joint_commands', 'thrusters', 'stance', 'setpoint', 'diagnostics')}
        for topic, name in ((contract.JOINT_COMMANDS, 'joint_commands'),
                            (contract.THRUSTER_COMMAND, 'thrusters'),
                            (contract.STANCE_FOOT, 'stance'), (contract.THRUST_SETPOINT, 'setpoint'),
                            (contract.DIAGNOSTICS, 'diagnostics')):
            self.probe.create_subscription(topic.msg_type, topic.name, self.received[name].append, topic.qos)
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
                        and self.node.count_subscribers(contract.JOINT_COMMANDS.name) > 0
                        and self.node.count_subscribers(contract.THRUSTER_COMMAND.name) > 0
                        and self.node.count_subscribers(contract.STANCE_FOOT.name) > 0, 'discovery')

    def publish(self, name, sample):
        msg = {'joints': joint_state_to_msg,
               'odom': lambda s: odometry_to_msg(s, ODOM_FRAME, BASE_FRAME),
               'com': lambda s: odometry_to_msg(s, ODOM_FRAME, COM_FRAME),
               'footstep': footstep_to_msg}[name](sample)
        self.pubs[name].publish(msg)
        return msg

    def spin_until(self, condition, what, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def diagnostic_values(self):
        status = self.received['diagnostics'][-1].status[0]
        return {value.key: value.value for value in status.values}, status

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def rig(ros_context):
    rig = Rig(ros_context)
    yield rig
    rig.close()


def test_one_command_per_complete_stamp_equal_to_the_core(rig, model):
    stamps = [k * TICK_NS for k in range(1, 4)]
    for stamp in stamps:
        samples = dict(zip(('joints', 'odom', 'com', 'footstep'), inputs(model, stamp)))
        for name in ('footstep', 'com', 'joints', 'odom'):      # any order
            rig.publish(name, samples[name])
        # The latched footstep keeps only the last value: wait for each tick's command.
        rig.spin_until(lambda: len(rig.received['joint_commands']) == stamps.index(stamp) + 1, 'command')
    rig.spin_until(lambda: len(rig.received['thrusters']) == 3, 'thruster commands')
    rig.spin_for(0.2)
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.received['joint_commands']] == stamps
    # The gait state is published once (the first step), the thrust setpoint at start-up (latched).
    assert len(rig.received['stance']) == 1
    assert stance_foot_from_msg(rig.received['stance'][0]).foot == 'left_foot'
    assert vector_from_msg(rig.received['setpoint'][-1])[2] == 0.0
    # The shell adds nothing: the core fed the same samples gives the same torques and thrust.
    core = LegController(model, LegControlConfig())
    for stamp, msg, thrust_msg in zip(stamps, rig.received['joint_commands'], rig.received['thrusters']):
        expected = core.update(*inputs(model, stamp))
        np.testing.assert_allclose(joint_command_from_msg(msg).effort, expected.joint_command.effort,
                                   atol=1e-9)
        np.testing.assert_allclose(thruster_command_from_msg(thrust_msg).forces, expected.thrusters.forces,
                                   atol=1e-9)


def test_an_incomplete_tick_waits(rig, model):
    joints, base, com, footstep = inputs(model, TICK_NS)
    for name, sample in (('joints', joints), ('odom', base), ('com', com)):
        rig.publish(name, sample)
    rig.spin_for(0.4)
    assert rig.received['joint_commands'] == []
    rig.publish('footstep', footstep)
    rig.spin_until(lambda: len(rig.received['joint_commands']) == 1, 'the completed tick')


def test_bad_messages_are_rejected_counted_and_never_produce_nan(rig, model):
    joints, base, com, footstep = inputs(model, TICK_NS)
    bad_joints = joint_state_to_msg(joints)
    bad_joints.velocity[1] = math.nan
    rig.pubs['joints'].publish(bad_joints)
    bad_odom = odometry_to_msg(base, ODOM_FRAME, BASE_FRAME)
    bad_odom.pose.pose.position.x = math.inf
    rig.pubs['odom'].publish(bad_odom)
    bad_footstep = footstep_to_msg(footstep)
    bad_footstep.header.frame_id = 'map'
    rig.pubs['footstep'].publish(bad_footstep)

    def counted():
        return rig.received['diagnostics'] and rig.diagnostic_values()[0].get('rejected_total') == '3'
    rig.spin_until(counted, 'three rejections on /diagnostics')
    values, status = rig.diagnostic_values()
    assert values['rejected /joint_states/not_finite'] == '1'
    assert values['rejected /state_estimate/odom/not_finite'] == '1'
    assert values['rejected /planner/footstep/wrong_frame'] == '1'
    assert status.level == status.WARN
    assert rig.received['joint_commands'] == []
    for name, sample in (('joints', joints), ('odom', base), ('com', com), ('footstep', footstep)):
        rig.publish(name, sample)
    rig.spin_until(lambda: len(rig.received['joint_commands']) == 1, 'the command from valid inputs')
    assert np.all(np.isfinite(joint_command_from_msg(rig.received['joint_commands'][0]).effort))


def test_thrust_changes_at_run_time_and_bad_values_are_refused(rig, model):
    rig.spin_until(lambda: rig.received['setpoint'], 'the start-up setpoint')
    weight = model.total_mass * GRAVITY
    refused = rig.node.set_parameters([Parameter('thrust_n', value=weight)])[0]
    assert not refused.successful and 'thrust_n' in refused.reason
    refused = rig.node.set_parameters([Parameter('height_kp', value=-5.0)])[0]
    assert not refused.successful and 'height_kp' in refused.reason
    accepted = rig.node.set_parameters([Parameter('thrust_n', value=12.0)])[0]
    assert accepted.successful
    assert rig.node.controller.thrust_n == 12.0
    rig.spin_until(lambda: vector_from_msg(rig.received['setpoint'][-1])[2] == 12.0, 'the new setpoint')
    assert rig.node.set_parameters([Parameter('swing_kp', value=[100.0, 120.0, 140.0])])[0].successful
    assert rig.node.controller.config.swing_kp == (100.0, 120.0, 140.0)


def test_bad_start_up_parameter_stops_the_node(ros_context):
    with pytest.raises(ParameterConfigError, match='swing_kd'):
        LegControllerNode(context=ros_context, parameter_overrides=[Parameter('swing_kd', value=[1.0, 2.0])])
    with pytest.raises(ParameterConfigError, match='thrust_n'):
        LegControllerNode(context=ros_context, parameter_overrides=[Parameter('thrust_n', value=100.0)])


def test_parameter_file_loads_and_matches_the_core_defaults(ros_context, model):
    import rclpy
    import yaml
    from rclpy.context import Context

    from harpy_msgs_py.model import config_dir

    path = config_dir() / 'leg_controller_node.yaml'
    from_file = yaml.safe_load(path.read_text())['harpy_leg_controller']['ros__parameters']
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)],
               domain_id=ros_context.get_domain_id())
    try:
        node = LegControllerNode(context=context)
        for name, value in from_file.items():
            assert node.get_parameter(name).value == pytest.approx(value), name
        from harpy_leg_control.gait import GaitConfig
        assert node.controller.config == LegControlConfig(gait=GaitConfig(step_period_s=model.step_period))
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_console_script_exits_2_with_one_line_on_a_bad_parameter(domain_id):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(sys.executable).with_name('harpy-leg-controller')
    done = subprocess.run([str(script), '--ros-args', '-p', 'height_kp:=-1.0'],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert 'height_kp' in done.stderr and done.stderr.count('\n') == 1


def test_realtime_mode_answers_every_joint_state_with_the_latest_estimate(ros_context, model):
    rig = Rig(ros_context, parameter_overrides=[Parameter('lockstep', value=False)])
    try:
        joints, base, com, _ = inputs(model, TICK_NS)
        rig.publish('joints', joints)
        rig.spin_for(0.3)
        assert rig.received['joint_commands'] == []          # no estimate yet: nothing to answer with
        rig.publish('odom', base)
        rig.publish('com', com)
        rig.spin_for(0.3)
        for k in (2, 3):                                      # no footstep at all: feet hold their places
            rig.publish('joints', inputs(model, k * TICK_NS)[0])
        rig.spin_until(lambda: len(rig.received['joint_commands']) == 2, 'two commands')
        assert [stamp_to_ns(msg.header.stamp) for msg in rig.received['joint_commands']] == [2 * TICK_NS,
                                                                                            3 * TICK_NS]
    finally:
        rig.close()


def test_subscribes_only_to_hardware_topics(rig):
    names = {subscription.topic_name for subscription in rig.node.subscriptions}
    assert names == {contract.JOINT_STATES.name, contract.STATE_ESTIMATE.name, contract.COM_ESTIMATE.name,
                     contract.FOOTSTEP.name}
    assert all(contract.TOPICS_BY_NAME[name].hardware for name in names)


def test_sim_time_going_back_restarts_the_gait(rig, model):
    # A sim reset restarts its clock at 0: a complete tick older than the last one starts the gait
    # afresh (stance on the first foot again, step count 0) instead of being refused for ever.
    def tick(stamp):
        samples = dict(zip(('joints', 'odom', 'com', 'footstep'), inputs(model, stamp)))
        before = len(rig.received['joint_commands'])
        for name in ('joints', 'odom', 'com', 'footstep'):
            rig.publish(name, samples[name])
        rig.spin_until(lambda: len(rig.received['joint_commands']) > before, f'command for {stamp}')
        return stamp_to_ns(rig.received['joint_commands'][-1].header.stamp)

    for k in range(1, 200):
        assert tick(k * TICK_NS) == k * TICK_NS
    assert rig.node.controller.gait.steps > 0
    assert tick(0) == 0
    assert rig.node.controller.gait.steps == 0
    assert tick(TICK_NS) == TICK_NS
