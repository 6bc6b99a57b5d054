"""Converters: round trips are exact, and every malformed message raises MessageValidationError."""

import math

import numpy as np
import pytest
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from harpy_msgs_py import convert
from harpy_msgs_py.convert import MessageValidationError
from harpy_msgs_py.names import JOINT_NAMES
from harpy_msgs_py.samples import (BaseState, Footstep, ImuSample, JointCommand, JointStateSample,
                                   StanceFoot, ThrusterCommand)
from harpy_msgs_py.spatial import rotation_matrix


def _quaternion(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.append(axis * math.sin(angle / 2), math.cos(angle / 2))


def test_stamp_round_trip_is_exact():
    for stamp in (0, 2_000_000, 1_999_999_999, 123_456_789_012_345):
        assert convert.stamp_to_ns(convert.ns_to_stamp(stamp)) == stamp


def test_joint_state_round_trip_and_reordering():
    sample = JointStateSample(2_000_000, np.arange(6.0), np.arange(6.0) / 10, -np.arange(6.0))
    msg = convert.joint_state_to_msg(sample)
    assert list(msg.name) == list(JOINT_NAMES)
    back = convert.joint_state_from_msg(msg)
    np.testing.assert_array_equal(back.position, sample.position)
    # A driver may publish the joints in any order: the converter maps them by name.
    shuffled = JointState(name=list(reversed(JOINT_NAMES)), position=list(reversed(range(6))),
                          velocity=[0.0] * 6, effort=[0.0] * 6)
    np.testing.assert_array_equal(convert.joint_state_from_msg(shuffled).position, np.arange(6.0))


@pytest.mark.parametrize('names, effort, reason', [
    (list(JOINT_NAMES), [0.0] * 5, 'wrong_length'),
    (list(JOINT_NAMES), [0.0] * 5 + [math.nan], 'not_finite'),
    (list(JOINT_NAMES), [0.0] * 5 + [math.inf], 'not_finite'),
    (list(JOINT_NAMES[:5]) + ['tail'], [0.0] * 6, 'unknown_joint'),
    (list(JOINT_NAMES[:5]), [0.0] * 5, 'missing_joint'),
    (list(JOINT_NAMES[:5]) + [JOINT_NAMES[0]], [0.0] * 6, 'duplicate_joint'),
    ([], [], 'missing_joint'),
])
def test_bad_joint_commands_are_rejected_with_a_reason(names, effort, reason):
    with pytest.raises(MessageValidationError) as error:
        convert.joint_command_from_msg(JointState(name=names, effort=effort))
    assert error.value.reason == reason


def test_joint_command_round_trip():
    command = JointCommand(4_000_000, np.linspace(-1, 1, 6))
    back = convert.joint_command_from_msg(convert.joint_command_to_msg(command))
    assert back.stamp_ns == command.stamp_ns
    np.testing.assert_array_equal(back.effort, command.effort)


def test_thruster_layout_round_trip_and_rejections():
    forces = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    msg = convert.thruster_command_to_msg(ThrusterCommand(forces))
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [('thruster', 2, 6), ('axis', 3, 3)]
    np.testing.assert_array_equal(convert.thruster_command_from_msg(msg).forces, forces)
    no_layout = Float64MultiArray(data=forces.reshape(-1).tolist())
    with pytest.raises(MessageValidationError, match='wrong_layout'):
        convert.thruster_command_from_msg(no_layout)
    swapped = convert.thruster_command_to_msg(ThrusterCommand(forces))
    swapped.layout.dim = [MultiArrayDimension(label='axis', size=3, stride=3),
                          MultiArrayDimension(label='thruster', size=2, stride=6)]
    with pytest.raises(MessageValidationError, match='wrong_layout'):
        convert.thruster_command_from_msg(swapped)
    short = convert.thruster_command_to_msg(ThrusterCommand(forces))
    short.data = short.data[:5]
    with pytest.raises(MessageValidationError, match='wrong_length'):
        convert.thruster_command_from_msg(short)
    bad = convert.thruster_command_to_msg(ThrusterCommand(forces))
    bad.data[2] = math.nan
    with pytest.raises(MessageValidationError, match='not_finite'):
        convert.thruster_command_from_msg(bad)


def test_imu_round_trip_and_quaternion_check():
    sample = ImuSample(6_000_000, _quaternion([1, 2, 3], 0.4), np.array([0.1, 0.2, 0.3]),
                       np.array([0.0, 0.0, 9.81]))
    back = convert.imu_from_msg(convert.imu_to_msg(sample))
    np.testing.assert_allclose(back.orientation, sample.orientation, atol=1e-15)
    msg = Imu()
    msg.header.frame_id = 'base_link'
    msg.orientation.w = 2.0
    with pytest.raises(MessageValidationError, match='bad_quaternion'):
        convert.imu_from_msg(msg)
    msg.orientation.w = 1.0
    msg.header.frame_id = 'imu_link'
    with pytest.raises(MessageValidationError, match='wrong_frame'):
        convert.imu_from_msg(msg)


def test_odometry_twist_is_in_the_child_frame():
    # REP 105: twist in base_link. A robot yawed by 90 deg moving along world +x moves along its
    # own -y; the round trip restores the world-frame velocity.
    orientation = _quaternion([0, 0, 1], math.pi / 2)
    state = BaseState(8_000_000, np.array([1.0, 2.0, 0.5]), orientation, np.array([1.0, 0.0, 0.0]),
                      np.array([0.0, 0.0, 0.3]))
    msg = convert.odometry_to_msg(state, 'odom')
    assert msg.twist.twist.linear.y == pytest.approx(-1.0)
    assert msg.twist.twist.linear.x == pytest.approx(0.0, abs=1e-15)
    back = convert.odometry_from_msg(msg)
    np.testing.assert_allclose(back.linear_velocity, state.linear_velocity, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(back.orientation), rotation_matrix(orientation), atol=1e-15)


def test_footstep_and_stance_foot():
    footstep = Footstep(10_000_000, np.array([0.1, 0.1, 0.0]))
    msg = convert.footstep_to_msg(footstep)
    assert msg.header.frame_id == 'odom'
    assert convert.footstep_from_msg(msg).stamp_ns == footstep.stamp_ns
    msg.header.frame_id = 'base_link'
    with pytest.raises(MessageValidationError, match='wrong_frame'):
        convert.footstep_from_msg(msg)
    stance = StanceFoot(250_000_000, 'right_foot', np.array([0.0, -0.1, 0.0]))
    back = convert.stance_foot_from_msg(convert.stance_foot_to_msg(stance))
    assert (back.step_start_ns, back.foot) == (stance.step_start_ns, stance.foot)
    bad = convert.stance_foot_to_msg(stance)
    bad.child_frame_id = 'middle_foot'
    with pytest.raises(MessageValidationError, match='unknown_foot'):
        convert.stance_foot_from_msg(bad)


def test_diagnostics_values_are_strings():
    status = convert.diagnostic_status('harpy_sim: commands', 'harpy', 'warn', 'rejected',
                                       {'not_finite': 3, 'solve_ms': 0.123456789})
    assert status.level == status.WARN
    assert [(kv.key, kv.value) for kv in status.values] == [('not_finite', '3'), ('solve_ms', '0.123457')]
