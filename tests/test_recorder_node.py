"""The recorder node over real DDS: what publishers send is what an independent reader (rosbags with
the Jazzy typestore) finds in the bag; a recorder killed with SIGKILL leaves a readable prefix."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from harpy_bringup.bag_tools import bag_info, format_bag_info, read_bag
from harpy_bringup.recorder_node import RecorderNode, qos_to_dict
from harpy_msgs_py import contract
from harpy_msgs_py.names import JOINT_NAMES
from harpy_msgs_py.params import ParameterConfigError

from ros_helpers import spin_until

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)




def joint_state(index: int) -> JointState:
    msg = JointState()
    msg.header.stamp.sec = index // 100
    msg.header.stamp.nanosec = (index % 100) * 10_000_000
    msg.name = list(JOINT_NAMES)
    msg.position = [0.001 * index] * 6
    msg.velocity = [0.0] * 6
    msg.effort = [float(index), -float(index), 0.5, 0.0, 1.0, 2.0]
    return msg


def odometry(index: int) -> Odometry:
    msg = Odometry()
    msg.header.frame_id = 'odom'
    msg.child_frame_id = 'base_link'
    msg.pose.pose.position.x = 0.01 * index
    msg.pose.pose.position.z = 0.5
    msg.pose.pose.orientation.w = 1.0
    return msg


def thrust(index: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='thruster', size=2, stride=6),
                      MultiArrayDimension(label='axis', size=3, stride=3)]
    msg.data = [0.0, 0.0, float(index), 0.0, 0.0, float(index)]
    return msg


def recorded_count(bag: Path) -> int:
    """Messages metadata.yaml says are in the bag (0 while it does not exist yet)."""
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, TypeError, KeyError):
        return 0
    return int(info['message_count'])


def recorder(context, bag: Path, **params) -> RecorderNode:
    overrides = [Parameter('output', value=str(bag))]
    overrides += [Parameter(name, value=value) for name, value in params.items()]
    return RecorderNode(context=context, parameter_overrides=overrides)


def test_recorded_bag_passes_rosbags_with_counts_types_values_and_hashes(ros_context, tmp_path):
    bag = tmp_path / 'run'
    source = Node('bag_test_source', context=ros_context)
    # a latched footstep published before the recorder exists must still be recorded (transient local)
    footstep_pub = contract.FOOTSTEP.publisher(source)
    footstep = PoseStamped()
    footstep.header.frame_id = 'odom'
    footstep.pose.position.x = 0.125
    footstep_pub.publish(footstep)
    node = recorder(ros_context, bag)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(source)
    pubs = {topic.name: topic.publisher(source) for topic in
            (contract.JOINT_STATES, contract.STATE_ESTIMATE, contract.THRUSTER_COMMAND,
             contract.CONTROL_EFFORT)}
    assert spin_until(executor, lambda: all(node.matched_publishers()[name] == 1 for name in pubs)
                      and all(p.get_subscription_count() >= 1 for p in pubs.values())
                      and footstep_pub.get_subscription_count() >= 1)
    assert node.matched_publishers()['/imu/data'] == 0
    sent = {'/joint_states': 60, '/state_estimate/odom': 30, '/thrusters/command': 20,
            '/planner/control_effort': 0}
    for i in range(60):
        pubs['/joint_states'].publish(joint_state(i))
        if i < 30:
            pubs['/state_estimate/odom'].publish(odometry(i))
        if i < 20:
            pubs['/thrusters/command'].publish(thrust(i))
        executor.spin_once(timeout_sec=0)
    expected = dict(sent, **{'/planner/footstep': 1})
    assert spin_until(executor, lambda: all(node.counts().get(name) == count
                                           for name, count in expected.items()))
    hashes = {name: str(source.get_publishers_info_by_topic(name)[0].topic_type_hash) for name in pubs}
    node.finalize()
    executor.shutdown()
    node.destroy_node()
    source.destroy_node()

    with Reader(bag) as reader:
        connections = {c.topic: c for c in reader.connections}
        # every contract topic is declared, with its contract type
        assert set(connections) == {topic.name for topic in contract.ALL_TOPICS}
        for topic in contract.ALL_TOPICS:
            module = topic.msg_type.__module__.split('.')[0]
            assert connections[topic.name].msgtype == f'{module}/msg/{topic.msg_type.__name__}'
        for name, count in expected.items():
            assert connections[name].msgcount == count
        # the type hash in the bag is the one DDS announces for the publishers' type
        for name, digest in hashes.items():
            assert connections[name].digest == digest
        values: dict[str, list] = {name: [] for name in expected}
        for connection, _, raw in reader.messages():
            msg = TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == '/joint_states':
                assert list(msg.name) == list(JOINT_NAMES)
                values['/joint_states'].append(msg.effort[0])
            elif connection.topic == '/state_estimate/odom':
                values['/state_estimate/odom'].append(msg.pose.pose.position.x)
            elif connection.topic == '/thrusters/command':
                assert [d.label for d in msg.layout.dim] == ['thruster', 'axis']
                values['/thrusters/command'].append(msg.data[2])
            elif connection.topic == '/planner/footstep':
                values['/planner/footstep'].append(msg.pose.position.x)
    assert values['/joint_states'] == [float(i) for i in range(60)]
    assert values['/state_estimate/odom'] == pytest.approx([0.01 * i for i in range(30)])
    assert values['/thrusters/command'] == [float(i) for i in range(20)]
    assert values['/planner/footstep'] == [0.125]

    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    offered = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in metadata['topics_with_message_count']}
    assert offered['/planner/footstep'][0]['durability'] == 'transient_local'
    assert offered['/joint_states'] == [qos_to_dict(contract.JOINT_STATES.qos)]
    assert bag_info(bag).complete


def test_a_burst_the_recorder_never_spun_for_is_written_at_finalize(ros_context, tmp_path):
    # In one process DDS delivers at publish time. 800 messages published while the recorder does
    # not spin are all in the bag only if its reliable history (queue_depth 1000) holds them and
    # finalize() takes what the executor did not.
    bag = tmp_path / 'burst'
    node = recorder(ros_context, bag, topics=['/planner/control_effort'])
    source = Node('burst_source', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    pub = contract.CONTROL_EFFORT.publisher(source)
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    for i in range(800):
        msg = Vector3Stamped()
        msg.vector.x = float(i)
        pub.publish(msg)
    assert node.counts()['/planner/control_effort'] == 0
    node.finalize()
    executor.shutdown()
    node.destroy_node()
    source.destroy_node()
    info = bag_info(bag)
    assert info.complete and info.topic('/planner/control_effort').count == 800
    values = [TYPESTORE.deserialize_cdr(m.data, 'geometry_msgs/msg/Vector3Stamped').vector.x
              for m in read_bag(bag).messages['/planner/control_effort']]
    assert values == [float(i) for i in range(800)]


def test_no_executor_serves_the_recordings_and_a_batch_is_logged_in_the_order_received(ros_context, tmp_path):
    # The recording subscriptions wait on a never-spun node, and the drain timer takes them in
    # batches, one topic after the other. Published in one burst (one batch): clock t_1, joint
    # state 1, clock t_2, joint state 2, ... With sim time each joint state must be logged at the
    # clock received just before it, t_k (taken topic by topic, every one would get the last clock).
    from rosgraph_msgs.msg import Clock
    bag = tmp_path / 'order'
    node = recorder(ros_context, bag, topics=['/clock', '/joint_states'], use_sim_time=True,
                    drain_period_s=0.5)
    # (the one subscription an executor serves is rclpy's time source, for the node clock)
    assert [sub.topic_name for sub in node.subscriptions] == ['/clock']
    assert {sub.topic_name for sub in node._inputs_node.subscriptions} == {'/clock', '/joint_states'}
    source = Node('order_source', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    clock_pub, state_pub = contract.CLOCK.publisher(source), contract.JOINT_STATES.publisher(source)
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() >= 2   # recorder, time source
                      and state_pub.get_subscription_count() >= 1)
    ticks = [1_000_000_000 + 2_000_000 * k for k in range(1, 21)]
    for k, t_ns in enumerate(ticks, start=1):
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
        clock_pub.publish(clock)
        state_pub.publish(joint_state(k))
    assert spin_until(executor, lambda: node.counts().get('/joint_states') == 20)
    node.finalize()
    executor.shutdown()
    node.destroy_node()
    source.destroy_node()
    recorded = read_bag(bag)
    assert [m.log_time_ns for m in recorded.messages['/joint_states']] == ticks


def test_an_existing_output_is_a_clear_configuration_error(ros_context, tmp_path):
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'metadata.yaml').write_text('x')
    with pytest.raises(ParameterConfigError, match='harpy_recorder: output: .*not an empty directory'):
        recorder(ros_context, tmp_path / 'taken')
    with pytest.raises(ParameterConfigError, match='compression'):
        recorder(ros_context, tmp_path / 'other', compression='gzip')


def test_recorder_killed_with_sigkill_leaves_a_readable_prefix(ros_context, tmp_path, domain_id):
    bag = tmp_path / 'killed'
    script = Path(sys.executable).with_name('harpy-recorder')
    process = subprocess.Popen(
        [str(script), '--ros-args', '-p', f'output:={bag}', '-p', 'topics:=[/joint_states]',
         '-p', 'chunk_size:=4096', '-p', 'flush_period_s:=0.1'],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        source = Node('kill_source', context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(source)
        pub = contract.JOINT_STATES.publisher(source)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, timeout=20.0), \
            'recorder subprocess never subscribed'
        # Discovery is asymmetric: the publisher may see the recorder before the recorder sees the
        # publisher. Send warm-up messages (effort -1) until the recorder has written one to disk
        # (its metadata.yaml, rewritten on every flush, counts it); from then on nothing may be lost.
        deadline = time.monotonic() + 20.0
        while recorded_count(bag) == 0 and time.monotonic() < deadline:
            warm_up = joint_state(0)
            warm_up.effort[0] = -1.0
            pub.publish(warm_up)
            time.sleep(0.02)
        assert recorded_count(bag) > 0, 'recorder subprocess never recorded a message'
        sent = 0
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            pub.publish(joint_state(sent))
            sent += 1
            time.sleep(0.002)
        process.send_signal(signal.SIGKILL)  # mid-run: messages are still arriving
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -signal.SIGKILL
    executor.shutdown()
    source.destroy_node()

    info = bag_info(bag)
    assert not info.complete
    assert 'INCOMPLETE' in format_bag_info(info)
    recorded = read_bag(bag)
    assert not recorded.complete
    # what survived is exactly the first `count` messages sent, in order (only the tail is lost)
    decoded = [TYPESTORE.deserialize_cdr(m.data, 'sensor_msgs/msg/JointState').effort[0]
               for m in recorded.messages['/joint_states']]
    numbered = [value for value in decoded if value >= 0.0]
    assert decoded == [-1.0] * (len(decoded) - len(numbered)) + numbered
    assert numbered == [float(i) for i in range(len(numbered))]
    assert 0 < len(numbered) <= sent


def test_ctrl_c_finishes_the_bag_with_every_delivered_message(ros_context, tmp_path, domain_id):
    bag = tmp_path / 'interrupted'
    script = Path(sys.executable).with_name('harpy-recorder')
    process = subprocess.Popen(
        [str(script), '--ros-args', '-p', f'output:={bag}', '-p', 'topics:=[/joint_states]'],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        source = Node('sigint_source', context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(source)
        pub = contract.JOINT_STATES.publisher(source)
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, timeout=20.0)
        # as in the SIGKILL test: wait until the recorder has a message (warm-ups, effort -1)
        deadline = time.monotonic() + 20.0
        while recorded_count(bag) == 0 and time.monotonic() < deadline:
            warm_up = joint_state(0)
            warm_up.effort[0] = -1.0
            pub.publish(warm_up)
            time.sleep(0.05)
        # The publisher keeps only 10 messages for repairs (keep last 10), so pace it as a loop
        # would; then Ctrl-C right away: what was delivered must be in the bag.
        for i in range(300):
            pub.publish(joint_state(i))
            time.sleep(0.002)
        time.sleep(0.2)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    executor.shutdown()
    source.destroy_node()
    assert process.returncode == 0, stderr.decode()
    info = bag_info(bag)
    assert info.complete
    recorded = read_bag(bag)
    numbered = [value for value in (TYPESTORE.deserialize_cdr(m.data, 'sensor_msgs/msg/JointState').effort[0]
                                    for m in recorded.messages['/joint_states']) if value >= 0.0]
    assert numbered == [float(i) for i in range(300)]


def test_sim_time_stamps_are_the_latest_clock(ros_context, tmp_path):
    # With use_sim_time every message is logged at the last /clock the recorder received: publish
    # clock t_k, wait until it is recorded, publish a joint state: it must be logged at t_k.
    from rosgraph_msgs.msg import Clock
    bag = tmp_path / 'sim_time'
    node = recorder(ros_context, bag, topics=['/clock', '/joint_states'], use_sim_time=True)
    source = Node('clock_source', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    clock_pub = contract.CLOCK.publisher(source)
    state_pub = contract.JOINT_STATES.publisher(source)
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() >= 1
                      and state_pub.get_subscription_count() >= 1)
    # a message before the first /clock is held and logged at that first clock
    state_pub.publish(joint_state(0))
    assert spin_until(executor, lambda: len(node._held) == 1)
    ticks = [(k, 1_000_000_000 * k + 2_000_000 * k + 7) for k in range(1, 6)]   # odd ns on purpose
    for k, t_ns in ticks:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
        clock_pub.publish(clock)
        assert spin_until(executor, lambda: node.counts()['/clock'] == k)
        state_pub.publish(joint_state(k))
        assert spin_until(executor, lambda: node.counts()['/joint_states'] == k + 1)
    node.finalize()
    executor.shutdown()
    node.destroy_node()
    source.destroy_node()
    recorded = read_bag(bag)
    expected = [t_ns for _, t_ns in ticks]
    assert [m.log_time_ns for m in recorded.messages['/clock']] == expected
    assert [m.log_time_ns for m in recorded.messages['/joint_states']] == expected[:1] + expected


def test_parameter_file_lists_the_contract_and_starts_the_node(ros_context, tmp_path):
    from harpy_msgs_py.model import config_dir
    params_file = config_dir() / 'recorder_node.yaml'
    values = yaml.safe_load(params_file.read_text())['harpy_recorder']['ros__parameters']
    assert values['topics'] == [topic.name for topic in contract.ALL_TOPICS]
    node = RecorderNode(context=ros_context, cli_args=['--ros-args', '--params-file', str(params_file)],
                        parameter_overrides=[Parameter('output', value=str(tmp_path / 'from_file'))])
    assert node.get_parameter('use_sim_time').value is True
    assert node.get_parameter('compression').value == 'zstd'
    assert set(node.recorded_topics) == {topic.name for topic in contract.ALL_TOPICS}
    node.destroy_node()
    assert bag_info(tmp_path / 'from_file').complete


def test_a_topic_outside_the_contract_is_recorded_once_it_appears(ros_context, tmp_path):
    from std_msgs.msg import String
    bag = tmp_path / 'custom'
    node = recorder(ros_context, bag, topics=['/custom/notes'])
    assert node.recorded_topics == ()
    source = Node('custom_source', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    pub = source.create_publisher(String, '/custom/notes', 10)
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    for text in ('a', 'bb', 'ccc'):
        pub.publish(String(data=text))
    assert spin_until(executor, lambda: node.counts().get('/custom/notes') == 3)
    node.finalize()
    executor.shutdown()
    node.destroy_node()
    source.destroy_node()
    with Reader(bag) as reader:
        (connection,) = reader.connections
        assert connection.msgtype == 'std_msgs/msg/String'
        assert [TYPESTORE.deserialize_cdr(raw, connection.msgtype).data
                for _, _, raw in reader.messages()] == ['a', 'bb', 'ccc']
        # the offered QoS recorded is what the publisher offered (discovered, reliable volatile)
        (offer,) = connection.ext.offered_qos_profiles
        assert offer.reliability.name == 'RELIABLE' and offer.durability.name == 'VOLATILE'
