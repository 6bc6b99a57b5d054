"""Bag tools on bags recorded from real rclpy publishers (real DDS): info, time series, bounds,
plots, a bag cut off at known chunk boundaries, and bad input.

Expected values are the ones published here (or closed forms of them: Euler angles of a quaternion
built from known angles, message rates of evenly spaced log times), never the tools' own output.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

import rclpy
from harpy_bringup.bag_tools import (BagError, bag_info, control_effort_bounds, decode_messages, format_bag_info,
                                     joint_effort_series, odometry_series, plot_bag,
                                     quaternion_to_rpy, read_bag, recover_bag, vector_series)
from harpy_bringup.bag_writer import BagWriter, qos_profile_dict
from harpy_bringup.recorder_node import RecorderNode
from harpy_msgs_py.diagnostic_keys import U_MAX_X, U_MAX_Y
from harpy_msgs_py import contract
from harpy_msgs_py.names import JOINT_NAMES

from ros_helpers import spin_until

N = 40
STEP_NS = 2_000_000                       # 500 Hz stamps, as a sim tick
ROLL, PITCH, YAW = 0.1, -0.05, 0.2        # rad
SHUFFLED = ['right_knee', 'left_hip_frontal', 'right_hip_sagittal', 'left_knee',
            'right_hip_frontal', 'left_hip_sagittal']
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def euler_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll), as the half-angle product of the three."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def stamp(msg, index: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(index * STEP_NS, 1_000_000_000)


def odometry(index: int, frame: str, offset: float) -> Odometry:
    msg = Odometry()
    stamp(msg, index)
    msg.header.frame_id = frame
    msg.child_frame_id = 'base_link'
    position = msg.pose.pose.position
    position.x, position.y, position.z = 0.01 * index + offset, 0.002 * index, 0.5
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = euler_quaternion(ROLL, PITCH, YAW)
    msg.twist.twist.linear.x = 0.2
    return msg


def joint_effort(index: int, joint: str) -> float:
    """Effort of ``joint`` at ``index``: distinct per joint (k) and growing with the index."""
    return JOINT_NAMES.index(joint) + 0.1 * index




PUBLISHED = {
    '/state_estimate/odom': N, '/sim/ground_truth/odom': N, '/state_estimate/com': N,
    '/planner/control_effort': N, '/joint_commands': N, '/planner/capture_point': N,
    '/planner/footstep': 4, '/diagnostics': 2,
}


@pytest.fixture(scope='module')
def recorded(tmp_path_factory, domain_id) -> Path:
    """A bag the recorder node wrote from real publishers of the contract's topics."""
    bag = tmp_path_factory.mktemp('tools') / 'run'
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = RecorderNode(context=context, parameter_overrides=[Parameter('output', value=str(bag))])
        source = Node('tools_source', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(source)
        topics = [contract.TOPICS_BY_NAME[name] for name in PUBLISHED]
        pubs = {t.name: t.publisher(source) for t in topics}
        assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()))
        for i in range(N):
            pubs['/state_estimate/odom'].publish(odometry(i, 'odom', 0.0))
            pubs['/sim/ground_truth/odom'].publish(odometry(i, 'world', 0.005))
            pubs['/state_estimate/com'].publish(odometry(i, 'odom', 0.01))
            effort = Vector3Stamped()
            stamp(effort, i)
            effort.vector.x, effort.vector.y = 2.0 * math.sin(0.3 * i), 1.5 * math.cos(0.3 * i)
            pubs['/planner/control_effort'].publish(effort)
            command = JointState()
            stamp(command, i)
            command.name = SHUFFLED
            command.effort = [joint_effort(i, joint) for joint in SHUFFLED]
            pubs['/joint_commands'].publish(command)
            point = PointStamped()
            stamp(point, i)
            point.point.x, point.point.y = 0.01 * i + 0.05, 0.002 * i - 0.03
            pubs['/planner/capture_point'].publish(point)
            if i % 10 == 0:
                step = PoseStamped()
                stamp(step, i)
                step.pose.position.x = 0.01 * i + 0.1
                pubs['/planner/footstep'].publish(step)
            if i % 20 == 0:
                diagnostics = DiagnosticArray()
                stamp(diagnostics, i)
                diagnostics.status = [DiagnosticStatus(name='harpy_cp_planner: qp', values=[
                    KeyValue(key=U_MAX_X, value='3.0'), KeyValue(key=U_MAX_Y, value='2.5')])]
                pubs['/diagnostics'].publish(diagnostics)
            executor.spin_once(timeout_sec=0)
        assert spin_until(executor, lambda: all(node.counts()[name] == count
                                               for name, count in PUBLISHED.items()))
        node.finalize()
        executor.shutdown()
        node.destroy_node()
        source.destroy_node()
    finally:
        context.try_shutdown()
    return bag


