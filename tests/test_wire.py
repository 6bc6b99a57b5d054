"""CDR codec of the hot-path messages, against independent implementations: rclpy's
serialize_message/deserialize_message with convert, rosbags' CDR writer (little and big endian) and a
small schema-driven writer here (XCDR1 and PLAIN_CDR2, non-zero padding). Decoding is the message
path bit for bit, validation rejects identically, garbage raises only MessageValidationError."""

from __future__ import annotations

import math
import struct
from dataclasses import fields

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from harpy_msgs_py import convert, wire
from harpy_msgs_py.convert import MessageValidationError
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES
from harpy_msgs_py.samples import BaseState, ImuSample, JointCommand, JointStateSample, ThrusterCommand
from harpy_msgs_py.spatial import rotation_matrix

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FRAMES = ['', 'a', 'od', 'odo', 'odom', 'world', 'base_l', 'base_li', 'base_lin', 'base_link', 'bäse']
MAX_STAMP = 2**31 * 10**9  # exclusive: sec is int32


# ---------------------------------------------------------------- samples and comparison


def _unit(rng) -> np.ndarray:
    quaternion = rng.normal(size=4)
    return quaternion / np.linalg.norm(quaternion)


def _joint_state(rng) -> JointStateSample:
    return JointStateSample(int(rng.integers(MAX_STAMP)), rng.normal(size=6), rng.normal(size=6) * 10,
                            rng.normal(size=6) * 3)


def _joint_command(rng) -> JointCommand:
    return JointCommand(int(rng.integers(MAX_STAMP)), rng.normal(size=6) * 5)


def _imu(rng) -> ImuSample:
    return ImuSample(int(rng.integers(MAX_STAMP)), _unit(rng), rng.normal(size=3), rng.normal(size=3) * 9.81)


def _base_state(rng) -> BaseState:
    return BaseState(int(rng.integers(MAX_STAMP)), rng.normal(size=3), _unit(rng), rng.normal(size=3),
                     rng.normal(size=3))


def _thruster(rng) -> ThrusterCommand:
    return ThrusterCommand(rng.normal(size=(2, 3)) * 20)


def _assert_identical(a, b) -> None:
    """Same dataclass, same ints and strings, arrays of the same dtype, shape and bits."""
    assert type(a) is type(b)
    for field in fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and (x.dtype, x.shape) == (y.dtype, y.shape), field.name
            assert x.tobytes() == y.tobytes(), f'{field.name}: {x} != {y}'
        else:
            assert type(x) is type(y) and x == y, field.name


# ---------------------------------------------------------------- independent writers


def _to_rosbags(msg, typename: str):
    """rclpy message -> the rosbags message of the same content."""
    values = {}
    for name, (kind, detail) in TYPESTORE.fielddefs[typename][1]:
        value = getattr(msg, name)
        if kind == Nodetype.NAME:
            value = _to_rosbags(value, detail)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (element_kind, element), _ = detail
            if element_kind == Nodetype.NAME:
                value = [_to_rosbags(item, element) for item in value]
            elif element[0] == 'string':
                value = list(value)
            else:
                value = np.array(value, dtype=np.float64)
        values[name] = value
    return TYPESTORE.types[typename](**values)


def _rosbags_cdr(msg, typename: str, little_endian: bool) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(_to_rosbags(msg, typename), typename, little_endian=little_endian))


_PRIMITIVES = {'float64': 'd', 'int32': 'i', 'uint32': 'I'}


def _schema_cdr(msg, typename: str, order: str, align8: int, header: bytes) -> bytes:
    """rclpy message -> CDR from the rosbags schema; ``align8``: 8 (XCDR1) or 4 (PLAIN_CDR2)."""
    body = bytearray()

    def put(value, kind, detail):
        if kind == Nodetype.NAME:
            for name, (sub_kind, sub_detail) in TYPESTORE.fielddefs[detail][1]:
                put(getattr(value, name), sub_kind, sub_detail)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            if kind == Nodetype.SEQUENCE:
                put(len(value), Nodetype.BASE, ('uint32', 0))
            for item in value:
                put(item, *detail[0])
        elif detail[0] == 'string':
            data = value.encode() + b'\0'
            put(len(data), Nodetype.BASE, ('uint32', 0))
            body.extend(data)
        else:
            code = _PRIMITIVES[detail[0]]
            body.extend(b'\xee' * (-len(body) % min(struct.calcsize(code), align8)))  # padding is not zero
            body.extend(struct.pack(order + code, value))

    put(msg, Nodetype.NAME, typename)
    return header + bytes(body)


