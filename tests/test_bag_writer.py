"""BagWriter against independent readers: rosbags (rosbag2 reader + Jazzy typestore), the mcap
library's own indexed reader, and mcap-ros2-support's schema parser.

Message bytes are made with rosbags' CDR serializer (an implementation independent of ours), so
everything read back is compared with values set here, not with the writer's output.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from harpy_bringup.bag_writer import (BagError, BagWriter, message_definition, qos_profile_dict,
                                      qos_profiles_yaml, type_description_hash)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RELIABLE_10 = qos_profile_dict('keep_last', 10, 'reliable', 'volatile')
LATCHED_1 = qos_profile_dict('keep_last', 1, 'reliable', 'transient_local')


def joint_state_cdr(index: int) -> bytes:
    """A JointState whose first position is ``index`` (bytes from rosbags' serializer)."""
    types = TYPESTORE.types
    msg = types['sensor_msgs/msg/JointState'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=index, nanosec=0), frame_id='base_link'),
        name=['left_knee', 'right_knee'], position=np.array([float(index), -1.5]),
        velocity=np.array([0.25, 0.5]), effort=np.array([], dtype=np.float64))
    return bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def vector_cdr(x: float) -> bytes:
    types = TYPESTORE.types
    msg = types['geometry_msgs/msg/Vector3Stamped'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='odom'),
        vector=types['geometry_msgs/msg/Vector3'](x=x, y=-x, z=0.0))
    return bytes(TYPESTORE.serialize_cdr(msg, 'geometry_msgs/msg/Vector3Stamped'))


@pytest.fixture
def two_topic_bag(tmp_path):
    """40 JointStates at 100 Hz from t = 1 s and 7 Vector3Stamped at 10 Hz from t = 1.05 s."""
    path = tmp_path / 'two_topics'
    with BagWriter(path, chunk_size=2048) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE_10])
        writer.add_topic('/planner/control_effort', 'geometry_msgs/Vector3Stamped', [LATCHED_1])
        for i in range(40):
            writer.write('/joint_states', joint_state_cdr(i), 1_000_000_000 + i * 10_000_000)
        for i in range(7):
            writer.write('/planner/control_effort', vector_cdr(0.5 * i), 1_050_000_000 + i * 100_000_000)
    return path


def test_rosbags_reads_topics_types_counts_and_values(two_topic_bag):
    with Reader(two_topic_bag) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert set(by_topic) == {'/joint_states', '/planner/control_effort'}
        assert by_topic['/joint_states'].msgtype == 'sensor_msgs/msg/JointState'
        assert by_topic['/planner/control_effort'].msgtype == 'geometry_msgs/msg/Vector3Stamped'
        assert by_topic['/joint_states'].msgcount == 40
        assert by_topic['/planner/control_effort'].msgcount == 7
        assert reader.message_count == 47
        positions, efforts = [], []
        for connection, timestamp, raw in reader.messages():
            msg = TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == '/joint_states':
                assert timestamp == 1_000_000_000 + len(positions) * 10_000_000
                positions.append(msg.position[0])
                assert list(msg.name) == ['left_knee', 'right_knee']
            else:
                efforts.append((msg.vector.x, msg.vector.y))
    assert positions == [float(i) for i in range(40)]
    assert efforts == [(0.5 * i, -0.5 * i) for i in range(7)]


