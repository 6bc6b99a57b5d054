"""CDR wire format of the contract's hot-path messages (no ROS imports).

Hot-path topics are published as serialized bytes (``publisher.publish(data)``) and subscribed with
``raw=True``; this module turns those bytes into the samples of :mod:`harpy_msgs_py.samples` and back
without rclpy's message objects. Results are exactly those of the message path (``deserialize_message``
then ``convert.*_from_msg``, bit for bit): both validate with convert's ``*_from_fields`` helpers.

Layout (as ``rclpy.serialization.serialize_message`` writes it): a 4-byte encapsulation header
(``00 01 00 00``: CDR little endian, XCDR1), then the body, in which every primitive is aligned to its
own size counted from the start of the body; a string is a uint32 length including the NUL, the bytes
and the NUL; a sequence is a uint32 count, then its elements (an empty float64 sequence adds no
padding). Padding and trailing bytes may hold anything (rclpy leaves them uninitialised) and are
ignored. Readers take CDR_BE/CDR_LE (``00 00``/``00 01``) and PLAIN_CDR2 BE/LE (``00 06``/``00 07``:
8-byte primitives aligned to 4, no DHEADERs, as the ROS C type support writes it); writers emit CDR_LE
XCDR1 with zero padding. Other encapsulations, truncated or garbled bytes raise
:class:`~harpy_msgs_py.convert.MessageValidationError` with reason ``unsupported_encoding`` or
``malformed``; invalid content raises it with convert's reasons.
"""

from __future__ import annotations

import functools
import struct
from struct import Struct
from typing import NamedTuple, Sequence

import numpy as np

from harpy_msgs_py.convert import (EFFORT_ARRAY_LABEL, THRUSTER_LAYOUT_LABELS, MessageValidationError,
                                   body_linear_velocity, effort_array_from_fields, footstep_from_fields, imu_from_fields, joint_command_from_fields,
                                   joint_state_from_fields, odometry_from_fields,
                                   thruster_command_from_fields)
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES, NUM_JOINTS, ODOM_FRAME, THRUSTER_AXES, THRUSTERS
from harpy_msgs_py.samples import (BaseState, ContactWrench, Footstep, ImuSample, JointCommand,
                                   JointStateSample, ThrusterCommand)

Bytes = bytes | bytearray | memoryview

CDR_LE = b'\x00\x01\x00\x00'
"""Encapsulation header the writers emit: CDR little endian (XCDR1), no options."""
_ENCAPSULATIONS = {  # first two header bytes -> (byte order, mask of the 8-byte primitives' alignment)
    b'\x00\x00': ('>', 7), b'\x00\x01': ('<', 7),  # CDR_BE, CDR_LE: float64 aligned to 8
    b'\x00\x06': ('>', 3), b'\x00\x07': ('<', 3),  # PLAIN_CDR2 BE, LE: float64 aligned to 4
}
_NS = 1_000_000_000


def _structs(fmt: str) -> dict[str, Struct]:
    """One format, precompiled for both byte orders."""
    return {order: Struct(order + fmt) for order in '<>'}


_STAMP = _structs('iI')  # builtin_interfaces/Time: sec int32, nanosec uint32
_UINT32 = _structs('I')
_IMU = _structs('4d72x3d72x3d72x')  # orientation, angular velocity, linear acceleration, 3 covariances
_ODOMETRY = _structs('7d288x6d288x')  # pose position + orientation, covariance, twist, covariance
_MAX_COUNT = 17
_FLOAT64S = {order: [Struct(f'{order}{count}d').unpack_from for count in range(_MAX_COUNT)] for order in '<>'}
_JOINT_VALUES_LE = Struct('<6dI4x6dI4x6d')  # position, velocity count + padding + values, effort ...
_THREE_LE, _SIX_LE, _SEVEN_LE = Struct('<3d'), Struct('<6d'), Struct('<7d')
_POSE_VALUES = _structs('7d')  # geometry_msgs/Pose: position, orientation
_ZERO_COVARIANCE = bytes(36 * 8)


def _malformed(detail: str) -> MessageValidationError:
    return MessageValidationError('malformed', detail)


# ---------------------------------------------------------------- reading


