"""The state estimator node over real rclpy/DDS: pairing by stamp, rejections on /diagnostics,
parameter refusal. Every wait is on a condition (messages received, peers matched), not a sleep."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (imu_to_msg, joint_state_to_msg, odometry_from_msg, stamp_to_ns,
                                   stance_foot_to_msg)
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ODOM_FRAME
from harpy_msgs_py.params import ParameterConfigError
from harpy_msgs_py.samples import ImuSample, JointStateSample, StanceFoot

from harpy_leg_control.estimator import StateEstimator
from harpy_leg_control.kinematics import foot_position
from harpy_leg_control.state_estimator_node import StateEstimatorNode

TICK_NS = 2_000_000


def standing_samples(model, stamp_ns):
    """The robot standing still, upright: IMU reads +g along z, joints at the standing pose."""
    imu = ImuSample(stamp_ns, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 0.0, GRAVITY]))
    joints = JointStateSample(stamp_ns, np.array(model.standing_joint_positions), np.zeros(6), np.zeros(6))
    return imu, joints


class Rig:
    """The estimator node plus a test node publishing sensors and recording outputs, one executor."""

    def __init__(self, context, **node_kwargs):
        self.node = StateEstimatorNode(context=context, **node_kwargs)
        self.probe = Node('estimator_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.imu_pub = self.probe.create_publisher(contract.IMU.msg_type, contract.IMU.name,
                                                   contract.IMU.qos)
        self.joint_pub = self.probe.create_publisher(contract.JOINT_STATES.msg_type,
                                                     contract.JOINT_STATES.name, contract.JOINT_STATES.qos)
        self.stance_pub = self.probe.create_publisher(contract.STANCE_FOOT.msg_type,
                                                      contract.STANCE_FOOT.name, contract.STANCE_FOOT.qos)
        self.odom, self.com, self.diagnostics = [], [], []
        self.probe.create_subscription(contract.STATE_ESTIMATE.msg_type, contract.STATE_ESTIMATE.name,
                                       self.odom.append, contract.STATE_ESTIMATE.qos)
        self.probe.create_subscription(contract.COM_ESTIMATE.msg_type, contract.COM_ESTIMATE.name,
                                       self.com.append, contract.COM_ESTIMATE.qos)
        self.probe.create_subscription(contract.DIAGNOSTICS.msg_type, contract.DIAGNOSTICS.name,
                                       self.diagnostics.append, contract.DIAGNOSTICS.qos)
        self.spin_until(lambda: (self.imu_pub.get_subscription_count() > 0
                                 and self.joint_pub.get_subscription_count() > 0
                                 and self.stance_pub.get_subscription_count() > 0
                                 and self.node.count_subscribers(contract.STATE_ESTIMATE.name) > 0
                                 and self.node.count_subscribers(contract.COM_ESTIMATE.name) > 0),
                        'discovery')

    def spin_until(self, condition, what, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def latest_diagnostic_values(self):
        status = self.diagnostics[-1].status[0]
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


def test_one_odom_and_one_com_per_paired_stamp(rig, model):
    stamps = [k * TICK_NS for k in range(1, 6)]
    for stamp in stamps:
        imu, joints = standing_samples(model, stamp)
        rig.imu_pub.publish(imu_to_msg(imu))
        rig.joint_pub.publish(joint_state_to_msg(joints))
    rig.spin_until(lambda: len(rig.odom) >= 5 and len(rig.com) >= 5, 'five estimates')
    rig.spin_for(0.3)     # nothing more may arrive
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == stamps
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.com] == stamps
    assert {(msg.header.frame_id, msg.child_frame_id) for msg in rig.odom} == {(ODOM_FRAME, BASE_FRAME)}
    assert {(msg.header.frame_id, msg.child_frame_id) for msg in rig.com} == {(ODOM_FRAME, COM_FRAME)}
    # Standing still: zero velocity, base at the height that puts the feet on the ground.
    state = odometry_from_msg(rig.odom[-1])
    q = model.standing_joint_positions
    np.testing.assert_allclose(state.linear_velocity, 0.0, atol=1e-9)
    standing_height = model.foot_radius - foot_position(model, 0, q[:3])[2]
    assert state.position[2] == pytest.approx(standing_height, abs=1e-9)
    # The shell adds nothing: same numbers as the pure core fed the same samples.
    core = StateEstimator(model)
    for stamp in stamps:
        expected = core.update(*standing_samples(model, stamp), None)
    np.testing.assert_allclose(odometry_from_msg(rig.com[-1]).position, expected.com.position, atol=1e-12)
    # Covariances: the filter's position and velocity blocks (upright: base_link axes = odom axes).
    pose_cov = np.array(rig.odom[-1].pose.covariance).reshape(6, 6)
    twist_cov = np.array(rig.odom[-1].twist.covariance).reshape(6, 6)
    np.testing.assert_allclose(pose_cov[:3, :3], expected.covariance[:3, :3], atol=1e-15)
    np.testing.assert_allclose(twist_cov[:3, :3], expected.covariance[3:, 3:], atol=1e-15)
    assert np.all(np.linalg.eigvalsh(expected.covariance) > 0.0)


def test_mismatched_stamps_wait_for_their_partner(rig, model):
    imu1, joints1 = standing_samples(model, 1 * TICK_NS)
    imu2, joints2 = standing_samples(model, 2 * TICK_NS)
    rig.imu_pub.publish(imu_to_msg(imu1))
    rig.joint_pub.publish(joint_state_to_msg(joints2))
    rig.spin_for(0.5)
    assert rig.odom == [] and rig.com == []
    rig.joint_pub.publish(joint_state_to_msg(joints1))
    rig.spin_until(lambda: len(rig.odom) == 1, 'the tick-1 estimate')
    assert stamp_to_ns(rig.odom[0].header.stamp) == TICK_NS
    rig.imu_pub.publish(imu_to_msg(imu2))
    rig.spin_until(lambda: len(rig.odom) == 2 and len(rig.com) == 2, 'the tick-2 estimate')
    assert stamp_to_ns(rig.odom[1].header.stamp) == 2 * TICK_NS


def test_bad_messages_are_rejected_and_counted_on_diagnostics(rig, model):
    imu, joints = standing_samples(model, TICK_NS)
    bad_imu = imu_to_msg(imu)
    bad_imu.linear_acceleration.z = float('nan')
    bad_joints = joint_state_to_msg(joints)
    bad_joints.name[2] = 'left_elbow'
    bad_stance = stance_foot_to_msg(StanceFoot(0, 'left_foot', np.zeros(3)))
    bad_stance.child_frame_id = 'tail'
    rig.imu_pub.publish(bad_imu)
    rig.joint_pub.publish(bad_joints)
    rig.stance_pub.publish(bad_stance)

    def counted():
        if not rig.diagnostics:
            return False
        values, _ = rig.latest_diagnostic_values()
        return values.get('rejected_total') == '3'
    rig.spin_until(counted, 'three rejections on /diagnostics')
    values, status = rig.latest_diagnostic_values()
    assert values['rejected /imu/data/not_finite'] == '1'
    assert values['rejected /joint_states/unknown_joint'] == '1'
    assert values['rejected /gait/stance_foot/unknown_foot'] == '1'
    assert values['estimates'] == '0'
    assert status.level == status.WARN
    assert rig.odom == []
    # The good partner samples of the same stamp still pair up and are used.
    rig.imu_pub.publish(imu_to_msg(imu))
    rig.joint_pub.publish(joint_state_to_msg(joints))
    rig.spin_until(lambda: len(rig.odom) == 1, 'the estimate from the valid samples')
    assert np.isfinite(odometry_from_msg(rig.odom[0]).position).all()


def test_latest_stance_foot_is_used(rig, model):
    rig.stance_pub.publish(stance_foot_to_msg(StanceFoot(0, 'right_foot', np.zeros(3))))
    rig.spin_until(lambda: (rig.diagnostics
                            and rig.latest_diagnostic_values()[0]['stance_foot'] == 'right_foot'),
                   'the stance foot on /diagnostics')
    rig.imu_pub.publish(imu_to_msg(standing_samples(model, TICK_NS)[0]))
    rig.joint_pub.publish(joint_state_to_msg(standing_samples(model, TICK_NS)[1]))
    rig.spin_until(lambda: len(rig.odom) == 1, 'one estimate')
    rig.spin_until(lambda: rig.diagnostics and rig.latest_diagnostic_values()[0]['estimates'] == '1',
                   'diagnostics after the estimate')
    values, _ = rig.latest_diagnostic_values()
    assert values['stance_foot'] == 'right_foot'
    assert (values['contact_left'], values['contact_right']) == ('False', 'True')


def test_bad_parameter_is_refused_with_a_reason(rig):
    result = rig.node.set_parameters([Parameter('foot_velocity_noise', value=-0.1)])[0]
    assert not result.successful
    assert 'foot_velocity_noise' in result.reason
    assert rig.node.get_parameter('foot_velocity_noise').value > 0.0
    accepted = rig.node.set_parameters([Parameter('foot_velocity_noise', value=0.02)])[0]
    assert accepted.successful
    assert rig.node.estimator.config.foot_velocity_noise == 0.02


def test_bad_start_up_parameter_stops_the_node(ros_context):
    with pytest.raises(ParameterConfigError, match='accel_noise_density'):
        StateEstimatorNode(context=ros_context,
                           parameter_overrides=[Parameter('accel_noise_density', value=float('nan'))])


def test_parameter_file_loads_and_matches_the_core_defaults(ros_context):
    import rclpy
    import yaml
    from rclpy.context import Context

    from harpy_leg_control.estimator import EstimatorConfig
    from harpy_msgs_py.model import config_dir

    path = config_dir() / 'state_estimator_node.yaml'
    from_file = yaml.safe_load(path.read_text())['harpy_state_estimator']['ros__parameters']
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)],
               domain_id=ros_context.get_domain_id())
    try:
        node = StateEstimatorNode(context=context)
        for name, value in from_file.items():
            assert node.get_parameter(name).value == pytest.approx(value), name
        assert node.estimator.config == EstimatorConfig(**{
            name: value for name, value in from_file.items() if hasattr(EstimatorConfig, name)})
        assert node.estimator.config == EstimatorConfig()
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_console_script_exits_2_with_one_line_on_a_bad_parameter(domain_id):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(sys.executable).with_name('harpy-state-estimator')
    done = subprocess.run([str(script), '--ros-args', '-p', 'accel_noise_density:=-1.0'],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert 'accel_noise_density' in done.stderr and done.stderr.count('\n') == 1


def test_diagnostics_follow_sim_time(ros_context):
    # With use_sim_time the 2 Hz report runs on /clock: its stamp is sim time, not wall time.
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    rig = Rig(ros_context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    try:
        clock_pub = rig.probe.create_publisher(contract.CLOCK.msg_type, contract.CLOCK.name,
                                               contract.CLOCK.qos)
        rig.spin_until(lambda: clock_pub.get_subscription_count() > 0, 'the clock subscription')
        sim_ns = 7_000_000_000

        def advanced():
            nonlocal sim_ns
            sim_ns += 100_000_000
            clock_pub.publish(Clock(clock=Time(sec=sim_ns // 1_000_000_000,
                                               nanosec=sim_ns % 1_000_000_000)))
            return bool(rig.diagnostics)
        rig.spin_until(advanced, 'a diagnostics report on sim time')
        stamp = stamp_to_ns(rig.diagnostics[0].header.stamp)
        assert 7_000_000_000 < stamp <= sim_ns
    finally:
        rig.close()


def test_repeated_tick_is_dropped_and_time_going_back_restarts_the_estimate(rig, model):
    def publish(stamp):
        imu, joints = standing_samples(model, stamp)
        rig.imu_pub.publish(imu_to_msg(imu))
        rig.joint_pub.publish(joint_state_to_msg(joints))
    for stamp in (1 * TICK_NS, 2 * TICK_NS, 3 * TICK_NS):
        publish(stamp)
    rig.spin_until(lambda: len(rig.odom) == 3, 'three estimates')
    publish(3 * TICK_NS)                      # the same tick again: no second estimate
    publish(1 * TICK_NS)                      # time went back (sim reset): a fresh estimate
    rig.spin_until(lambda: len(rig.odom) == 4, 'the estimate after the reset')
    rig.spin_for(0.3)
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == [k * TICK_NS for k in (1, 2, 3, 1)]
    rig.spin_until(lambda: rig.diagnostics and rig.latest_diagnostic_values()[0]['time_resets'] == '1',
                   'the reset on /diagnostics')
    np.testing.assert_array_equal(odometry_from_msg(rig.odom[3]).position,
                                  odometry_from_msg(rig.odom[0]).position)   # started afresh
    values, _ = rig.latest_diagnostic_values()
    assert values['rejected sensors/repeated_stamp'] == '1'
    assert values['estimates'] == '4'


def test_lockstep_with_the_sim_node_reproduces_the_direct_loop(ros_context, model):
    # The real sim node in lockstep, this estimator node, and a probe that answers each estimate
    # with a joint PD command (zero thrust) for the same tick. The estimates must equal those of the
    # cores composed directly (HarpyWorld + StateEstimator, same PD, same seeded sensor noise):
    # the shell pairs exactly the samples of each tick and adds nothing.
    from harpy_msgs_py.convert import (joint_command_to_msg, joint_state_from_msg,
                                       thruster_command_to_msg)
    from harpy_msgs_py.samples import JointCommand, ThrusterCommand
    from harpy_sim_node.sim_node import build_sim_node
    from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

    ticks = 150
    noise = {'gyro_std': 0.005, 'accel_std': 0.05, 'encoder_std': 5e-4, 'encoder_velocity_std': 0.05}
    target = np.array(model.standing_joint_positions)

    def pd(position, velocity):
        return 150.0 * (target - position) - 3.0 * velocity

    world = HarpyWorld(model, SimConfig(noise=SensorNoise(**noise), seed=3))
    core = StateEstimator(model)
    expected = []
    for _ in range(ticks):
        joints = world.joint_states()
        expected.append(core.update(world.imu(), joints, None).base)
        world.step(pd(joints.position, joints.velocity), np.zeros((2, 3)))
    world.close()

    estimator = StateEstimatorNode(context=ros_context)
    probe = Node('lockstep_probe', context=ros_context)
    sim = build_sim_node(context=ros_context,
                         parameter_overrides={'min_subscribers': 2, 'seed': 3, **noise})
    joint_cmd_pub = probe.create_publisher(contract.JOINT_COMMANDS.msg_type,
                                           contract.JOINT_COMMANDS.name, contract.JOINT_COMMANDS.qos)
    thrust_pub = probe.create_publisher(contract.THRUSTER_COMMAND.msg_type,
                                        contract.THRUSTER_COMMAND.name, contract.THRUSTER_COMMAND.qos)
    joints_by_stamp, estimates, estimated = {}, [], set()

    def answer(stamp):
        """Command tick ``stamp`` once both its joint state and its estimate are in."""
        if stamp in joints_by_stamp and stamp in estimated:
            joints = joints_by_stamp.pop(stamp)
            joint_cmd_pub.publish(joint_command_to_msg(JointCommand(stamp, pd(joints.position,
                                                                              joints.velocity))))
            thrust_pub.publish(thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3)))))

    def on_joints(msg):
        sample = joint_state_from_msg(msg)
        joints_by_stamp[sample.stamp_ns] = sample
        answer(sample.stamp_ns)

    def on_odom(msg):
        estimates.append(msg)
        estimated.add(stamp_to_ns(msg.header.stamp))
        answer(stamp_to_ns(msg.header.stamp))

    probe.create_subscription(contract.JOINT_STATES.msg_type, contract.JOINT_STATES.name, on_joints,
                              contract.JOINT_STATES.qos)
    probe.create_subscription(contract.STATE_ESTIMATE.msg_type, contract.STATE_ESTIMATE.name, on_odom,
                              contract.STATE_ESTIMATE.qos)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (estimator, probe):
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 10.0
        while not (estimator.count_subscribers(contract.STATE_ESTIMATE.name) > 0
                   and estimator.count_publishers(contract.IMU.name) > 0
                   and joint_cmd_pub.get_subscription_count() > 0
                   and thrust_pub.get_subscription_count() > 0):
            assert time.monotonic() < deadline, 'discovery'
            executor.spin_once(timeout_sec=0.05)
        executor.add_node(sim)      # the sim's first tick waits for both /joint_states subscribers
        deadline = time.monotonic() + 60.0
        while len(estimates) < ticks:
            assert time.monotonic() < deadline, f'only {len(estimates)} lockstep ticks'
            executor.spin_once(timeout_sec=0.05)
        assert sim.lockstep_timeouts == 0
    finally:
        executor.shutdown()
        for node in (sim, estimator, probe):
            node.destroy_node()
    got = [odometry_from_msg(msg) for msg in estimates[:ticks]]
    assert [state.stamp_ns for state in got] == [state.stamp_ns for state in expected]
    np.testing.assert_allclose([s.position for s in got], [s.position for s in expected], atol=1e-12)
    np.testing.assert_allclose([s.linear_velocity for s in got], [s.linear_velocity for s in expected],
                               atol=1e-12)
