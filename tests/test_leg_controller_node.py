"""The leg controller node over real rclpy/DDS: lockstep pairing of the inputs by stamp (the footstep
awaited only on the planner's rate grid), realtime answers with the latest inputs and their age
limit, best-effort and reliable sensor publishers, the published commands equal the pure core's,
gait state and thrust setpoint latched, rejections and synchroniser counters on /diagnostics,
parameters refused with a reason. Waits are on conditions (matches, messages, reports)."""

from __future__ import annotations

import itertools
import math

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
from harpy_msgs_py.names import BASE_FRAME, ODOM_FRAME
from harpy_msgs_py.params import ParameterConfigError
from harpy_msgs_py.samples import BaseState, Footstep, JointStateSample

from harpy_leg_control.kinematics import foot_position
from harpy_leg_control.leg_control import LegControlConfig, LegController
from harpy_leg_control.leg_controller_node import LegControllerNode

from driver_qos import default_file_args, driver_qos
from ros_helpers import assert_console_script_refuses, repeat_until, spin_for, wait_for

TICK_NS = 2_000_000
LOCKSTEP = {'lockstep': True, 'sensor_qos': 'reliable'}
"""What the lockstep graph sets: exact stamp pairing over reliable sensor delivery."""
PLAN_RATE = {'footstep_rate_hz': 100.0}
"""A planner at 100 Hz on 500 Hz ticks: its rate gate passes t = 0, 10, 20 ms (every 5th tick)."""


def inputs(model, stamp):
    """Standing still, upright, feet on the ground; footstep under the right hip. (No CoM estimate:
    the node computes the CoM from the odometry and the joints, as the core does given None.)"""
    q = np.array(model.standing_joint_positions, dtype=float)
    height = model.foot_radius - foot_position(model, 0, q[:3])[2]
    joints = JointStateSample(stamp, q, np.zeros(6), np.zeros(6))
    base = BaseState(stamp, np.array([0.0, 0.0, height]), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3),
                     np.zeros(3))
    footstep = Footstep(stamp, np.array([0.01, -0.1, 0.0]))
    return joints, base, footstep


def core_command(core, stamp, footstep):
    """The pure core's command for the tick of ``stamp`` (CoM from the odometry and joints)."""
    joints, base, _ = inputs(core.model, stamp)
    return core.update(joints, base, None, footstep)


def overrides(**values):
    return [Parameter(name, value=value) for name, value in values.items()]