def _encodings(msg, typename: str) -> dict[str, bytes]:
    """The message as rclpy, rosbags (LE, BE) and the schema writer (XCDR1 BE, PLAIN_CDR2 LE, BE) write it."""
    return {'rclpy': serialize_message(msg),
            'rosbags_le': _rosbags_cdr(msg, typename, True),
            'rosbags_be': _rosbags_cdr(msg, typename, False),
            'xcdr1_be': _schema_cdr(msg, typename, '>', 8, b'\x00\x00\x00\x00'),
            'cdr2_le': _schema_cdr(msg, typename, '<', 4, b'\x00\x07\x00\x00'),
            'cdr2_be': _schema_cdr(msg, typename, '>', 4, b'\x00\x06\x00\x00')}


def test_the_schema_writer_agrees_with_rosbags():
    msg = convert.odometry_to_msg(_base_state(np.random.default_rng(0)), 'odom', 'base_link')
    typename = 'nav_msgs/msg/Odometry'
    assert (_schema_cdr(msg, typename, '>', 8, b'\x00\x00\x00\x00').replace(b'\xee', b'\x00')
            == _rosbags_cdr(msg, typename, False))


# ---------------------------------------------------------------- round trips, every encoding

TYPES = {  # name: (encode, decode, make sample, to_msg, from_msg, message class, type name)
    'joint_state': (wire.encode_joint_state, wire.decode_joint_state, _joint_state,
                    convert.joint_state_to_msg, convert.joint_state_from_msg, JointState,
                    'sensor_msgs/msg/JointState'),
    'joint_command': (wire.encode_joint_command, wire.decode_joint_command, _joint_command,
                      convert.joint_command_to_msg, convert.joint_command_from_msg, JointState,
                      'sensor_msgs/msg/JointState'),
    'imu': (wire.encode_imu, wire.decode_imu, _imu, convert.imu_to_msg, convert.imu_from_msg, Imu,
            'sensor_msgs/msg/Imu'),
    'odometry': (lambda state: wire.encode_odometry(state, 'odom', 'base_link'),
                 lambda data: wire.decode_odometry(data)[0], _base_state,
                 lambda state: convert.odometry_to_msg(state, 'odom', 'base_link'),
                 convert.odometry_from_msg, Odometry, 'nav_msgs/msg/Odometry'),
    'thruster_command': (wire.encode_thruster_command, wire.decode_thruster_command, _thruster,
                         convert.thruster_command_to_msg, convert.thruster_command_from_msg,
                         Float64MultiArray, 'std_msgs/msg/Float64MultiArray'),
}


@pytest.mark.parametrize('kind', TYPES)
def test_encoded_bytes_are_what_rclpy_reads_and_rosbags_writes(kind):
    encode, _, make, to_msg, from_msg, msg_type, typename = TYPES[kind]
    rng = np.random.default_rng(1)
    for _ in range(50):
        sample = make(rng)
        data = encode(sample)
        msg = deserialize_message(data, msg_type)
        assert msg == to_msg(sample)
        assert data == _rosbags_cdr(msg, typename, True)  # zero padding, no trailing bytes
        back = from_msg(msg)
        _assert_identical(back, from_msg(to_msg(sample)))
        if kind in ('imu', 'odometry'):  # renormalised (and rotated twice): the sample up to rounding
            for field in fields(sample):
                np.testing.assert_allclose(getattr(back, field.name), getattr(sample, field.name),
                                           rtol=0, atol=1e-14)
        else:
            _assert_identical(back, sample)


@pytest.mark.parametrize('kind', TYPES)
def test_decoding_is_the_message_path_bit_for_bit_in_every_encoding(kind):
    _, decode, make, to_msg, from_msg, _, typename = TYPES[kind]
    rng = np.random.default_rng(2)
    for _ in range(50):
        msg = to_msg(make(rng))
        expected = from_msg(msg)
        for data in _encodings(msg, typename).values():
            for view in (data, bytearray(data), memoryview(data)):
                _assert_identical(decode(view), expected)


