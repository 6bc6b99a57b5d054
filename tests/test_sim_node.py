"""The harpy_sim node over real rclpy/DDS: lockstep pairing, determinism, watchdog, rejections, the
tool outputs' rate, /diagnostics on the steady clock with the loop timing figures.

Each test runs the sim node and a peer node in one executor on the session's own ROS domain and
waits on matches and messages, never on fixed sleeps.
"""

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (joint_command_to_msg, joint_state_from_msg, stamp_to_ns,
                                   thruster_command_to_msg)
from harpy_msgs_py.log_throttle import DEADLINE_LOG_PERIOD_S
from harpy_msgs_py.names import JOINT_NAMES, SIM_NODE
from harpy_msgs_py.samples import JointCommand, ThrusterCommand
from harpy_sim_node.sim_node import build_sim_node

from ros_helpers import log_lines, spin_for, spin_until, wait_for

PERIOD_NS = 2_000_000   # 500 Hz default control rate


class Peer:
    """A test node standing in for the controllers: commands out, sensors and diagnostics in."""

    def __init__(self, context, executor):
        self.node = Node('sim_test_peer', context=context)
        self.executor = executor
        executor.add_node(self.node)
        self.joints = contract.JOINT_COMMANDS.publisher(self.node)
        self.thrust = contract.THRUSTER_COMMAND.publisher(self.node)
        self.states: list = []
        self.diagnostics: list = []
        self.on_state = None
        self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS.name,
                                      self.diagnostics.append, contract.DIAGNOSTICS.qos)

    def listen(self):
        """Subscribe to /joint_states (this starts a lockstep sim with min_subscribers 1)."""
        def on_state(msg):
            self.states.append(joint_state_from_msg(msg))
            if self.on_state is not None:
                self.on_state(self.states[-1])
        contract.JOINT_STATES.subscribe(self.node, on_state)

    def send(self, stamp_ns, effort, thrust=np.zeros((2, 3))):
        self.thrust.publish(thruster_command_to_msg(ThrusterCommand(np.asarray(thrust))))
        self.joints.publish(joint_command_to_msg(JointCommand(stamp_ns, np.asarray(effort))))

    def latest_diagnostics(self) -> dict[str, str]:
        status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values} | {'_level': status.level}

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


class _Graph:
    """Makes (sim node, peer) pairs on one executor; ``dispose`` destroys them all."""

    def __init__(self, context, executor):
        self.context = context
        self.executor = executor
        self.made = []

    def __call__(self, **overrides):
        context, executor, made = self.context, self.executor, self.made
        sim = build_sim_node(context=context, parameter_overrides=overrides)
        executor.add_node(sim)
        peer = Peer(context, executor)
        made.append((sim, peer))
        # Commands are reliable but volatile: wait until the sim's subscriptions match.
        wait_for(peer.executor, lambda: peer.joints.get_subscription_count() >= 1
                        and peer.thrust.get_subscription_count() >= 1)
        return sim, peer

    def effort_array(self, **overrides):
        """A sim with ``joint_command_input: effort_array`` and its peer (which __call__ cannot
        make: it waits for /joint_commands, which this sim ignores), plus the peer's effort array
        publisher, matched."""
        sim = build_sim_node(context=self.context,
                             parameter_overrides=dict(overrides, joint_command_input='effort_array'))
        self.executor.add_node(sim)
        peer = Peer(self.context, self.executor)
        self.made.append((sim, peer))
        array_pub = peer.node.create_publisher(Float64MultiArray, contract.EFFORT_ARRAY_TOPIC,
                                               contract.COMMAND_QOS)
        wait_for(self.executor, lambda: array_pub.get_subscription_count() >= 1
                 and peer.thrust.get_subscription_count() >= 1)
        return sim, peer, array_pub

    def dispose(self):
        for sim, peer in self.made:
            peer.close()
            self.executor.remove_node(sim)
            sim.destroy_node()
        self.made.clear()


def _graph(context, executor):
    graph = _Graph(context, executor)
    yield graph
    graph.dispose()
    executor.shutdown()


@pytest.fixture
def graph(ros_context):
    yield from _graph(ros_context, SingleThreadedExecutor(context=ros_context))


@pytest.fixture
def events_graph(ros_context):
    """The same with rclpy's EventsExecutor (the fast one an in-process graph would use)."""
    from rclpy.experimental import EventsExecutor
    yield from _graph(ros_context, EventsExecutor(context=ros_context))


def pd_torques(sample, target, kp=40.0, kd=1.5):
    return kp * (target - sample.position) - kd * sample.velocity


def run_lockstep(make, model, commands):
    """Answer ``commands`` ticks with PD towards the standing pose plus a small thrust; return the
    sim's final time, its lockstep timeout count and the received joint states. Both nodes are
    destroyed afterwards, so that runs never overlap."""
    sim, peer = make(mode='lockstep', lockstep_timeout=60.0)
    target = model.standing_joint_positions
    thrust = np.array([[0.5, 0.0, 4.0], [0.5, 0.0, 4.0]])

    def answer(sample):
        if len(peer.states) <= commands:
            peer.send(sample.stamp_ns, pd_torques(sample, target), thrust)
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == commands + 1)
    # No command for the last tick: the sim must not publish another one by itself.
    spin_for(peer.executor, 0.3)
    result = sim.world.time_ns, sim.lockstep_timeouts, list(peer.states)
    make.dispose()
    return result


