"""The pure driver checks on synthetic recordings built from closed forms.

The reference recording is a conforming driver written down from physics, independently of the
stack: a torso turning about a fixed body axis n by theta(t) = 0.2 sin(2 pi t) (so the body rate is
theta'(t) n exactly), a proper acceleration R^T (0, 0, g), stamps k / 500 Hz, the commanded
torques reported as effort while commanding and damping-free zero effort from 54 ms after the last
command. Each test breaks one thing and expects exactly the check that judges it to fail. QoS
matching is compared with rclpy's own ``qos_check_compatible`` (the rmw's rules).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, LivelinessPolicy, QoSCompatibility, QoSProfile, ReliabilityPolicy,
                       qos_check_compatible)

from harpy_bringup.driver_check import (CHECK_NAMES, PASS, CommandRecord, DriverRecording, Endpoint,
                                        ImuRecord, JointRecord, NodeRequest, QosSpec, ReferenceTiming, evaluate,
                                        expectations_from, qos_incompatibility, reference_timing)
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import JOINT_NAMES

RATE_HZ = 500.0
PERIOD_NS = 2_000_000
DURATION_S = 1.5
COMMAND_WINDOW_S = (0.5, 0.8)
WATCHDOG_S = 0.054
AXIS = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
RELIABLE = QosSpec('reliable')
TYPES = {'/joint_states': 'sensor_msgs/msg/JointState', '/imu/data': 'sensor_msgs/msg/Imu'}


@pytest.fixture(scope='module')
def expect(model):
    requests = [NodeRequest('harpy_control', topic, QosSpec('best_effort'), 'test') for topic in TYPES]
    return expectations_from(model, ReferenceTiming(RATE_HZ, 0.05), TYPES, requests,
                             {'/joint_commands': RELIABLE, '/thrusters/command': RELIABLE})


def _imu_at(t: float, gyro_scale: float = 1.0) -> tuple:
    theta, theta_dot = 0.2 * math.sin(2 * math.pi * t), 0.4 * math.pi * math.cos(2 * math.pi * t)
    quaternion = (*(AXIS * math.sin(theta / 2)), math.cos(theta / 2))
    # Rodrigues: R = I + sin K + (1 - cos) K^2 about AXIS; the proper acceleration is R^T (0, 0, g).
    k = np.array([[0, -AXIS[2], AXIS[1]], [AXIS[2], 0, -AXIS[0]], [-AXIS[1], AXIS[0], 0]])
    rotation = np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * k @ k
    return (quaternion, tuple(gyro_scale * theta_dot * AXIS), tuple(rotation.T @ np.array([0, 0, GRAVITY])))


def conforming(expect, rate_hz: float = RATE_HZ, watchdog_s: float | None = WATCHDOG_S) -> DriverRecording:
    torques = expect.check_torques()
    standing = [0.5 * (low + high) for low, high in zip(expect.position_lower, expect.position_upper)]
    recording = DriverRecording(
        publishers={topic: [Endpoint('driver', kind, RELIABLE)] for topic, kind in TYPES.items()},
        command_subscriptions={'/joint_commands': [Endpoint('driver', 'sensor_msgs/msg/JointState', RELIABLE)]})
    period_ns = round(1e9 / rate_hz)
    last_command_ns = None
    for k in range(int(DURATION_S * rate_hz)):
        stamp = 10 ** 9 + k * period_ns
        t = k * period_ns * 1e-9
        commanding = COMMAND_WINDOW_S[0] <= t < COMMAND_WINDOW_S[1]
        applying = commanding or (last_command_ns is not None and (
            watchdog_s is None or stamp - last_command_ns < watchdog_s * 1e9))
        effort = tuple(torques.tolist()) if applying else (0.0,) * 6
        recording.joints.append(JointRecord(stamp + 1_000_000, stamp, JOINT_NAMES, tuple(standing), (0.0,) * 6,
                                            effort))
        recording.imu.append(ImuRecord(stamp + 900_000, stamp, 'base_link', *_imu_at(t)))
        if commanding:
            recording.commands.append(CommandRecord(stamp + 1_100_000, stamp, tuple(torques.tolist())))
            last_command_ns = stamp
    recording.diagnostics.append((10 ** 9, ('driver: bus',)))
    return recording


def _failed(recording, expect) -> tuple[str, ...]:
    return evaluate(recording, expect).failed


def test_the_conforming_recording_passes_every_check(expect):
    report = evaluate(conforming(expect), expect)
    assert [check.name for check in report.checks] == list(CHECK_NAMES)
    assert all(check.status == PASS for check in report.checks), report.table()
    assert report.check('imu_gyro_units').values['gyro_over_orientation_rate'] == pytest.approx(1.0, abs=0.01)
    assert report.check('imu_gravity').values['magnitude_m_s2'] == pytest.approx(GRAVITY, abs=1e-9)
    assert report.check('watchdog').values['safe_after_s'] == pytest.approx(WATCHDOG_S, abs=PERIOD_NS / 1e9)


def test_a_gyro_in_deg_per_s_reads_57_times_the_rotation_rate(expect):
    recording = conforming(expect)
    recording.imu = [dataclasses.replace(r, angular_velocity=tuple(np.degrees(r.angular_velocity)))
                     for r in recording.imu]
    report = evaluate(recording, expect)
    assert report.failed == ('imu_gyro_units',)
    assert 'deg/s' in report.check('imu_gyro_units').reason
    assert report.check('imu_gyro_units').values['gyro_over_orientation_rate'] == pytest.approx(180 / math.pi,
                                                                                                rel=0.01)


def test_a_gyro_with_the_wrong_sign_or_axes(expect):
    flipped = conforming(expect)
    flipped.imu = [dataclasses.replace(r, angular_velocity=tuple(-np.array(r.angular_velocity))) for r in flipped.imu]
    assert _failed(flipped, expect) == ('imu_gyro_units',)
    swapped = conforming(expect)   # (x, y, z) -> (x, -y, z): the axis (1, 1, 0) becomes (1, -1, 0), orthogonal
    swapped.imu = [dataclasses.replace(r, angular_velocity=(r.angular_velocity[0], -r.angular_velocity[1],
                                                            r.angular_velocity[2])) for r in swapped.imu]
    assert _failed(swapped, expect) == ('imu_gyro_units',)


def test_gravity_in_g_or_pointing_down_or_in_another_frame(expect):
    in_g = conforming(expect)
    in_g.imu = [dataclasses.replace(r, linear_acceleration=tuple(np.array(r.linear_acceleration) / GRAVITY))
                for r in in_g.imu]
    report = evaluate(in_g, expect)
    assert report.failed == ('imu_gravity',) and 'in g instead' in report.check('imu_gravity').reason
    down = conforming(expect)
    down.imu = [dataclasses.replace(r, linear_acceleration=tuple(-np.array(r.linear_acceleration)))
                for r in down.imu]
    report = evaluate(down, expect)
    assert report.failed == ('imu_gravity',) and 'points down' in report.check('imu_gravity').reason
    sideways = conforming(expect)  # an IMU mounted with z along the body x axis
    sideways.imu = [dataclasses.replace(r, linear_acceleration=(r.linear_acceleration[2], r.linear_acceleration[1],
                                                                -r.linear_acceleration[0])) for r in sideways.imu]
    assert _failed(sideways, expect) == ('imu_gravity',)


def test_imu_frame_and_quaternion(expect):
    wrong_frame = conforming(expect)
    wrong_frame.imu = [dataclasses.replace(r, frame_id='imu_link') for r in wrong_frame.imu]
    assert _failed(wrong_frame, expect) == ('imu_frame',)
    zeros = conforming(expect)
    zeros.imu[10] = dataclasses.replace(zeros.imu[10], orientation=(0.0, 0.0, 0.0, 0.0))
    assert _failed(zeros, expect) == ('imu_quaternion',)


@pytest.mark.parametrize('names, words', [
    (JOINT_NAMES[3:] + JOINT_NAMES[:3], 'wrong order'),
    (JOINT_NAMES[:5] + ('right_ankle',), "missing ['right_knee']"),
    (JOINT_NAMES[:5] + (JOINT_NAMES[0],), "duplicated ['left_hip_frontal']"),
])
def test_joint_names(expect, names, words):
    recording = conforming(expect)
    recording.joints = [dataclasses.replace(r, names=names) for r in recording.joints]
    report = evaluate(recording, expect)
    assert 'joint_names' in report.failed and words in report.check('joint_names').reason


def test_wrong_order_with_values_following_the_names_fails_only_the_names(expect):
    """Values follow their names: the nodes (which map by name) would work, the order is still wrong."""
    recording = conforming(expect)
    order = [3, 4, 5, 0, 1, 2]
    recording.joints = [dataclasses.replace(r, names=tuple(r.names[i] for i in order),
                                            position=tuple(r.position[i] for i in order),
                                            effort=tuple(r.effort[i] for i in order)) for r in recording.joints]
    assert _failed(recording, expect) == ('joint_names',)


def test_joint_limits_and_values(expect):
    beyond = conforming(expect)
    upper = expect.position_upper[2]
    beyond.joints[5] = dataclasses.replace(beyond.joints[5], position=beyond.joints[5].position[:2] + (upper + 0.1,)
                                           + beyond.joints[5].position[3:])
    report = evaluate(beyond, expect)
    assert report.failed == ('joint_limits',) and 'left_knee' in report.check('joint_limits').reason
    no_velocity = conforming(expect)
    no_velocity.joints[7] = dataclasses.replace(no_velocity.joints[7], velocity=())
    assert _failed(no_velocity, expect) == ('joint_values',)
    nan_effort = conforming(expect)
    nan_effort.joints[0] = dataclasses.replace(nan_effort.joints[0], effort=(math.nan,) * 6)
    assert _failed(nan_effort, expect) == ('joint_values',)


def test_rate_100_hz_instead_of_500(expect):
    report = evaluate(conforming(expect, rate_hz=100.0), expect)
    assert report.failed == ('rate',)
    assert report.check('rate').values['/imu/data']['rate_hz'] == pytest.approx(100.0, rel=1e-6)


def test_rate_from_stamps_warns_when_arrivals_lag_or_cycles_are_missing(expect):
    lagging = conforming(expect)   # stamps at 500 Hz, arriving at 2/3 of that in wall time
    for records in (lagging.joints, lagging.imu):
        records[:] = [dataclasses.replace(r, received_ns=int(r.stamp_ns * 1.5)) for r in records]
    report = evaluate(lagging, expect)
    assert report.check('rate').status == 'warn' and '1.50 x slower than its stamps' in report.check('rate').reason
    gaps = conforming(expect)      # every third cycle missing: median interval still one period
    gaps.joints, gaps.imu = gaps.joints[::3] + gaps.joints[1::3], gaps.imu[::3] + gaps.imu[1::3]
    gaps.joints.sort(key=lambda r: r.stamp_ns)
    gaps.imu.sort(key=lambda r: r.stamp_ns)
    report = evaluate(gaps, expect)
    assert report.check('rate').status == 'warn' and '33% of the cycles missing' in report.check('rate').reason


def test_stamps_going_back_or_repeating(expect):
    back = conforming(expect)
    for records in (back.joints, back.imu):
        records[100] = dataclasses.replace(records[100], stamp_ns=records[100].stamp_ns - 3 * PERIOD_NS)
    report = evaluate(back, expect)
    assert report.failed == ('stamps',) and 'went back 1 times' in report.check('stamps').reason
    repeated = conforming(expect)
    for records in (repeated.joints, repeated.imu):
        records[100] = dataclasses.replace(records[100], stamp_ns=records[99].stamp_ns)
    assert _failed(repeated, expect) == ('stamps',)


def test_jitter_of_the_stamps(expect):
    """Half the samples stamped 1.5 periods late: |interval - median| = 1.5 periods at p99 > 1 period."""
    recording = conforming(expect)
    for records in (recording.joints, recording.imu):
        for index in range(1, len(records), 2):
            records[index] = dataclasses.replace(records[index], stamp_ns=records[index].stamp_ns + 1.5 * PERIOD_NS)
    assert 'jitter' in _failed(recording, expect)


def test_joint_states_and_imu_more_than_a_period_apart(expect):
    recording = conforming(expect)
    recording.imu = [dataclasses.replace(r, stamp_ns=r.stamp_ns + 3 * PERIOD_NS) for r in recording.imu]
    report = evaluate(recording, expect)
    assert report.failed == ('pairing',)
    assert report.check('pairing').values['arrival_paired_gap_median_ms'] == pytest.approx(6.0)


def test_an_imu_at_a_quarter_of_the_rate_leaves_joint_states_unpaired(expect):
    recording = conforming(expect)
    recording.imu = recording.imu[::4]
    assert 'pairing' in _failed(recording, expect)


def test_command_effort_names_a_joint_mix_up_and_a_sign(expect):
    swapped = conforming(expect)   # the driver reports left_knee's effort under left_hip_frontal and back
    swapped.joints = [dataclasses.replace(r, effort=(r.effort[2], r.effort[1], r.effort[0]) + r.effort[3:])
                      for r in swapped.joints]
    report = evaluate(swapped, expect)
    assert report.failed == ('command_effort',)
    assert 'left_hip_frontal shows the command of left_knee' in report.check('command_effort').reason
    flipped = conforming(expect)
    flipped.joints = [dataclasses.replace(r, effort=(-r.effort[0],) + r.effort[1:]) for r in flipped.joints]
    report = evaluate(flipped, expect)
    assert 'left_hip_frontal shows the command with the opposite sign' in report.check('command_effort').reason


def test_watchdog_missing_late_and_on_time(expect):
    report = evaluate(conforming(expect, watchdog_s=None), expect)
    assert report.failed == ('watchdog',) and 'no watchdog' in report.check('watchdog').reason
    late = evaluate(conforming(expect, watchdog_s=0.15), expect)
    assert late.failed == ('watchdog',) and 'later than' in late.check('watchdog').reason


def test_no_diagnostics(expect):
    recording = conforming(expect)
    recording.diagnostics.clear()
    assert _failed(recording, expect) == ('diagnostics',)


def test_topics_types_and_extra_publishers(expect):
    wrong_type = conforming(expect)
    wrong_type.publishers['/imu/data'] = [Endpoint('driver', 'sensor_msgs/msg/MagneticField', RELIABLE)]
    assert _failed(wrong_type, expect) == ('topics',)
    two = conforming(expect)
    two.publishers['/joint_states'].append(Endpoint('harpy_sim', TYPES['/joint_states'], RELIABLE))
    assert 'only the driver' in evaluate(two, expect).check('topics').reason
    controllers = conforming(expect)
    controllers.command_publishers = {'/joint_commands': ['harpy_control']}
    assert 'stop the controllers' in evaluate(controllers, expect).check('topics').reason


def test_qos_against_nodes_that_request_reliable(expect):
    reliable_nodes = dataclasses.replace(expect, node_requests=tuple(
        dataclasses.replace(request, qos=RELIABLE) for request in expect.node_requests))
    best_effort = conforming(expect)
    best_effort.publishers = {topic: [Endpoint('driver', kind, QosSpec('best_effort'))]
                              for topic, kind in TYPES.items()}
    assert _failed(best_effort, expect) == ()
    report = evaluate(best_effort, reliable_nodes)
    assert report.failed == ('qos',) and 'harpy_control' in report.check('qos').reason
    latched_commands = conforming(expect)
    latched_commands.command_subscriptions['/joint_commands'] = [
        Endpoint('driver', 'sensor_msgs/msg/JointState', QosSpec('reliable', 'transient_local'))]
    assert 'transient_local' in evaluate(latched_commands, expect).check('qos').reason


_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE, 'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE, 'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}
_LIVELINESS = {'automatic': LivelinessPolicy.AUTOMATIC, 'manual_by_topic': LivelinessPolicy.MANUAL_BY_TOPIC}


def _profile(spec: QosSpec) -> QoSProfile:
    profile = QoSProfile(depth=10, reliability=_RELIABILITY[spec.reliability],
                         durability=_DURABILITY[spec.durability], liveliness=_LIVELINESS[spec.liveliness])
    if spec.deadline_ns is not None:
        profile.deadline = Duration(nanoseconds=spec.deadline_ns)
    if spec.lease_ns is not None:
        profile.liveliness_lease_duration = Duration(nanoseconds=spec.lease_ns)
    return profile


_SPECS = [QosSpec(r, d, deadline, live, lease)
          for r, d, deadline, live, lease in itertools.product(
              _RELIABILITY, _DURABILITY, (None, 10_000_000, 50_000_000), _LIVELINESS, (None, 100_000_000))]


def test_qos_rules_agree_with_the_rmw():
    for offered, requested in itertools.product(_SPECS, repeat=2):
        compatibility, reason = qos_check_compatible(_profile(offered), _profile(requested))
        ours = qos_incompatibility(offered, requested)
        assert (compatibility != QoSCompatibility.ERROR) == (ours is None), (offered, requested, reason, ours)


def test_reference_timing_is_the_sim_nodes(model):
    from harpy_sim_node.sim_node import PARAMETERS
    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert reference_timing() == ReferenceTiming(defaults['control_rate_hz'], defaults['command_timeout'])


def test_an_empty_recording_fails_without_crashing(expect):
    report = evaluate(DriverRecording({}, {}), expect)
    assert not report.passed
    assert set(report.failed) >= {'topics', 'joint_names', 'imu_frame', 'rate', 'command_effort', 'diagnostics'}
    assert 'FAIL' in report.table()