def test_info_lists_topics_types_and_the_published_counts(recorded):
    info = bag_info(recorded)
    assert info.complete and info.problem is None
    for name, count in PUBLISHED.items():
        topic = info.topic(name)
        assert topic.count == count == topic.declared_count
        module = contract.TOPICS_BY_NAME[name].msg_type.__module__.split('.')[0]
        assert topic.type == f'{module}/msg/{contract.TOPICS_BY_NAME[name].msg_type.__name__}'
    assert info.topic('/imu/data').count == 0  # declared (contract) but never published
    assert info.message_count == sum(PUBLISHED.values())
    text = format_bag_info(info)
    assert 'complete' in text and 'INCOMPLETE' not in text
    row = next(line for line in text.splitlines() if line.startswith('/joint_commands '))
    assert row.split()[1:3] == ['sensor_msgs/msg/JointState', str(N)]


def test_series_decode_to_the_values_sent(recorded):
    bag = read_bag(recorded)
    odom = odometry_series(bag, '/state_estimate/odom')
    index = np.arange(N)
    np.testing.assert_array_equal(odom.stamp_ns, index * STEP_NS)
    np.testing.assert_allclose(odom.position, np.column_stack([0.01 * index, 0.002 * index,
                                                               np.full(N, 0.5)]))
    np.testing.assert_allclose(odom.velocity[:, 0], 0.2)
    np.testing.assert_allclose(odom.rpy, np.tile([ROLL, PITCH, YAW], (N, 1)), atol=1e-12)
    torques = joint_effort_series(bag, '/joint_commands')
    expected = np.array([[joint_effort(i, joint) for joint in JOINT_NAMES] for i in range(N)])
    np.testing.assert_allclose(torques.effort, expected)
    xi = vector_series(bag, '/planner/capture_point')
    np.testing.assert_allclose(xi.values[:, :2], np.column_stack([0.01 * index + 0.05,
                                                                  0.002 * index - 0.03]))
    steps = vector_series(bag, '/planner/footstep')
    np.testing.assert_allclose(steps.values[:, 0], [0.1, 0.2, 0.3, 0.4])
    only = read_bag(recorded, topics=['/planner/footstep'])
    assert set(only.messages) == {'/planner/footstep'}


def test_rpy_of_axis_rotations_is_the_angle():
    half = 0.3
    for axis in range(3):
        q = np.zeros(4)
        q[axis], q[3] = math.sin(half), math.cos(half)
        expected = np.zeros(3)
        expected[axis] = 2 * half
        np.testing.assert_allclose(quaternion_to_rpy(q)[0], expected, atol=1e-12)


def test_control_effort_bounds_only_from_the_planners_diagnostics(recorded):
    bounds, source = control_effort_bounds(read_bag(recorded))
    assert bounds == (3.0, 2.5) and source.startswith('/diagnostics')
    without = read_bag(recorded, topics=['/planner/control_effort'])
    bounds, reason = control_effort_bounds(without)
    assert bounds is None and 'not drawn' in reason


def test_plot_writes_the_four_figures(recorded, tmp_path):
    skipped: list[str] = []
    paths = plot_bag(recorded, tmp_path / 'plots', skipped=skipped)
    assert [p.name for p in paths] == ['states.png', 'control_effort.png', 'joint_torques.png',
                                       'capture_point.png']
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000
    assert skipped == []