class Rig:
    def __init__(self, context, **node_kwargs):
        self.node = LegControllerNode(context=context, **node_kwargs)
        self.probe = Node('leg_controller_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        def pub(topic):
            return topic.publisher(self.probe)
        self.pubs = {'joints': pub(contract.JOINT_STATES), 'odom': pub(contract.STATE_ESTIMATE),
                     'footstep': pub(contract.FOOTSTEP)}
        self.received = {name: [] for name in
                         ('joint_commands', 'thrusters', 'stance', 'setpoint', 'diagnostics')}
        for topic, name in ((contract.JOINT_COMMANDS, 'joint_commands'),
                            (contract.THRUSTER_COMMAND, 'thrusters'),
                            (contract.STANCE_FOOT, 'stance'), (contract.THRUST_SETPOINT, 'setpoint'),
                            (contract.DIAGNOSTICS, 'diagnostics')):
            topic.subscribe(self.probe, self.received[name].append)
        wait_for(self.executor, lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
                        and self.node.count_subscribers(contract.JOINT_COMMANDS.name) > 0
                        and self.node.count_subscribers(contract.THRUSTER_COMMAND.name) > 0
                        and self.node.count_subscribers(contract.STANCE_FOOT.name) > 0, 'discovery')

    def publish(self, name, sample):
        msg = {'joints': joint_state_to_msg,
               'odom': lambda s: odometry_to_msg(s, ODOM_FRAME, BASE_FRAME),
               'footstep': footstep_to_msg}[name](sample)
        self.pubs[name].publish(msg)
        return msg

    def diagnostic_values(self):
        status = self.received['diagnostics'][-1].status[0]
        return {value.key: value.value for value in status.values}, status

    def wait_for_report(self, condition, what):
        """Spin until the latest /diagnostics values satisfy ``condition``; return them. (A report
        may predate the last inputs: a condition on counters should include the command count.)"""
        wait_for(self.executor, lambda: self.received['diagnostics']
                        and condition(self.diagnostic_values()[0]), what)
        return self.diagnostic_values()[0]

    def command_stamps(self):
        return [stamp_to_ns(msg.header.stamp) for msg in self.received['joint_commands']]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def rig(ros_context):
    """The node in lockstep (as the lockstep graph runs it)."""
    rig = Rig(ros_context, parameter_overrides=overrides(**LOCKSTEP))
    yield rig
    rig.close()


def test_one_command_per_complete_stamp_equal_to_the_core(ros_context, model):
    # Ticks 2, 4, 6 ms with the planner at 100 Hz: the first tick is a planning tick (the footstep
    # of its stamp is awaited); 4 and 6 ms lie in the same 10 ms period, where the planner does not
    # plan: like the planner, the test sends the footstep only on the first tick; the others use it.
    rig = Rig(ros_context, parameter_overrides=overrides(**LOCKSTEP, **PLAN_RATE))
    try:
        stamps = [k * TICK_NS for k in range(1, 4)]
        footstep = inputs(model, stamps[0])[2]
        orders = (('footstep', 'joints', 'odom'), ('odom', 'joints'), ('joints', 'odom'))
        for stamp, order in zip(stamps, orders):
            samples = dict(zip(('joints', 'odom', 'footstep'), inputs(model, stamp)))
            for name in order:                                      # any order
                rig.publish(name, samples[name])
            # The latched footstep keeps only the last value: wait for each tick's command.
            wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == stamps.index(stamp) + 1,
                           'command')
        wait_for(rig.executor, lambda: len(rig.received['thrusters']) == 3, 'thruster commands')
        spin_for(rig.executor, 0.2)
        assert rig.command_stamps() == stamps
    finally:
        rig.close()
    # The gait state is published once (the first step), the thrust setpoint at start-up (latched).
    assert len(rig.received['stance']) == 1
    assert stance_foot_from_msg(rig.received['stance'][0]).foot == 'left_foot'
    assert vector_from_msg(rig.received['setpoint'][-1])[2] == 0.0
    # The shell adds nothing: the core fed the same samples gives the same torques and thrust.
    core = LegController(model, LegControlConfig())
    for stamp, msg, thrust_msg in zip(stamps, rig.received['joint_commands'], rig.received['thrusters']):
        expected = core_command(core, stamp, footstep)
        np.testing.assert_allclose(joint_command_from_msg(msg).effort, expected.joint_command.effort,
                                   atol=1e-9)
        np.testing.assert_allclose(thruster_command_from_msg(thrust_msg).forces, expected.thrusters.forces,
                                   atol=1e-9)


def test_an_incomplete_tick_waits(rig, model):
    joints, base, footstep = inputs(model, TICK_NS)
    for name, sample in (('joints', joints), ('odom', base)):
        rig.publish(name, sample)
    spin_for(rig.executor, 0.4)
    assert rig.received['joint_commands'] == []
    rig.publish('footstep', footstep)
    wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 1, 'the completed tick')


def test_a_repeated_joint_state_of_the_last_tick_gets_the_same_command_again(rig, model):
    # A lockstep sim sends a tick again when no command answered it (lost at start-up, before the
    # peers matched): the controller sends the command it computed, not a second update of the gait.
    joints, base, footstep = inputs(model, TICK_NS)
    for name, sample in (('footstep', footstep), ('odom', base), ('joints', joints)):
        rig.publish(name, sample)
    wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 1
                   and len(rig.received['thrusters']) == 1, 'the command')
    rig.publish('joints', joints)
    wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 2
                   and len(rig.received['thrusters']) == 2, 'the command again')
    assert rig.received['joint_commands'][1] == rig.received['joint_commands'][0]
    assert rig.received['thrusters'][1] == rig.received['thrusters'][0]
    values = rig.wait_for_report(lambda values: values['repeated_answers'] == '1', 'the repeat')
    assert values['commands'] == '1'


def test_bad_messages_are_rejected_counted_and_never_produce_nan(rig, model):
    joints, base, footstep = inputs(model, TICK_NS)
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
    wait_for(rig.executor, counted, 'three rejections on /diagnostics')
    values, status = rig.diagnostic_values()
    assert values['rejected /joint_states/not_finite'] == '1'
    assert values['rejected /state_estimate/odom/not_finite'] == '1'
    assert values['rejected /planner/footstep/wrong_frame'] == '1'
    assert status.level == status.WARN
    assert rig.received['joint_commands'] == []
    for name, sample in (('joints', joints), ('odom', base), ('footstep', footstep)):
        rig.publish(name, sample)
    wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 1, 'the command from valid inputs')
    assert np.all(np.isfinite(joint_command_from_msg(rig.received['joint_commands'][0]).effort))