def test_lockstep_one_tick_per_command_and_deterministic(graph, model):
    # Lockstep contract: tick k+1 is published only after the command stamped t_k; so N commands
    # give exactly N + 1 ticks stamped 0, T, ..., N T (T = 1 / 500 Hz, exact integer ns).
    commands = 60
    time_ns, timeouts, first = run_lockstep(graph, model, commands)
    assert [s.stamp_ns for s in first] == [k * PERIOD_NS for k in range(commands + 1)]
    assert time_ns == commands * PERIOD_NS
    assert timeouts == 0
    # The applied effort (published back as effort) is the PD command of the previous tick.
    target = model.standing_joint_positions
    np.testing.assert_allclose(first[5].effort, np.clip(pd_torques(first[4], target),
                                                        -model.torque_limits, model.torque_limits))
    # Same commands as a function of the same states -> bit-identical second run (PyBullet DIRECT
    # is deterministic, and lockstep removes every timing effect).
    _, _, second = run_lockstep(graph, model, commands)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)


def test_lockstep_under_the_events_executor(events_graph, model, graph):
    # The sim's steady-clock timers and lockstep callbacks work under EventsExecutor too, with the
    # same trajectory as under the SingleThreadedExecutor.
    _, _, events = run_lockstep(events_graph, model, 30)
    _, _, single = run_lockstep(graph, model, 30)
    assert [s.stamp_ns for s in events] == [k * PERIOD_NS for k in range(31)]
    for a, b in zip(events, single):
        np.testing.assert_array_equal(a.position, b.position)


def test_lockstep_waits_for_both_commands_and_ignores_stale_stamps(graph, model):
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0)
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == 1)
    effort = np.full(6, 0.25)
    # A joint command alone (no thruster command since the last advance) must not advance.
    peer.joints.publish(joint_command_to_msg(JointCommand(0, effort)))
    spin_for(peer.executor, 0.2)
    assert len(peer.states) == 1
    peer.thrust.publish(thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3)))))
    wait_for(peer.executor, lambda: len(peer.states) == 2)
    np.testing.assert_allclose(peer.states[1].effort, effort)
    # Tick 1 is out; a command stamped t_0 (stale) and one stamped in the future are ignored.
    peer.send(0, effort)
    peer.send(5 * PERIOD_NS, effort)
    spin_for(peer.executor, 0.2)
    assert len(peer.states) == 2
    peer.send(PERIOD_NS, -effort)
    peer.send(PERIOD_NS, effort)           # duplicate for t_1: arrives after the advance -> stale
    wait_for(peer.executor, lambda: len(peer.states) == 3)
    np.testing.assert_allclose(peer.states[2].effort, -effort)
    wait_for(peer.executor, lambda: sim.gate.ignored['stale_stamp'] >= 2)
    assert sim.gate.ignored['future_stamp'] == 1
    wait_for(peer.executor, lambda: peer.diagnostics
                    and peer.latest_diagnostics().get('ignored stale_stamp') == '2')


def test_bad_commands_are_rejected_counted_and_never_applied(graph, model):
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0)
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == 1)
    good_thrust = thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3))))
    good_effort = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])

    def joints(names, effort):
        msg = JointState()
        msg.name = list(names)
        msg.effort = [float(value) for value in effort]
        return msg

    nan_effort = good_effort.copy()
    nan_effort[2] = math.nan
    bad_joints = [
        joints(JOINT_NAMES, nan_effort),                                        # not_finite
        joints(('left_ankle',) + JOINT_NAMES[1:], good_effort),                 # unknown_joint
        joints(JOINT_NAMES[:5], good_effort[:5]),                               # missing_joint
        joints(JOINT_NAMES, good_effort[:5]),                                   # wrong_length
    ]
    layout_swapped = thruster_command_to_msg(ThrusterCommand(np.ones((2, 3))))
    layout_swapped.layout.dim[0].label, layout_swapped.layout.dim[1].label = 'axis', 'thruster'
    nan_thrust = thruster_command_to_msg(ThrusterCommand(np.ones((2, 3))))
    nan_thrust.data[4] = math.inf
    short_thrust = thruster_command_to_msg(ThrusterCommand(np.ones((2, 3))))
    short_thrust.data = short_thrust.data[:5]
    # Seven malformed messages: all rejected with the converters' reasons; no tick may follow.
    for msg in (layout_swapped, nan_thrust, short_thrust):
        peer.thrust.publish(msg)
    for msg in bad_joints:
        peer.joints.publish(msg)
    wait_for(peer.executor, lambda: sum(sim.rejected.values()) == 7)
    thrust_topic, joint_topic = contract.THRUSTER_COMMAND.name, contract.JOINT_COMMANDS.name
    assert dict(sim.rejected) == {f'{thrust_topic}/wrong_layout': 1, f'{thrust_topic}/not_finite': 1,
                                  f'{thrust_topic}/wrong_length': 1, f'{joint_topic}/not_finite': 1,
                                  f'{joint_topic}/wrong_length': 1, f'{joint_topic}/unknown_joint': 1,
                                  f'{joint_topic}/missing_joint': 1}
    # A good thruster command alone still does not complete the pair: the bad joint commands were
    # not taken as the command for t_0.
    peer.thrust.publish(good_thrust)
    spin_for(peer.executor, 0.2)
    assert len(peer.states) == 1
    # Now a valid command: exactly it is applied.
    peer.joints.publish(joint_command_to_msg(JointCommand(0, good_effort)))
    wait_for(peer.executor, lambda: len(peer.states) == 2)
    np.testing.assert_array_equal(peer.states[1].effort, good_effort)
    wait_for(peer.executor, lambda: peer.diagnostics
                    and peer.latest_diagnostics().get('rejected_total') == '7')
    report = peer.latest_diagnostics()
    assert report[f'rejected {thrust_topic}/wrong_layout'] == '1'
    assert report[f'rejected {joint_topic}/unknown_joint'] == '1'
    assert report['_level'] == DiagnosticStatus.WARN