def test_plot_skips_figures_whose_topics_are_missing(recorded, tmp_path):
    # a bag holding only the joint commands, copied message by message from the recorded one
    source = read_bag(recorded, topics=['/joint_commands'])
    partial = tmp_path / 'partial'
    with BagWriter(partial) as writer:
        writer.add_topic('/joint_commands', 'sensor_msgs/msg/JointState',
                         [qos_profile_dict('keep_last', 10, 'reliable', 'volatile')])
        for message in source.messages['/joint_commands']:
            writer.write('/joint_commands', message.data, message.log_time_ns)
    skipped: list[str] = []
    paths = plot_bag(partial, tmp_path / 'out', skipped=skipped)
    assert [p.name for p in paths] == ['joint_torques.png']
    assert len(skipped) == 3
    assert any('/state_estimate/odom' in note for note in skipped)
    assert any('/planner/control_effort' in note for note in skipped)
    assert any('/planner/capture_point' in note for note in skipped)


def chunked_copy(recorded: Path, target: Path, per_chunk: int) -> list[int]:
    """Copy /joint_commands into a bag with exactly ``per_chunk`` messages per chunk and log times
    10 ms apart; return each chunk's end offset in the MCAP file."""
    source = read_bag(recorded, topics=['/joint_commands'])
    with BagWriter(target, chunk_size=1 << 20) as writer:
        writer.add_topic('/joint_commands', 'sensor_msgs/msg/JointState')
        for i, message in enumerate(source.messages['/joint_commands']):
            writer.write('/joint_commands', message.data, 5_000_000_000 + i * 10_000_000)
            if (i + 1) % per_chunk == 0:
                writer.flush()
    with open(target / f'{target.name}_0.mcap', 'rb') as stream:
        indexes = make_reader(stream).get_summary().chunk_indexes
    return [index.chunk_start_offset + index.chunk_length for index in indexes]


def test_rates_and_duration_from_log_times(recorded, tmp_path):
    chunked_copy(recorded, tmp_path / 'even', per_chunk=8)
    info = bag_info(tmp_path / 'even')
    # N messages 10 ms apart: (N - 1) intervals over (N - 1) * 10 ms -> 100 Hz, span (N-1)*10 ms
    assert info.topic('/joint_commands').rate_hz == pytest.approx(100.0)
    assert info.duration_s == pytest.approx((N - 1) * 0.01)


@pytest.mark.parametrize('cut', ['mid_chunk', 'chunk_end', 'into_header'])
def test_a_cut_off_bag_reads_up_to_its_last_complete_chunk(recorded, tmp_path, cut):
    bag = tmp_path / 'cut'
    ends = chunked_copy(recorded, bag, per_chunk=8)          # N = 40 -> 5 chunks of 8
    assert len(ends) == 5
    keep_chunks = 3
    mcap_file = bag / 'cut_0.mcap'
    data = mcap_file.read_bytes()
    length = {'mid_chunk': (ends[keep_chunks - 1] + ends[keep_chunks]) // 2,
              'chunk_end': ends[keep_chunks - 1] + 1,       # one byte into the next record
              'into_header': ends[keep_chunks - 1] + 5}[cut]
    mcap_file.write_bytes(data[:length])
    info = bag_info(bag)
    assert not info.complete and 'last complete chunk' in info.problem
    # metadata.yaml (from the close) still says 40; the data holds the first 3 chunks
    topic = info.topic('/joint_commands')
    assert topic.count == keep_chunks * 8 and topic.declared_count == N
    torques = joint_effort_series(read_bag(bag), '/joint_commands')
    np.testing.assert_allclose(torques.effort[:, 0], [0.1 * i for i in range(keep_chunks * 8)])
    assert 'INCOMPLETE' in format_bag_info(info)


