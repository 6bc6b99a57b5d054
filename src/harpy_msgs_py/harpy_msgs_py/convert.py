"""Converters between the samples of :mod:`harpy_msgs_py.samples` and the contract's messages.

Every ``*_from_msg`` validates what it reads: NaN or inf, wrong array lengths, unknown, missing or
repeated joint names and a wrong thruster layout raise :class:`MessageValidationError`, which nodes
catch, count and report on /diagnostics instead of applying the message. The validation of the hot-path
types lives in field-level helpers (``*_from_fields``) that :mod:`harpy_msgs_py.wire` shares, so a
message object and its CDR bytes are accepted, rejected and converted identically.
"""

from __future__ import annotations

import math
from operator import itemgetter
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from harpy_msgs_py.names import (BASE_FRAME, FOOT_FRAMES, JOINT_NAMES, NUM_JOINTS, ODOM_FRAME, WORLD_FRAME,
                                 THRUSTER_AXES, THRUSTERS)
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.samples import (BaseState, ContactWrench, Footstep, ImuSample, JointCommand,
                                   JointStateSample, StanceFoot, ThrusterCommand)

_JOINT_INDEX = {name: index for index, name in enumerate(JOINT_NAMES)}
THRUSTER_LAYOUT_LABELS = ('thruster', 'axis')
_THRUSTER_LAYOUT = ((THRUSTER_LAYOUT_LABELS[0], len(THRUSTERS)),
                    (THRUSTER_LAYOUT_LABELS[1], len(THRUSTER_AXES)))
EFFORT_ARRAY_LABEL = 'joint'
"""Layout label of the ros2_control effort array (one dimension of the six joints)."""


class MessageValidationError(ValueError):
    """An incoming message is malformed; ``reason`` is a short key for counting rejections."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f'{reason}: {detail}')
        self.reason = reason


# ---------------------------------------------------------------- time


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(stamp_ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    seconds, nanoseconds = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=seconds, nanosec=nanoseconds)


# ---------------------------------------------------------------- validation helpers

# Plausibility bounds: a finite value beyond them is no measurement or command of this robot (far
# beyond any sensor's full scale or actuator's reach) and is rejected as 'out_of_range'.
MAX_JOINT_POSITION_RAD = 2.0 * math.pi
"""One full turn; every joint's range is a fraction of it."""
MAX_JOINT_VELOCITY_RAD_S = 500.0
MAX_JOINT_EFFORT_NM = 1000.0
"""Tens of times the torque limits; commands within it are clamped to the limits by the driver."""
MAX_ANGULAR_RATE_RAD_S = 100.0
"""MEMS gyros saturate at about 35-70 rad/s (2000-4000 deg/s)."""
MAX_ACCELERATION_M_S2 = 1000.0
"""About 100 g; MEMS accelerometers saturate at 16-32 g."""
MAX_POSITION_M = 10000.0
MAX_SPEED_M_S = 100.0
MAX_THRUST_N = 1000.0
"""Per thruster axis; the driver clamps each thruster to its own maximum."""
MAX_PUSH_N = 10000.0
"""A /sim/push force (a test disturbance)."""


def finite_array(values: Iterable[float], length: int, what: str) -> np.ndarray:
    """Array of ``length`` finite floats, else :class:`MessageValidationError`."""
    array = np.asarray(values, dtype=float)
    if array.shape != (length,):
        raise MessageValidationError('wrong_length', f'{what}: expected {length} values, got {array.size}')
    if not np.all(np.isfinite(array)):
        raise MessageValidationError('not_finite', f'{what}: contains NaN or inf: {array.tolist()}')
    return array


def _finite(values: Sequence[float], length: int, what: str) -> Sequence[float]:
    """``values`` if it is ``length`` finite floats, else the same error as :func:`finite_array`."""
    if len(values) != length:
        raise MessageValidationError('wrong_length', f'{what}: expected {length} values, got {len(values)}')
    if not all(map(math.isfinite, values)):
        raise MessageValidationError('not_finite', f'{what}: contains NaN or inf: {list(values)}')
    return values


def _bounded(values: Sequence[float], length: int, limit: float, what: str) -> Sequence[float]:
    """``values`` if it is ``length`` finite floats of magnitude <= ``limit``."""
    values = _finite(values, length, what)
    if max(map(abs, values), default=0.0) > limit:
        raise MessageValidationError('out_of_range', f'{what}: beyond +-{limit:g}: {list(values)}')
    return values