def test_lockstep_timeout_applies_safe_command_and_watchdog_reports(graph, model):
    # Commands stop after 10 ticks: every further tick waits lockstep_timeout of wall time, then
    # applies zero thrust and joint damping: effort_{k+1} = -safe_damping * velocity_k.
    damping = 0.8
    sim, peer = graph(mode='lockstep', lockstep_timeout=0.02, command_timeout=0.05,
                      safe_damping=damping)
    target = model.standing_joint_positions

    def answer(sample):
        if len(peer.states) <= 10:
            peer.send(sample.stamp_ns, pd_torques(sample, target) + 1.0)
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) >= 20)
    states = peer.states
    for previous, current in zip(states[11:19], states[12:20]):
        np.testing.assert_array_equal(current.effort, -damping * previous.velocity)
    assert sim.lockstep_timeouts >= 9
    assert sim.world.applied_thrust.tolist() == [[0.0] * 3] * 2
    # safe_damping can be changed at runtime; the next safe commands use the new value.
    assert sim.set_parameters([Parameter('safe_damping', value=0.3)])[0].successful
    changed_at = len(peer.states)
    wait_for(peer.executor, lambda: len(peer.states) >= changed_at + 5)
    for previous, current in zip(peer.states[changed_at + 1:-1], peer.states[changed_at + 2:]):
        np.testing.assert_array_equal(current.effort, -0.3 * previous.velocity)
    wait_for(peer.executor, lambda: peer.diagnostics
                    and peer.latest_diagnostics().get('watchdog_joint') == 'True')
    report = peer.latest_diagnostics()
    assert int(report['lockstep_timeouts']) >= 9
    assert report['_level'] == DiagnosticStatus.WARN


@pytest.mark.serial
def test_realtime_watchdog_engages_when_commands_stop(graph, model):
    # Realtime: the latest command is applied while it is younger than command_timeout (sim time);
    # once commands stop, zero thrust and joint damping only (effort = -safe_damping * velocity).
    damping = 0.5
    sim, peer = graph(mode='realtime', command_timeout=0.05, safe_damping=damping)
    effort = np.array([0.2, 0.3, -0.4, -0.2, 0.3, -0.4])
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) >= 1)
    deadline = time.monotonic() + 0.4
    while time.monotonic() < deadline:
        peer.send(0, effort, np.full((2, 3), 1.0))
        spin_for(peer.executor, 0.01)
    commanded_ticks = [s for s in peer.states if np.array_equal(s.effort, effort)]
    assert len(commanded_ticks) > 50
    stopped_at = len(peer.states)
    wait_for(peer.executor, lambda: len(peer.states) > stopped_at + 60)   # > 0.05 s sim time later
    tail = peer.states[-10:]
    for previous, current in zip(tail[:-1], tail[1:]):
        np.testing.assert_array_equal(current.effort, -damping * previous.velocity)
    assert sim.world.applied_thrust.tolist() == [[0.0] * 3] * 2
    wait_for(peer.executor, lambda: peer.diagnostics
                    and peer.latest_diagnostics().get('watchdog_joint') == 'True'
                    and int(peer.latest_diagnostics()['watchdog_engagements']) >= 1)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_commands_are_subscribed_reliable_in_lockstep_and_best_effort_newest_only_in_real_time(graph, mode):
    # The leg controller publishes its commands reliable; in real time the sim steps with the newest
    # one, so it asks for best effort (matched: the watchdog test above is answered through it) and a
    # depth of 1; lockstep applies every tick's command: reliable, depth 10.
    from rclpy.qos import ReliabilityPolicy
    sim, _ = graph(mode=mode)
    qos = {sub.topic_name: sub.qos_profile for sub in sim.subscriptions}
    expected = (ReliabilityPolicy.RELIABLE, 10) if mode == 'lockstep' else (ReliabilityPolicy.BEST_EFFORT, 1)
    for topic in (contract.JOINT_COMMANDS, contract.THRUSTER_COMMAND):
        assert (qos[topic.name].reliability, qos[topic.name].depth) == expected, topic.name


@pytest.mark.serial
def test_realtime_factor_paces_sim_time_to_a_fraction_of_wall_time(graph):
    # realtime_factor 0.25: sim time may never run ahead of 0.25 x the wall time since tick 0 (plus
    # one tick); on a loaded machine it may fall behind, but not below a fifth of that pace.
    sim, peer = graph(mode='realtime', realtime_factor=0.25)
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) >= 1)
    start = time.monotonic()
    spin_for(peer.executor, 0.8)
    elapsed = time.monotonic() - start
    sim_time = sim.world.time_ns / 1e9
    assert sim_time <= 0.25 * (elapsed + 0.05) + PERIOD_NS / 1e9
    assert sim_time >= 0.2 * 0.25 * elapsed