def test_thrust_changes_at_run_time_and_bad_values_are_refused(rig, model):
    wait_for(rig.executor, lambda: rig.received['setpoint'], 'the start-up setpoint')
    weight = model.total_mass * GRAVITY
    refused = rig.node.set_parameters([Parameter('thrust_n', value=weight)])[0]
    assert not refused.successful and 'thrust_n' in refused.reason
    refused = rig.node.set_parameters([Parameter('height_kp', value=-5.0)])[0]
    assert not refused.successful and 'height_kp' in refused.reason
    accepted = rig.node.set_parameters([Parameter('thrust_n', value=12.0)])[0]
    assert accepted.successful
    assert rig.node.controller.thrust_n == 12.0
    wait_for(rig.executor, lambda: vector_from_msg(rig.received['setpoint'][-1])[2] == 12.0, 'the new setpoint')
    assert rig.node.set_parameters([Parameter('swing_frequency_rad_s', value=45.0)])[0].successful
    assert rig.node.controller.config.swing_frequency_rad_s == 45.0
    refused = rig.node.set_parameters([Parameter('swing_damping_ratio', value=0.0)])[0]
    assert not refused.successful and 'swing_damping_ratio' in refused.reason
    assert rig.node.controller.config.swing_damping_ratio == 1.0


def test_bad_start_up_parameter_stops_the_node(ros_context):
    with pytest.raises(ParameterConfigError, match='swing_frequency_rad_s'):
        LegControllerNode(context=ros_context, parameter_overrides=[Parameter('swing_frequency_rad_s',
                                                                              value=[1.0, 2.0])])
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
        # The footstep grid defaults to the planner's rate (both from gait.footstep_rate_hz), so a
        # lockstep leg controller awaits a footstep exactly on the ticks the planner plans.
        assert node.get_parameter('footstep_rate_hz').value == model.footstep_rate_hz
        from harpy_cp_planner.cp_planner_node import parameter_specs as planner_specs
        assert {spec.name: spec.default for spec in planner_specs(model)}['rate_hz'] == model.footstep_rate_hz
        from harpy_leg_control.gait import GaitConfig
        # ... except the thrust slew, which the node takes from the robot model (as the planner does).
        assert node.controller.config == LegControlConfig(gait=GaitConfig(step_period_s=model.step_period),
                                                          thrust_slew_n_per_s=model.thrust_slew_n_per_s)
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_console_script_exits_2_with_one_line_on_a_bad_parameter(domain_id):
    assert_console_script_refuses('harpy-leg-controller', 'height_kp', '-1.0')


def test_realtime_mode_answers_every_odometry_with_the_latest_joint_state(ros_context, model):
    # Realtime (the default): the odometry is the trigger. Each one is answered at once with the
    # newest joint state (the command carries the joint state's stamp); joint states alone never
    # produce a command, and an odometry before any of them has none.
    rig = Rig(ros_context, parameter_overrides=overrides(lockstep=False, diagnostics_period_s=0.05))
    try:
        joints, base, _ = inputs(model, TICK_NS)
        rig.publish('odom', base)
        values = rig.wait_for_report(lambda v: v.get('sync joints.missing') == '1', 'the missing joint state counted')
        assert values['commands'] == '0'
        rig.publish('joints', joints)
        values = rig.wait_for_report(lambda v: v['pending joints'] == '1', 'the joint state received')
        assert values['commands'] == '0'                     # it does not trigger
        for count, k in enumerate((2, 3), start=1):           # no footstep at all: feet hold their places
            rig.publish('odom', inputs(model, k * TICK_NS)[1])
            wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == count, f'command {count}')
        assert rig.command_stamps() == [TICK_NS, TICK_NS]     # both with the newest joint state
        # A newer joint state: the next odometry is answered with it. An older one sent after that is
        # refused as out of order, and the odometry after it still gets the newer.
        rig.publish('joints', inputs(model, 4 * TICK_NS)[0])
        rig.wait_for_report(lambda v: v['pending joints'] == '1' and v['commands'] == '2',
                            'the newer joint state received')
        rig.publish('odom', inputs(model, 5 * TICK_NS)[1])
        wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 3, 'the third command')
        rig.publish('joints', inputs(model, TICK_NS)[0])
        rig.wait_for_report(lambda v: v.get('sync joints.out_of_order') == '1', 'the old joint state refused')
        rig.publish('odom', inputs(model, 6 * TICK_NS)[1])
        wait_for(rig.executor, lambda: len(rig.received['joint_commands']) == 4, 'the fourth command')
        assert rig.command_stamps() == [TICK_NS, TICK_NS, 4 * TICK_NS, 4 * TICK_NS]
        values = rig.wait_for_report(lambda v: v['commands'] == '4', 'the report after the commands')
        assert values['sync joints.missing'] == '1'
        assert 'sync joints.stale' not in values
    finally:
        rig.close()