def _array3(values: Sequence[float], what: str, limit: float = math.inf) -> np.ndarray:
    return np.array(_bounded(values, 3, limit, what), dtype=float)


def _vector3(vector, what: str, limit: float = math.inf) -> np.ndarray:
    return _array3((vector.x, vector.y, vector.z), what, limit)


def _unit_quaternion(values: Sequence[float], what: str) -> list[float]:
    """(x, y, z, w) of norm 1 +- 1e-3, renormalised (as Python floats)."""
    array = np.array(_finite(values, 4, what), dtype=float)
    norm = math.sqrt(array.dot(array))  # what np.linalg.norm computes, bit for bit
    if abs(norm - 1.0) > 1e-3:
        raise MessageValidationError('bad_quaternion', f'{what}: norm {norm:.6f} is not 1')
    return [value / norm for value in array.tolist()]  # what array / norm computes, bit for bit


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    """rotation_matrix(quaternion) bit for bit, faster: on Python floats rather than numpy scalars.
    Callers multiply with ``.dot``: the same BLAS gemv as ``@``, bit for bit, with less overhead."""
    if isinstance(quaternion, np.ndarray) and quaternion.dtype == np.float64:
        quaternion = quaternion.tolist()
    return rotation_matrix(quaternion)


def _set_vector3(target, values: np.ndarray) -> None:
    target.x, target.y, target.z = (float(values[0]), float(values[1]), float(values[2]))


def _set_quaternion(target, values: np.ndarray) -> None:
    target.x, target.y, target.z, target.w = (float(value) for value in values)


_JOINT_PICKERS: dict[tuple[str, ...], Callable] = {}
"""Valid name orders seen so far (at most 6! of them) -> their itemgetter."""


def _joint_picker(names: Sequence[str]) -> Callable:
    """itemgetter taking values in message order to JOINT_NAMES order; exactly the six names required."""
    key = tuple(names)
    picker = _JOINT_PICKERS.get(key)
    if picker is None:
        names = list(names)
        if len(names) != len(set(names)):
            raise MessageValidationError('duplicate_joint', f'repeated joint names in {names}')
        unknown = [name for name in names if name not in _JOINT_INDEX]
        if unknown:
            raise MessageValidationError('unknown_joint', f'unknown joint names {unknown}')
        missing = [name for name in JOINT_NAMES if name not in names]
        if missing:
            raise MessageValidationError('missing_joint', f'missing joint names {missing}')
        picker = _JOINT_PICKERS[key] = itemgetter(*(names.index(name) for name in JOINT_NAMES))
    return picker


# ---------------------------------------------------------------- joints


def joint_state_to_msg(sample: JointStateSample) -> JointState:
    """JointStateSample -> sensor_msgs/JointState with names in JOINT_NAMES order."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(sample.stamp_ns)
    msg.header.frame_id = BASE_FRAME
    msg.name = list(JOINT_NAMES)
    msg.position = sample.position.tolist()
    msg.velocity = sample.velocity.tolist()
    msg.effort = sample.effort.tolist()
    return msg


def joint_state_from_msg(msg: JointState) -> JointStateSample:
    """sensor_msgs/JointState (any name order) -> JointStateSample; position, velocity, effort required."""
    return joint_state_from_fields(stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity,
                                   msg.effort)


def joint_state_from_fields(stamp_ns: int, names: Sequence[str], position: Sequence[float],
                            velocity: Sequence[float], effort: Sequence[float]) -> JointStateSample:
    """The fields of a sensor_msgs/JointState (any name order; rad, rad/s, N m) -> JointStateSample."""
    pick = _joint_picker(names)
    return JointStateSample(
        stamp_ns,
        np.array(pick(_bounded(position, NUM_JOINTS, MAX_JOINT_POSITION_RAD, 'joint_states.position')),
                 dtype=float),
        np.array(pick(_bounded(velocity, NUM_JOINTS, MAX_JOINT_VELOCITY_RAD_S, 'joint_states.velocity')),
                 dtype=float),
        np.array(pick(_bounded(effort, NUM_JOINTS, MAX_JOINT_EFFORT_NM, 'joint_states.effort')), dtype=float))


def joint_command_to_msg(command: JointCommand) -> JointState:
    """JointCommand -> sensor_msgs/JointState carrying only names and effort (N m)."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(command.stamp_ns)
    msg.name = list(JOINT_NAMES)
    msg.effort = command.effort.tolist()
    return msg


def joint_command_from_msg(msg: JointState) -> JointCommand:
    """sensor_msgs/JointState with names and efforts -> JointCommand in JOINT_NAMES order."""
    return joint_command_from_fields(stamp_to_ns(msg.header.stamp), msg.name, msg.effort)