@pytest.mark.serial
@pytest.mark.parametrize('joint_command_input', ['joint_state', 'effort_array'])
def test_realtime_steps_on_the_answer_and_sends_the_sensors_at_their_wall_time(graph, joint_command_input):
    # Realtime at realtime_factor 0.1 (a 20 ms wall period), a peer answering each joint state at
    # once with a torque that names its tick. With stamped joint commands the world steps as soon
    # as the answer is in (within half a period of the sensors, where a step at the next wall time
    # comes a period after them) and holds the sensors of t_k+1 until their wall time; an effort
    # array has no stamp, so that world steps at the wall time. Either way the sensors go out one
    # wall period apart, and each tick's effort (the torque applied over the step that led to it)
    # is the answer to the tick before.
    from harpy_msgs_py.convert import effort_array_to_msg
    overrides = dict(mode='realtime', realtime_factor=0.1)
    if joint_command_input == 'joint_state':
        sim, peer = graph(**overrides)
    else:
        sim, peer, efforts = graph.effort_array(**overrides)
    wall_period_s = PERIOD_NS / 1e9 / 0.1

    def torque(stamp_ns):
        return np.full(6, 0.01 * (stamp_ns // PERIOD_NS % 50))

    arrivals = []

    def answer(sample):
        arrivals.append(time.monotonic())
        if joint_command_input == 'effort_array':
            peer.thrust.publish(thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3)))))
            efforts.publish(effort_array_to_msg(torque(sample.stamp_ns)))
        else:
            peer.send(sample.stamp_ns, torque(sample.stamp_ns))
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) >= 2)
    stepped_early = []
    for _ in range(15):
        count, stamp = len(peer.states), peer.states[-1].stamp_ns
        spin_until(peer.executor, lambda: sim.world.time_ns == stamp + PERIOD_NS or len(peer.states) > count,
                   timeout=wall_period_s)
        stepped_early.append(sim.world.time_ns == stamp + PERIOD_NS and len(peer.states) == count
                             and time.monotonic() - arrivals[-1] < 0.5 * wall_period_s)
        wait_for(peer.executor, lambda: len(peer.states) > count)
    if joint_command_input == 'effort_array':
        assert not any(stepped_early), stepped_early
    else:
        assert sum(stepped_early) >= 12, stepped_early
    intervals = np.diff(arrivals[-15:])
    assert 0.75 * wall_period_s < float(np.median(intervals)) < 1.25 * wall_period_s
    for previous, current in zip(peer.states[-12:-1], peer.states[-11:]):
        assert current.stamp_ns == previous.stamp_ns + PERIOD_NS
        np.testing.assert_array_equal(current.effort, torque(previous.stamp_ns))


@pytest.mark.parametrize('clock_rate_hz, clock_ms', [
    (None, [0, 10, 20, 30, 40]),             # the 100 Hz default: the first tick of each 10 ms bucket
    (500.0, list(range(0, 41, 2))),          # at the control rate: every tick
])
def test_reset_service_and_clock(graph, model, ros_context, clock_rate_hz, clock_ms):
    # /clock carries the sim time at clock_rate_hz (a RateGate on the tick stamps: on the 2 ms tick
    # grid from t = 0 a 100 Hz gate passes t = 0, 10, 20, ... ms); ~/reset returns the world to
    # t = 0 standing, and the clock goes back to 0 with it (time going back passes the gate).
    rate = {} if clock_rate_hz is None else {'clock_rate_hz': clock_rate_hz}
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, **rate)
    assert sim.get_parameter('clock_rate_hz').value == (100.0 if clock_rate_hz is None else clock_rate_hz)
    clocks = []
    peer.node.create_subscription(Clock, contract.CLOCK.name,
                                  lambda msg: clocks.append(stamp_to_ns(msg.clock)),
                                  contract.CLOCK.qos)
    wait_for(peer.executor, lambda: peer.node.count_publishers(contract.CLOCK.name) >= 1)

    def answer(sample):
        if len(peer.states) <= 20:
            peer.send(sample.stamp_ns, np.zeros(6))
    peer.on_state = answer
    peer.listen()
    expected = [ms * 1_000_000 for ms in clock_ms]
    wait_for(peer.executor, lambda: len(peer.states) == 21 and len(clocks) == len(expected))
    assert [state.stamp_ns for state in peer.states] == [k * PERIOD_NS for k in range(21)]
    spin_for(peer.executor, 0.1)                        # no tick after 40 ms (unanswered): no further clock
    assert clocks == expected
    client = peer.node.create_client(Trigger, f'/{sim.get_name()}/reset')
    wait_for(peer.executor, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    wait_for(peer.executor, future.done)
    assert future.result().success
    assert sim.world.time_ns == 0
    wait_for(peer.executor, lambda: len(peer.states) == 22 and len(clocks) == len(expected) + 1)
    assert peer.states[-1].stamp_ns == 0
    assert clocks[-1] == 0
    np.testing.assert_allclose(peer.states[-1].position, model.standing_joint_positions, atol=1e-12)


def test_push_topic_applies_force_for_push_duration(graph, model):
    # /sim/push: a world-frame force on the torso for push_duration of sim time. 200 N upward lifts
    # the robot off (the ground cannot pull), so the CoM gains (F / m - g) * duration upwards; after
    # that it is in free flight: v = (F / m - g) * duration - g * (t - duration).
    from geometry_msgs.msg import WrenchStamped
    from harpy_msgs_py.model import GRAVITY
    duration = 0.05
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, push_duration=duration)
    pusher = contract.PUSH.publisher(peer.node)
    wait_for(peer.executor, lambda: pusher.get_subscription_count() >= 1)
    push = WrenchStamped()
    push.header.frame_id = 'world'
    push.wrench.force.z = 200.0
    pusher.publish(push)
    wait_for(peer.executor, lambda: len(sim.world.pushes) == 1)
    assert sim.world.pushes[0].force_world == (0.0, 0.0, 200.0)
    assert sim.world.pushes[0].duration_s == duration
    target = model.standing_joint_positions
    ticks = 40   # 0.08 s

    def answer(sample):
        if len(peer.states) <= ticks:
            peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == ticks + 1)
    t = ticks * PERIOD_NS / 1e9
    expected = (200.0 / model.total_mass - GRAVITY) * duration - GRAVITY * (t - duration)
    _, com_velocity = sim.world.whole_body_com()
    assert com_velocity[2] == pytest.approx(expected, rel=0.02)
    # A push in another frame is rejected, not applied.
    push.header.frame_id = 'base_link'
    pusher.publish(push)
    wait_for(peer.executor, lambda: sim.rejected[f'{contract.PUSH.name}/wrong_frame'] == 1)
    assert len(sim.world.pushes) == 1