def test_realtime_answers_the_newest_estimate_when_it_fell_behind(ros_context, model):
    # Real time keeps only the newest sample of each per-tick input (keep last 1): three odometry
    # estimates that arrive while the node is not running (as when it falls behind) are answered
    # once, for the newest, instead of three commands for ever staler ticks.
    rig = Rig(ros_context, parameter_overrides=overrides(lockstep=False))
    try:
        rig.publish('joints', inputs(model, TICK_NS)[0])
        for k in (2, 3, 4):
            rig.publish('odom', inputs(model, k * TICK_NS)[1])
        wait_for(rig.executor, lambda: rig.received['joint_commands'], 'a command')
        spin_for(rig.executor, 0.3)     # nothing more may arrive
        assert len(rig.received['joint_commands']) == 1
        assert rig.node._sync.last_stamp_ns == 4 * TICK_NS   # the newest estimate was the one answered
    finally:
        rig.close()


@pytest.mark.parametrize('lockstep', [True, False])
def test_odometry_is_subscribed_reliable_in_lockstep_and_best_effort_newest_only_in_real_time(
        ros_context, lockstep):
    # The estimator publishes reliable; in real time the leg controller reads only the newest
    # estimate, so it asks for best effort (which matches that publisher, as the real-time test
    # above shows by being answered) and a depth of 1; lockstep answers every tick: reliable, 10.
    from rclpy.qos import ReliabilityPolicy
    rig = Rig(ros_context, parameter_overrides=overrides(lockstep=lockstep))
    try:
        qos = {sub.topic_name: sub.qos_profile for sub in rig.node.subscriptions}
        expected = (ReliabilityPolicy.RELIABLE, 10) if lockstep else (ReliabilityPolicy.BEST_EFFORT, 1)
        estimate = qos[contract.STATE_ESTIMATE.name]
        assert (estimate.reliability, estimate.depth) == expected
    finally:
        rig.close()


def test_subscribes_only_to_hardware_topics(rig):
    names = {subscription.topic_name for subscription in rig.node.subscriptions}
    # Not /state_estimate/com: the CoM comes from the odometry and the joints (the planner's input).
    assert names == {contract.JOINT_STATES.name, contract.STATE_ESTIMATE.name, contract.FOOTSTEP.name,
                     contract.HORIZONTAL_THRUST.name, contract.CMD_VEL.name}
    assert all(contract.TOPICS_BY_NAME[name].hardware for name in names)


def test_sim_time_going_back_restarts_the_gait(rig, model):
    # A sim reset restarts its clock at 0: a complete tick older than the last one starts the gait
    # afresh (stance on the first foot again, step count 0) instead of being refused for ever.
    def tick(stamp):
        samples = dict(zip(('joints', 'odom', 'footstep'), inputs(model, stamp)))
        before = len(rig.received['joint_commands'])
        for name in ('joints', 'odom', 'footstep'):
            rig.publish(name, samples[name])
        wait_for(rig.executor, lambda: len(rig.received['joint_commands']) > before, f'command for {stamp}')
        return stamp_to_ns(rig.received['joint_commands'][-1].header.stamp)

    for k in range(1, 200):
        assert tick(k * TICK_NS) == k * TICK_NS
    assert rig.node.controller.gait.steps > 0
    assert tick(0) == 0
    assert rig.node.controller.gait.steps == 0
    assert tick(TICK_NS) == TICK_NS
    # The synchroniser's restart, on /diagnostics (the report after the last command).
    values = rig.wait_for_report(lambda v: v['commands'] == '201', 'the report after the restart')
    assert values['restarts'] == '1'


# ------------------------------------------------------------------ sensor QoS (drivers)

def _default_file_args(*extra):
    return default_file_args('leg_controller_node.yaml', *extra)


def _joint_subscription(node):
    return next(sub for sub in node.subscriptions if sub.topic_name == contract.JOINT_STATES.name)


