"""Issue 9's bad-input table on the running graph: while the lockstep graph steps in place, a
hostile node publishes every case of the table on every topic the nodes subscribe to (NaN and inf,
wrong lengths, unknown and duplicated joint names, wrong frames, extreme values, empty messages,
wrong layouts). Each case must be rejected and counted by the node that subscribes, nothing may
crash, and the commands the leg controller sends stay finite and within the torque limits. The hostile messages carry stamps off the 2 ms tick grid (odd nanoseconds),
which tells them apart from the controller's own commands in the bag.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, Twist, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from harpy_bringup import bag_tools
from harpy_bringup.graph import GraphOptions, run_graph
from harpy_msgs_py import contract
from harpy_msgs_py.convert import ns_to_stamp
from harpy_msgs_py.diagnostic_keys import REJECTED, REJECTED_TOTAL, counters
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, CONTROL_NODE, JOINT_NAMES, ODOM_FRAME, PLANNER_NODE, SIM_NODE

HOSTILE_STAMP_NS = 1_000_001          # off the tick grid
NAN, INF, HUGE = math.nan, math.inf, 1e9


def _joint_states():
    def state(names=JOINT_NAMES, position=None, velocity=None, effort=None):
        msg = JointState(name=list(names))
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        msg.position = list(position if position is not None else [0.1] * 6)
        msg.velocity = list(velocity if velocity is not None else [0.0] * 6)
        msg.effort = list(effort if effort is not None else [0.0] * 6)
        return msg
    return [state(position=[NAN] + [0.0] * 5), state(velocity=[INF] * 6), state(position=[0.0] * 5),
            state(names=['left_elbow', *JOINT_NAMES[1:]]), state(names=[JOINT_NAMES[0], *JOINT_NAMES[:5]]),
            state(position=[HUGE] * 6), state(names=[], position=[], velocity=[], effort=[])]


def _joint_commands():
    def command(names=JOINT_NAMES, effort=None):
        msg = JointState(name=list(names), effort=list(effort if effort is not None else [0.0] * 6))
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        return msg
    return [command(effort=[NAN] * 6), command(effort=[HUGE] * 6), command(effort=[1.0] * 4),
            command(names=['left_wing', *JOINT_NAMES[1:]]), command(names=[], effort=[])]


def _imus():
    def imu(frame=BASE_FRAME, w=1.0, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 9.81)):
        msg = Imu()
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        msg.header.frame_id = frame
        msg.orientation.w = w
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = gyro
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = accel
        return msg
    return [imu(w=NAN), imu(w=2.0), imu(gyro=(HUGE, 0.0, 0.0)), imu(accel=(0.0, INF, 0.0)),
            imu(frame='imu_link'), Imu()]


def _odometries(child):
    def odometry(frame=ODOM_FRAME, child_frame=child, x=0.0, w=1.0):
        msg = Odometry()
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        msg.header.frame_id, msg.child_frame_id = frame, child_frame
        msg.pose.pose.position.x = x
        msg.pose.pose.orientation.w = w
        return msg
    return [odometry(x=NAN), odometry(x=HUGE), odometry(w=0.0), odometry(frame='map'),
            odometry(child_frame='left_foot' if child != 'left_foot' else 'base_link'), Odometry()]


def _footsteps():
    def footstep(frame=ODOM_FRAME, x=0.0):
        msg = PoseStamped()
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        msg.header.frame_id = frame
        msg.pose.position.x = x
        msg.pose.orientation.w = 1.0
        return msg
    return [footstep(x=NAN), footstep(x=HUGE), footstep(frame='world'), PoseStamped()]


def _thruster_commands():
    def command(dims=(('thruster', 2), ('axis', 3)), data=None):
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size) for label, size in dims]
        msg.data = list(data if data is not None else [0.0] * 6)
        return msg
    return [command(data=[NAN] * 6), command(data=[HUGE] * 6), command(data=[0.0] * 5),
            command(dims=(('axis', 3), ('thruster', 2))), Float64MultiArray()]


def _vectors(frame):
    def vector(x=0.0, z=0.0):
        msg = Vector3Stamped()
        msg.header.stamp = ns_to_stamp(HOSTILE_STAMP_NS)
        msg.header.frame_id = frame
        msg.vector.x, msg.vector.z = x, z
        return msg
    return [vector(x=NAN), vector(z=HUGE), vector(z=-1.0)]


def _pushes():
    def push(frame='world', x=0.0):
        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.wrench.force.x = x
        return msg
    return [push(x=NAN), push(x=HUGE), push(frame='base_link', x=1.0)]


def _twists():
    twist, turn = Twist(), Twist()
    twist.linear.x = NAN
    turn.angular.z = NAN  # the control loop's yaw-rate command
    # A finite but too fast command is clamped, not rejected: test_cp_planner_node,
    # test_control_node.
    return [twist, turn]


TABLE = [
    (contract.JOINT_STATES, _joint_states()), (contract.IMU, _imus()),
    (contract.STATE_ESTIMATE, _odometries(BASE_FRAME)), (contract.COM_ESTIMATE, _odometries(COM_FRAME)),
    (contract.STANCE_FOOT, _odometries('left_foot')), (contract.FOOTSTEP, _footsteps()),
    (contract.JOINT_COMMANDS, _joint_commands()), (contract.THRUSTER_COMMAND, _thruster_commands()),
    (contract.THRUST_SETPOINT, _vectors('world')), (contract.PUSH, _pushes()), (contract.CMD_VEL, _twists()),
]
"""Every topic a node of the graph subscribes to (the sim, estimator, planner and leg controller),
with its cases."""


class Hostile(Node):
    """Every 20 ms of wall time, publishes the next case of each topic's list (cycling): 50 bad
    messages per second and topic, beside the graph's own traffic. (A flood far beyond the
    subscriptions' history depth of 10 would evict good samples before they are taken: that is a
    denial of service, not bad input.)"""

    def __init__(self, context):
        super().__init__('harpy_test_hostile', context=context)
        self.sent = 0
        self._outputs = [(topic.publisher(self), cases)
                         for topic, cases in TABLE]
        self._round = 0
        self.create_timer(0.02, self._publish)

    def _publish(self):
        for publisher, cases in self._outputs:
            publisher.publish(cases[self._round % len(cases)])
            self.sent += 1
        self._round += 1


def _publish_hostile(domain_id: int) -> None:
    """Run the hostile node until SIGINT (its own process: no GIL shared with the graph)."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    hostile = Hostile(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(hostile)
    print('ready', flush=True)
    try:
        while context.ok():
            executor.spin_once(timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    print(hostile.sent, flush=True)


HOSTILE_RUN_S = 6.0
"""Sim seconds of the graph run under the hostile publisher."""


@pytest.fixture(scope='module')
def hostile_run(tmp_path_factory, domain_id):
    bag_dir = tmp_path_factory.mktemp('bad_input') / 'run'
    hostile = subprocess.Popen([sys.executable, __file__, str(domain_id)], stdout=subprocess.PIPE, text=True)
    try:
        # Its publishers exist before the graph starts: a fast graph (a 6 s run takes about 4 s of
        # wall time) must still see the whole table for two or more diagnostics periods.
        assert hostile.stdout.readline().strip() == 'ready'
        # As processes: the sim node, the control node over its topics and the planner node, so that
        # every input of the contract has a subscriber.
        result = run_graph(GraphOptions(duration_s=HOSTILE_RUN_S, record_dir=bag_dir, multiprocess=True),
                           domain_id=domain_id)
    finally:
        hostile.send_signal(signal.SIGINT)
        try:
            output, _ = hostile.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            # Never left behind: it would keep publishing its table on this session's domain.
            hostile.kill()
            hostile.communicate()
            raise
    return result, bag_dir, int(output.split()[-1])


def test_the_graph_runs_to_its_end_through_the_whole_table(hostile_run):
    # Nothing crashes: the graph reaches its end time with every case sent several times. (Whether
    # the robot keeps stepping is not asserted: on a machine starved enough for lockstep's wall-clock
    # footstep wait to expire, the run is no longer the deterministic one; see README limitations.)
    result, _, sent = hostile_run
    assert sent > 5 * sum(len(cases) for _, cases in TABLE)   # every case, several times
    assert result.summary.duration_s == pytest.approx(HOSTILE_RUN_S, abs=0.01)


def test_bad_footsteps_do_not_displace_the_planners_footsteps(hostile_run):
    # The hostile node publishes on /planner/footstep beside the planner. Every footstep the planner
    # sends must still reach the control loop, and no hostile one may take its place: the swing
    # foot never falls back on the controller's own placement (a stale footstep).
    result, _, _ = hostile_run
    control = result.diagnostics[f'{CONTROL_NODE}: loop']
    assert int(control['planner_fallback_ticks']) == 0
    assert control['planner_stale'] == 'False'


@pytest.mark.parametrize('status', [
    f'{CONTROL_NODE}: loop', f'{PLANNER_NODE}: capture point QP', f'{SIM_NODE}: commands',
])
def test_every_node_counts_and_reports_its_rejections(hostile_run, status):
    result, _, _ = hostile_run
    values = result.diagnostics[status]
    assert int(values[REJECTED_TOTAL]) > 20
    assert sum(counters(values, REJECTED).values()) == int(values[REJECTED_TOTAL])


def test_commands_stay_finite_and_within_the_limits(hostile_run, model):
    result, bag_dir, _ = hostile_run
    bag = bag_tools.read_bag(bag_dir)
    own = [message for _, message in bag_tools.decode_messages(bag, contract.JOINT_COMMANDS.name)
           if (message.header.stamp.nanosec % 1_000_000) == 0]
    assert len(own) > 0.9 * HOSTILE_RUN_S * 500
    efforts = np.array([message.effort for message in own])
    assert np.isfinite(efforts).all()
    assert (np.abs(efforts) <= np.asarray(model.torque_limits) + 1e-9).all()
    # Thruster commands carry no stamp to tell the hostile ones apart: the sim reports what it applies.
    applied = float(result.diagnostics[f'{SIM_NODE}: commands']['applied_thrust_n'])
    assert math.isfinite(applied) and applied <= 2.0 * model.max_thrust_per_thruster


if __name__ == '__main__':
    _publish_hostile(int(sys.argv[1]))
