"""The state estimator node over real rclpy/DDS: pairing by stamp (lockstep) and with the latest IMU
sample (realtime, with its age limit), best-effort and reliable sensor drivers, rejections and
synchroniser counters on /diagnostics (on the steady clock), parameter refusal. Every wait is on a
condition (messages received, peers matched, reports), not a sleep."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (imu_to_msg, joint_state_to_msg, odometry_from_msg, stamp_to_ns,
                                   stance_foot_to_msg)
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ESTIMATOR_NODE, ODOM_FRAME
from harpy_msgs_py.params import ParameterConfigError
from harpy_msgs_py.samples import ImuSample, JointStateSample, StanceFoot

from harpy_leg_control.estimator import StateEstimator
from harpy_leg_control.kinematics import foot_jacobian, foot_position
from harpy_leg_control.state_estimator_node import StateEstimatorNode

from driver_qos import default_file_args, driver_qos
from ros_helpers import assert_console_script_refuses, repeat_until, spin_for, wait_for

TICK_NS = 2_000_000
LOCKSTEP = [Parameter('lockstep', value=True), Parameter('sensor_qos', value='reliable')]
"""What the lockstep graph sets: exact stamp pairing over reliable sensor delivery."""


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
        self.imu_pub = contract.IMU.publisher(self.probe)
        self.joint_pub = self.probe.create_publisher(contract.JOINT_STATES.msg_type,
                                                     contract.JOINT_STATES.name, contract.JOINT_STATES.qos)
        self.stance_pub = self.probe.create_publisher(contract.STANCE_FOOT.msg_type,
                                                      contract.STANCE_FOOT.name, contract.STANCE_FOOT.qos)
        self.odom, self.com, self.diagnostics = [], [], []
        self.probe.create_subscription(contract.STATE_ESTIMATE.msg_type, contract.STATE_ESTIMATE.name,
                                       self.odom.append, contract.STATE_ESTIMATE.qos)
        self.probe.create_subscription(contract.COM_ESTIMATE.msg_type, contract.COM_ESTIMATE.name,
                                       self.com.append, contract.COM_ESTIMATE.qos)
        # Only the estimator's own reports: another node of the same context (another test's
        # leftover) also publishes on /diagnostics.
        self.probe.create_subscription(contract.DIAGNOSTICS.msg_type, contract.DIAGNOSTICS.name,
                                       self._on_diagnostics, contract.DIAGNOSTICS.qos)
        wait_for(self.executor, lambda: (self.imu_pub.get_subscription_count() > 0
                                 and self.joint_pub.get_subscription_count() > 0
                                 and self.stance_pub.get_subscription_count() > 0
                                 and self.node.count_subscribers(contract.STATE_ESTIMATE.name) > 0
                                 and self.node.count_subscribers(contract.COM_ESTIMATE.name) > 0),
                        'discovery')

    def _on_diagnostics(self, msg) -> None:
        if msg.status and msg.status[0].name.startswith(f'{ESTIMATOR_NODE}:'):
            self.diagnostics.append(msg)

    def latest_diagnostic_values(self):
        status = self.diagnostics[-1].status[0]
        return {value.key: value.value for value in status.values}, status

    def wait_for_report(self, condition, what):
        """Spin until the latest /diagnostics values satisfy ``condition``; return them."""
        wait_for(self.executor, lambda: self.diagnostics and condition(self.latest_diagnostic_values()[0]), what)
        return self.latest_diagnostic_values()[0]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def rig(ros_context):
    """The node in lockstep (as the lockstep graph runs it)."""
    rig = Rig(ros_context, parameter_overrides=LOCKSTEP)
    yield rig
    rig.close()


def test_one_odom_and_one_com_per_paired_stamp(rig, model):
    stamps = [k * TICK_NS for k in range(1, 6)]
    for stamp in stamps:
        imu, joints = standing_samples(model, stamp)
        rig.imu_pub.publish(imu_to_msg(imu))
        rig.joint_pub.publish(joint_state_to_msg(joints))
    wait_for(rig.executor, lambda: len(rig.odom) >= 5 and len(rig.com) >= 5, 'five estimates')
    spin_for(rig.executor, 0.3)     # nothing more may arrive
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
    spin_for(rig.executor, 0.5)
    assert rig.odom == [] and rig.com == []
    rig.joint_pub.publish(joint_state_to_msg(joints1))
    wait_for(rig.executor, lambda: len(rig.odom) == 1, 'the tick-1 estimate')
    assert stamp_to_ns(rig.odom[0].header.stamp) == TICK_NS
    rig.imu_pub.publish(imu_to_msg(imu2))
    wait_for(rig.executor, lambda: len(rig.odom) == 2 and len(rig.com) == 2, 'the tick-2 estimate')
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
    wait_for(rig.executor, counted, 'three rejections on /diagnostics')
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
    wait_for(rig.executor, lambda: len(rig.odom) == 1, 'the estimate from the valid samples')
    assert np.isfinite(odometry_from_msg(rig.odom[0]).position).all()


def test_latest_stance_foot_is_used(rig, model):
    rig.stance_pub.publish(stance_foot_to_msg(StanceFoot(0, 'right_foot', np.zeros(3))))
    wait_for(rig.executor, lambda: (rig.diagnostics
                            and rig.latest_diagnostic_values()[0]['stance_foot'] == 'right_foot'),
                   'the stance foot on /diagnostics')
    rig.imu_pub.publish(imu_to_msg(standing_samples(model, TICK_NS)[0]))
    rig.joint_pub.publish(joint_state_to_msg(standing_samples(model, TICK_NS)[1]))
    wait_for(rig.executor, lambda: len(rig.odom) == 1, 'one estimate')
    wait_for(rig.executor, lambda: rig.diagnostics and rig.latest_diagnostic_values()[0]['estimates'] == '1',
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


def test_slip_gate_parameters_are_validated_and_released_feet_counted_on_diagnostics(rig, model):
    for bad in (-1.0, 0.0):
        result = rig.node.set_parameters([Parameter('slip_gate_threshold', value=bad)])[0]
        assert not result.successful and 'slip_gate_threshold' in result.reason
    assert rig.node.estimator.config.slip_gate_threshold == 16.27
    assert not rig.node.estimator.config.slip_gate
    assert rig.node.set_parameters([Parameter('slip_gate', value=True)])[0].successful
    assert rig.node.estimator.config.slip_gate
    # Standing on the left foot, at rest for five ticks, then three ticks whose left-leg joint rates
    # say the foot moves 1 m/s forward under the resting base (the IMU reads rest): a velocity
    # innovation of 1 m/s against S ~ 0.02 (m/s)^2 (initial velocity and measurement variances),
    # d^2 ~ 50 > 16.27, so each of the three is released and counted; the resting ticks are not.
    rig.stance_pub.publish(stance_foot_to_msg(StanceFoot(0, 'left_foot', np.zeros(3))))
    wait_for(rig.executor, lambda: (rig.diagnostics
                            and rig.latest_diagnostic_values()[0]['stance_foot'] == 'left_foot'),
                   'the stance foot on /diagnostics')
    q = np.array(model.standing_joint_positions)
    sliding_rates = np.concatenate([np.linalg.solve(foot_jacobian(model, 0, q[:3]), [1.0, 0.0, 0.0]),
                                    np.zeros(3)])
    for tick in range(1, 9):
        imu, joints = standing_samples(model, tick * TICK_NS)
        if tick > 5:
            joints = JointStateSample(joints.stamp_ns, joints.position, sliding_rates, joints.effort)
        rig.imu_pub.publish(imu_to_msg(imu))
        rig.joint_pub.publish(joint_state_to_msg(joints))
        wait_for(rig.executor, lambda: len(rig.odom) == tick, f'the estimate of tick {tick}')
    values = rig.wait_for_report(lambda values: values['estimates'] == '8', 'diagnostics after 8 estimates')
    assert values['slipping_foot_updates'] == '3'
    assert (values['contact_left'], values['contact_right']) == ('False', 'False')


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
    assert_console_script_refuses('harpy-state-estimator', 'accel_noise_density', '-1.0')


def test_diagnostics_run_on_the_steady_clock_stamped_with_sim_time(ros_context):
    # The report is timed by the steady clock, so it keeps coming while sim time stands still (a
    # paused or finished sim); with use_sim_time it is stamped with the node's clock: sim time.
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    rig = Rig(ros_context, parameter_overrides=[Parameter('use_sim_time', value=True),
                                                Parameter('diagnostics_period_s', value=0.1)])
    try:
        clock_pub = contract.CLOCK.publisher(rig.probe)
        wait_for(rig.executor, lambda: clock_pub.get_subscription_count() > 0, 'the clock subscription')
        sim_ns = 7_250_000_000
        clock_pub.publish(Clock(clock=Time(sec=sim_ns // 1_000_000_000, nanosec=sim_ns % 1_000_000_000)))
        wait_for(rig.executor, lambda: rig.node.get_clock().now().nanoseconds == sim_ns, 'the node on sim time')
        seen = len(rig.diagnostics)
        # No further /clock: sim time stands still, and reports keep coming.
        wait_for(rig.executor, lambda: len(rig.diagnostics) >= seen + 3, 'reports while sim time stands still')
        stamps = [stamp_to_ns(msg.header.stamp) for msg in rig.diagnostics[seen:]]
        assert set(stamps) <= {0, sim_ns}                    # 0: reported before the first /clock
        assert stamps[-2:] == [sim_ns, sim_ns]
    finally:
        rig.close()


def test_repeated_tick_is_answered_again_and_time_going_back_restarts_the_estimate(rig, model):
    def publish(stamp):
        imu, joints = standing_samples(model, stamp)
        rig.imu_pub.publish(imu_to_msg(imu))
        rig.joint_pub.publish(joint_state_to_msg(joints))
    for stamp in (1 * TICK_NS, 2 * TICK_NS, 3 * TICK_NS):
        publish(stamp)
    wait_for(rig.executor, lambda: len(rig.odom) == 3, 'three estimates')
    publish(3 * TICK_NS)                      # the same tick again (the sim's start-up repeat)
    wait_for(rig.executor, lambda: len(rig.odom) == 4 and len(rig.com) == 4, 'the repeated answer')
    publish(1 * TICK_NS)                      # time went back (sim reset): a fresh estimate
    wait_for(rig.executor, lambda: len(rig.odom) == 5, 'the estimate after the reset')
    spin_for(rig.executor, 0.3)
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == [k * TICK_NS for k in (1, 2, 3, 3, 1)]
    # The repeat is the same answer, not a second estimate from the same samples.
    assert rig.odom[3] == rig.odom[2] and rig.com[3] == rig.com[2]
    wait_for(rig.executor, lambda: rig.diagnostics and rig.latest_diagnostic_values()[0]['time_resets'] == '1',
                   'the reset on /diagnostics')
    np.testing.assert_array_equal(odometry_from_msg(rig.odom[4]).position,
                                  odometry_from_msg(rig.odom[0]).position)   # started afresh
    values, _ = rig.latest_diagnostic_values()
    # The repeated tick: each of its samples is a duplicate of the last match's (synchroniser rule).
    assert values['sync imu.duplicate'] == '1' and values['sync joints.duplicate'] == '1'
    assert not [key for key in values if key.startswith('sync ') and not key.endswith('.duplicate')]
    assert values['rejected_total'] == '0'
    assert values['estimates'] == '4' and values['repeated_answers'] == '1'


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

    estimator = StateEstimatorNode(context=ros_context, parameter_overrides=LOCKSTEP)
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

    contract.JOINT_STATES.subscribe(probe, on_joints)
    contract.STATE_ESTIMATE.subscribe(probe, on_odom)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (estimator, probe):
        executor.add_node(node)
    try:
        wait_for(executor, lambda: (estimator.count_subscribers(contract.STATE_ESTIMATE.name) > 0
                                    and estimator.count_publishers(contract.IMU.name) > 0
                                    and joint_cmd_pub.get_subscription_count() > 0
                                    and thrust_pub.get_subscription_count() > 0), 'discovery')
        executor.add_node(sim)      # the sim's first tick waits for both /joint_states subscribers
        wait_for(executor, lambda: len(estimates) >= ticks, f'{ticks} lockstep ticks', timeout=60.0)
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


# ------------------------------------------------------------------ sensor QoS (drivers)

def _default_file_args(*extra):
    return default_file_args('state_estimator_node.yaml', *extra)


def _subscription(node, topic):
    return next(sub for sub in node.subscriptions if sub.topic_name == topic.name)


@pytest.mark.parametrize('reliability', ['best_effort', 'reliable'])
def test_default_parameter_file_matches_best_effort_and_reliable_drivers(ros_context, model, reliability):
    # Started alone with its parameter file, as a user runs it next to drivers: drivers publishing
    # /joint_states and /imu/data best effort (rclpy's sensor-data profile) or reliable are matched,
    # and their samples are estimated (realtime mode: each joint state with the latest IMU sample).
    rig = Rig(ros_context, cli_args=_default_file_args())
    try:
        assert rig.node.get_parameter('lockstep').value is False
        assert rig.node.get_parameter('sensor_qos').value == 'best_effort'
        qos = driver_qos(reliability)
        imu_driver = rig.probe.create_publisher(contract.IMU.msg_type, contract.IMU.name, qos)
        joint_driver = rig.probe.create_publisher(contract.JOINT_STATES.msg_type, contract.JOINT_STATES.name,
                                                  qos)
        wait_for(rig.executor, lambda: imu_driver.get_subscription_count() == 1
                       and joint_driver.get_subscription_count() == 1, 'the drivers matched')
        sent = []

        def send_tick():
            stamp = (len(sent) + 1) * TICK_NS
            imu, joints = standing_samples(model, stamp)
            imu_driver.publish(imu_to_msg(imu))               # only the drivers send sensor data
            joint_driver.publish(joint_state_to_msg(joints))
            sent.append(stamp)
        # best effort: repeat until estimated
        repeat_until(rig.executor, send_tick, lambda: rig.odom, "an estimate from the drivers' samples")
        wait_for(rig.executor, lambda: rig.com, 'the CoM estimate')
        assert {stamp_to_ns(msg.header.stamp) for msg in rig.odom + rig.com} <= set(sent)
        standing_height = model.foot_radius - foot_position(model, 0, model.standing_joint_positions[:3])[2]
        assert odometry_from_msg(rig.odom[0]).position[2] == pytest.approx(standing_height, abs=1e-9)
    finally:
        rig.close()


def test_reliable_sensor_qos_does_not_match_best_effort_drivers(ros_context, model):
    # The DDS rule the default works around: a reliable subscription never matches a best-effort
    # publisher. The incompatible-QoS event on each driver's publisher says discovery has seen the
    # pair and refused it; the subscriptions have only the probe's reliable publishers matched.
    from rclpy.event_handler import PublisherEventCallbacks
    rig = Rig(ros_context, cli_args=_default_file_args('-p', 'sensor_qos:=reliable'))
    try:
        refused = {contract.IMU.name: [], contract.JOINT_STATES.name: []}
        drivers = {topic.name: rig.probe.create_publisher(
            topic.msg_type, topic.name, driver_qos('best_effort'),
            event_callbacks=PublisherEventCallbacks(incompatible_qos=refused[topic.name].append))
            for topic in (contract.IMU, contract.JOINT_STATES)}
        wait_for(rig.executor, lambda: all(refused.values())
                       and rig.node.count_publishers(contract.IMU.name) == 2
                       and rig.node.count_publishers(contract.JOINT_STATES.name) == 2,
                       'the incompatible-QoS events')
        for topic in (contract.IMU, contract.JOINT_STATES):
            assert drivers[topic.name].get_subscription_count() == 0
            assert _subscription(rig.node, topic).get_publisher_count() == 1     # the probe's reliable one
        # The drivers' samples never reach the node; the reliable publishers' do.
        imu, joints = standing_samples(model, TICK_NS)
        drivers[contract.IMU.name].publish(imu_to_msg(imu))
        drivers[contract.JOINT_STATES.name].publish(joint_state_to_msg(joints))
        ticks = itertools.count(2)

        def send_tick():
            imu, joints = standing_samples(model, next(ticks) * TICK_NS)
            rig.imu_pub.publish(imu_to_msg(imu))
            rig.joint_pub.publish(joint_state_to_msg(joints))
        repeat_until(rig.executor, send_tick, lambda: rig.odom, 'an estimate from the reliable publishers')
        assert TICK_NS not in {stamp_to_ns(msg.header.stamp) for msg in rig.odom}
        assert all(driver.get_subscription_count() == 0 for driver in drivers.values())
    finally:
        rig.close()


def test_realtime_imu_older_than_max_imu_age_gives_no_estimate(ros_context, model):
    # Default (realtime) mode, max_imu_age_s 0.02: a joint state is estimated with the latest IMU
    # sample while that is at most 20 ms older; an older one is stale: no estimate, counted.
    rig = Rig(ros_context, parameter_overrides=[Parameter('diagnostics_period_s', value=0.05)])
    ms = 1_000_000
    try:
        assert rig.node.get_parameter('max_imu_age_s').value == 0.02
        rig.imu_pub.publish(imu_to_msg(standing_samples(model, 2 * ms)[0]))
        rig.wait_for_report(lambda v: v['pending imu'] == '1', 'the IMU sample received')
        rig.joint_pub.publish(joint_state_to_msg(standing_samples(model, 22 * ms)[1]))   # 20 ms: not older
        wait_for(rig.executor, lambda: len(rig.odom) == 1, 'the estimate for 22 ms')
        rig.joint_pub.publish(joint_state_to_msg(standing_samples(model, 24 * ms)[1]))   # 22 ms: stale
        values = rig.wait_for_report(lambda v: v.get('sync imu.stale') == '1', 'the stale IMU counted')
        assert values['estimates'] == '1'
        assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == [22 * ms]
    finally:
        rig.close()


def test_realtime_estimates_every_joint_state_with_the_latest_imu_sample(ros_context, model):
    # Default (realtime) mode, an IMU slower than the joint states: each joint state is estimated at
    # once with the latest IMU sample, and the estimate carries the joint state's stamp.
    rig = Rig(ros_context, parameter_overrides=[Parameter('diagnostics_period_s', value=0.05)])
    try:
        rig.imu_pub.publish(imu_to_msg(standing_samples(model, TICK_NS)[0]))
        rig.wait_for_report(lambda v: v['pending imu'] == '1', 'the IMU sample received')
        stamps = [k * TICK_NS for k in (1, 2, 3)]
        for count, stamp in enumerate(stamps, start=1):
            rig.joint_pub.publish(joint_state_to_msg(standing_samples(model, stamp)[1]))
            wait_for(rig.executor, lambda: len(rig.odom) == count and len(rig.com) == count, f'estimate {count}')
        rig.wait_for_report(lambda v: v['estimates'] == '3', 'three estimates reported')
    finally:
        rig.close()
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == stamps
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.com] == stamps
    # Standing still, IMU reading +g: at rest at the standing height.
    standing_height = model.foot_radius - foot_position(model, 0, model.standing_joint_positions[:3])[2]
    for msg in rig.odom:
        state = odometry_from_msg(msg)
        np.testing.assert_allclose(state.linear_velocity, 0.0, atol=1e-9)
        assert state.position[2] == pytest.approx(standing_height, abs=1e-9)


def test_realtime_answers_the_newest_tick_when_it_fell_behind(ros_context, model):
    # Real time keeps only the newest sensor sample per topic (keep last 1): five ticks that arrive
    # while the node is not running (as when it falls behind) give one estimate, of the newest tick,
    # instead of five estimates of ever staler ticks. Lockstep (the rig fixture) answers all five
    # (test_one_odom_and_one_com_per_paired_stamp).
    rig = Rig(ros_context)
    try:
        stamps = [k * TICK_NS for k in range(1, 6)]
        for stamp in stamps:
            imu, joints = standing_samples(model, stamp)
            rig.imu_pub.publish(imu_to_msg(imu))
            rig.joint_pub.publish(joint_state_to_msg(joints))
        wait_for(rig.executor, lambda: rig.odom and rig.com, 'an estimate')
        spin_for(rig.executor, 0.3)     # nothing more may arrive
    finally:
        rig.close()
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.odom] == [stamps[-1]]
    assert [stamp_to_ns(msg.header.stamp) for msg in rig.com] == [stamps[-1]]