def test_clock():
    for stamp_ns in (0, 1, 999_999_999, 1_000_000_000, 2_000_000, 123_456_789_012_345, MAX_STAMP - 1):
        data = wire.encode_clock(stamp_ns)
        assert convert.stamp_to_ns(deserialize_message(data, Clock).clock) == stamp_ns
        msg = Clock(clock=convert.ns_to_stamp(stamp_ns))
        assert data == _rosbags_cdr(msg, 'rosgraph_msgs/msg/Clock', True)
        for encoded in _encodings(msg, 'rosgraph_msgs/msg/Clock').values():
            assert wire.decode_clock(encoded) == stamp_ns


def test_negative_seconds_decode_as_in_the_message_path():
    msg = JointState(name=list(JOINT_NAMES), position=[0.0] * 6, velocity=[0.0] * 6, effort=[0.0] * 6)
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3, 5
    assert wire.decode_joint_state(serialize_message(msg)).stamp_ns == -2_999_999_995


@pytest.mark.parametrize('frame_id', FRAMES)
@pytest.mark.parametrize('child_frame_id', ['', 'com', 'base_link', 'left_foot'])
def test_odometry_frames_and_covariances_at_every_alignment(frame_id, child_frame_id):
    rng = np.random.default_rng(len(frame_id) * 10 + len(child_frame_id))
    state = _base_state(rng)
    pose_covariance, twist_covariance = rng.normal(size=36), rng.normal(size=(6, 6))
    data = wire.encode_odometry(state, frame_id, child_frame_id, pose_covariance, twist_covariance)
    expected = convert.odometry_to_msg(state, frame_id, child_frame_id)
    expected.pose.covariance, expected.twist.covariance = pose_covariance, twist_covariance.reshape(-1)
    assert deserialize_message(data, Odometry) == expected
    assert data == _rosbags_cdr(expected, 'nav_msgs/msg/Odometry', True)
    twist_only = wire.encode_odometry(state, frame_id, child_frame_id, twist_covariance=twist_covariance)
    twist_only_msg = deserialize_message(twist_only, Odometry)
    assert not any(twist_only_msg.pose.covariance)
    assert list(twist_only_msg.twist.covariance) == twist_covariance.reshape(-1).tolist()
    for encoding, encoded in _encodings(expected, 'nav_msgs/msg/Odometry').items():
        back, frame, child = wire.decode_odometry(encoded)
        _assert_identical(back, convert.odometry_from_msg(expected))
        assert (frame, child) == (frame_id, child_frame_id), encoding


@pytest.mark.parametrize('frame_id', FRAMES)
def test_joint_states_commands_and_imu_at_every_alignment(frame_id):
    rng = np.random.default_rng(len(frame_id))
    sample = _joint_state(rng)
    msg = deserialize_message(wire.encode_joint_state(sample, frame_id), JointState)
    assert msg.header.frame_id == frame_id and list(msg.name) == list(JOINT_NAMES)
    _assert_identical(convert.joint_state_from_msg(msg), sample)
    for message, decode, from_msg in (
            (convert.joint_state_to_msg(sample), wire.decode_joint_state, convert.joint_state_from_msg),
            (convert.joint_command_to_msg(_joint_command(rng)), wire.decode_joint_command,
             convert.joint_command_from_msg),
            (convert.imu_to_msg(_imu(rng)), wire.decode_imu, convert.imu_from_msg)):
        message.header.frame_id = frame_id
        typename = 'sensor_msgs/msg/Imu' if isinstance(message, Imu) else 'sensor_msgs/msg/JointState'
        for encoded in _encodings(message, typename).values():
            if isinstance(message, Imu) and frame_id != BASE_FRAME:   # the IMU measures in base_link
                for refuse in (lambda: decode(encoded), lambda: from_msg(message)):
                    with pytest.raises(MessageValidationError, match='wrong_frame'):
                        refuse()
            else:
                _assert_identical(decode(encoded), from_msg(message))


def test_joint_names_in_any_order_are_reordered():
    rng = np.random.default_rng(3)
    for _ in range(30):
        order = rng.permutation(6)
        position, velocity, effort = rng.normal(size=(3, 6))
        msg = JointState(name=[JOINT_NAMES[i] for i in order], position=position[order].tolist(),
                         velocity=velocity[order].tolist(), effort=effort[order].tolist())
        for data in _encodings(msg, 'sensor_msgs/msg/JointState').values():
            sample = wire.decode_joint_state(data)
            _assert_identical(sample, convert.joint_state_from_msg(msg))
            assert sample.position.tolist() == position.tolist()
            _assert_identical(wire.decode_joint_command(data), convert.joint_command_from_msg(msg))