def test_parameters_come_from_the_yaml_file_and_are_validated(ros_context):
    # config/sim_node.yaml is the node's parameter file; every key in it is a declared parameter.
    import yaml
    from rcl_interfaces.msg import ParameterType
    from harpy_msgs_py.model import config_dir
    from harpy_msgs_py.params import ParameterConfigError
    path = config_dir() / 'sim_node.yaml'
    values = yaml.safe_load(path.read_text())['harpy_sim']['ros__parameters']
    sim = build_sim_node(context=ros_context,
                         cli_args=['--ros-args', '--params-file', str(path), '-p',
                                   'command_timeout:=0.08'])
    try:
        for name, value in values.items():
            expected = 0.08 if name == 'command_timeout' else value
            assert sim.get_parameter(name).value == expected, name
        descriptor = sim.describe_parameter('command_timeout')
        assert descriptor.type == ParameterType.PARAMETER_DOUBLE and 'sim seconds' in \
            descriptor.description
        # A bad runtime change is refused with a reason and the old value stays.
        result = sim.set_parameters([Parameter('safe_damping', value=-1.0)])[0]
        assert not result.successful and 'safe_damping' in result.reason
        assert sim.get_parameter('safe_damping').value == values['safe_damping']
        assert sim.set_parameters([Parameter('safe_damping', value=2.0)])[0].successful
        assert sim.params['safe_damping'] == 2.0
    finally:
        sim.destroy_node()
    # Physics must be an integer multiple of control: refused at start-up.
    with pytest.raises(ParameterConfigError, match='integer multiple'):
        build_sim_node(context=ros_context, parameter_overrides={'control_rate_hz': 300.0})


@pytest.mark.parametrize('mode', ['lockstep', pytest.param('realtime', marks=pytest.mark.serial)])
def test_tick_0_waits_until_sensors_and_commands_are_matched(ros_context, mode):
    # Tick 0 needs a /joint_states subscriber AND publishers on both command topics: a command sent
    # before its publisher matched would be lost and the lockstep would wait at tick 0 for ever. In
    # realtime, as on hardware, the clock too starts once the controllers are there.
    executor = SingleThreadedExecutor(context=ros_context)
    sim = build_sim_node(context=ros_context, parameter_overrides={'lockstep_timeout': 60.0, 'mode': mode})
    listener = Node('sim_start_listener', context=ros_context)
    for node in (sim, listener):
        executor.add_node(node)
    ticks = []
    contract.JOINT_STATES.subscribe(listener, ticks.append)
    try:
        spin_for(executor, 0.3)
        assert not ticks
        contract.JOINT_COMMANDS.publisher(listener)
        contract.THRUSTER_COMMAND.publisher(listener)
        spin_until(executor, lambda: ticks)
        if mode == 'lockstep':
            assert [stamp_to_ns(msg.header.stamp) for msg in ticks] == [0]
        else:                                   # realtime keeps ticking with the safe command
            assert stamp_to_ns(ticks[0].header.stamp) == 0
    finally:
        executor.shutdown()
        listener.destroy_node()
        sim.destroy_node()


def test_lockstep_sends_tick_0_again_until_a_command_answers_it(graph, model):
    # The sim sees only its own matches: tick 0's sensors, or an answer between two other nodes, can
    # go to a peer that has not matched yet and be lost. Until the first command, every
    # lockstep_timeout of wall time without one sends the same tick again (same stamp, same state);
    # the answer to a repeat advances the world as the answer to the original would.
    sim, peer = graph(mode='lockstep', lockstep_timeout=0.2)
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) >= 3)
    assert [state.stamp_ns for state in peer.states] == [0, 0, 0]
    for repeat in peer.states[1:]:
        np.testing.assert_array_equal(repeat.position, peer.states[0].position)
        np.testing.assert_array_equal(repeat.velocity, peer.states[0].velocity)
    assert sim.world.time_ns == 0 and sim.lockstep_timeouts == 0
    target = model.standing_joint_positions
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.send(0, pd_torques(peer.states[0], target))
    wait_for(peer.executor, lambda: peer.states[-1].stamp_ns >= 5 * PERIOD_NS)
    stamps = [state.stamp_ns for state in peer.states]
    repeats = stamps.count(0) - 1
    assert stamps[repeats:] == [k * PERIOD_NS for k in range(len(stamps) - repeats)]
    wait_for(peer.executor, lambda: peer.diagnostics
                    and int(peer.latest_diagnostics()['repeated_ticks']) == repeats)
    assert sim.repeated_ticks == repeats and sim.lockstep_timeouts == 0


def test_end_time_stops_the_lockstep_sim_and_scripted_pushes_come_from_the_parameter(graph, model):
    # end_time_s = 0.04 s at 500 Hz is 20 ticks: ticks 0..20 are published, then the sim stands
    # still however long the peer keeps answering (no lockstep timeouts are counted either).
    sim, peer = graph(mode='lockstep', lockstep_timeout=0.05, end_time_s=0.04,
                      scripted_pushes='0.01:3,-4:0.02;0.5:0,0,9')
    assert [(p.start_s, p.force_world, p.duration_s) for p in sim.world.pushes] == [
        (0.01, (3.0, -4.0, 0.0), 0.02), (0.5, (0.0, 0.0, 9.0), 0.1)]
    target = model.standing_joint_positions
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == 21)
    spin_for(peer.executor, 0.3)
    assert len(peer.states) == 21
    assert sim.world.time_ns == 20 * PERIOD_NS
    assert sim.finished and sim.lockstep_timeouts == 0


