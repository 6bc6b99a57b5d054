"""The control node over real rclpy and DDS (harpy_control.control_node).

Expectations: the direct loop (the reference composition of the same cores) for the commands; the
contract for the topics; the stage nodes' own checks for the prefixed parameters."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_control.control_node import ControlNode
from harpy_msgs_py import contract, wire
from ros_helpers import wait_for

DURATION_S = 2.0
PUSH = '0.8:6.0,3.0'


def _sim_node(context, duration_s=DURATION_S, **overrides):
    parameters = {'hardware': 'sim', 'mode': 'lockstep', 'end_time_s': duration_s,
                  'sim.scripted_pushes': PUSH, 'publish.commands_hz': 500.0, **overrides}
    return ControlNode(context=context, parameter_overrides=[Parameter(name, value=value)
                                                             for name, value in parameters.items()])


def _command_log(node, context):
    """Every /joint_commands message the node publishes, decoded, in a deep reliable history."""
    received = []
    listener = node.create_subscription(
        JointState, contract.JOINT_COMMANDS.name, lambda data: received.append(wire.decode_joint_command(data)),
        QoSProfile(depth=100_000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    return received, listener


def test_lockstep_node_with_the_sim_inside_equals_the_direct_loop(ros_context):
    from harpy_sim_node.pushes import parse_pushes
    reference = run_direct_loop(DirectLoopConfig(duration_s=DURATION_S, pushes=parse_pushes(PUSH)))
    node = _sim_node(ros_context)
    received, _ = _command_log(node, ros_context)
    executor = EventsExecutor(context=ros_context)
    executor.add_node(node)
    try:
        wait_for(executor, lambda: node.finished and len(received) >= reference.t.size, 'the run and its commands')
    finally:
        executor.shutdown()
        node.destroy_node()
    assert [command.stamp_ns for command in received] == [round(t * 1e9) for t in reference.t]
    np.testing.assert_array_equal(np.array([command.effort for command in received]), reference.joint_torque)


def test_a_failing_stage_brings_the_safe_command_and_the_node_lives_on(ros_context):
    node = _sim_node(ros_context, duration_s=1.0)
    received, _ = _command_log(node, ros_context)
    planner = node.chain.planner
    real_plan = planner.plan
    fail_at_ns = 500_000_000

    def plan_that_breaks(com, *args, **kwargs):          # a fault drill: the planner raises from 0.5 s on
        if com.stamp_ns >= fail_at_ns:
            raise RuntimeError('drill: planner broke')
        return real_plan(com, *args, **kwargs)
    planner.plan = plan_that_breaks
    executor = EventsExecutor(context=ros_context)
    executor.add_node(node)
    try:
        wait_for(executor, lambda: node.finished and len(received) >= 500, 'the run past the failure')
        values = node.diagnostics_values()
    finally:
        executor.shutdown()
        node.destroy_node()
    assert values['failure'].startswith('planner: RuntimeError: drill')
    after = [command for command in received if command.stamp_ns > fail_at_ns]
    assert len(after) > 200
    # The safe command: joint damping only, tau = -kd * qdot within the torque limits (zero thrust).
    assert all(np.all(np.abs(command.effort) < 5.0) for command in after)
    assert node.chain.controller.fallbacks >= len(after)


def test_stage_parameters_keep_their_names_and_checks_under_a_prefix(ros_context):
    node = _sim_node(ros_context)
    try:
        refused = node.set_parameters([Parameter('leg.swing_frequency_rad_s', value=-1.0)])[0]
        assert not refused.successful and 'swing_frequency_rad_s' in refused.reason
        accepted = node.set_parameters([Parameter('leg.swing_frequency_rad_s', value=35.0)])[0]
        assert accepted.successful
        assert node.chain.controller.config.swing_frequency_rad_s == 35.0
        assert not node.set_parameters([Parameter('leg.thrust_n', value=100.0)])[0].successful   # >= m g
        assert node.set_parameters([Parameter('estimator.foot_velocity_noise', value=0.05)])[0].successful
        assert node.chain.estimator.config.foot_velocity_noise == 0.05
        assert not node.set_parameters([Parameter('planner.horizon', value=0)])[0].successful
    finally:
        node.destroy_node()


def test_the_parameter_file_declares_what_the_node_has(ros_context):
    """config/control_node.yaml names every parameter the node declares (and nothing else), with the
    declared defaults, so a user editing it edits what runs."""
    import yaml
    from harpy_msgs_py.model import config_dir
    tree = yaml.safe_load((config_dir() / 'control_node.yaml').read_text())['harpy_control']['ros__parameters']

    def flat(values, prefix=''):
        for name, value in values.items():
            if isinstance(value, dict):
                yield from flat(value, f'{prefix}{name}.')
            else:
                yield f'{prefix}{name}', value
    in_file = dict(flat(tree))
    node = _sim_node(ros_context)
    try:
        declared = {name: node.get_parameter(name).value for name in node._parameters
                    if name not in ('use_sim_time', 'start_type_description_service')
                    and not name.startswith('sim.')}
    finally:
        node.destroy_node()
    in_file = {name: value for name, value in in_file.items() if not name.startswith('sim.')}
    overridden = {'hardware', 'mode', 'end_time_s', 'publish.commands_hz'}
    assert set(in_file) == set(declared)
    for name, value in in_file.items():
        if name not in overridden:
            assert declared[name] == pytest.approx(value) if isinstance(value, float) else declared[name] == value, name


def test_the_planner_from_a_topic_gives_the_commands_of_the_planner_in_the_loop(ros_context):
    # The same planner core as a harpy-cp-planner node: in lockstep each planning tick waits for its
    # footstep, so the commands are the direct loop's (the planner takes the stance foot of the tick
    # before from /gait/stance_foot, sent before the CoM estimate it plans on), but for the CoM's
    # trip through an Odometry message (its twist rotated into the child frame and back, REP 105,
    # which changes the last bits of a float64: 1e-11 N m here, held to 1e-6 N m over the run).
    from harpy_cp_planner.cp_planner_node import CpPlannerNode
    from harpy_sim_node.pushes import parse_pushes
    reference = run_direct_loop(DirectLoopConfig(duration_s=DURATION_S, pushes=parse_pushes(PUSH)))
    node = _sim_node(ros_context, planner_source='topic')
    planner = CpPlannerNode(context=ros_context, parameter_overrides=[Parameter('lockstep', value=True)])
    received, _ = _command_log(node, ros_context)
    executor = EventsExecutor(context=ros_context)
    executor.add_node(planner)
    executor.add_node(node)
    try:
        wait_for(executor, lambda: node.finished and len(received) >= reference.t.size, 'the run and its commands')
        waits = node.footstep_waits_expired
    finally:
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()
    assert waits == 0
    assert [command.stamp_ns for command in received] == [round(t * 1e9) for t in reference.t]
    np.testing.assert_allclose(np.array([command.effort for command in received]), reference.joint_torque,
                               rtol=0.0, atol=1e-6)


def test_cmd_vel_sets_the_walking_velocity_and_yaw_rate_within_their_limits(ros_context):
    # linear x, y: the planner stage's velocity, clamped per axis to planner.max_cmd_vel; angular.z:
    # the leg stage's yaw rate, clamped to leg.max_yaw_rate_rad_s; a non-finite command is refused
    # and the previous one stays. Each clamp (cmd_vel_clamped) and refusal (rejected) is counted.
    from geometry_msgs.msg import Twist
    node = _sim_node(ros_context)
    try:
        limit = node.get_parameter('planner.max_cmd_vel').value
        yaw_limit = node.get_parameter('leg.max_yaw_rate_rad_s').value

        def twist(x, y, z):
            msg = Twist()
            msg.linear.x, msg.linear.y, msg.angular.z = x, y, z
            return msg
        node._on_cmd_vel(twist(0.2, -0.1, 0.3))
        np.testing.assert_array_equal(node.chain.cmd_vel_heading, [0.2, -0.1])
        assert node.chain.controller.config.yaw_rate_rad_s == 0.3
        node._on_cmd_vel(twist(5.0, 5.0, 0.0))
        np.testing.assert_array_equal(node.chain.cmd_vel_heading, [limit[0], limit[1]])
        node._on_cmd_vel(twist(float('nan'), 0.0, 0.0))
        np.testing.assert_array_equal(node.chain.cmd_vel_heading, [limit[0], limit[1]])
        assert node.rejected[f'{contract.CMD_VEL.name}/not_finite'] == 1
        assert node.cmd_vel_clamped == 1 and sum(node.rejected.values()) == 1   # clamped is taken, not rejected
        node._on_cmd_vel(twist(0.0, 0.0, 10.0 * yaw_limit))
        assert node.chain.controller.yaw_rate_rad_s == pytest.approx(yaw_limit) and node.cmd_vel_clamped == 2
    finally:
        node.destroy_node()


def test_cmd_vel_yaw_is_refused_with_thrusters_fixed_to_the_torso(ros_context):
    from geometry_msgs.msg import Twist
    node = _sim_node(ros_context, thrust_frame='body')
    try:
        msg = Twist()
        msg.angular.z = 0.3
        node._on_cmd_vel(msg)
        assert node.rejected[f'{contract.CMD_VEL.name}/no_yaw_authority'] == 1
        assert node.chain.controller.config.yaw_rate_rad_s == 0.0
    finally:
        node.destroy_node()


def test_on_the_fake_bus_the_loop_answers_each_bus_cycle(ros_context):
    # hardware fake_bus: the driver template's bus in the node's process, read at each tick's wall
    # time (real time). The robot hangs in its harness: the loop estimates and commands, the bus
    # takes the torques (within the joint limits) and the thrust, one answer per cycle read.
    from harpy_msgs_py.model import load_model
    node = ControlNode(context=ros_context, parameter_overrides=[Parameter('hardware', value='fake_bus')])
    executor = EventsExecutor(context=ros_context)
    executor.add_node(node)
    try:
        wait_for(executor, lambda: node.loop.ticks >= 200, '200 bus cycles')
        values = node.diagnostics_values()
        torques = node.hardware.bus._torque
    finally:
        executor.shutdown()
        node.destroy_node()
    assert values['ticks'] >= 200 and values['failure'] == 'none'
    assert np.all(np.isfinite(torques)) and np.any(torques != 0.0)
    assert np.all(np.abs(torques) <= load_model().torque_limits)
    assert 0.0 < values['command_latency_p50_ms'] < 2.0