def test_stamp_ns_of_any_stamped_message():
    rng = np.random.default_rng(4)
    state, sample = _base_state(rng), _joint_state(rng)
    msg = convert.joint_state_to_msg(sample)
    for stamp_ns, data in ((state.stamp_ns, wire.encode_odometry(state, 'odom', 'com')),
                           (sample.stamp_ns, wire.encode_joint_state(sample)),
                           (sample.stamp_ns, serialize_message(msg)),
                           (sample.stamp_ns, _rosbags_cdr(msg, 'sensor_msgs/msg/JointState', False)),
                           (sample.stamp_ns, _schema_cdr(msg, 'sensor_msgs/msg/JointState', '<', 4,
                                                         b'\x00\x07\x00\x00')),
                           (77, wire.encode_clock(77))):
        assert wire.stamp_ns_of(data) == stamp_ns
    for data in (b'', b'\x00\x01\x00\x00', wire.encode_clock(77)[:11]):
        with pytest.raises(MessageValidationError, match='malformed'):
            wire.stamp_ns_of(data)
    with pytest.raises(MessageValidationError, match='unsupported_encoding'):
        wire.stamp_ns_of(b'\x00\x03' + wire.encode_clock(77)[2:])


def test_the_shared_arithmetic_is_the_previous_numpy_arithmetic_bit_for_bit():
    # convert's helpers rotate with rotation_matrix on Python floats and ndarray.dot, normalise with
    # sqrt(dot) and divide in Python: the bits of rotation_matrix(array) @ v, array / np.linalg.norm.
    rng = np.random.default_rng(5)
    for _ in range(3000):
        state = _base_state(rng)
        state.orientation = state.orientation * (1 + rng.uniform(-9e-4, 9e-4))  # renormalised
        old = rotation_matrix(state.orientation).T @ state.linear_velocity
        assert convert.body_linear_velocity(state).tobytes() == old.tobytes()
        unit = state.orientation / np.linalg.norm(state.orientation)
        back = convert.odometry_from_fields(0, (0.0, 0.0, 0.0), state.orientation.tolist(),
                                            state.linear_velocity.tolist(), (0.0, 0.0, 0.0))
        assert back.orientation.tobytes() == unit.tobytes()
        assert back.linear_velocity.tobytes() == (rotation_matrix(unit) @ state.linear_velocity).tobytes()


# ---------------------------------------------------------------- validation: the same rejections


def _joint_states(command: bool):
    """Invalid joint states; as joint commands (only names and effort are checked) some are valid."""
    names, six = list(JOINT_NAMES), [0.0] * 6
    cases = []
    for field in ('position', 'velocity', 'effort'):
        for values, reason in (([0.0] * 5, 'wrong_length'), ([0.0] * 7, 'wrong_length'), ([], 'wrong_length'),
                               ([0.0] * 5 + [math.nan], 'not_finite'), ([math.inf] + [0.0] * 5, 'not_finite'),
                               ([0.0] * 2 + [-math.inf] + [0.0] * 3, 'not_finite')):
            arrays = {'position': six, 'velocity': six, 'effort': six, field: values}
            checked = field == 'effort' or not command
            cases.append((JointState(name=names, **arrays), reason if checked else None))
    for names, reason in ((list(JOINT_NAMES[:5]) + ['tail'], 'unknown_joint'),
                          (list(JOINT_NAMES[:5]), 'missing_joint'),
                          (list(JOINT_NAMES[:5]) + [JOINT_NAMES[0]], 'duplicate_joint'),
                          ([], 'missing_joint'), (list(JOINT_NAMES) + ['extra'], 'unknown_joint'),
                          (['LEFT_HIP_FRONTAL'] + list(JOINT_NAMES[1:]), 'unknown_joint'),
                          (list(JOINT_NAMES[:3]) + [''] + list(JOINT_NAMES[4:]), 'unknown_joint')):
        cases.append((JointState(name=names, position=six, velocity=six, effort=[0.0] * len(names)), reason))
    return cases