@pytest.mark.parametrize('reliability', ['best_effort', 'reliable'])
def test_default_parameter_file_matches_best_effort_and_reliable_drivers(ros_context, model, reliability):
    # Started alone with its parameter file, as a user runs it next to a driver: a driver publishing
    # /joint_states best effort (rclpy's sensor-data profile) or reliable is matched, and its joint
    # states are used (realtime mode: each odometry is answered at once with the newest joint
    # state, and the command carries that joint state's stamp).
    from sensor_msgs.msg import JointState
    rig = Rig(ros_context, cli_args=_default_file_args())
    try:
        assert rig.node.get_parameter('lockstep').value is False
        assert rig.node.get_parameter('sensor_qos').value == 'best_effort'
        driver = rig.probe.create_publisher(JointState, contract.JOINT_STATES.name, driver_qos(reliability))
        wait_for(rig.executor, lambda: driver.get_subscription_count() == 1, 'the driver matched')
        sent = []

        def send_tick():
            stamp = (len(sent) + 1) * TICK_NS
            joints, base, _ = inputs(model, stamp)
            driver.publish(joint_state_to_msg(joints))      # only the driver sends joint states
            rig.publish('odom', base)
            sent.append(stamp)
        # best effort: repeat until answered
        repeat_until(rig.executor, send_tick, lambda: rig.received['joint_commands'],
                     "a command for the driver's joint states")
        assert set(rig.command_stamps()) <= set(sent)
        assert np.all(np.isfinite(joint_command_from_msg(rig.received['joint_commands'][0]).effort))
    finally:
        rig.close()


def test_reliable_sensor_qos_does_not_match_a_best_effort_driver(ros_context, model):
    # The DDS rule the default works around: a reliable subscription never matches a best-effort
    # publisher. The incompatible-QoS event on the driver's publisher says discovery has seen the
    # pair and refused it; the subscription then has only the reliable publisher matched.
    from rclpy.event_handler import PublisherEventCallbacks
    from sensor_msgs.msg import JointState
    rig = Rig(ros_context, cli_args=_default_file_args('-p', 'sensor_qos:=reliable'))
    try:
        refused = []
        driver = rig.probe.create_publisher(
            JointState, contract.JOINT_STATES.name, driver_qos('best_effort'),
            event_callbacks=PublisherEventCallbacks(incompatible_qos=refused.append))
        wait_for(rig.executor, lambda: refused and rig.node.count_publishers(contract.JOINT_STATES.name) == 2,
                       'the incompatible-QoS event')
        assert driver.get_subscription_count() == 0
        assert _joint_subscription(rig.node).get_publisher_count() == 1      # the probe's reliable one
        # Its joint states never reach the node; the reliable publisher's do (a command, stamped
        # with the newest joint state, answers each odometry: repeated with new stamps until a
        # joint state is in before an estimate).
        driver_stamp = TICK_NS
        driver.publish(joint_state_to_msg(inputs(model, driver_stamp)[0]))
        ticks = itertools.count(2)

        def send_tick():
            joints, base, _ = inputs(model, next(ticks) * TICK_NS)
            rig.publish('joints', joints)
            rig.publish('odom', base)
        repeat_until(rig.executor, send_tick, lambda: rig.received['joint_commands'],
                     'a command for the reliable joint states')
        assert driver_stamp not in rig.command_stamps()
        assert driver.get_subscription_count() == 0
    finally:
        rig.close()


# ------------------------------------------------------------------ lockstep footstep grid