def joint_command_from_fields(stamp_ns: int, names: Sequence[str], effort: Sequence[float]) -> JointCommand:
    """Names (any order) and efforts (N m) of a joint command -> JointCommand in JOINT_NAMES order."""
    pick = _joint_picker(names)
    return JointCommand(stamp_ns, np.array(pick(_bounded(effort, NUM_JOINTS, MAX_JOINT_EFFORT_NM,
                                                         'joint_commands.effort')), dtype=float))


# ---------------------------------------------------------------- thrusters


def thruster_command_to_msg(command: ThrusterCommand) -> Float64MultiArray:
    """ThrusterCommand -> Float64MultiArray with layout thruster(2) x axis(3), row-major."""
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=THRUSTER_LAYOUT_LABELS[0], size=len(THRUSTERS),
                            stride=len(THRUSTERS) * len(THRUSTER_AXES)),
        MultiArrayDimension(label=THRUSTER_LAYOUT_LABELS[1], size=len(THRUSTER_AXES),
                            stride=len(THRUSTER_AXES)),
    ]
    msg.layout.data_offset = 0
    msg.data = np.asarray(command.forces, dtype=float).reshape(-1).tolist()
    return msg


def thruster_command_from_msg(msg: Float64MultiArray) -> ThrusterCommand:
    """Float64MultiArray with the thruster layout -> ThrusterCommand; any other layout is rejected."""
    return thruster_command_from_fields([(dim.label, dim.size) for dim in msg.layout.dim],
                                        msg.layout.data_offset, msg.data)


def thruster_command_from_fields(dims: Iterable[tuple[str, int]], data_offset: int,
                                 data: Sequence[float]) -> ThrusterCommand:
    """Layout (label, size) pairs, data_offset and data (N) of a Float64MultiArray -> ThrusterCommand."""
    got = tuple(dims)
    if got != _THRUSTER_LAYOUT or data_offset != 0:
        raise MessageValidationError(
            'wrong_layout', f'thruster command layout must be {_THRUSTER_LAYOUT} with data_offset 0, '
                            f'got {got} offset {data_offset}')
    data = np.array(_bounded(data, len(THRUSTERS) * len(THRUSTER_AXES), MAX_THRUST_N,
                             'thrusters.command.data'), dtype=float)
    return ThrusterCommand(data.reshape(len(THRUSTERS), len(THRUSTER_AXES)))


def effort_array_to_msg(effort: np.ndarray) -> Float64MultiArray:
    """Six joint efforts, N m, in JOINT_NAMES order -> Float64MultiArray as a ros2_control
    forward_command_controller (effort_controllers/JointGroupEffortController) takes it."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=EFFORT_ARRAY_LABEL, size=NUM_JOINTS, stride=NUM_JOINTS)]
    msg.data = np.asarray(effort, dtype=float).tolist()
    return msg


def effort_array_from_msg(msg: Float64MultiArray) -> np.ndarray:
    """Float64MultiArray of six efforts -> (6,) N m in JOINT_NAMES order (see effort_array_from_fields)."""
    return effort_array_from_fields([(dim.label, dim.size) for dim in msg.layout.dim], msg.layout.data_offset,
                                    msg.data)


def effort_array_from_fields(dims: Iterable[tuple[str, int]], data_offset: int,
                             data: Sequence[float]) -> np.ndarray:
    """Layout (label, size) pairs, data_offset and data of an effort array -> (6,) N m in JOINT_NAMES
    order. The layout may be empty (what ros2_control users usually send) or one dimension of six."""
    got = tuple(dims)
    if (got and (len(got) != 1 or got[0][1] != NUM_JOINTS)) or data_offset != 0:
        raise MessageValidationError('wrong_layout', f'effort array layout must be empty or one dimension of '
                                                     f'{NUM_JOINTS}, data_offset 0; got {got} offset {data_offset}')
    return np.array(_finite(data, NUM_JOINTS, 'effort_array.data'), dtype=float)


# ---------------------------------------------------------------- IMU


def imu_to_msg(sample: ImuSample) -> Imu:
    """ImuSample -> sensor_msgs/Imu in base_link (covariances unknown: zero, as REP 145 allows)."""
    msg = Imu()
    msg.header.stamp = ns_to_stamp(sample.stamp_ns)
    msg.header.frame_id = BASE_FRAME
    _set_quaternion(msg.orientation, sample.orientation)
    _set_vector3(msg.angular_velocity, sample.angular_velocity)
    _set_vector3(msg.linear_acceleration, sample.linear_acceleration)
    return msg


def imu_from_msg(msg: Imu) -> ImuSample:
    """sensor_msgs/Imu -> ImuSample."""
    orientation, angular, linear = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    return imu_from_fields(stamp_to_ns(msg.header.stamp),
                           (orientation.x, orientation.y, orientation.z, orientation.w),
                           (angular.x, angular.y, angular.z), (linear.x, linear.y, linear.z),
                           msg.header.frame_id)


def imu_from_fields(stamp_ns: int, orientation: Sequence[float], angular_velocity: Sequence[float],
                    linear_acceleration: Sequence[float], frame_id: str = BASE_FRAME) -> ImuSample:
    """Fields of a sensor_msgs/Imu (quaternion x y z w, rad/s, m/s^2) -> ImuSample (renormalised).
    The contract's IMU measures in base_link: another frame is rejected ('wrong_frame')."""
    if frame_id != BASE_FRAME:
        raise MessageValidationError('wrong_frame', f'imu frame must be {BASE_FRAME!r}, got {frame_id!r}')
    return ImuSample(stamp_ns, np.array(_unit_quaternion(orientation, 'imu.orientation')),
                     _array3(angular_velocity, 'imu.angular_velocity', MAX_ANGULAR_RATE_RAD_S),
                     _array3(linear_acceleration, 'imu.linear_acceleration', MAX_ACCELERATION_M_S2))