def test_metadata_is_rosbag2_version_9(two_topic_bag):
    info = yaml.safe_load((two_topic_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['two_topics_0.mcap']
    assert info['message_count'] == 47
    # first message at 1.00 s, last at 1.39 s (joint states) vs 1.65 s (effort): span 0.65 s
    assert info['starting_time'] == {'nanoseconds_since_epoch': 1_000_000_000}
    assert info['duration'] == {'nanoseconds': 650_000_000}
    assert info['files'] == [{'path': 'two_topics_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': 1_000_000_000},
                              'duration': {'nanoseconds': 650_000_000}, 'message_count': 47}]
    # storage-level (chunk) compression is not rosbag2 file/message compression: both empty
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    joint = topics['/joint_states']
    assert joint['message_count'] == 40
    assert joint['topic_metadata']['serialization_format'] == 'cdr'
    qos = joint['topic_metadata']['offered_qos_profiles']
    assert qos[0]['history'] == 'keep_last' and qos[0]['depth'] == 10
    assert qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
    # unset durations are RMW_DURATION_INFINITE, as rosbag2 stores them
    assert qos[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', joint['topic_metadata']['type_description_hash'])


def test_mcap_file_follows_the_ros2_profile(two_topic_bag):
    with open(two_topic_bag / 'two_topics_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        joint = channels['/joint_states']
        assert joint.message_encoding == 'cdr'
        assert yaml.safe_load(joint.metadata['offered_qos_profiles']) == [RELIABLE_10]
        assert joint.metadata['topic_type_hash'] == type_description_hash('sensor_msgs/msg/JointState')
        schema = summary.schemas[joint.schema_id]
        assert schema.name == 'sensor_msgs/msg/JointState' and schema.encoding == 'ros2msg'
        # 40 JointStates of ~100 bytes with 2 kB chunks: several chunks, all compressed
        assert len(summary.chunk_indexes) >= 2
        assert {index.compression for index in summary.chunk_indexes} == {'zstd'}
        assert summary.statistics.channel_message_counts[joint.id] == 40


def test_schema_has_every_dependency_once_in_rosbag2_layout():
    # nav_msgs/Odometry = Header + string + PoseWithCovariance + TwistWithCovariance; those pull in
    # Time, Pose, Point, Quaternion, Twist, Vector3 (the ROS 2 message definitions).
    text = message_definition('nav_msgs/msg/Odometry')
    assert text.startswith('# This represents an estimate of a position and velocity')
    expected = {'std_msgs/msg/Header', 'builtin_interfaces/msg/Time',
                'geometry_msgs/msg/PoseWithCovariance', 'geometry_msgs/msg/Pose',
                'geometry_msgs/msg/Point', 'geometry_msgs/msg/Quaternion',
                'geometry_msgs/msg/TwistWithCovariance', 'geometry_msgs/msg/Twist',
                'geometry_msgs/msg/Vector3'}
    headers = re.findall(r'^={80}\nMSG: (\S+)$', text, flags=re.MULTILINE)
    assert sorted(headers) == sorted(expected)
    assert all(len(line) == 80 for line in text.splitlines() if line.startswith('='))
    # an independent parser turns it into a decoder for every type
    from mcap.records import Schema
    decoder = DecoderFactory().decoder_for('cdr', Schema(id=1, name='nav_msgs/msg/Odometry',
                                                         encoding='ros2msg', data=text.encode()))
    types = TYPESTORE.types
    odom = types['nav_msgs/msg/Odometry'](
        header=types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](sec=4, nanosec=5),
                                            frame_id='odom'),
        child_frame_id='base_link',
        pose=types['geometry_msgs/msg/PoseWithCovariance'](
            pose=types['geometry_msgs/msg/Pose'](
                position=types['geometry_msgs/msg/Point'](x=1.0, y=2.0, z=0.5),
                orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.arange(36, dtype=np.float64)),
        twist=types['geometry_msgs/msg/TwistWithCovariance'](
            twist=types['geometry_msgs/msg/Twist'](
                linear=types['geometry_msgs/msg/Vector3'](x=0.1, y=0.0, z=0.0),
                angular=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.3)),
            covariance=np.zeros(36)))
    decoded = decoder(bytes(TYPESTORE.serialize_cdr(odom, 'nav_msgs/msg/Odometry')))
    assert decoded.header.stamp.nanosec == 5 and decoded.child_frame_id == 'base_link'
    assert decoded.pose.pose.position.z == 0.5 and decoded.twist.twist.angular.z == 0.3
    assert list(decoded.pose.covariance) == list(range(36))


def test_type_hashes_are_per_type():
    joint = type_description_hash('sensor_msgs/JointState')
    assert joint == type_description_hash('sensor_msgs/msg/JointState')
    assert joint != type_description_hash('sensor_msgs/msg/Imu')


def test_metadata_is_written_at_open_and_on_flush(tmp_path):
    writer = BagWriter(tmp_path / 'live', chunk_size=1 << 20)
    metadata = tmp_path / 'live' / 'metadata.yaml'
    assert yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']['message_count'] == 0
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE_10])
    for i in range(5):
        writer.write('/joint_states', joint_state_cdr(i), i)
    listed = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
    assert [t['topic_metadata']['name'] for t in listed['topics_with_message_count']] == ['/joint_states']
    writer.flush()
    flushed = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
    assert flushed['topics_with_message_count'][0]['message_count'] == 5
    writer.close()
    writer.close()  # idempotent


def test_qos_yaml_round_trips():
    text = qos_profiles_yaml([RELIABLE_10, LATCHED_1])
    assert yaml.safe_load(text) == [RELIABLE_10, LATCHED_1]
    assert qos_profiles_yaml([]) == ''


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions_read_back(tmp_path, compression):
    path = tmp_path / compression
    with BagWriter(path, compression=compression, chunk_size=1024) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE_10])
        for i in range(20):
            writer.write('/joint_states', joint_state_cdr(i), i)
    with open(path / f'{compression}_0.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert {index.compression for index in summary.chunk_indexes} == {'' if compression == 'none' else 'lz4'}
    with Reader(path) as reader:
        values = [TYPESTORE.deserialize_cdr(raw, c.msgtype).position[0] for c, _, raw in reader.messages()]
    assert values == [float(i) for i in range(20)]


def test_bad_input_raises_bag_error(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'something').write_text('x')
    with pytest.raises(BagError, match='not an empty directory'):
        BagWriter(tmp_path / 'full')
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'a', compression='gzip')
    with pytest.raises(BagError, match='chunk_size'):
        BagWriter(tmp_path / 'b', chunk_size=10)
    with BagWriter(tmp_path / 'c') as writer:
        with pytest.raises(BagError, match='not installed'):
            writer.add_topic('/x', 'no_such_pkg/msg/Thing')
        with pytest.raises(BagError, match='pkg/msg/Type'):
            writer.add_topic('/x', 'JointState')
        with pytest.raises(BagError, match='not added'):
            writer.write('/never_added', b'\x00\x01\x00\x00', 0)
        writer.add_topic('/y', 'std_msgs/msg/Float64MultiArray')
        with pytest.raises(BagError, match='already added'):
            writer.add_topic('/y', 'sensor_msgs/msg/Imu')
    with pytest.raises(BagError, match='closed'):
        writer.write('/y', b'', 0)