def _imus():
    cases = []
    for orientation, reason in (((0.0, 0.0, 0.0, 2.0), 'bad_quaternion'),
                                ((0.0, 0.0, 0.0, 0.0), 'bad_quaternion'),
                                ((0.0, 0.0, 0.0, 1.0011), 'bad_quaternion'),
                                ((1e300, 1e300, 0.0, 0.0), 'bad_quaternion'),  # the norm overflows
                                ((math.nan, 0.0, 0.0, 1.0), 'not_finite'),
                                ((0.0, 0.0, 0.0, math.inf), 'not_finite')):
        msg = Imu()
        msg.header.frame_id = BASE_FRAME
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = orientation
        cases.append((msg, reason))
    for field in ('angular_velocity', 'linear_acceleration'):
        for axis in 'xyz':
            msg = Imu()
            msg.header.frame_id = BASE_FRAME
            msg.orientation.w = 1.0
            setattr(getattr(msg, field), axis, -math.inf if axis == 'y' else math.nan)
            cases.append((msg, 'not_finite'))
        msg = Imu()
        msg.header.frame_id = BASE_FRAME
        msg.orientation.w = 1.0
        setattr(getattr(msg, field), 'z', 1e9)
        cases.append((msg, 'out_of_range'))
    msg = Imu()
    msg.header.frame_id = 'imu_link'
    msg.orientation.w = 1.0
    cases.append((msg, 'wrong_frame'))
    return cases


def _odometries():
    cases = []
    for orientation, reason in (((0.0, 0.0, 0.0, 2.0), 'bad_quaternion'),
                                ((0.0, 0.0, 0.0, 0.0), 'bad_quaternion'),
                                ((0.0, math.nan, 0.0, 1.0), 'not_finite')):
        msg = Odometry()
        quaternion = msg.pose.pose.orientation
        quaternion.x, quaternion.y, quaternion.z, quaternion.w = orientation
        msg.pose.pose.position.x = math.nan  # the orientation is checked first, in convert and wire
        cases.append((msg, reason))
    for vector in ('position', 'linear', 'angular'):
        for axis, value in (('x', math.nan), ('z', math.inf)):
            msg = Odometry()
            msg.pose.pose.orientation.w = 1.0
            msg.twist.twist.angular.y = math.nan if vector == 'linear' else 0.0  # linear is checked first
            target = msg.pose.pose.position if vector == 'position' else getattr(msg.twist.twist, vector)
            setattr(target, axis, value)
            cases.append((msg, 'not_finite'))
    return cases


def _thrusters():
    forces = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    good = [('thruster', 2, 6), ('axis', 3, 3)]

    def make(dims, data=forces, offset=0):
        msg = Float64MultiArray(data=data)
        msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                          for label, size, stride in dims]
        msg.layout.data_offset = offset
        return msg

    return [(make([]), 'wrong_layout'), (make(good[::-1]), 'wrong_layout'),
            (make(good, offset=1), 'wrong_layout'), (make([good[0], ('axis', 4, 3)]), 'wrong_layout'),
            (make(good[:1]), 'wrong_layout'), (make(good + [('extra', 1, 1)]), 'wrong_layout'),
            (make([('', 2, 6), good[1]]), 'wrong_layout'),
            (make(good, forces[:5]), 'wrong_length'), (make(good, forces + [0.0]), 'wrong_length'),
            (make(good, []), 'wrong_length'),
            (make(good, forces[:2] + [math.nan] + forces[3:]), 'not_finite'),
            (make(good, [math.inf] + forces[1:]), 'not_finite'),
            (make([('thruster', 2, 0), ('axis', 3, 0)]), None)]  # strides are not checked


REJECTIONS = ([('joint_state', msg, reason) for msg, reason in _joint_states(command=False)]
              + [('joint_command', msg, reason) for msg, reason in _joint_states(command=True)]
              + [('imu', msg, reason) for msg, reason in _imus()]
              + [('odometry', msg, reason) for msg, reason in _odometries()]
              + [('thruster_command', msg, reason) for msg, reason in _thrusters()])


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')  # np.linalg.norm warned too
@pytest.mark.parametrize('kind, msg, reason', REJECTIONS)
def test_every_rejection_of_convert_is_the_same_through_wire(kind, msg, reason):
    _, decode, _, _, from_msg, _, typename = TYPES[kind]
    try:
        expected = from_msg(msg)
    except MessageValidationError as error:
        expected = error
    if reason is None:
        assert not isinstance(expected, MessageValidationError)
    else:
        assert isinstance(expected, MessageValidationError) and expected.reason == reason
    for encoding, data in _encodings(msg, typename).items():
        if reason is None:
            _assert_identical(decode(data), expected)
        else:
            with pytest.raises(MessageValidationError) as error:
                decode(data)
            assert (error.value.reason, str(error.value)) == (expected.reason, str(expected)), encoding