@pytest.mark.parametrize('pushes', ['1:2', '1:2,3:0', 'a:1,2', '-1:1,2', '1:1,nan'])
def test_bad_scripted_pushes_stop_start_up(ros_context, pushes):
    from harpy_msgs_py.params import ParameterConfigError
    with pytest.raises(ParameterConfigError, match='scripted_pushes'):
        build_sim_node(context=ros_context, parameter_overrides={'scripted_pushes': pushes})


@pytest.mark.parametrize('overrides', [{'slope_deg': 60.0}, {'slope_deg': -61.0}, {'slope_deg': float('nan')},
                                       {'slope_heading_deg': float('inf')}, {'slope_start_m': -2.0}])
def test_bad_slopes_stop_start_up(ros_context, overrides):
    from harpy_msgs_py.params import ParameterConfigError
    with pytest.raises(ParameterConfigError, match='slope'):
        build_sim_node(context=ros_context, parameter_overrides=overrides)


@pytest.mark.parametrize('start, expected_start', [(-1.0, None), (0.75, 0.75)])
def test_slope_parameters_build_the_world_terrain(ros_context, start, expected_start):
    # A negative slope_start_m means no flat run-up: the robot starts on the slope.
    from harpy_msgs_py.terrain import SlopeTerrain
    sim = build_sim_node(context=ros_context, parameter_overrides={
        'slope_deg': 30.0, 'slope_heading_deg': 180.0, 'slope_start_m': start})
    try:
        assert sim.world.terrain == SlopeTerrain(30.0, 180.0, expected_start)
    finally:
        sim.destroy_node()


# ------------------------------------------------------------------ rates and loop timing

TIMING_KEYS = ('command_latency_p50_ms', 'command_latency_p99_ms', 'late_tick_fraction', 'overruns',
               'ticks', 'rtf')


def _deep_subscription(peer, topic, store):
    """A reader that keeps every message of ``topic`` (the contract's keeps the last 10)."""
    from rclpy.qos import QoSProfile
    qos = QoSProfile(history=topic.qos.history, depth=1000, reliability=topic.qos.reliability,
                     durability=topic.qos.durability)
    return peer.node.create_subscription(topic.msg_type, topic.name, store.append, qos)


@pytest.mark.parametrize('end_ms, final_extra', [(46, True), (40, False)])
def test_lockstep_tools_at_tool_rate_and_on_the_final_tick(graph, model, end_ms, final_extra):
    # 500 Hz ticks, tool_rate_hz 100: ground truth and contacts go out on the ticks a 100 Hz rate gate
    # passes (t = 0, 10, 20, ... ms: every 5th tick) and on the final tick before end_time_s (46 ms:
    # one more; 40 ms is a tool tick anyway). /diagnostics comes on the steady timer (60 s here: never
    # during the run) and once when the end time is reached, with the loop timing figures.
    from nav_msgs.msg import Odometry
    ms = 1_000_000
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, end_time_s=end_ms / 1000.0,
                      tool_rate_hz=100.0, diagnostics_period_s=60.0)
    truth, left, right = [], [], []
    readers = [_deep_subscription(peer, topic, store) for topic, store in (
        (contract.GROUND_TRUTH, truth), (contract.CONTACT_LEFT, left), (contract.CONTACT_RIGHT, right))]
    # Volatile topics: matched before tick 0 (the sim starts when the peer listens to /joint_states).
    wait_for(peer.executor, lambda: all(reader.get_publisher_count() >= 1 for reader in readers))
    target = model.standing_joint_positions
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.listen()
    ticks = end_ms * ms // PERIOD_NS + 1                       # ticks 0 .. end published
    wait_for(peer.executor, lambda: len(peer.states) == ticks and peer.diagnostics)
    expected = list(range(0, end_ms * ms + 1, 10 * ms)) + ([end_ms * ms] if final_extra else [])
    wait_for(peer.executor, lambda: len(truth) >= len(expected) and len(left) >= len(expected)
                    and len(right) >= len(expected))
    assert [stamp_to_ns(msg.header.stamp) for msg in truth] == expected
    assert all(isinstance(msg, Odometry) for msg in truth)
    for contacts in (left, right):
        assert [stamp_to_ns(msg.header.stamp) for msg in contacts] == expected
    assert [s.stamp_ns for s in peer.states] == [k * PERIOD_NS for k in range(ticks)]
    # The one report of the run: at the end time, with the timing keys.
    assert len(peer.diagnostics) == 1
    report = peer.latest_diagnostics()
    assert float(report['sim_time_s']) == pytest.approx(end_ms / 1000.0)
    assert set(TIMING_KEYS) <= set(report)
    # Every step used the command of its own tick (lockstep): none late; ticks - 1 steps so far,
    # ticks 0 .. end - 1 answered (the report goes out with the final tick's sensors).
    assert int(report['ticks']) == ticks - 1
    assert float(report['late_tick_fraction']) == 0.0
    assert int(report['overruns']) == 0
    assert 0.0 < float(report['command_latency_p50_ms']) <= float(report['command_latency_p99_ms'])
    assert float(report['rtf']) > 0.0