def test_lockstep_awaits_the_footstep_only_on_the_planners_grid(ros_context, model):
    # Ticks every 2 ms; the planner plans at footstep_rate_hz = 100 Hz on the same stamps (its rate
    # gate: the first tick, then the first tick of each new 10 ms period), so the footstep of t is
    # awaited at t = 0, 10, 20 ms only. Off the grid the newest footstep received is used.
    rig = Rig(ros_context, parameter_overrides=overrides(**LOCKSTEP, **PLAN_RATE, diagnostics_period_s=0.05))
    ms = 1_000_000
    footsteps = {stamp: Footstep(stamp, np.array(position)) for stamp, position in (
        (0, [0.01, -0.10, 0.0]), (10 * ms, [0.04, -0.13, 0.0]), (14 * ms, [-0.03, -0.16, 0.0]),
        (20 * ms, [0.02, -0.11, 0.0]))}
    late = Footstep(4 * ms, np.array([0.3, -0.3, 0.0]))     # an old plan arriving late

    def tick(stamp):
        joints, base, _ = inputs(model, stamp)
        for name, sample in (('joints', joints), ('odom', base)):
            rig.publish(name, sample)

    def commanded(stamp):
        wait_for(rig.executor, lambda: rig.command_stamps()[-1:] == [stamp], f'the command for {stamp} ns')

    def waiting(commands):
        """The tick's two inputs are held (pending) and no command came for it."""
        values = rig.wait_for_report(
            lambda v: v['commands'] == str(commands)
            and all(v[f'pending {name}'] == '1' for name in ('joints', 'odom')), 'a waiting tick')
        assert values['pending footstep'] == '0'
        assert len(rig.command_stamps()) == commands

    try:
        rig.publish('footstep', footsteps[0])
        tick(0)
        commanded(0)
        for stamp in (2 * ms, 4 * ms, 6 * ms, 8 * ms):        # off the grid: no footstep needed
            tick(stamp)
            commanded(stamp)
        tick(10 * ms)                                         # on the grid without its footstep
        waiting(5)
        rig.publish('footstep', footsteps[10 * ms])
        commanded(10 * ms)
        tick(12 * ms)
        commanded(12 * ms)
        rig.publish('footstep', footsteps[10 * ms])           # the same plan again: a duplicate
        rig.wait_for_report(lambda v: v.get('sync footstep.duplicate') == '1', 'the duplicate counted')
        rig.publish('footstep', footsteps[14 * ms])           # an extra plan between grid ticks
        rig.wait_for_report(lambda v: v['commands'] == '7' and v['pending footstep'] == '1',
                            'the extra footstep held')
        tick(14 * ms)
        commanded(14 * ms)
        tick(16 * ms)
        commanded(16 * ms)
        rig.publish('footstep', late)                         # older than the last tick
        rig.wait_for_report(lambda v: v['commands'] == '9' and v['pending footstep'] == '1',
                            'the late footstep held')
        tick(18 * ms)
        commanded(18 * ms)
        tick(20 * ms)                                         # the next grid tick waits again
        waiting(10)
        rig.publish('footstep', footsteps[20 * ms])
        commanded(20 * ms)
        values = rig.wait_for_report(lambda v: v['commands'] == '11' and v['pending footstep'] == '0',
                                     'the final report')
    finally:
        rig.close()
    stamps = [k * TICK_NS for k in range(11)]
    assert rig.command_stamps() == stamps
    # The late plan was discarded unused as out of order, the repeated one as a duplicate; nothing
    # else was dropped, and lockstep never counts stale or missing inputs.
    assert {key: value for key, value in values.items() if key.startswith('sync ')} == {
        'sync footstep.duplicate': '1', 'sync footstep.out_of_order': '1'}
    assert all(values[f'pending {name}'] == '0' for name in ('joints', 'odom', 'footstep'))
    assert values['restarts'] == '0'
    # Each command is the core's for the footstep in use: the tick's own on the grid, else the newest
    # one received (0 ms for 2-8 ms, 10 ms for 12 ms, the extra 14 ms plan for 14-18 ms).
    in_use = {0: 0, 2: 0, 4: 0, 6: 0, 8: 0, 10: 10, 12: 10, 14: 14, 16: 14, 18: 14, 20: 20}

    def core_efforts(footstep_of):
        core = LegController(model, LegControlConfig())
        return [core_command(core, stamp, footstep_of(stamp)).joint_command.effort for stamp in stamps]

    expected = core_efforts(lambda stamp: footsteps[in_use[stamp // ms] * ms])
    for stamp, msg, effort in zip(stamps, rig.received['joint_commands'], expected):
        np.testing.assert_allclose(joint_command_from_msg(msg).effort, effort, atol=1e-9, err_msg=str(stamp))
    # The extra plan changed the command (the comparison can tell the footsteps apart).
    without_extra = core_efforts(lambda stamp: footsteps[(10 if in_use[stamp // ms] == 14 else
                                                          in_use[stamp // ms]) * ms])
    assert np.max(np.abs(without_extra[7] - expected[7])) > 1e-6


# ------------------------------------------------------------------ realtime input age

def test_realtime_inputs_older_than_max_input_age_give_no_command(ros_context, model):
    # Default (realtime) mode, max_input_age_s 0.02: an odometry is answered with the newest joint
    # state while that is at most 20 ms older than the odometry; an older one is stale: no command
    # (the driver's watchdog takes over), counted, once per odometry.
    rig = Rig(ros_context, parameter_overrides=overrides(diagnostics_period_s=0.05))
    ms = 1_000_000
    try:
        assert rig.node.get_parameter('max_input_age_s').value == 0.02
        rig.publish('joints', inputs(model, 2 * ms)[0])
        rig.wait_for_report(lambda v: v['pending joints'] == '1', 'the joint state received')
        rig.publish('odom', inputs(model, 22 * ms)[1])        # joints 20 ms older: not older than the limit
        wait_for(rig.executor, lambda: rig.command_stamps() == [2 * ms], 'the command for the 22 ms odometry')
        rig.publish('odom', inputs(model, 24 * ms)[1])        # joints 22 ms older: stale
        rig.wait_for_report(lambda v: v.get('sync joints.stale') == '1', 'the stale joint state')
        rig.publish('odom', inputs(model, 28 * ms)[1])
        values = rig.wait_for_report(lambda v: v.get('sync joints.stale') == '2', 'stale again')
        assert values['commands'] == '1'
        assert rig.command_stamps() == [2 * ms]
        # A fresh joint state: odometry is answered again.
        ticks = itertools.count(15)

        def send_tick():
            joints, base, _ = inputs(model, next(ticks) * TICK_NS)
            rig.publish('joints', joints)
            rig.publish('odom', base)
        repeat_until(rig.executor, send_tick, lambda: len(rig.command_stamps()) >= 2,
                     'a command after a fresh joint state')
        assert rig.command_stamps()[1] >= 30 * ms
    finally:
        rig.close()


@pytest.mark.parametrize('output', ['both', 'effort_array'])
def test_effort_array_output_carries_the_torques_in_contract_order(ros_context, model, output):
    # joint_command_output: the torques of each command also (both) or only (effort_array) as the
    # Float64MultiArray a ros2_control effort controller takes: the efforts of the core's command in
    # JOINT_NAMES order; thruster commands stay on /thrusters/command.
    from std_msgs.msg import Float64MultiArray
    rig = Rig(ros_context, parameter_overrides=overrides(**LOCKSTEP, joint_command_output=output))
    arrays = []
    try:
        rig.probe.create_subscription(Float64MultiArray, contract.EFFORT_ARRAY_TOPIC, arrays.append,
                                      contract.COMMAND_QOS)
        wait_for(rig.executor, lambda: rig.node.count_subscribers(contract.EFFORT_ARRAY_TOPIC) > 0, 'array subscription')
        samples = dict(zip(('joints', 'odom', 'footstep'), inputs(model, TICK_NS)))
        for name, sample in samples.items():
            rig.publish(name, sample)
        wait_for(rig.executor, lambda: arrays and rig.received['thrusters'], 'array and thrust')
        spin_for(rig.executor, 0.2)
        publishers = rig.node.count_publishers(contract.JOINT_COMMANDS.name)
    finally:
        rig.close()
    expected = core_command(LegController(model, LegControlConfig()), TICK_NS, inputs(model, TICK_NS)[2])
    assert len(arrays) == 1
    assert [(dim.label, dim.size) for dim in arrays[0].layout.dim] == [('joint', 6)]
    np.testing.assert_allclose(arrays[0].data, expected.joint_command.effort, atol=1e-9)
    if output == 'both':
        assert publishers == 1
        np.testing.assert_array_equal(joint_command_from_msg(rig.received['joint_commands'][0]).effort,
                                      np.array(arrays[0].data))
    else:
        assert publishers == 0 and rig.received['joint_commands'] == []


def test_planned_horizontal_thrust_is_validated_and_applied(rig, model):
    # /planner/horizontal_thrust: NaN, inf, a wrong frame, a non-zero z and more than two thrusters
    # can give are rejected and counted (never a NaN command); a valid one reaches the core, whose
    # thrusters then add up to (f_x, f_y, u_t) (upright: base_link axes are the world's).
    from harpy_msgs_py.convert import vector_to_msg
    from harpy_msgs_py.samples import HorizontalThrust
    publisher = contract.HORIZONTAL_THRUST.publisher(rig.probe)
    wait_for(rig.executor, lambda: publisher.get_subscription_count() > 0, 'thrust subscription')
    limit = 2.0 * model.max_thrust_per_thruster
    bad = [vector_to_msg(TICK_NS, ODOM_FRAME, np.array([math.nan, 0.0, 0.0])),
           vector_to_msg(TICK_NS, ODOM_FRAME, np.array([0.0, math.inf, 0.0])),
           vector_to_msg(TICK_NS, BASE_FRAME, np.array([-5.0, 0.0, 0.0])),
           vector_to_msg(TICK_NS, ODOM_FRAME, np.array([-5.0, 0.0, 1.0])),
           vector_to_msg(TICK_NS, ODOM_FRAME, np.array([-limit, -1.0, 0.0]))]
    for msg in bad:
        publisher.publish(msg)
    values = rig.wait_for_report(lambda values: values.get('rejected_total') == '5', 'five rejections')
    assert values['rejected /planner/horizontal_thrust/not_finite'] == '2'
    assert values['rejected /planner/horizontal_thrust/wrong_frame'] == '1'
    assert values['rejected /planner/horizontal_thrust/out_of_range'] == '2'
    force = np.array([-8.0, 3.0])
    publisher.publish(vector_to_msg(TICK_NS, ODOM_FRAME, np.array([force[0], force[1], 0.0])))
    wait_for(rig.executor, lambda: rig.node.horizontal_thrust is not None, 'the valid thrust')
    samples = inputs(model, TICK_NS)
    for name, sample in zip(('joints', 'odom', 'footstep'), samples):
        rig.publish(name, sample)
    wait_for(rig.executor, lambda: len(rig.received['thrusters']) == 1, 'the thruster command')
    forces = thruster_command_from_msg(rig.received['thrusters'][0]).forces
    assert np.all(np.isfinite(forces))
    np.testing.assert_allclose(forces.sum(axis=0), [force[0], force[1], 0.0], atol=1e-9)
    expected = LegController(model, LegControlConfig()).update(samples[0], samples[1], None, samples[2],
                                                               HorizontalThrust(TICK_NS, force))
    np.testing.assert_allclose(forces, expected.thrusters.forces, atol=1e-9)


def test_cmd_vel_angular_z_is_rejected_with_thrusters_fixed_to_the_torso(ros_context):
    # Body-fixed thrusters push along the torso's z axis only, which gives no yaw moment about the
    # vertical (thrust_allocation): a turn cannot be made, so a non-zero yaw rate is rejected and
    # counted rather than silently ignored; zero (the default) is accepted.
    from geometry_msgs.msg import Twist
    rig = Rig(ros_context, parameter_overrides=overrides(**LOCKSTEP, thrust_frame='body'))
    try:
        assert rig.node.controller.allocator.body_fixed
        publisher = contract.CMD_VEL.publisher(rig.probe)
        wait_for(rig.executor, lambda: publisher.get_subscription_count() > 0, 'cmd_vel subscription')
        command = Twist()
        command.angular.z = 0.5
        publisher.publish(command)
        values = rig.wait_for_report(lambda values: values.get('rejected_total') == '1', 'the rejection')
        assert values['rejected /cmd_vel/no_yaw_authority'] == '1'
        assert rig.node.controller.yaw_rate_rad_s == 0.0
    finally:
        rig.close()


def test_cmd_vel_angular_z_is_the_yaw_rate_command_limited_and_validated(rig, model):
    # /cmd_vel angular.z sets the core's yaw-rate command; beyond max_yaw_rate_rad_s it is clamped and
    # counted, a non-finite one is rejected and the previous command stays (never a NaN thrust).
    from geometry_msgs.msg import Twist
    publisher = contract.CMD_VEL.publisher(rig.probe)
    wait_for(rig.executor, lambda: publisher.get_subscription_count() > 0, 'cmd_vel subscription')
    limit = rig.node.controller.config.max_yaw_rate_rad_s
    command = Twist()
    command.angular.z = 0.5
    publisher.publish(command)
    wait_for(rig.executor, lambda: rig.node.controller.yaw_rate_rad_s == 0.5, 'the yaw-rate command')
    command.angular.z = 3.0 * limit
    publisher.publish(command)
    wait_for(rig.executor, lambda: rig.node.controller.yaw_rate_rad_s == limit, 'the clamped command')
    command.angular.z = math.nan
    publisher.publish(command)
    values = rig.wait_for_report(lambda values: values.get('rejected_total') == '1', 'the rejection')
    assert values['rejected /cmd_vel/not_finite'] == '1'
    assert values['cmd_vel_clamped'] == '1'
    assert rig.node.controller.yaw_rate_rad_s == limit
    # The next tick's thrusters carry the yaw moment of the PD for the clamped command at rest:
    # k_d * limit on the first tick (nothing integrated yet), a fore-aft difference of that / a_y.
    for name, sample in zip(('joints', 'odom', 'footstep'), inputs(model, TICK_NS)):
        rig.publish(name, sample)
    wait_for(rig.executor, lambda: len(rig.received['thrusters']) == 1, 'the thruster command')
    forces = thruster_command_from_msg(rig.received['thrusters'][0]).forces
    half_span = 0.5 * (model.thruster_mount[0][1] - model.thruster_mount[1][1])
    expected = rig.node.controller.config.thruster_yaw_kd * limit
    assert (forces[1, 0] - forces[0, 0]) * half_span == pytest.approx(expected, rel=1e-9)
    # A limit below the command takes effect as a parameter, refused when negative.
    assert rig.node.set_parameters([Parameter('max_yaw_rate_rad_s', value=0.2)])[0].successful
    assert rig.node.controller.yaw_rate_rad_s == 0.2
    refused = rig.node.set_parameters([Parameter('yaw_error_limit_rad', value=0.0)])[0]
    assert not refused.successful and 'yaw_error_limit_rad' in refused.reason