class _Reader:
    """Cursor over one serialized message: byte order, offset, alignment relative to the body.
    A read past the end or of a garbled field raises MessageValidationError('malformed')."""

    __slots__ = ('data', 'pos', 'order', 'mask8', 'u32')

    def __init__(self, data: Bytes) -> None:
        if type(data) is not bytes:
            data = bytes(memoryview(data))
        if len(data) < 4:
            raise _malformed(f'{len(data)} bytes, shorter than the encapsulation header')
        encapsulation = _ENCAPSULATIONS.get(data[:2])
        if encapsulation is None:
            raise MessageValidationError('unsupported_encoding', f'encapsulation {data[:4].hex()}')
        self.order, self.mask8 = encapsulation
        self.data, self.pos, self.u32 = data, 4, _UINT32[self.order].unpack_from

    def stamp(self) -> int:
        """The builtin_interfaces/Time the body starts with, ns."""
        try:
            sec, nanosec = _STAMP[self.order].unpack_from(self.data, 4)
        except struct.error:
            raise _truncated(self.data, 4) from None
        self.pos = 12
        return sec * _NS + nanosec

    def uint32(self) -> int:
        pos = self.pos + (-self.pos & 3)
        try:
            value = self.u32(self.data, pos)[0]
        except struct.error:
            raise _truncated(self.data, pos) from None
        self.pos = pos + 4
        return value

    def string(self) -> str:
        data, pos = self.data, self.pos + (-self.pos & 3)
        try:  # (the hot paths inline uint32)
            size = self.u32(data, pos)[0]
        except struct.error:
            raise _truncated(data, pos) from None
        start = pos + 4
        self.pos = end = start + size
        chunk = data[start:end]
        text = _TEXTS.get(chunk)
        if text is None or end > len(data):
            text = _text(chunk, size, start)
        return text

    def strings(self) -> list[str]:
        count = self.uint32()
        if count > (len(self.data) - self.pos) >> 2:  # a string takes >= 4 bytes
            raise _malformed(f'{count} strings at offset {self.pos} exceed the message')
        return [self.string() for _ in range(count)]

    def float64s(self) -> tuple[float, ...]:
        data, pos = self.data, self.pos + (-self.pos & 3)
        try:
            count = self.u32(data, pos)[0]
        except struct.error:
            raise _truncated(data, pos) from None
        self.pos = pos = pos + 4
        if not count:  # no padding either
            return ()
        pos += (4 - pos) & self.mask8
        if count > (len(data) - pos) >> 3:
            raise _malformed(f'{count} float64 at offset {pos} exceed the message')
        self.pos = pos + 8 * count
        if count < _MAX_COUNT:
            return _FLOAT64S[self.order][count](data, pos)
        return struct.unpack_from(f'{self.order}{count}d', data, pos)

    def float64_block(self, structs: dict[str, Struct]) -> tuple[float, ...]:
        """A fixed run of float64 (``structs``: its format in both byte orders)."""
        pos = self.pos + ((4 - self.pos) & self.mask8)
        block = structs[self.order]
        try:
            values = block.unpack_from(self.data, pos)
        except struct.error:
            raise _truncated(self.data, pos) from None
        self.pos = pos + block.size
        return values


_TEXTS: dict[bytes, str] = {}
"""Valid strings seen (bytes with the NUL) -> text: names and frame ids repeat in every message."""


def _text(chunk: bytes, size: int, start: int) -> str:
    """Text of a string's ``size`` bytes, checked; size 0 reads as '', as Fast CDR (rclpy) reads it."""
    if len(chunk) != size or chunk.find(0) != size - 1:  # truncated, no NUL at the end, or a NUL inside
        raise _malformed(f'string of {size} bytes at offset {start} is not NUL-terminated')
    try:
        text = chunk[:-1].decode()
    except UnicodeDecodeError as error:
        raise _malformed(f'string at offset {start} is not UTF-8: {error}') from None
    if len(_TEXTS) < 256:
        _TEXTS[chunk] = text
    return text


def _truncated(data: bytes, pos: int) -> MessageValidationError:
    return _malformed(f'truncated: {len(data)} bytes, read at offset {pos}')