def _latency_p50_ms(make, model, delay_s):
    """Lockstep run of 40 ticks with a peer answering each tick ``delay_s`` of wall time after its
    joint state arrives; the sim's p50 command latency from its end-of-run report."""
    sim, peer = make(mode='lockstep', lockstep_timeout=60.0, end_time_s=0.08, diagnostics_period_s=60.0)
    target = model.standing_joint_positions

    def answer(sample):
        if delay_s:
            time.sleep(delay_s)        # the peer's compute time
        peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: peer.diagnostics)
    report = peer.latest_diagnostics()
    make.dispose()
    assert report['sim_time_s'] == '0.08' and report['lockstep_timeouts'] == '0'
    return float(report['command_latency_p50_ms'])


@pytest.mark.serial
def test_command_latency_includes_the_peers_answer_time(graph, model):
    # The latency of tick k runs from publishing its sensors to receiving the command answering it,
    # so a peer that answers only after a fixed wall delay D has every latency >= D (a lower bound:
    # the reported percentile is never below the true value); an immediate answer is well below D.
    delay_ms = 6.0
    delayed = _latency_p50_ms(graph, model, delay_ms / 1000.0)
    immediate = _latency_p50_ms(graph, model, 0.0)
    assert delayed >= delay_ms
    assert immediate < 0.5 * delay_ms


@pytest.mark.serial
def test_realtime_reports_the_loop_timing_on_the_steady_clock(graph, model):
    # Realtime with a peer that answers every tick: the periodic report (0.2 s of steady time)
    # carries the figures. Sim time never runs ahead of the wall clock (rtf <= 1, plus one tick).
    sim, peer = graph(mode='realtime', diagnostics_period_s=0.2)
    target = model.standing_joint_positions
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.listen()
    wait_for(peer.executor, lambda: peer.diagnostics and float(peer.latest_diagnostics()['sim_time_s']) >= 0.2
                    and int(peer.latest_diagnostics()['ticks']) > 0)
    report = peer.latest_diagnostics()
    assert set(TIMING_KEYS) <= set(report)
    ticks = int(report['ticks'])
    assert ticks >= 1 and int(report['overruns']) >= 0
    assert 0.0 <= float(report['late_tick_fraction']) <= 1.0
    assert 0.0 < float(report['command_latency_p50_ms']) <= float(report['command_latency_p99_ms'])
    sim_time = float(report['sim_time_s'])
    assert 0.0 < float(report['rtf']) <= 1.0 + PERIOD_NS / 1e9 / sim_time + 0.01


def _report_with(peer, key):
    """The first /diagnostics report that has ``key`` and covers at least one tick of its window."""
    for array in peer.diagnostics:
        status = array.status[0]
        values = {kv.key: kv.value for kv in status.values}
        if values.get(key) not in (None, 'None'):
            return status, values
    return None


@pytest.mark.parametrize('answer_delay_s', [None, 0.005])
def test_realtime_warns_when_a_report_window_misses_the_deadlines(graph, model, answer_delay_s):
    # Realtime at rtf 1 (a tick is 2 ms of wall time). With a controller that listens but never
    # answers every step has no command, so every tick of a window is late (100 %, limit 0.5 %) and
    # no latency is measured; a controller
    # that answers 5 ms after each joint state makes every latency at least 5 ms (p99 above the
    # limit of one tick, 2 ms) and, slower than a tick, leaves ticks late too. Either way the report
    # warns with the figures and their limits, which it also reports as values.
    sim, peer = graph(mode='realtime', diagnostics_period_s=0.2)
    target = model.standing_joint_positions
    if answer_delay_s is not None:
        def answer(sample):
            time.sleep(answer_delay_s)
            peer.send(sample.stamp_ns, pd_torques(sample, target))
        peer.on_state = answer
    peer.listen()       # the clock starts once a controller is there (min_subscribers)
    key = 'window_command_latency_p99_ms' if answer_delay_s else 'window_late_tick_fraction'
    wait_for(peer.executor, lambda: _report_with(peer, key) is not None)
    status, values = _report_with(peer, key)
    assert float(values['late_tick_limit']) == 0.005
    assert float(values['latency_p99_limit_ms']) == pytest.approx(2.0)
    assert status.level == DiagnosticStatus.WARN
    if answer_delay_s is None:
        assert float(values['window_late_tick_fraction']) == 1.0
        assert 'not keeping up since the last report: 100.0 % of the ticks late (limit 0.5 %)' in status.message
    else:
        assert float(values['window_command_latency_p99_ms']) >= 5.0
        assert 'not keeping up since the last report: ' in status.message
        assert 'ms (limit 2 ms)' in status.message


@pytest.mark.parametrize('answer_delay_s, lines_expected', [(None, 0), (0.005, 1)])
def test_realtime_logs_its_deadline_warning_once_answered_and_at_most_once_per_log_period(
        graph, model, answer_delay_s, lines_expected):
    # Every report (each 0.2 s) warns on /diagnostics: with no controller answering every tick is
    # late; with one answering 5 ms after each joint state every latency is at least 5 ms (limit
    # 2 ms). The console line needs a window that began after the first answer (so never without
    # answers), then comes once per DEADLINE_LOG_PERIOD_S (10 s): within the second or so until
    # the fifth warning report, exactly one line.
    sim, peer = graph(mode='realtime', diagnostics_period_s=0.2)
    lines: list = []
    log_lines(peer.node, lines, SIM_NODE)
    if answer_delay_s is not None:
        target = model.standing_joint_positions

        def answer(sample):
            time.sleep(answer_delay_s)
            peer.send(sample.stamp_ns, pd_torques(sample, target))
        peer.on_state = answer
    start_s = time.monotonic()
    peer.listen()

    def warning_reports() -> int:
        return sum(1 for array in peer.diagnostics
                   if array.status[0].message.startswith('not keeping up since the last report'))
    wait_for(peer.executor, lambda: warning_reports() >= 5)
    spin_for(peer.executor, 0.2)    # the last report's line, had it logged one, arrives
    assert time.monotonic() - start_s < DEADLINE_LOG_PERIOD_S    # all within one log period
    warnings = [line for line in lines if 'not keeping up since the last report' in line.msg]
    assert len(warnings) == lines_expected
    if warnings:
        assert warnings[0].level == Log.WARN
        assert 'ms (limit 2 ms)' in warnings[0].msg


