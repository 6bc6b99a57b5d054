"""The harpy_cp_planner node over real rclpy/DDS: footsteps for CoM estimates at the planning rate,
parameter refusal, rejection of bad estimates, thrust from the topic. Expected placements come from
the closed-form capture point (eqs. 15-17) and the in-place lateral offset w (1 - tanh(omega T / 2));
which estimates are planned from the rate gate's rule (the first estimate of each 1/rate_hz period of
the stamps)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from harpy_cp_planner.cp_planner_node import CpPlannerNode, parameter_specs
from harpy_msgs_py import contract
from harpy_msgs_py.convert import (odometry_to_msg, stamp_to_ns, stance_foot_to_msg, vector_to_msg)
from harpy_msgs_py.diagnostic_keys import U_MAX_X, U_MAX_Y
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import COM_FRAME, ODOM_FRAME, PLANNER_NODE
from harpy_msgs_py.rates import DEFAULT_TOOL_RATE_HZ
from harpy_msgs_py.samples import BaseState, StanceFoot

from ros_helpers import spin_for, spin_until


def plan_period_ns(model) -> int:
    """1 / rate_hz of the planner's default rate (gait.footstep_rate_hz), ns: estimates this far
    apart lie in different planning periods, so each is planned."""
    return round(1e9 / model.footstep_rate_hz)


def tool_period_ns() -> int:
    """1 / tool_rate_hz of the planner's default tool rate (100 Hz), ns: planned estimates this far
    apart (also a whole number of planning periods) each get a capture point and an effort."""
    return round(1e9 / DEFAULT_TOOL_RATE_HZ)


class Harness:
    """A planner node and a peer node that feeds it and records what it publishes."""

    def __init__(self, context, overrides: list[Parameter]):
        self.planner = CpPlannerNode(context=context, parameter_overrides=overrides)
        self.peer = Node('planner_test_peer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.planner)
        self.executor.add_node(self.peer)
        self.footsteps, self.capture_points, self.efforts, self.diagnostics = [], [], [], []
        for topic, store in ((contract.FOOTSTEP, self.footsteps),
                             (contract.CAPTURE_POINT, self.capture_points),
                             (contract.CONTROL_EFFORT, self.efforts),
                             (contract.DIAGNOSTICS, self.diagnostics)):
            topic.subscribe(self.peer, store.append)
        self.com_pub = self._publisher(contract.COM_ESTIMATE)
        self.stance_pub = self._publisher(contract.STANCE_FOOT)
        self.thrust_pub = self._publisher(contract.THRUST_SETPOINT)
        publishers = (self.com_pub, self.stance_pub, self.thrust_pub)
        assert spin_until(self.executor, lambda: all(pub.get_subscription_count() >= 1 for pub in publishers)
                               and self.peer.count_publishers(contract.FOOTSTEP.name) >= 1)

    def _publisher(self, topic: contract.Topic):
        return topic.publisher(self.peer)

    def send_com(self, stamp_ns: int, position, velocity):
        state = BaseState(stamp_ns, np.array(position, float), np.array([0.0, 0.0, 0.0, 1.0]),
                          np.array(velocity, float), np.zeros(3))
        self.com_pub.publish(odometry_to_msg(state, ODOM_FRAME, COM_FRAME))

    def footstep_for(self, stamp_ns: int):
        assert spin_until(self.executor, lambda: any(stamp_to_ns(m.header.stamp) == stamp_ns for m in self.footsteps))
        return next(m for m in self.footsteps if stamp_to_ns(m.header.stamp) == stamp_ns)

    def close(self):
        self.executor.shutdown()
        self.planner.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def make_harness(ros_context):
    harnesses = []

    def make(**overrides):
        harness = Harness(ros_context, [Parameter(name, value=value) for name, value in overrides.items()])
        harnesses.append(harness)
        return harness

    yield make
    for harness in harnesses:
        harness.close()


def plan_outputs_kept(harness: Harness) -> dict[str, list]:
    """Readers of the footstep, capture point and effort that keep every message (the footstep topic
    itself keeps only the latest), matched before returning; keyed 'footstep', 'capture', 'effort'."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    kept: dict[str, list] = {}
    for topic, name in ((contract.FOOTSTEP, 'footstep'), (contract.CAPTURE_POINT, 'capture'),
                        (contract.CONTROL_EFFORT, 'effort')):
        kept[name] = []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE, durability=topic.qos.durability)
        harness.peer.create_subscription(topic.msg_type, topic.name, kept[name].append, qos)
    assert spin_until(harness.executor, lambda: all(harness.peer.count_publishers(topic.name) >= 1 for topic in (
        contract.FOOTSTEP, contract.CAPTURE_POINT, contract.CONTROL_EFFORT)))
    return kept