def stamp_ns_of(data: Bytes) -> int:
    """header.stamp (ns) of any stamped message (its first 8 body bytes), nothing else decoded."""
    if len(data) < 12:
        raise _malformed(f'{len(data)} bytes, too short for a header stamp')
    return _Reader(data[:12]).stamp()


# ---------------------------------------------------------------- writing


class _Writer:
    """CDR_LE body bytes from offset ``pos`` of the body: the constant parts of a message (frame ids,
    joint names, layout), built once, and the marker arrays."""

    def __init__(self, pos: int) -> None:
        self.parts: list[bytes] = []
        self.pos = pos  # offset in the body, for alignment

    def raw(self, data: bytes) -> _Writer:
        self.parts.append(data)
        self.pos += len(data)
        return self

    def align(self, size: int) -> _Writer:
        return self.raw(b'\0' * (-self.pos % size))

    def packed(self, layout: Struct, *values: float | int, alignment: int) -> _Writer:
        """``values`` packed by ``layout`` (little endian), after padding to ``alignment``."""
        return self.align(alignment).raw(layout.pack(*values))

    def uint32(self, value: int) -> _Writer:
        return self.align(4).raw(_UINT32['<'].pack(value))

    def string(self, text: str) -> _Writer:
        data = text.encode() + b'\0'
        return self.uint32(len(data)).raw(data)

    def strings(self, texts: Sequence[str]) -> _Writer:
        self.uint32(len(texts))
        for text in texts:
            self.string(text)
        return self

    def bytes(self) -> bytes:
        return b''.join(self.parts)


def _canonical(data: Bytes, middle: bytes, values: Struct) -> tuple[int, tuple] | None:
    """Fast path for the bytes this stack's own writers emit: CDR_LE, then after the stamp exactly
    ``middle`` (frame id, the contract's joint names in contract order, counts, padding). Returns
    (stamp ns, the ``values`` that follow) or None, and then the general reader decodes ``data``:
    the result is the same either way, this only skips parsing the names."""
    start = 12 + len(middle)
    if (type(data) is not bytes or data[:2] != CDR_LE[:2] or len(data) < start + values.size
            or not data.startswith(middle, 12)):
        return None
    sec, nanosec = _STAMP['<'].unpack_from(data, 4)
    return sec * _NS + nanosec, values.unpack_from(data, start)


def _header(stamp_ns: int) -> bytes:
    """Encapsulation header and header.stamp (or Clock.clock)."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return CDR_LE + _STAMP['<'].pack(sec, nanosec)


@functools.lru_cache(maxsize=64)
def _frames(*frame_ids: str) -> bytes:
    """header.frame_id (and child_frame_id) after the stamp, then the padding before float64."""
    writer = _Writer(8)
    for frame_id in frame_ids:
        writer.string(frame_id)
    return writer.align(8).bytes()


@functools.lru_cache(maxsize=64)
def _joint_state_middle(frame_id: str) -> bytes:
    """frame_id, names, position count and padding: all between the stamp and the values."""
    return _Writer(8).string(frame_id).strings(JOINT_NAMES).uint32(NUM_JOINTS).align(8).bytes()


_JOINT_COMMAND_MIDDLE = (  # no frame_id, names, no position, no velocity, effort count, padding
    _Writer(8).string('').strings(JOINT_NAMES).uint32(0).uint32(0).uint32(NUM_JOINTS).align(8).bytes())
_THRUSTER_VALUES = len(THRUSTERS) * len(THRUSTER_AXES)
_THRUSTER_PREFIX = CDR_LE + (  # layout.dim (label, size, stride each), layout.data_offset, data count
    _Writer(0).uint32(2).string(THRUSTER_LAYOUT_LABELS[0]).uint32(len(THRUSTERS)).uint32(_THRUSTER_VALUES)
    .string(THRUSTER_LAYOUT_LABELS[1]).uint32(len(THRUSTER_AXES)).uint32(len(THRUSTER_AXES))
    .uint32(0).uint32(_THRUSTER_VALUES).align(8).bytes())
_EFFORT_ARRAY_PREFIX = CDR_LE + (  # one layout dim (label, size, stride), data_offset, data count
    _Writer(0).uint32(1).string(EFFORT_ARRAY_LABEL).uint32(NUM_JOINTS).uint32(NUM_JOINTS)
    .uint32(0).uint32(NUM_JOINTS).align(8).bytes())


# ---------------------------------------------------------------- rosgraph_msgs/Clock


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock of ``stamp_ns`` (sim time, ns >= 0)."""
    return _header(stamp_ns)