# ---------------------------------------------------------------- odometry


def odometry_to_msg(state: BaseState, frame_id: str, child_frame_id: str = BASE_FRAME) -> Odometry:
    """BaseState -> nav_msgs/Odometry. As REP 105 asks, the twist is expressed in the child frame:
    the linear velocity is rotated from ``frame_id`` into base_link."""
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(state.stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    _set_vector3(msg.pose.pose.position, state.position)
    _set_quaternion(msg.pose.pose.orientation, state.orientation)
    _set_vector3(msg.twist.twist.linear, body_linear_velocity(state))
    _set_vector3(msg.twist.twist.angular, state.angular_velocity)
    return msg


def body_linear_velocity(state: BaseState) -> np.ndarray:
    """Linear velocity (3,) of ``state`` rotated from its frame into base_link, m/s (odometry twist)."""
    return _rotation(state.orientation).T.dot(state.linear_velocity)


def odometry_from_msg(msg: Odometry) -> BaseState:
    """nav_msgs/Odometry (twist in the child frame) -> BaseState (linear velocity in the parent frame)."""
    pose, twist = msg.pose.pose, msg.twist.twist
    return odometry_from_fields(
        stamp_to_ns(msg.header.stamp), (pose.position.x, pose.position.y, pose.position.z),
        (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w),
        (twist.linear.x, twist.linear.y, twist.linear.z), (twist.angular.x, twist.angular.y, twist.angular.z))


def odometry_from_fields(stamp_ns: int, position: Sequence[float], orientation: Sequence[float],
                         twist_linear: Sequence[float], twist_angular: Sequence[float]) -> BaseState:
    """Pose (m, quaternion x y z w) and child-frame twist (m/s, rad/s) of a nav_msgs/Odometry ->
    BaseState, its linear velocity rotated into the parent frame."""
    orientation = _unit_quaternion(orientation, 'odom.pose.orientation')
    body_velocity = _array3(twist_linear, 'odom.twist.linear', MAX_SPEED_M_S)
    return BaseState(stamp_ns, _array3(position, 'odom.pose.position', MAX_POSITION_M), np.array(orientation),
                     rotation_matrix(orientation).dot(body_velocity),
                     _array3(twist_angular, 'odom.twist.angular', MAX_ANGULAR_RATE_RAD_S))


# ---------------------------------------------------------------- contacts, planner, gait


def contact_to_msg(contact: ContactWrench, frame_id: str) -> WrenchStamped:
    """ContactWrench -> geometry_msgs/WrenchStamped (force only, torque zero)."""
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(contact.stamp_ns)
    msg.header.frame_id = frame_id
    _set_vector3(msg.wrench.force, contact.force)
    return msg


def contact_from_msg(msg: WrenchStamped) -> ContactWrench:
    """geometry_msgs/WrenchStamped -> ContactWrench (force only)."""
    return ContactWrench(stamp_to_ns(msg.header.stamp), _vector3(msg.wrench.force, 'wrench.force'))


def wrench_force_from_msg(msg: WrenchStamped) -> np.ndarray:
    """Force (3,) of a WrenchStamped, N, validated (used for /sim/push)."""
    return _vector3(msg.wrench.force, 'wrench.force', MAX_PUSH_N)


def push_force_from_msg(msg: WrenchStamped) -> np.ndarray:
    """The force (3,) of a /sim/push, N in the world frame (an empty frame_id counts as world),
    validated; MessageValidationError ('wrong_frame', or the force's reason) otherwise."""
    if msg.header.frame_id not in ('', WORLD_FRAME):
        raise MessageValidationError('wrong_frame', f'push force must be in {WORLD_FRAME!r}, '
                                                    f'got {msg.header.frame_id!r}')
    return wrench_force_from_msg(msg)


def footstep_to_msg(footstep: Footstep) -> PoseStamped:
    """Footstep -> PoseStamped in odom, stamped with the estimate time it was planned from."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(footstep.stamp_ns)
    msg.header.frame_id = ODOM_FRAME
    _set_vector3(msg.pose.position, footstep.position)
    msg.pose.orientation.w = 1.0
    return msg


def footstep_from_msg(msg: PoseStamped) -> Footstep:
    """PoseStamped in odom -> Footstep."""
    position = msg.pose.position
    return footstep_from_fields(stamp_to_ns(msg.header.stamp), msg.header.frame_id,
                                (position.x, position.y, position.z))


def footstep_from_fields(stamp_ns: int, frame_id: str, position: Sequence[float]) -> Footstep:
    """A footstep's fields (stamp ns, frame, position (3,) m) -> validated Footstep in odom."""
    if frame_id != ODOM_FRAME:
        raise MessageValidationError('wrong_frame', f'footstep frame must be {ODOM_FRAME!r}, '
                                                    f'got {frame_id!r}')
    return Footstep(stamp_ns, _array3(position, 'footstep.position', MAX_POSITION_M))


def stance_foot_to_msg(stance: StanceFoot) -> Odometry:
    """StanceFoot -> Odometry: child_frame_id names the foot, stamp is the step start, pose its place."""
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stance.step_start_ns)
    msg.header.frame_id = ODOM_FRAME
    msg.child_frame_id = stance.foot
    _set_vector3(msg.pose.pose.position, stance.position)
    msg.pose.pose.orientation.w = 1.0
    return msg