# ---------------------------------------------------------------- garbage: MessageValidationError only


def _decoders():
    yield 'clock', wire.decode_clock, wire.encode_clock(123_456_789)
    rng = np.random.default_rng(6)
    for kind, (encode, decode, make, to_msg, *_) in TYPES.items():
        yield kind, decode, encode(make(rng))
        yield kind, decode, serialize_message(to_msg(make(rng)))  # padding and trailing bytes not zero


DECODERS = list(_decoders())
DECODER_IDS = [f'{kind}-{index % 2}' for index, (kind, _, _) in enumerate(DECODERS)]


def _length_without_trailing_bytes(kind: str, data: bytes) -> int:
    if kind == 'clock':
        return 12
    *_, msg_type, typename = TYPES[kind]
    return len(_rosbags_cdr(deserialize_message(data, msg_type), typename, True))


@pytest.mark.parametrize('kind, decode, data', DECODERS, ids=DECODER_IDS)
def test_truncated_at_every_byte_is_malformed(kind, decode, data):
    length = _length_without_trailing_bytes(kind, data)
    for end in range(len(data) + 1):
        if end < length:
            with pytest.raises(MessageValidationError) as error:
                decode(data[:end])
            assert error.value.reason == 'malformed', end
        else:  # rclpy's trailing bytes (8 after a JointState) are not needed
            decode(data[:end])