def decode_clock(data: Bytes) -> int:
    """rosgraph_msgs/Clock -> its time, ns."""
    return _Reader(data).stamp()


# ---------------------------------------------------------------- sensor_msgs/JointState


def encode_joint_state(sample: JointStateSample, frame_id: str = BASE_FRAME) -> bytes:
    """JointStateSample (six positions rad, velocities rad/s, efforts N m) -> sensor_msgs/JointState
    with names in JOINT_NAMES order, as convert.joint_state_to_msg."""
    values = _JOINT_VALUES_LE.pack(*sample.position.tolist(), NUM_JOINTS, *sample.velocity.tolist(),
                                   NUM_JOINTS, *sample.effort.tolist())
    return b''.join((_header(sample.stamp_ns), _joint_state_middle(frame_id), values))


def decode_joint_state(data: Bytes) -> JointStateSample:
    """sensor_msgs/JointState (names in any order) -> JointStateSample in JOINT_NAMES order, validated
    as convert.joint_state_from_msg (frame_id not checked)."""
    canonical = _canonical(data, _joint_state_middle(BASE_FRAME), _JOINT_VALUES_LE)
    if canonical is not None:
        stamp_ns, values = canonical
        if values[6] == NUM_JOINTS and values[13] == NUM_JOINTS:   # velocity and effort counts
            return joint_state_from_fields(stamp_ns, JOINT_NAMES, values[0:6], values[7:13], values[14:20])
    reader = _Reader(data)
    stamp_ns = reader.stamp()
    reader.string()
    names = reader.strings()
    return joint_state_from_fields(stamp_ns, names, reader.float64s(), reader.float64s(), reader.float64s())


def encode_joint_command(command: JointCommand) -> bytes:
    """JointCommand -> sensor_msgs/JointState of names and efforts (N m) only, frame_id empty, as
    convert.joint_command_to_msg."""
    values = _SIX_LE.pack(*command.effort.tolist())
    return b''.join((_header(command.stamp_ns), _JOINT_COMMAND_MIDDLE, values))


def decode_joint_command(data: Bytes) -> JointCommand:
    """sensor_msgs/JointState of names and efforts -> JointCommand in JOINT_NAMES order, validated as
    convert.joint_command_from_msg (position and velocity read past, not checked)."""
    canonical = _canonical(data, _JOINT_COMMAND_MIDDLE, _SIX_LE)
    if canonical is not None:
        return joint_command_from_fields(canonical[0], JOINT_NAMES, canonical[1])
    reader = _Reader(data)
    stamp_ns = reader.stamp()
    reader.string()
    names = reader.strings()
    reader.float64s()
    reader.float64s()
    return joint_command_from_fields(stamp_ns, names, reader.float64s())


# ---------------------------------------------------------------- sensor_msgs/Imu


def encode_imu(sample: ImuSample) -> bytes:
    """ImuSample -> sensor_msgs/Imu in base_link, covariances zero, as convert.imu_to_msg."""
    values = _IMU['<'].pack(*sample.orientation.tolist(), *sample.angular_velocity.tolist(),
                            *sample.linear_acceleration.tolist())
    return b''.join((_header(sample.stamp_ns), _frames(BASE_FRAME), values))


def decode_imu(data: Bytes) -> ImuSample:
    """sensor_msgs/Imu -> ImuSample, frame and quaternion checked (renormalised) as
    convert.imu_from_msg (covariances not checked)."""
    reader = _Reader(data)
    stamp_ns = reader.stamp()
    frame_id = reader.string()
    values = reader.float64_block(_IMU)
    return imu_from_fields(stamp_ns, values[0:4], values[4:7], values[7:10], frame_id)


# ---------------------------------------------------------------- nav_msgs/Odometry