def _position(msg) -> np.ndarray:
    return np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])


def _all_finite(harness: Harness) -> bool:
    values = [_position(m) for m in harness.footsteps]
    values += [np.array([m.point.x, m.point.y, m.point.z]) for m in harness.capture_points]
    values += [np.array([m.vector.x, m.vector.y, m.vector.z]) for m in harness.efforts]
    return all(np.all(np.isfinite(value)) for value in values)


def test_footstep_for_com_estimate(make_harness, model):
    harness = make_harness(use_qp=False, predict_touchdown=True)
    w, period = 0.1, model.step_period
    harness.stance_pub.publish(stance_foot_to_msg(StanceFoot(0, 'left_foot', np.array([0.0, w, 0.0]))))
    assert spin_until(harness.executor, lambda: harness.planner.stance is not None)
    stamp = 123_000_000
    harness.send_com(stamp, [0.1, 0.02, 0.5], [0.2, -0.1, 0.0])
    footstep = harness.footstep_for(stamp)
    omega = math.sqrt(GRAVITY / model.nominal_height)
    # LIP about the left foot (0, w) for the rest of the step, then the capture point p + p'/omega
    remaining = period - 0.123
    relative, velocity = np.array([0.1, 0.02 - w]), np.array([0.2, -0.1])
    growth, rate = math.cosh(omega * remaining), math.sinh(omega * remaining)
    at_touchdown = np.array([0.0, w]) + relative * growth + velocity * rate / omega
    velocity_at_touchdown = relative * omega * rate + velocity * growth
    capture_xy = at_touchdown + velocity_at_touchdown / omega
    lateral = w * (1.0 - math.tanh(0.5 * omega * period))
    expected = np.array([capture_xy[0], capture_xy[1] - lateral, 0.0])      # right foot swings
    assert footstep.header.frame_id == ODOM_FRAME
    np.testing.assert_allclose(_position(footstep), expected, atol=1e-9)
    assert spin_until(harness.executor, lambda: harness.capture_points and harness.efforts)
    capture = harness.capture_points[-1]
    assert stamp_to_ns(capture.header.stamp) == stamp
    np.testing.assert_allclose([capture.point.x, capture.point.y], capture_xy, atol=1e-9)
    assert harness.efforts[-1].vector.x == 0.0 and harness.efforts[-1].vector.y == 0.0


def test_qp_effort_published_and_used(make_harness, model):
    harness = make_harness()
    second = 1_000_000 + tool_period_ns()                  # the next planning and tool period
    harness.send_com(1_000_000, [0.0, 0.0, 0.5], [0.0, 0.0, 0.0])       # sets the reference
    harness.footstep_for(1_000_000)
    harness.send_com(second, [0.05, 0.0, 0.5], [0.0, 0.0, 0.0])
    footstep = harness.footstep_for(second)
    assert spin_until(harness.executor, lambda: any(stamp_to_ns(m.header.stamp) == second for m in harness.efforts))
    effort = next(m for m in harness.efforts if stamp_to_ns(m.header.stamp) == second).vector
    assert effort.x < 0.0                                                # body ahead: steer back
    assert effort.y == pytest.approx(0.0, abs=1e-9)                      # no gait yet: no lateral orbit
    omega = math.sqrt(GRAVITY / model.nominal_height)
    assert footstep.pose.position.x == pytest.approx(0.05 - effort.x / omega, abs=1e-9)


