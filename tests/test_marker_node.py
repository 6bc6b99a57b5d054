"""The marker node over real DDS, and its topics in a recorded graph run read back by rosbags.

A known state goes in (odometry, joint state, stance foot, footstep, then the thruster command that
answers the estimate and releases the drawing); the foot markers that come out must sit where the
leg kinematics (eqs. 1-2) put the feet, and /robot_description must reach a
subscriber that joins late. In the recorded walking run the markers come at the configured rate:
the rate gate passes the first estimate of every 1/rate_hz period, so a run of D seconds from t = 0
gives floor(D rate_hz) + 1 marker arrays.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from conftest import WALK_DURATION_S
from harpy_bringup import bag_tools
from harpy_bringup.marker_node import MarkerNode
from harpy_leg_control.kinematics import foot_position
from harpy_msgs_py import contract
from harpy_msgs_py.convert import (footstep_to_msg, joint_state_to_msg, odometry_to_msg,
                                   stance_foot_to_msg, thruster_command_to_msg)
from harpy_msgs_py.model import config_dir, load_model
from harpy_msgs_py.names import ODOM_FRAME
from harpy_msgs_py.samples import BaseState, Footstep, JointStateSample, StanceFoot, ThrusterCommand
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.urdf import harpy_urdf
from ros_helpers import spin_until

STAMP_NS = 1_234_000_000
POSITION = np.array([0.2, 0.1, 0.52])
ORIENTATION = np.array([0.02, -0.03, 0.1, 1.0]) / np.linalg.norm([0.02, -0.03, 0.1, 1.0])
JOINTS = np.array([0.05, -0.6, 0.35, -0.04, -0.5, 0.3])
THRUST = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 3.0]])


def config_rate_hz() -> float:
    values = yaml.safe_load((config_dir() / 'marker_node.yaml').read_text())
    return float(values['harpy_markers']['ros__parameters']['rate_hz'])


@pytest.fixture
def rig(ros_context):
    params = str(config_dir() / 'marker_node.yaml')
    node = MarkerNode(context=ros_context, cli_args=['--ros-args', '--params-file', params])
    source = Node('marker_test_source', context=ros_context)
    received: list[MarkerArray] = []
    contract.MARKERS.subscribe(source, received.append)
    pubs = {topic.name: topic.publisher(source) for topic in
            (contract.JOINT_STATES, contract.STATE_ESTIMATE, contract.STANCE_FOOT, contract.FOOTSTEP,
             contract.THRUSTER_COMMAND)}
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(source)
    assert spin_until(executor, lambda: all(pub.get_subscription_count() >= 1 for pub in pubs.values())
                      and node.count_publishers(contract.MARKERS.name) >= 1)
    yield node, source, pubs, received, executor
    executor.shutdown()
    source.destroy_node()
    node.destroy_node()


def test_foot_markers_of_a_known_state_are_the_forward_kinematics(rig, model):
    node, _, pubs, received, executor = rig
    pubs[contract.STANCE_FOOT.name].publish(stance_foot_to_msg(StanceFoot(0, 'left_foot', np.zeros(3))))
    pubs[contract.FOOTSTEP.name].publish(footstep_to_msg(Footstep(STAMP_NS, np.array([0.3, -0.1, 0.0]))))
    joints = JointStateSample(STAMP_NS, JOINTS, np.zeros(6), np.zeros(6))
    pubs[contract.JOINT_STATES.name].publish(joint_state_to_msg(joints))
    state = BaseState(STAMP_NS, POSITION, ORIENTATION, np.zeros(3), np.zeros(3))
    pubs[contract.STATE_ESTIMATE.name].publish(odometry_to_msg(state, ODOM_FRAME))
    assert spin_until(executor, lambda: node._draw_request is not None)
    assert not received                       # drawn once the leg controller has answered
    pubs[contract.THRUSTER_COMMAND.name].publish(thruster_command_to_msg(ThrusterCommand(THRUST)))
    assert spin_until(executor, lambda: received)
    markers = {(m.ns, m.id): m for m in received[0].markers}
    rotation = rotation_matrix(ORIENTATION)
    for leg in range(2):
        foot = markers[('estimate/feet', leg)]
        expected = POSITION + rotation @ foot_position(model, leg, JOINTS[3 * leg:3 * leg + 3])
        actual = [foot.pose.position.x, foot.pose.position.y, foot.pose.position.z]
        np.testing.assert_allclose(actual, expected, atol=1e-12)
        assert foot.header.frame_id == ODOM_FRAME
        assert foot.header.stamp.sec * 10 ** 9 + foot.header.stamp.nanosec == STAMP_NS
    stance, swing = markers[('estimate/feet', 0)], markers[('estimate/feet', 1)]
    assert (stance.color.r, stance.color.g, stance.color.b) != (swing.color.r, swing.color.g, swing.color.b)
    foothold = markers[('estimate/foothold', 0)].pose.position
    assert (foothold.x, foothold.y, foothold.z) == (0.3, -0.1, 0.0)
    assert not [key for key in markers if key[0].startswith('ground_truth/')]   # no truth published


def test_no_executor_serves_the_marker_inputs(rig):
    # Every input waits on the never-spun inputs node until the poll timer takes it: the marker
    # node has no subscription of its own for an executor to wake it per tick.
    node, *_ = rig
    assert not list(node.subscriptions)
    assert node._inputs_node.get_name() == 'harpy_markers_inputs'
    assert {sub.topic_name for sub in node._inputs_node.subscriptions} == {
        contract.STATE_ESTIMATE.name, contract.THRUSTER_COMMAND.name, contract.JOINT_STATES.name,
        contract.CAPTURE_POINT.name, contract.FOOTSTEP.name, contract.STANCE_FOOT.name,
        contract.GROUND_TRUTH.name}


def test_a_batch_is_drawn_as_received_each_estimate_with_the_thrust_that_answered_it(rig, model):
    # Two rate periods of ticks (joint state, estimate, then the thruster command answering it)
    # are delivered before one poll takes them all. Replayed in the order received, each drawing
    # gets the thrust of its own tick: the arrow from a mount is thrust_scale R f (scene_markers).
    # Taking the newest thrust for every drawing would give both the second tick's force.
    node, _, pubs, received, executor = rig
    period_ns = round(1e9 / config_rate_hz())
    thrusts = [np.array([[1.0, 0.0, 4.0], [0.0, -1.0, 5.0]]), np.array([[0.0, 2.0, 7.0], [3.0, 0.0, 9.0]])]
    for tick, thrust in enumerate(thrusts):
        stamp_ns = STAMP_NS + tick * period_ns
        pubs[contract.JOINT_STATES.name].publish(joint_state_to_msg(
            JointStateSample(stamp_ns, JOINTS, np.zeros(6), np.zeros(6))))
        pubs[contract.STATE_ESTIMATE.name].publish(odometry_to_msg(
            BaseState(stamp_ns, POSITION, ORIENTATION, np.zeros(3), np.zeros(3)), ODOM_FRAME))
        pubs[contract.THRUSTER_COMMAND.name].publish(thruster_command_to_msg(ThrusterCommand(thrust)))
    deadline = time.monotonic() + 10.0
    taken = 0
    while taken < 3 * len(thrusts) and time.monotonic() < deadline:
        time.sleep(0.05)
        taken += node.poll()
    assert taken == 3 * len(thrusts)
    assert node.published == len(thrusts)
    assert spin_until(executor, lambda: len(received) == len(thrusts))
    scale = float(node.get_parameter('thrust_scale_m_per_n').value)
    rotation = rotation_matrix(ORIENTATION)
    for tick, (array, thrust) in enumerate(zip(received, thrusts)):
        stamp = array.markers[0].header.stamp
        assert stamp.sec * 10 ** 9 + stamp.nanosec == STAMP_NS + tick * period_ns
        arrows = {m.id: m for m in array.markers if m.ns == 'estimate/thrust'}
        for index in range(2):
            start, end = ([p.x, p.y, p.z] for p in arrows[index].points)
            np.testing.assert_allclose(np.subtract(end, start), scale * rotation @ thrust[index], atol=1e-12)


def test_a_late_subscriber_gets_the_robot_description(rig, ros_context):
    *_, executor = rig
    late = Node('late_viewer', context=ros_context)
    descriptions: list[str] = []
    late.create_subscription(String, contract.ROBOT_DESCRIPTION.name, lambda msg: descriptions.append(msg.data),
                             contract.ROBOT_DESCRIPTION.qos)
    executor.add_node(late)
    try:
        assert spin_until(executor, lambda: descriptions)
        assert descriptions == [harpy_urdf(load_model())]
    finally:
        executor.remove_node(late)
        late.destroy_node()


def test_a_malformed_estimate_is_counted_and_dropped(rig):
    node, source, pubs, received, executor = rig
    raw = contract.STATE_ESTIMATE.publisher(source)
    assert spin_until(executor, lambda: raw.get_subscription_count() >= 1)
    raw.publish(b'\x00\x01\x00\x00' + bytes(8) + b'\xff' * 3)   # a stamp, then garbage
    pubs[contract.JOINT_STATES.name].publish(joint_state_to_msg(JointStateSample(
        STAMP_NS, JOINTS, np.zeros(6), np.zeros(6))))
    assert spin_until(executor, lambda: node.rejected)
    assert list(node.rejected) == [f'{contract.STATE_ESTIMATE.name}/malformed']
    assert not received
    # It keeps working: the next valid estimate (a new rate period) is drawn, here when the one
    # after it comes without a thruster command in between.
    for stamp_ns in (STAMP_NS, STAMP_NS + 2_000_000):
        state = BaseState(stamp_ns, POSITION, ORIENTATION, np.zeros(3), np.zeros(3))
        pubs[contract.STATE_ESTIMATE.name].publish(odometry_to_msg(state, ODOM_FRAME))
        assert spin_until(executor, lambda: node._draw_request is not None or received)
    assert spin_until(executor, lambda: received)
    assert received[0].markers[0].header.stamp.sec * 10 ** 9 + received[0].markers[0].header.stamp.nanosec == STAMP_NS


def test_bad_rate_parameter_is_refused(ros_context):
    from harpy_msgs_py.params import ParameterConfigError
    with pytest.raises(ParameterConfigError, match='rate_hz'):
        MarkerNode(context=ros_context, parameter_overrides=[Parameter('rate_hz', value=0.0)])


def test_recorded_run_holds_the_description_and_markers_at_the_configured_rate(walking_bag, model):
    info = bag_tools.bag_info(walking_bag)
    assert info.topic(contract.ROBOT_DESCRIPTION.name).count == 1
    bag = bag_tools.read_bag(walking_bag, topics=[contract.MARKERS.name])
    arrays = [message for _, message in bag_tools.decode_messages(bag, contract.MARKERS.name)]
    rate = config_rate_hz()
    assert abs(len(arrays) - (math.floor(WALK_DURATION_S * rate) + 1)) <= 1
    stamps = np.array([array.markers[0].header.stamp.sec * 10 ** 9 + array.markers[0].header.stamp.nanosec
                       for array in arrays])
    # One per period: consecutive stamps lie one period apart, give or take one period of the
    # estimate the markers are drawn on (the control loop's publish.estimate_hz).
    control = yaml.safe_load((config_dir() / 'control_node.yaml').read_text())['harpy_control']['ros__parameters']
    estimate_period_s = 1.0 / control['publish']['estimate_hz']
    assert np.all(np.abs(np.diff(stamps) * 1e-9 - 1.0 / rate) <= estimate_period_s + 0.5e-3)
    namespaces = {marker.ns for marker in arrays[-1].markers}
    assert {'estimate/feet', 'estimate/foothold', 'estimate/capture_point', 'estimate/com',
            'estimate/thrust', 'ground_truth/legs'} <= namespaces
    stance_colours = {tuple(round(c, 3) for c in (m.color.r, m.color.g, m.color.b))
                      for array in arrays for m in array.markers if m.ns == 'estimate/feet'}
    assert len(stance_colours) == 2   # stance and swing foot, alternating while walking


def test_rosbags_reads_the_description_and_the_markers(walking_bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(walking_bag) as reader:
        connections = {c.topic: c for c in reader.connections}
        description = connections[contract.ROBOT_DESCRIPTION.name]
        markers = connections[contract.MARKERS.name]
        assert (description.msgtype, markers.msgtype) == ('std_msgs/msg/String',
                                                          'visualization_msgs/msg/MarkerArray')
        texts = [typestore.deserialize_cdr(raw, description.msgtype).data
                 for _, _, raw in reader.messages(connections=[description])]
        assert texts == [harpy_urdf(load_model())]
        arrays = [typestore.deserialize_cdr(raw, markers.msgtype)
                  for _, _, raw in reader.messages(connections=[markers])]
        assert len(arrays) == markers.msgcount > 0
        feet = [m for m in arrays[0].markers if m.ns == 'estimate/feet']
        assert [m.id for m in feet] == [0, 1]