def encode_odometry(state: BaseState, frame_id: str, child_frame_id: str,
                    pose_covariance: Sequence[float] | None = None,
                    twist_covariance: Sequence[float] | None = None) -> bytes:
    """BaseState -> nav_msgs/Odometry as convert.odometry_to_msg: pose in ``frame_id``, twist in
    ``child_frame_id`` (the linear velocity rotated into it by convert's arithmetic, bit for bit);
    covariances (36,) row-major (6 x 6 accepted), zero when not given."""
    pose = _SEVEN_LE.pack(*state.position.tolist(), *state.orientation.tolist())
    twist = _SIX_LE.pack(*body_linear_velocity(state).tolist(), *state.angular_velocity.tolist())
    return b''.join((_header(state.stamp_ns), _frames(frame_id, child_frame_id), pose,
                     _covariance(pose_covariance), twist, _covariance(twist_covariance)))


def _covariance(values: Sequence[float] | None) -> bytes:
    return _ZERO_COVARIANCE if values is None else np.asarray(values, dtype='<f8').reshape(36).tobytes()


def decode_odometry(data: Bytes) -> tuple[BaseState, str, str]:
    """nav_msgs/Odometry -> (BaseState exactly as convert.odometry_from_msg gives it, linear velocity
    in the parent frame; header.frame_id; child_frame_id). Covariances are not read."""
    reader = _Reader(data)
    stamp_ns = reader.stamp()
    frame_id, child_frame_id = reader.string(), reader.string()
    values = reader.float64_block(_ODOMETRY)
    state = odometry_from_fields(stamp_ns, values[0:3], values[3:7], values[7:10], values[10:13])
    return state, frame_id, child_frame_id


# ---------------------------------------------------------------- std_msgs/Float64MultiArray


def encode_thruster_command(command: ThrusterCommand) -> bytes:
    """ThrusterCommand (N, (2, 3)) -> Float64MultiArray with layout thruster(2) x axis(3), row-major,
    as convert.thruster_command_to_msg."""
    return _THRUSTER_PREFIX + _SIX_LE.pack(*np.asarray(command.forces, dtype=float).reshape(-1).tolist())


def decode_thruster_command(data: Bytes) -> ThrusterCommand:
    """Float64MultiArray with the thruster layout -> ThrusterCommand; any other layout is rejected, as
    convert.thruster_command_from_msg does."""
    return thruster_command_from_fields(*_multi_array_fields(data))


def _multi_array_fields(data: Bytes) -> tuple[list[tuple[str, int]], int, tuple[float, ...]]:
    """(layout (label, size) pairs, data_offset, data) of a Float64MultiArray."""
    reader = _Reader(data)
    count = reader.uint32()
    if count > (len(reader.data) - reader.pos) // 12:  # label >= 4 bytes, size, stride
        raise _malformed(f'{count} layout dimensions exceed the message')
    dims = []
    for _ in range(count):
        label, size = reader.string(), reader.uint32()
        reader.uint32()  # stride, not checked
        dims.append((label, size))
    data_offset = reader.uint32()
    return dims, data_offset, reader.float64s()


def encode_effort_array(effort: np.ndarray) -> bytes:
    """Six efforts, N m, JOINT_NAMES order -> Float64MultiArray as convert.effort_array_to_msg."""
    return _EFFORT_ARRAY_PREFIX + _SIX_LE.pack(*np.asarray(effort, dtype=float).tolist())


def decode_effort_array(data: Bytes) -> np.ndarray:
    """Float64MultiArray of six efforts -> (6,) N m, validated as convert.effort_array_from_fields."""
    return effort_array_from_fields(*_multi_array_fields(data))


# ---------------------------------------------------------------- geometry_msgs stamped types


def encode_point_stamped(stamp_ns: int, frame_id: str, point: Sequence[float]) -> bytes:
    """(3,) point -> geometry_msgs/PointStamped, as convert.point_to_msg."""
    return b''.join((_header(stamp_ns), _frames(frame_id), _THREE_LE.pack(*map(float, point))))


def encode_vector3_stamped(stamp_ns: int, frame_id: str, vector: Sequence[float]) -> bytes:
    """(3,) vector -> geometry_msgs/Vector3Stamped, as convert.vector_to_msg (the layout of
    PointStamped: a header and three float64)."""
    return encode_point_stamped(stamp_ns, frame_id, vector)