def _rejected_or_decoded(decode, data) -> None:
    try:
        decode(data)
    except MessageValidationError:
        pass


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')
@pytest.mark.parametrize('kind, decode, data', DECODERS, ids=DECODER_IDS)
def test_random_and_mutated_bytes_raise_only_message_validation_error(kind, decode, data):
    rng = np.random.default_rng(7)
    for _ in range(300):
        noise = rng.integers(0, 256, size=int(rng.integers(0, 2 * len(data))), dtype=np.uint8).tobytes()
        _rejected_or_decoded(decode, noise)
        _rejected_or_decoded(decode, data[:2] + noise)
        mutated = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            mutated[int(rng.integers(4, len(data)))] = int(rng.integers(0, 256))
        _rejected_or_decoded(decode, bytes(mutated))
        offset = 4 + 4 * int(rng.integers(0, (len(data) - 4) // 4))  # counts and lengths: huge or wrong
        for value in (0xFFFFFFFF, 0x7FFFFFFF, 0x10000, int(rng.integers(0, 64))):
            _rejected_or_decoded(decode, data[:offset] + struct.pack('<I', value) + data[offset + 4:])


def _joint_state_bytes(frame_id: bytes = b'base_link\0', names: list[bytes] | None = None,
                       name_count: int | None = None, counts=(6, 6, 6)) -> bytes:
    """A CDR_LE JointState written by hand, to garble one part of it."""
    body = bytearray(struct.pack('<iI', 1, 2))

    def uint32(value: int) -> None:
        body.extend(b'\0' * (-len(body) % 4) + struct.pack('<I', value))

    uint32(len(frame_id))
    body.extend(frame_id)
    names = [name.encode() + b'\0' for name in JOINT_NAMES] if names is None else names
    uint32(len(names) if name_count is None else name_count)
    for name in names:
        uint32(len(name))
        body.extend(name)
    for count in counts:
        uint32(count)
        body.extend(b'\0' * (-len(body) % 8) + struct.pack('<6d', *range(6)))
    return wire.CDR_LE + bytes(body)


def test_each_garbled_part_of_a_joint_state_is_malformed():
    assert wire.decode_joint_state(_joint_state_bytes()).position.tolist() == list(range(6))
    assert wire.decode_joint_state(_joint_state_bytes(b'')).stamp_ns == 1_000_000_002  # length 0: ''
    names = [name.encode() + b'\0' for name in JOINT_NAMES]
    garbled = {
        'frame without NUL': _joint_state_bytes(b'base_link!'),
        'frame with a NUL inside': _joint_state_bytes(b'base\0link\0'),
        'frame not UTF-8': _joint_state_bytes(b'base_\xff\xfe\0'),
        'name without NUL': _joint_state_bytes(names=names[:5] + [b'right_knee']),
        'name not UTF-8': _joint_state_bytes(names=names[:5] + [b'\xc3\0']),
        'huge name count': _joint_state_bytes(name_count=0xFFFFFFFF),
        'name count past the end': _joint_state_bytes(name_count=60),
        'huge position count': _joint_state_bytes(counts=(0xFFFFFFFF, 6, 6)),
        'huge velocity count': _joint_state_bytes(counts=(6, 0x20000000, 6)),
        'effort count past the end': _joint_state_bytes(counts=(6, 6, 7)),
        'huge frame length': wire.CDR_LE + struct.pack('<iII', 1, 2, 0xFFFFFFFF) + b'base_link\0',
    }
    for what, data in garbled.items():
        with pytest.raises(MessageValidationError) as error:
            wire.decode_joint_state(data)
        assert error.value.reason == 'malformed', what
    thruster = bytearray(wire.encode_thruster_command(_thruster(np.random.default_rng(9))))
    thruster[4:8] = struct.pack('<I', 0xFFFFFFFF)  # layout.dim count
    with pytest.raises(MessageValidationError, match='malformed'):
        wire.decode_thruster_command(bytes(thruster))


@pytest.mark.parametrize('header', [b'\x00\x02', b'\x00\x03', b'\x00\x08', b'\x00\x09', b'\x00\x0a',
                                    b'\x00\x0b', b'\x01\x00', b'\x01\x01', b'\xff\xff'])
def test_other_encapsulations_are_unsupported(header):
    for _, decode, data in DECODERS:
        with pytest.raises(MessageValidationError) as error:
            decode(header + data[2:])
        assert error.value.reason == 'unsupported_encoding'


def test_encapsulation_options_are_ignored():
    data = wire.encode_imu(_imu(np.random.default_rng(10)))
    _assert_identical(wire.decode_imu(data[:2] + b'\x00\x03' + data[4:]), wire.decode_imu(data))


# ---------------------------------------------------------------- planner and contact outputs


@pytest.mark.parametrize('frame_id', FRAMES)
def test_stamped_geometry_encoders_are_what_rclpy_reads(frame_id):
    # The planner's and the sim's 100-250 Hz outputs: rclpy must read exactly what convert writes.
    from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped

    from harpy_msgs_py.samples import ContactWrench, Footstep
    rng = np.random.default_rng(len(frame_id))
    stamp, values = int(rng.integers(MAX_STAMP)), rng.normal(size=3)
    cases = (
        (wire.encode_point_stamped(stamp, frame_id, values), PointStamped,
         convert.point_to_msg(stamp, frame_id, values)),
        (wire.encode_vector3_stamped(stamp, frame_id, values), Vector3Stamped,
         convert.vector_to_msg(stamp, frame_id, values)),
        (wire.encode_contact(ContactWrench(stamp, values), frame_id), WrenchStamped,
         convert.contact_to_msg(ContactWrench(stamp, values), frame_id)),
    )
    for data, msg_type, expected in cases:
        assert deserialize_message(data, msg_type) == expected
    footstep = Footstep(stamp, values)
    assert deserialize_message(wire.encode_footstep(footstep), PoseStamped) == convert.footstep_to_msg(footstep)


def test_footstep_decoding_is_the_message_path_and_rejects_alike():
    from geometry_msgs.msg import PoseStamped

    from harpy_msgs_py.samples import Footstep
    footstep = Footstep(123_456_789, np.array([0.1, -0.2, 0.0]))
    msg = convert.footstep_to_msg(footstep)
    decoded = wire.decode_footstep(serialize_message(msg))
    assert decoded.stamp_ns == footstep.stamp_ns
    np.testing.assert_array_equal(decoded.position, convert.footstep_from_msg(msg).position)
    bad_frame = PoseStamped()
    bad_frame.header.frame_id = 'world'
    not_finite = convert.footstep_to_msg(Footstep(0, np.array([math.nan, 0.0, 0.0])))
    for bad, reason in ((bad_frame, 'wrong_frame'), (not_finite, 'not_finite')):
        with pytest.raises(MessageValidationError) as via_wire:
            wire.decode_footstep(serialize_message(bad))
        with pytest.raises(MessageValidationError) as via_message:
            convert.footstep_from_msg(bad)
        assert via_wire.value.reason == via_message.value.reason == reason
    data = serialize_message(msg)
    for end in range(len(data) - 8):
        with pytest.raises(MessageValidationError):
            wire.decode_footstep(data[:end])


def _effort_arrays():
    efforts = [0.5, -1.0, 1.5, -2.0, 2.5, -3.0]

    def make(dims, data=efforts, offset=0):
        msg = Float64MultiArray(data=data)
        msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
        msg.layout.data_offset = offset
        return msg

    return [(make([]), None), (make([('joint', 6, 6)]), None), (make([('', 6, 0)]), None),
            (make([('joint', 5, 5)]), 'wrong_layout'), (make([('thruster', 2, 6), ('axis', 3, 3)]), 'wrong_layout'),
            (make([], offset=1), 'wrong_layout'), (make([], efforts[:5]), 'wrong_length'),
            (make([], efforts + [0.0]), 'wrong_length'), (make([], [math.nan] + efforts[1:]), 'not_finite')]


def test_effort_array_bytes_are_what_rclpy_reads_and_rosbags_writes():
    rng = np.random.default_rng(5)
    for _ in range(20):
        effort = rng.normal(size=6)
        data = wire.encode_effort_array(effort)
        msg = deserialize_message(data, Float64MultiArray)
        assert msg == convert.effort_array_to_msg(effort)
        assert data == _rosbags_cdr(msg, 'std_msgs/msg/Float64MultiArray', True)
        np.testing.assert_array_equal(wire.decode_effort_array(data), effort)


@pytest.mark.parametrize('msg, reason', _effort_arrays())
def test_effort_array_decoding_and_rejections_are_the_message_paths(msg, reason):
    typename = 'std_msgs/msg/Float64MultiArray'
    if reason is None:
        expected = convert.effort_array_from_msg(msg)
        for data in _encodings(msg, typename).values():
            np.testing.assert_array_equal(wire.decode_effort_array(data), expected)
        return
    with pytest.raises(MessageValidationError) as from_msg_error:
        convert.effort_array_from_msg(msg)
    assert from_msg_error.value.reason == reason
    for data in _encodings(msg, typename).values():
        with pytest.raises(MessageValidationError) as error:
            wire.decode_effort_array(data)
        assert (error.value.reason, str(error.value)) == (reason, str(from_msg_error.value))


# ---------------------------------------------------------------- marker node output


def _marker_cases() -> list[wire.MarkerFields]:
    """Markers of every type the scene draws, with frame ids, namespaces and point counts that put
    each field at a different alignment."""
    rng = np.random.default_rng(11)
    cases = []
    for index, (marker_type, points) in enumerate(((1, 0), (5, 8), (7, 3), (0, 2), (2, 0), (3, 1))):
        cases.append(wire.MarkerFields(
            int(rng.integers(MAX_STAMP)), 'odom' if index % 2 else 'world', 'ns/' + 'x' * index, index,
            marker_type, tuple(rng.normal(size=3)), tuple(rng.normal(size=4)), tuple(rng.uniform(size=3)),
            tuple(float(v) for v in rng.uniform(size=4).astype(np.float32)),
            tuple(tuple(point) for point in rng.normal(size=(points, 3)))))
    return cases


def test_marker_arrays_are_what_rclpy_reads_and_rosbags_writes():
    # The reference is built field by field as rclpy messages, independently of the encoder.
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray
    markers = _marker_cases()
    for count in range(len(markers) + 1):
        expected = MarkerArray()
        for fields_ in markers[:count]:
            marker = Marker(ns=fields_.namespace, id=fields_.marker_id, type=fields_.marker_type,
                            action=Marker.ADD, points=[Point(x=x, y=y, z=z) for x, y, z in fields_.points])
            marker.header.stamp = convert.ns_to_stamp(fields_.stamp_ns)
            marker.header.frame_id = fields_.frame_id
            marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = fields_.position
            (marker.pose.orientation.x, marker.pose.orientation.y, marker.pose.orientation.z,
             marker.pose.orientation.w) = fields_.orientation
            marker.scale.x, marker.scale.y, marker.scale.z = fields_.scale
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = fields_.color
            expected.markers.append(marker)
        data = wire.encode_marker_array(markers[:count])
        assert deserialize_message(data, MarkerArray) == expected
        assert data == _rosbags_cdr(expected, 'visualization_msgs/msg/MarkerArray', True)