def test_recover_turns_a_cut_off_bag_into_one_rosbags_opens(recorded, tmp_path):
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.typesys import Stores, get_typestore
    bag = tmp_path / 'cut'
    ends = chunked_copy(recorded, bag, per_chunk=8)
    mcap_file = bag / 'cut_0.mcap'
    mcap_file.write_bytes(mcap_file.read_bytes()[:(ends[1] + ends[2]) // 2])   # 2 chunks survive
    with pytest.raises(ReaderError):
        with Reader(bag) as reader:          # no footer: rosbag2 readers refuse it
            list(reader.messages())
    info = recover_bag(bag, tmp_path / 'recovered')
    assert info.complete and info.topic('/joint_commands').count == 16
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'recovered') as reader:
        (connection,) = reader.connections
        assert connection.msgcount == 16
        times, first_efforts = zip(*[(t, typestore.deserialize_cdr(raw, connection.msgtype).effort)
                                     for _, t, raw in reader.messages()])
    assert list(times) == [5_000_000_000 + i * 10_000_000 for i in range(16)]
    # effort of SHUFFLED[0] (right_knee, index 5) at message i is 5 + 0.1 i
    np.testing.assert_allclose([e[0] for e in first_efforts], [5 + 0.1 * i for i in range(16)])


def test_bad_input_is_a_bag_error(recorded, tmp_path):
    with pytest.raises(BagError, match='no such directory'):
        bag_info(tmp_path / 'nothing_here')
    (tmp_path / 'file.txt').write_text('hello')
    with pytest.raises(BagError, match='not a bag directory'):
        bag_info(tmp_path / 'file.txt')
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag_info(tmp_path / 'empty_dir')
    with pytest.raises(BagError, match='no metadata.yaml'):
        plot_bag(tmp_path / 'empty_dir', tmp_path / 'plots')
    (tmp_path / 'no_metadata').mkdir()
    shutil.copy(recorded / 'run_0.mcap', tmp_path / 'no_metadata' / 'run_0.mcap')
    with pytest.raises(BagError, match='holds run_0.mcap.*ros2 bag reindex'):
        bag_info(tmp_path / 'no_metadata')

    def broken(name: str, metadata: str | None = None, mcap: bytes | None = None) -> Path:
        bag = tmp_path / name
        shutil.copytree(recorded, bag)
        if metadata is not None:
            (bag / 'metadata.yaml').write_text(metadata)
        if mcap is not None:
            (bag / 'run_0.mcap').write_bytes(mcap)
        return bag

    with pytest.raises(BagError, match='unreadable'):
        bag_info(broken('bad_yaml', metadata='rosbag2_bagfile_information: [unclosed'))
    with pytest.raises(BagError, match='rosbag2_bagfile_information'):
        bag_info(broken('not_mapping', metadata='- 1\n- 2\n'))
    with pytest.raises(BagError, match="storage 'hdf5' is not supported"):
        bag_info(broken('hdf5', metadata='rosbag2_bagfile_information:\n  storage_identifier: hdf5\n'
                        '  relative_file_paths: [run_0.h5]\n'))
    with pytest.raises(BagError, match='run_0.db3: bag file is missing'):
        bag_info(broken('sqlite', metadata='rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n'
                        '  relative_file_paths: [run_0.db3]\n'))
    with pytest.raises(BagError, match='empty file'):
        bag_info(broken('empty_mcap', mcap=b''))
    with pytest.raises(BagError, match='not an MCAP file'):
        bag_info(broken('garbage_mcap', mcap=bytes(range(256)) * 4))
    with pytest.raises(BagError, match='not an MCAP file'):
        bag_info(broken('short_mcap', mcap=b'\x89MCAP'))
    missing = broken('missing_mcap')
    (missing / 'run_0.mcap').unlink()
    with pytest.raises(BagError, match='missing'):
        bag_info(missing)


# ------------------------------------------------------------------ bags from other recorders

BEAT_DEFINITION = 'uint32 count\nfloat64 level\n'
"""A message type no ROS distribution has: its definition travels only inside the bag."""


def rosbags_bag(path: Path, storage: str) -> Path:
    """A bag written by rosbags' Writer (rosbag2 version 9) in ``storage``, with bytes from rosbags'
    own CDR serializer: odometry and joint commands harpy plots, a std_msgs/String topic, a topic
    under a plotted name with another type, a custom type defined only in the bag, and one whose
    type is defined nowhere."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(BEAT_DEFINITION, 'harpy_test/msg/Beat'))
    T = store.types
    Header, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        odom = writer.add_connection('/state_estimate/odom', 'nav_msgs/msg/Odometry', typestore=store)
        joints = writer.add_connection('/joint_commands', 'sensor_msgs/msg/JointState', typestore=store)
        chatter = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        wrong = writer.add_connection('/planner/control_effort', 'std_msgs/msg/String', typestore=store)
        beat = writer.add_connection('/beat', 'harpy_test/msg/Beat', typestore=store)
        unknown = writer.add_connection('/mystery', 'mystery_msgs/msg/Thing', msgdef='',
                                        rihs01='RIHS01_' + '0' * 64)

        def odometry_at(index: int, stamp_: object) -> object:
            pose = T['geometry_msgs/msg/Pose'](T['geometry_msgs/msg/Point'](0.01 * index, 0.0, 0.5),
                                               T['geometry_msgs/msg/Quaternion'](*euler_quaternion(ROLL, PITCH, YAW)))
            twist = T['geometry_msgs/msg/Twist'](T['geometry_msgs/msg/Vector3'](0.2, 0.0, 0.0),
                                                 T['geometry_msgs/msg/Vector3'](0.0, 0.0, 0.0))
            return T['nav_msgs/msg/Odometry'](Header(stamp_, 'odom'), 'base_link',
                                              T['geometry_msgs/msg/PoseWithCovariance'](pose, np.zeros(36)),
                                              T['geometry_msgs/msg/TwistWithCovariance'](twist, np.zeros(36)))

        for i in range(N):
            t = i * STEP_NS
            stamp_ = Time(*divmod(t, 1_000_000_000))
            writer.write(odom, t, store.serialize_cdr(odometry_at(i, stamp_), 'nav_msgs/msg/Odometry'))
            command = T['sensor_msgs/msg/JointState'](
                Header(stamp_, ''), SHUFFLED, np.zeros(0), np.zeros(0),
                np.array([joint_effort(i, joint) for joint in SHUFFLED]))
            writer.write(joints, t, store.serialize_cdr(command, 'sensor_msgs/msg/JointState'))
            text = T['std_msgs/msg/String'](f'hello {i}')
            writer.write(chatter, t, store.serialize_cdr(text, 'std_msgs/msg/String'))
            if i % 4 == 0:
                writer.write(wrong, t, store.serialize_cdr(text, 'std_msgs/msg/String'))
                writer.write(beat, t, store.serialize_cdr(T['harpy_test/msg/Beat'](i, 0.5 * i), 'harpy_test/msg/Beat'))
                writer.write(unknown, t, b'\x00\x01\x00\x00\x07\x00\x00\x00')
    return path


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_from_rosbags_writer_is_read_listed_and_plotted(tmp_path, storage):
    bag_dir = rosbags_bag(tmp_path / storage, storage)
    info = bag_info(bag_dir)
    assert info.complete and info.storage == storage and info.version == 9
    counts = {'/state_estimate/odom': N, '/joint_commands': N, '/chatter': N, '/planner/control_effort': N // 4,
              '/beat': N // 4, '/mystery': N // 4}
    assert {t.name: t.count for t in info.topics} == counts
    assert info.topic('/mystery').type == 'mystery_msgs/msg/Thing'
    assert info.topic('/joint_commands').rate_hz == pytest.approx(1e9 / STEP_NS)
    text = format_bag_info(info)
    assert 'plotted by harpy bag plot: /joint_commands, /state_estimate/odom;' in text
    assert '/mystery' in text and '/beat' in text

    bag = read_bag(bag_dir)
    odom = odometry_series(bag, '/state_estimate/odom')
    np.testing.assert_array_equal(odom.stamp_ns, np.arange(N) * STEP_NS)
    np.testing.assert_allclose(odom.position[:, 0], 0.01 * np.arange(N))
    np.testing.assert_allclose(odom.rpy, np.tile([ROLL, PITCH, YAW], (N, 1)), atol=1e-12)
    expected = np.array([[joint_effort(i, joint) for joint in JOINT_NAMES] for i in range(N)])
    np.testing.assert_allclose(joint_effort_series(bag, '/joint_commands').effort, expected)
    # a type only the bag defines decodes with that definition; one defined nowhere is listed only
    beats = [message for _, message in decode_messages(bag, '/beat')]
    assert [(b.count, b.level) for b in beats] == [(i, 0.5 * i) for i in range(0, N, 4)]
    assert not bag.can_decode('/mystery')
    with pytest.raises(BagError, match='mystery_msgs/msg/Thing cannot be decoded'):
        decode_messages(bag, '/mystery')

    skipped: list[str] = []
    paths = plot_bag(bag_dir, tmp_path / f'{storage}_plots', skipped=skipped)
    assert [p.name for p in paths] == ['states.png', 'joint_torques.png']
    assert any('/planner/control_effort has type std_msgs/msg/String' in note for note in skipped)
    assert any('/planner/capture_point' in note for note in skipped)


def rosbags_copy(source: Path, target: Path, storage: str) -> None:
    """Copy a bag message by message with rosbags' Reader and Writer (not the project's code)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    with Reader(source) as reader, Writer(target, version=9, storage_plugin=plugin) as writer:
        copies = {connection.id: writer.add_connection(
            connection.topic, connection.msgtype, msgdef=connection.msgdef.data, rihs01=connection.digest,
            offered_qos_profiles=connection.ext.offered_qos_profiles) for connection in reader.connections}
        for connection, timestamp, data in reader.messages():
            writer.write(copies[connection.id], timestamp, data)