def stance_foot_from_msg(msg: Odometry) -> StanceFoot:
    """Odometry of the stance foot (in odom, child frame the foot) -> StanceFoot."""
    if msg.header.frame_id != ODOM_FRAME:
        raise MessageValidationError('wrong_frame', f'stance foot frame must be {ODOM_FRAME!r}, '
                                                    f'got {msg.header.frame_id!r}')
    if msg.child_frame_id not in FOOT_FRAMES:
        raise MessageValidationError('unknown_foot', f'stance foot must be one of {FOOT_FRAMES}, '
                                                     f'got {msg.child_frame_id!r}')
    orientation = msg.pose.pose.orientation
    _unit_quaternion((orientation.x, orientation.y, orientation.z, orientation.w), 'stance_foot.orientation')
    return StanceFoot(stamp_to_ns(msg.header.stamp), msg.child_frame_id,
                      _vector3(msg.pose.pose.position, 'stance_foot.position', MAX_POSITION_M))


def point_to_msg(stamp_ns: int, frame_id: str, point: np.ndarray) -> PointStamped:
    """(3,) point -> PointStamped."""
    msg = PointStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = (float(value) for value in point)
    return msg


def vector_to_msg(stamp_ns: int, frame_id: str, vector: np.ndarray) -> Vector3Stamped:
    """(3,) vector -> Vector3Stamped."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    _set_vector3(msg.vector, vector)
    return msg


def vector_from_msg(msg: Vector3Stamped) -> np.ndarray:
    """Vector3Stamped -> validated (3,) array."""
    return _vector3(msg.vector, 'vector')


# ---------------------------------------------------------------- diagnostics

LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """One DiagnosticStatus; ``level`` is 'ok', 'warn', 'error' or 'stale'."""
    status = DiagnosticStatus()
    status.level = LEVELS[level]
    status.name = name
    status.hardware_id = hardware_id
    status.message = message
    status.values = [KeyValue(key=str(key), value=_format_value(value)) for key, value in values.items()]
    return status


def _format_value(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}' if math.isfinite(value) else str(value)
    return str(value)


def diagnostic_array(stamp_ns: int, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    """DiagnosticArray of the given statuses."""
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.status = statuses
    return msg