def test_bad_parameters_refused_and_node_keeps_running(make_harness, model):
    harness = make_harness()
    later = 4_000_000 + tool_period_ns()                   # the next planning and tool period
    client = AsyncParameterClient(harness.peer, PLANNER_NODE)
    assert client.wait_for_services(timeout_sec=10.0) or spin_until(harness.executor, client.services_are_ready)

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        assert spin_until(harness.executor, future.done)
        return future.result().results[0]

    for name, value, reason in (('thrust_n', 50.0, 'below the weight'),
                                ('r_diag', [50.0], 'needs 2 values'),
                                ('q_diag', [100.0, -1.0, 0.1, 0.1], '>= 0.0'),
                                ('thrust_source', 'wind', 'one of'),
                                ('z0', 1.5, 'cannot reach')):
        result = set_parameter(name, value)
        assert not result.successful and reason in result.reason, (name, result.reason)
    assert harness.planner.get_parameter('thrust_n').value == 0.0
    assert set_parameter('q_diag', [200.0, 200.0, 0.1, 0.1]).successful     # arrays via the service
    harness.send_com(4_000_000, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    harness.footstep_for(4_000_000)
    assert harness.planner.planner_config.q_diag == (200.0, 200.0, 0.1, 0.1)
    assert set_parameter('use_qp', False).successful
    harness.send_com(later, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    harness.footstep_for(later)
    assert spin_until(harness.executor, lambda: any(stamp_to_ns(m.header.stamp) == later for m in harness.efforts))
    effort = next(m for m in harness.efforts if stamp_to_ns(m.header.stamp) == later).vector
    assert effort.x == 0.0 and effort.y == 0.0                           # the accepted change applies


def test_nan_estimate_rejected_counted_and_never_published(make_harness, model):
    # Estimates on planning ticks (one per planning period), as a lockstep leg controller awaits them.
    harness = make_harness(diagnostics_period_s=0.1, lockstep=True)
    first, second, third = (1_000_000 + k * plan_period_ns(model) for k in range(3))
    harness.send_com(first, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    harness.footstep_for(first)
    bad = odometry_to_msg(BaseState(second, np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 0.0, 1.0]),
                                    np.zeros(3), np.zeros(3)), ODOM_FRAME, COM_FRAME)
    bad.pose.pose.position.x = float('nan')
    harness.com_pub.publish(bad)
    wrong_frame = odometry_to_msg(BaseState(third, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
                                            np.zeros(3), np.zeros(3)), ODOM_FRAME, 'base_link')
    harness.com_pub.publish(wrong_frame)
    assert spin_until(harness.executor, lambda: sum(harness.planner.rejected.values()) == 2)
    assert harness.planner.rejected == {f'{contract.COM_ESTIMATE.name}/not_finite': 1,
                                       f'{contract.COM_ESTIMATE.name}/wrong_frame': 1}
    # A malformed estimate is not answered: its stamp cannot be trusted either (a lockstep leg
    # controller goes on without the footstep after its footstep_wait_s).
    stamps = [stamp_to_ns(m.header.stamp) for m in harness.footsteps]
    assert second not in stamps and third not in stamps
    # The rate gate was not used up: a good estimate in the malformed one's period is planned.
    harness.send_com(second + 1, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    harness.footstep_for(second + 1)
    assert _all_finite(harness)

    def reported():
        for array in harness.diagnostics:
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if values.get(f'rejected {contract.COM_ESTIMATE.name}/not_finite') == '1' and status.name.startswith(PLANNER_NODE):
                    # the QP box bounds it plans with, which the bag plots read
                    bounds = harness.planner.planner_config.u_max
                    assert (float(values[U_MAX_X]), float(values[U_MAX_Y])) == tuple(bounds)
                    return True
        return False

    assert spin_until(harness.executor, reported)


def test_thrust_from_topic(make_harness, model):
    harness = make_harness(thrust_source='topic', use_qp=False, stance_half_width=0.0,
                           min_foot_separation=0.0)
    thrust = 22.0
    harness.thrust_pub.publish(vector_to_msg(0, 'odom', np.array([0.0, 0.0, thrust])))
    assert spin_until(harness.executor, lambda: harness.planner.topic_thrust == thrust)
    harness.thrust_pub.publish(vector_to_msg(0, 'odom', np.array([0.0, 0.0, 60.0])))   # above m g
    assert spin_until(harness.executor, lambda: harness.planner.rejected.get(f'{contract.THRUST_SETPOINT.name}/out_of_range') == 1)
    # The planner slews the thrust as the leg controller applies it (the model's slew rate, from 0 at
    # its first plan): the first plan is at 0 N, one planned 1 s later at the full 22 N.
    assert model.thrust_slew_n_per_s * 1.0 >= thrust
    for stamp, planned in ((7_000_000, 0.0), (1_007_000_000, thrust)):
        harness.send_com(stamp, [0.0, 0.0, 0.5], [0.3, 0.0, 0.0])
        footstep = harness.footstep_for(stamp)
        omega = math.sqrt((GRAVITY - planned / model.total_mass) / model.nominal_height)
        assert footstep.pose.position.x == pytest.approx(0.3 / omega, abs=1e-9)


def test_cmd_vel_beyond_the_limits_is_clamped_per_axis_and_counted(make_harness):
    from geometry_msgs.msg import Twist
    harness = make_harness(max_cmd_vel=[0.3, 0.15])
    publisher = harness._publisher(contract.CMD_VEL)
    assert spin_until(harness.executor, lambda: publisher.get_subscription_count() >= 1)
    command = Twist()
    command.linear.x, command.linear.y = 5.0, -1e9
    publisher.publish(command)
    assert spin_until(harness.executor, lambda: harness.planner.cmd_vel.tolist() == [0.3, -0.15])
    command.linear.x, command.linear.y = 0.1, 0.05          # within the limits: used as sent
    publisher.publish(command)
    assert spin_until(harness.executor, lambda: harness.planner.cmd_vel.tolist() == [0.1, 0.05])


def test_console_script_reads_yaml_and_refuses_bad_start_up_values():
    config = Path(__file__).resolve().parents[1] / 'config' / 'cp_planner_node.yaml'
    script = Path(sys.executable).parent / 'harpy-cp-planner'
    bad = subprocess.run([str(script), '--ros-args', '--params-file', str(config), '-p', 'thrust_n:=50.0'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip().count('\n') == 0 and 'below the weight' in bad.stderr
    good = subprocess.Popen([str(script), '--ros-args', '--params-file', str(config)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        assert good.poll() is None                     # still running with the shipped parameters
        good.send_signal(signal.SIGINT)
        _, stderr = good.communicate(timeout=30)
    finally:
        if good.poll() is None:
            good.kill()
    assert good.returncode == 0, stderr


def test_yaml_names_only_declared_parameters(model):
    config = Path(__file__).resolve().parents[1] / 'config' / 'cp_planner_node.yaml'
    values = yaml.safe_load(config.read_text())[PLANNER_NODE]['ros__parameters']
    specs = {spec.name: spec for spec in parameter_specs(model)}
    assert set(values) <= set(specs)
    for name, value in values.items():
        assert specs[name].problem(value) is None, name
        assert type(value) is type(specs[name].default), name      # YAML types match the declarations


def test_plans_the_first_estimate_of_each_period_at_rate_hz(make_harness):
    # rate_hz 100 on 500 Hz estimates (every 2 ms for 50 ms): the rate gate passes an estimate when
    # its stamp lies in a later 10 ms period than the last planned one, so exactly the estimates at
    # 0, 10, 20, 30 and 40 ms are planned (footstep, capture point and effort with their stamps);
    # the others are not even decoded (a NaN one among them is not rejected). Time going back (a sim
    # reset) passes at once.
    harness = make_harness(rate_hz=100.0, lockstep=True)   # every estimate delivered
    ms = 1_000_000
    deep = plan_outputs_kept(harness)

    def stamps(name):
        return [stamp_to_ns(msg.header.stamp) for msg in deep[name]]

    def send(stamp):
        if stamp == 24 * ms:                                  # off the grid: never decoded
            bad = odometry_to_msg(BaseState(stamp, np.array([0.0, 0.0, 0.5]),
                                            np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3)),
                                  ODOM_FRAME, COM_FRAME)
            bad.pose.pose.position.x = float('nan')
            harness.com_pub.publish(bad)
        else:
            harness.send_com(stamp, [0.001 * stamp / ms, 0.0, 0.5], [0.1, 0.0, 0.0])

    # One 10 ms period at a time (five estimates; the subscription keeps the last 10), each until its
    # plan is out; then a 50 ms estimate, planned after every earlier estimate was handled.
    for period in range(5):
        for stamp in range(10 * period * ms, (10 * period + 10) * ms, 2 * ms):
            send(stamp)
        assert spin_until(harness.executor, lambda: 10 * period * ms in stamps('footstep'))
    send(50 * ms)
    assert spin_until(harness.executor, lambda: 50 * ms in stamps('footstep') and 50 * ms in stamps('capture')
                              and 50 * ms in stamps('effort'))
    planned = [k * 10 * ms for k in range(6)]
    for name in deep:
        assert stamps(name) == planned, name
    assert harness.planner.rejected == {}
    # A sim reset: stamps restart below the last planned one; the first passes, then the rule again.
    for stamp in (2 * ms, 4 * ms, 8 * ms, 10 * ms):
        send(stamp)
    assert spin_until(harness.executor, lambda: all(stamps(name)[-1:] == [10 * ms] for name in deep))
    for name in deep:
        assert stamps(name)[len(planned):] == [2 * ms, 10 * ms], name
    assert _all_finite(harness)


def test_capture_point_and_effort_go_out_at_the_tool_rate(make_harness, model):
    # At the default rates (planning at gait.footstep_rate_hz, 250 Hz: every 4 ms; tools at 100 Hz)
    # every estimate 4 ms apart is planned, and of the planned ones the first of each 10 ms period
    # of their stamps also gets a capture point and an effort: over 0-36 ms those at 0, 12, 20
    # and 32 ms.
    assert plan_period_ns(model) == 4_000_000 and tool_period_ns() == 10_000_000
    harness = make_harness()
    ms = 1_000_000
    deep = plan_outputs_kept(harness)
    planned = [4 * ms * k for k in range(10)]
    for stamp in planned:
        harness.send_com(stamp, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
        harness.footstep_for(stamp)
    assert spin_until(harness.executor, lambda: len(deep['footstep']) == len(planned)
                      and len(deep['capture']) == len(deep['effort']) == 4)
    spin_for(harness.executor, 0.2)
    assert [stamp_to_ns(m.header.stamp) for m in deep['footstep']] == planned
    for name in ('capture', 'effort'):
        assert [stamp_to_ns(m.header.stamp) for m in deep[name]] == [0, 12 * ms, 20 * ms, 32 * ms], name


@pytest.mark.parametrize('lockstep', [True, False])
def test_real_time_plans_the_newest_estimate_of_a_backlog(make_harness, model, lockstep):
    # Three estimates, each in a planning period of its own, arrive while the planner is not
    # running (as when it falls behind). Lockstep (reliable, keep last 10) plans all three; real
    # time (best effort, keep last 1) keeps only the newest sample, so only it is planned.
    harness = make_harness(lockstep=lockstep)
    stamps = [1_000_000 + k * plan_period_ns(model) for k in range(3)]
    for stamp in stamps:
        harness.send_com(stamp, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    harness.footstep_for(stamps[-1])
    spin_for(harness.executor, 0.2)
    planned = [stamp_to_ns(m.header.stamp) for m in harness.footsteps]
    assert planned == (stamps if lockstep else stamps[-1:])


def test_a_repeated_estimate_of_the_last_planned_tick_gets_the_same_footstep_again(make_harness):
    # A lockstep sim sends a tick again when no command answered it (a message lost at start-up);
    # the planner answers the repeated estimate with the footstep it sent, not a new plan.
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    harness = make_harness()
    footsteps = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=contract.FOOTSTEP.qos.durability)
    harness.peer.create_subscription(contract.FOOTSTEP.msg_type, contract.FOOTSTEP.name,
                                     footsteps.append, qos)
    assert spin_until(harness.executor, lambda: harness.peer.count_publishers(contract.FOOTSTEP.name) >= 1)
    harness.send_com(0, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    assert spin_until(harness.executor, lambda: len(footsteps) == 1)
    harness.send_com(0, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    assert spin_until(harness.executor, lambda: len(footsteps) == 2)
    assert footsteps[1] == footsteps[0]
    assert spin_until(harness.executor, lambda: harness.diagnostics and {
        kv.key: kv.value for kv in harness.diagnostics[-1].status[0].values}['repeated_answers'] == '1')
    values = {kv.key: kv.value for kv in harness.diagnostics[-1].status[0].values}
    assert values['plans'] == '1'


@pytest.mark.parametrize('thrust_in_qp', [False, True])
def test_horizontal_thrust_published_only_with_thrust_in_qp(make_harness, model, thrust_in_qp):
    # A CoM moving fast forward (a push): with thrust_in_qp the QP's first horizontal thrust is
    # published with the estimate's stamp, in odom, z = 0, backwards and within the thrusters'
    # budget (25 N each less the 5 N reserve, no vertical thrust); off, nothing is published.
    harness = make_harness(thrust_in_qp=thrust_in_qp)
    received = []
    contract.HORIZONTAL_THRUST.subscribe(harness.peer, received.append)
    assert spin_until(harness.executor,
                      lambda: harness.peer.count_publishers(contract.HORIZONTAL_THRUST.name) >= 1)
    assert harness.planner.planner_config.thrust_in_qp == thrust_in_qp
    stamp = 10_000_000
    harness.send_com(stamp, [0.0, 0.0, 0.5], [0.6, 0.0, 0.0])
    harness.footstep_for(stamp)
    if not thrust_in_qp:
        spin_for(harness.executor, 0.3)
        assert received == []
        return
    assert spin_until(harness.executor, lambda: received)
    msg = received[-1]
    assert stamp_to_ns(msg.header.stamp) == stamp and msg.header.frame_id == ODOM_FRAME
    budget = 2.0 * (model.max_thrust_per_thruster - 5.0)
    assert msg.vector.z == 0.0 and msg.vector.x < -1.0
    assert math.hypot(msg.vector.x, msg.vector.y) <= budget * (1.0 + 1e-6)