def encode_contact(contact: ContactWrench, frame_id: str) -> bytes:
    """ContactWrench -> geometry_msgs/WrenchStamped (force, zero torque), as convert.contact_to_msg."""
    return b''.join((_header(contact.stamp_ns), _frames(frame_id),
                     _SIX_LE.pack(*map(float, contact.force), 0.0, 0.0, 0.0)))


def encode_footstep(footstep: Footstep) -> bytes:
    """Footstep -> geometry_msgs/PoseStamped in odom, identity orientation, as convert.footstep_to_msg."""
    return b''.join((_header(footstep.stamp_ns), _frames(ODOM_FRAME),
                     _SEVEN_LE.pack(*map(float, footstep.position), 0.0, 0.0, 0.0, 1.0)))


def decode_footstep(data: Bytes) -> Footstep:
    """geometry_msgs/PoseStamped in odom -> Footstep, validated as convert.footstep_from_msg
    (orientation not read)."""
    reader = _Reader(data)
    stamp_ns = reader.stamp()
    frame_id = reader.string()
    values = reader.float64_block(_POSE_VALUES)
    return footstep_from_fields(stamp_ns, frame_id, values[0:3])


# ---------------------------------------------------------------- visualization_msgs/MarkerArray


class MarkerFields(NamedTuple):
    """The fields of a visualization_msgs/Marker that the scene sets (action ADD, no lifetime, no
    per-point colours, text, texture or mesh). ``stamp_ns`` is header.stamp; ``marker_type`` the
    Marker type constant (ARROW 0, CUBE 1, SPHERE 2, CYLINDER 3, LINE_LIST 5, SPHERE_LIST 7); lengths
    in m, colour r, g, b, a in 0-1."""

    stamp_ns: int
    frame_id: str
    namespace: str
    marker_id: int
    marker_type: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]
    points: tuple[tuple[float, float, float], ...]


_MARKER_ADD = 0
_MARKER_IDS = Struct('<3i')              # id, type, action
_MARKER_POSE_SCALE = Struct('<10d')      # pose position + orientation, scale
_MARKER_COLOR_LIFETIME = Struct('<4fiI?')  # color r g b a, lifetime sec + nanosec, frame_locked


def _marker(writer: _Writer, marker: MarkerFields) -> None:
    sec, nanosec = divmod(int(marker.stamp_ns), _NS)
    writer.packed(_STAMP['<'], sec, nanosec, alignment=4)
    writer.string(marker.frame_id)
    writer.string(marker.namespace)
    writer.packed(_MARKER_IDS, marker.marker_id, marker.marker_type, _MARKER_ADD, alignment=4)
    writer.packed(_MARKER_POSE_SCALE, *marker.position, *marker.orientation, *marker.scale, alignment=8)
    writer.packed(_MARKER_COLOR_LIFETIME, *marker.color, 0, 0, False, alignment=4)
    writer.uint32(len(marker.points))
    if marker.points:
        writer.packed(Struct(f'<{3 * len(marker.points)}d'),
                      *(value for point in marker.points for value in point), alignment=8)
    writer.raw(_MARKER_TAIL)


def _marker_tail() -> bytes:
    """The empty fields after ``points``: colors, texture_resource, texture (header, format, data),
    uv_coordinates, text, mesh_resource, mesh_file (filename, data), mesh_use_embedded_materials.
    They need 4-byte alignment at most and start 4-aligned, so their bytes never change."""
    writer = _Writer(0)
    writer.uint32(0)
    writer.string('')
    writer.packed(_STAMP['<'], 0, 0, alignment=4)
    for _ in range(2):
        writer.string('')
    for _ in range(2):
        writer.uint32(0)
    for _ in range(3):
        writer.string('')
    writer.uint32(0)
    return writer.raw(b'\0').bytes()


_MARKER_TAIL = _marker_tail()


def encode_marker_array(markers: Sequence[MarkerFields]) -> bytes:
    """visualization_msgs/MarkerArray of ``markers``: the bytes rclpy's serializer writes for the
    same message (padding zeroed)."""
    writer = _Writer(0).uint32(len(markers))
    for marker in markers:
        _marker(writer, marker)
    return CDR_LE + writer.bytes()