def test_the_recorders_bag_as_sqlite3_reads_the_same_as_the_mcap_original(recorded, tmp_path):
    sqlite = tmp_path / 'as_sqlite3'
    rosbags_copy(recorded, sqlite, 'sqlite3')
    original, copy = bag_info(recorded), bag_info(sqlite)
    assert copy.storage == 'sqlite3' and copy.complete
    published = {name: (t.type, t.count, t.first_ns, t.last_ns) for t in original.topics
                 if (name := t.name) in PUBLISHED}
    assert {t.name: (t.type, t.count, t.first_ns, t.last_ns) for t in copy.topics if t.count} == published
    np.testing.assert_array_equal(odometry_series(read_bag(sqlite), '/state_estimate/odom').position,
                                  odometry_series(read_bag(recorded), '/state_estimate/odom').position)
    assert control_effort_bounds(read_bag(sqlite))[0] == (3.0, 2.5)


def test_plotted_types_are_the_contracts():
    from harpy_bringup.bag_tools import PLOTTED_TYPES
    for name, type_name in PLOTTED_TYPES.items():
        msg_type = contract.TOPICS_BY_NAME[name].msg_type
        assert type_name == f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def test_harpy_bag_info_and_plot_take_an_sqlite3_bag(tmp_path, capsys):
    from harpy_bringup import cli
    bag_dir = rosbags_bag(tmp_path / 'humble_style', 'sqlite3')
    assert cli.main(['bag', 'info', str(bag_dir)]) == 0
    out = capsys.readouterr().out
    assert 'storage:     sqlite3 (rosbag2 version 9)' in out
    assert next(line for line in out.splitlines() if line.startswith('/mystery ')).split()[1:3] == [
        'mystery_msgs/msg/Thing', str(N // 4)]
    assert cli.main(['bag', 'plot', str(bag_dir), '-o', str(tmp_path / 'plots')]) == 0
    assert sorted(p.name for p in (tmp_path / 'plots').iterdir()) == ['joint_torques.png', 'states.png']
    assert 'control effort: skipped, /planner/control_effort has type std_msgs/msg/String' in capsys.readouterr().err