def test_lockstep_reports_no_deadlines(graph, model):
    # Lockstep waits for every command: wall-clock deadlines do not apply, and the report has none.
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, end_time_s=0.02, diagnostics_period_s=60.0)
    target = model.standing_joint_positions
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.listen()
    wait_for(peer.executor, lambda: peer.diagnostics)
    report = peer.latest_diagnostics()
    assert not {'late_tick_limit', 'latency_p99_limit_ms', 'window_late_tick_fraction'} & set(report)


def test_lockstep_takes_the_ros2_control_effort_array(graph, model):
    # joint_command_input: effort_array: the sim takes the six efforts (contract order) as a
    # Float64MultiArray, with the validation of /joint_commands (bad arrays rejected, counted, never
    # applied) and the lockstep pairing of the thruster command (the newest since the last advance).
    from harpy_msgs_py.convert import effort_array_to_msg
    sim, peer, array_pub = graph.effort_array(mode='lockstep', lockstep_timeout=60.0)
    assert peer.joints.get_subscription_count() == 0   # /joint_commands is not listened to
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == 1)
    effort = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    nan_array = effort_array_to_msg(effort)
    nan_array.data[3] = math.nan
    short_array = effort_array_to_msg(effort)
    short_array.data = short_array.data[:5]
    two_dims = thruster_command_to_msg(ThrusterCommand(np.ones((2, 3))))
    for msg in (nan_array, short_array, two_dims):
        array_pub.publish(msg)
    peer.thrust.publish(thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3)))))
    wait_for(peer.executor, lambda: sum(sim.rejected.values()) == 3)
    assert dict(sim.rejected) == {f'{contract.EFFORT_ARRAY_TOPIC}/{reason}': 1
                                  for reason in ('not_finite', 'wrong_length', 'wrong_layout')}
    spin_for(peer.executor, 0.2)
    assert len(peer.states) == 1
    bare = Float64MultiArray(data=effort.tolist())     # no layout, as ros2_control users send it
    array_pub.publish(bare)
    wait_for(peer.executor, lambda: len(peer.states) == 2)
    np.testing.assert_array_equal(peer.states[1].effort, effort)
    assert sim.lockstep_timeouts == 0


def test_injected_latency_applies_each_command_exactly_that_much_later(graph, model):
    # command_latency_s = 6 ms at a 2 ms tick: by definition the command answering tick k (received
    # at t_k) applies from t_k + 6 ms, i.e. during step k + 3, which the joint state of tick k + 4
    # reports as its effort. Before then the sim has no delivered command: joint damping only. The
    # lockstep sim still advances once per answered tick.
    delay_ticks, ticks = 3, 60
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, command_latency_s=0.006,
                      safe_damping=0.5, end_time_s=ticks * PERIOD_NS * 1e-9)
    assert sim.gate.injecting

    def effort(tick):
        return np.full(6, 0.001 * (tick + 1))
    peer.on_state = lambda sample: peer.send(sample.stamp_ns, effort(sample.stamp_ns // PERIOD_NS))
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == ticks + 1)
    for index, state in enumerate(peer.states[1:], start=1):
        stepped = index - 1                       # the step this state's effort was applied in
        if stepped < delay_ticks:
            np.testing.assert_array_equal(state.effort, -0.5 * peer.states[stepped].velocity)
        else:
            np.testing.assert_array_equal(state.effort, effort(stepped - delay_ticks))
    assert sim.lockstep_timeouts == 0


def test_injected_drops_are_counted_on_diagnostics_and_never_stall_lockstep(graph, model):
    # Each command is dropped with probability 0.2 (Binomial(n, 0.2) per kind); lockstep then steps
    # with the latest delivered command, so the sim reaches its end time without a lockstep timeout.
    ticks, fraction = 400, 0.2
    sim, peer = graph(mode='lockstep', lockstep_timeout=60.0, command_drop_fraction=fraction, seed=5,
                      end_time_s=ticks * PERIOD_NS * 1e-9)
    target = model.standing_joint_positions
    end_ns = ticks * PERIOD_NS

    def answer(sample):
        if sample.stamp_ns < end_ns:
            peer.send(sample.stamp_ns, pd_torques(sample, target))
    peer.on_state = answer
    peer.listen()
    wait_for(peer.executor, lambda: len(peer.states) == ticks + 1)
    wait_for(peer.executor, lambda: peer.diagnostics
                    and float(peer.latest_diagnostics()['sim_time_s']) == pytest.approx(end_ns * 1e-9))
    values = peer.latest_diagnostics()
    bound = 4.0 * math.sqrt(ticks * fraction * (1.0 - fraction))
    for kind in ('joint_command', 'thruster_command'):
        assert int(values[f'dropped {kind}']) == sim.gate.dropped[kind]
        assert abs(sim.gate.dropped[kind] - ticks * fraction) <= bound
    assert sim.lockstep_timeouts == 0 and sim.finished
