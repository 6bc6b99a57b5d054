"""Driver conformance checks: does a hardware driver speak the topic contract? (no ROS imports)

``harpy check-driver`` records what a driver publishes for a few seconds (the rclpy shell in
:mod:`harpy_bringup.driver_check_node`) into a :class:`DriverRecording` of plain values, and
:func:`evaluate` turns it into one :class:`Check` per item: ``pass``, ``warn`` (could not be confirmed,
or worth a look) or ``fail``, each with a reason. The expectations come from the contract's single
sources: joint order (:mod:`harpy_msgs_py.names`), limits (config/harpy.yaml), the control rate and the
watchdog's ``command_timeout`` (the reference driver's settings, config/sim_node.yaml:
:func:`reference_timing`), and the QoS the control nodes' subscriptions request (built by the shell from
:func:`harpy_msgs_py.contract.sensor_subscription_qos` with each node's ``sensor_qos``).

QoS matching follows the DDS request/offered rules: reliability, durability, deadline and liveliness
must each be offered at least as strongly as requested. The control nodes request volatile
durability, no deadline and automatic liveliness with an infinite lease: the weakest of each, which
every publisher offers. So with the default ``sensor_qos: best_effort`` every driver matches, and
the only QoS a driver can get wrong for them is reliability against nodes configured
``sensor_qos: reliable`` (the lockstep graph): a best-effort publisher then delivers nothing, with
only an "incompatible QoS" warning. The check still evaluates every policy (a future node may request
more), and also checks the other direction: the driver's command subscriptions must accept the
control node's reliable, volatile publishers (a driver that requests transient-local commands never
receives one).

Frames: the IMU orientation is base_link in a world frame with z up (REP 103/105); its linear
acceleration is the proper acceleration, +g along the world vertical expressed in base_link at rest.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from harpy_msgs_py.model import GRAVITY, HarpyModel, config_dir
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES, SIM_NODE
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.topic_names import IMU, JOINT_STATES

PASS, WARN, FAIL = 'pass', 'warn', 'fail'

RATE_TOLERANCE = 0.2
"""A topic's measured rate may differ from the control rate by this fraction (a driver on 100 Hz
instead of 500 Hz is off by 80 %; a loaded machine delays a few ticks, not a fifth of them)."""
STAMP_JITTER_FAIL_PERIODS = 1.0
"""Fail when the p99 of |stamp interval - median interval| exceeds this many periods."""
ARRIVAL_JITTER_WARN_PERIODS = 2.0
"""Warn when the p99 of |arrival interval - period| exceeds this many periods (that depends on the
checking machine too, so it only warns)."""
PAIRING_PERIODS = 1.0
"""Joint states and IMU samples must be from the same tick or at most this many periods apart."""
LIMIT_TOLERANCE_RAD = 0.05
"""Positions may exceed the model's joint limits by this much (joint stops are soft)."""
QUATERNION_TOLERANCE = 1e-3
"""|q| must be 1 within this (the converters' tolerance)."""
GRAVITY_TOLERANCE = 0.15
"""At rest |linear acceleration| must be g within this fraction."""
GRAVITY_ANGLE_DEG = 15.0
"""At rest the acceleration must point along the world vertical (from the orientation) within this."""
REST_RATE_RAD_S = 0.3
"""A sample counts as (nearly) at rest when the orientation turns slower than this."""
MOTION_RMS_RAD_S = 0.05
"""The gyro's units can be confirmed only when the orientation turns at least this fast (RMS)."""
DEG_PER_RAD = 180.0 / math.pi
COMMAND_TORQUE_FRACTION = 0.05
"""The command-path check commands this fraction of each joint's torque limit (1 N m of 20 N m)."""
COMMAND_PATTERN = (1.0, -0.8, 0.6, -0.9, 0.7, -0.5)
"""Sign and size per joint (JOINT_NAMES order): distinct values, so a reported effort that shows
another joint's command names the mix-up."""
EFFORT_TOLERANCE = 0.25
"""A reflected effort may differ from the command by this fraction of it (plus 0.02 N m)."""
EFFORT_TOLERANCE_NM = 0.02
SETTLE_S = 0.02
"""Effort is compared from this long after the first command (delivery and one driver cycle)."""
WATCHDOG_SLACK_PERIODS = 10
"""The safe state may come this many of the driver's periods after ``command_timeout`` (at least a
fifth of it): delivery latency and the driver's cycle, measured in the driver's stamps."""
CHECK_NAMES = ('topics', 'qos', 'joint_names', 'joint_limits', 'joint_values', 'imu_frame',
               'imu_quaternion', 'imu_gravity', 'imu_gyro_units', 'rate', 'jitter', 'stamps', 'pairing',
               'command_effort', 'watchdog', 'diagnostics')


@dataclass(frozen=True)
class ReferenceTiming:
    """Control rate (Hz) and watchdog timeout (s) a driver must meet."""

    control_rate_hz: float
    command_timeout_s: float


def reference_timing(path: str | Path | None = None) -> ReferenceTiming:
    """The reference driver's (the sim node's) ``control_rate_hz`` and ``command_timeout`` from its
    parameter file (default config/sim_node.yaml)."""
    params_path = Path(path) if path is not None else config_dir() / 'sim_node.yaml'
    data = yaml.safe_load(params_path.read_text())
    try:
        params = data[SIM_NODE]['ros__parameters']
        return ReferenceTiming(float(params['control_rate_hz']), float(params['command_timeout']))
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f'{params_path}: no {SIM_NODE} control_rate_hz/command_timeout: {error}') from error


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain values: reliability 'reliable'/'best_effort', durability
    'volatile'/'transient_local', deadline and liveliness lease in ns (None = infinite), liveliness
    'automatic'/'manual_by_topic'."""

    reliability: str
    durability: str = 'volatile'
    deadline_ns: int | None = None
    liveliness: str = 'automatic'
    lease_ns: int | None = None

    def describe(self) -> str:
        parts = [self.reliability, self.durability]
        if self.deadline_ns is not None:
            parts.append(f'deadline {self.deadline_ns / 1e6:g} ms')
        if self.liveliness != 'automatic' or self.lease_ns is not None:
            lease = 'inf' if self.lease_ns is None else f'{self.lease_ns / 1e6:g} ms'
            parts.append(f'liveliness {self.liveliness} lease {lease}')
        return ', '.join(parts)


_STRENGTH = {'best_effort': 0, 'reliable': 1, 'volatile': 0, 'transient_local': 1,
             'automatic': 0, 'manual_by_topic': 1}


def qos_incompatibility(offered: QosSpec, requested: QosSpec) -> str | None:
    """Why a publisher offering ``offered`` does not match a subscription requesting ``requested``
    (the DDS request/offered rules), or None when they match."""
    if _STRENGTH[offered.reliability] < _STRENGTH[requested.reliability]:
        return f'publisher offers {offered.reliability}, subscription requests {requested.reliability}'
    if _STRENGTH[offered.durability] < _STRENGTH[requested.durability]:
        return f'publisher offers {offered.durability}, subscription requests {requested.durability}'
    if requested.deadline_ns is not None and (offered.deadline_ns is None
                                              or offered.deadline_ns > requested.deadline_ns):
        return 'publisher offers a longer deadline than the subscription requests'
    if _STRENGTH[offered.liveliness] < _STRENGTH[requested.liveliness]:
        return f'publisher offers {offered.liveliness} liveliness, subscription requests {requested.liveliness}'
    if requested.lease_ns is not None and (offered.lease_ns is None or offered.lease_ns > requested.lease_ns):
        return 'publisher offers a longer liveliness lease than the subscription requests'
    return None


@dataclass(frozen=True)
class Endpoint:
    """A publisher or subscription seen on the graph: its node, type ('pkg/msg/Type') and QoS."""

    node: str
    topic_type: str
    qos: QosSpec


@dataclass(frozen=True)
class JointRecord:
    """One /joint_states message as received: wall time of arrival ns, header stamp ns, raw fields."""

    received_ns: int
    stamp_ns: int
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


@dataclass(frozen=True)
class ImuRecord:
    """One /imu/data message as received (quaternion x, y, z, w; rad/s; m/s^2)."""

    received_ns: int
    stamp_ns: int
    frame_id: str
    orientation: tuple[float, float, float, float]
    angular_velocity: tuple[float, float, float]
    linear_acceleration: tuple[float, float, float]


@dataclass(frozen=True)
class CommandRecord:
    """One joint command the checker sent: wall time ns, the joint-state stamp it answers, efforts
    N m in JOINT_NAMES order (thrust zero)."""

    sent_ns: int
    stamp_ns: int
    effort: tuple[float, ...]


@dataclass
class DriverRecording:
    """Everything the checker saw, as plain values (the input of :func:`evaluate`)."""

    publishers: dict[str, list[Endpoint]]
    """Topic name -> publishers of the sensor topics (the checker's own excluded)."""
    command_subscriptions: dict[str, list[Endpoint]]
    """Command topic name -> the driver's subscriptions to it."""
    command_publishers: dict[str, list[str]] = field(default_factory=dict)
    """Command topic name -> nodes other than the checker publishing it (controllers left running)."""
    joints: list[JointRecord] = field(default_factory=list)
    imu: list[ImuRecord] = field(default_factory=list)
    commands: list[CommandRecord] = field(default_factory=list)
    diagnostics: list[tuple[int, tuple[str, ...]]] = field(default_factory=list)
    """(arrival wall time ns, status names) of each /diagnostics message."""


@dataclass(frozen=True)
class NodeRequest:
    """A control node's subscription to a sensor topic: node name, topic, requested QoS and why."""

    node: str
    topic: str
    qos: QosSpec
    source: str


@dataclass(frozen=True)
class Expectations:
    """What a conforming driver does (see the module docstring for where each value comes from)."""

    joint_names: tuple[str, ...]
    position_lower: tuple[float, ...]
    position_upper: tuple[float, ...]
    torque_limits: tuple[float, ...]
    control_rate_hz: float
    command_timeout_s: float
    sensor_types: dict[str, str]
    """Sensor topic name -> its contract type ('sensor_msgs/msg/JointState')."""
    node_requests: tuple[NodeRequest, ...]
    command_offers: dict[str, QosSpec]
    """Command topic name -> the QoS the control node publishes it with."""
    gravity: float = GRAVITY

    @property
    def period_ns(self) -> float:
        return 1e9 / self.control_rate_hz

    def check_torques(self) -> np.ndarray:
        """The command-path check's torques, N m (JOINT_NAMES order)."""
        return (np.array(COMMAND_PATTERN) * COMMAND_TORQUE_FRACTION * np.array(self.torque_limits))


def expectations_from(model: HarpyModel, timing: ReferenceTiming, sensor_types: dict[str, str],
                      node_requests: Sequence[NodeRequest], command_offers: dict[str, QosSpec]
                      ) -> Expectations:
    """Expectations from the robot model, the reference timing and the contract's topics and QoS."""
    return Expectations(JOINT_NAMES, tuple(model.position_lower.tolist()),
                        tuple(model.position_upper.tolist()), tuple(model.torque_limits.tolist()),
                        timing.control_rate_hz, timing.command_timeout_s, dict(sensor_types),
                        tuple(node_requests), dict(command_offers))


@dataclass(frozen=True)
class Check:
    """One result: name (one of :data:`CHECK_NAMES`), status pass/warn/fail, reason, figures."""

    name: str
    status: str
    reason: str
    values: dict = field(default_factory=dict)


@dataclass(frozen=True)
class DriverReport:
    """Every check of one run."""

    checks: tuple[Check, ...]

    @property
    def passed(self) -> bool:
        """True when no check failed (warnings allowed)."""
        return all(check.status != FAIL for check in self.checks)

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(check.name for check in self.checks if check.status == FAIL)

    def check(self, name: str) -> Check:
        return next(check for check in self.checks if check.name == name)

    def table(self) -> str:
        """One line per check: name, status, reason."""
        lines = [f'{"check":<16}{"result":<8}reason']
        for check in self.checks:
            lines.append(f'{check.name:<16}{check.status.upper():<8}{check.reason}')
        verdict = 'PASS' if self.passed else f'FAIL ({", ".join(self.failed)})'
        lines.append(f'{"driver":<16}{verdict}')
        return '\n'.join(lines)

    def as_dict(self) -> dict:
        return {'passed': self.passed, 'failed': list(self.failed),
                'checks': [asdict(check) for check in self.checks]}


# ---------------------------------------------------------------------------------- the checks


def _p99(values: np.ndarray) -> float:
    return float(np.percentile(values, 99)) if len(values) else 0.0


def check_topics(recording: DriverRecording, expect: Expectations) -> Check:
    problems = []
    for topic, expected_type in expect.sensor_types.items():
        publishers = recording.publishers.get(topic, [])
        if not publishers:
            problems.append(f'{topic}: no publisher')
            continue
        wrong = [f'{p.node} publishes {p.topic_type}' for p in publishers if p.topic_type != expected_type]
        if wrong:
            problems.append(f'{topic}: expected {expected_type}, ' + '; '.join(wrong))
        if len(publishers) > 1:
            problems.append(f'{topic}: {len(publishers)} publishers ({", ".join(p.node for p in publishers)}): '
                            'only the driver may publish it')
    for topic, nodes in recording.command_publishers.items():
        if nodes:
            problems.append(f'{", ".join(nodes)} also publish {topic}: stop the controllers during the check')
    if problems:
        return Check('topics', FAIL, '; '.join(problems))
    return Check('topics', PASS, ', '.join(f'{topic} {kind} from {recording.publishers[topic][0].node}'
                                           for topic, kind in expect.sensor_types.items()))


def check_qos(recording: DriverRecording, expect: Expectations) -> Check:
    problems = []
    for request in expect.node_requests:
        for publisher in recording.publishers.get(request.topic, []):
            reason = qos_incompatibility(publisher.qos, request.qos)
            if reason:
                problems.append(f'{request.node} ({request.source}) will not receive {request.topic} '
                                f'from {publisher.node}: {reason}')
    for topic, offered in expect.command_offers.items():
        for subscription in recording.command_subscriptions.get(topic, []):
            reason = qos_incompatibility(offered, subscription.qos)
            if reason:
                problems.append(f'{subscription.node} will not receive {topic} from the control node: {reason}')
    offered = {topic: [p.qos.describe() for p in publishers]
               for topic, publishers in recording.publishers.items()}
    if problems:
        return Check('qos', FAIL, '; '.join(problems), {'offered': offered})
    if not any(recording.publishers.get(request.topic) for request in expect.node_requests):
        return Check('qos', WARN, 'no sensor publisher to compare', {'offered': offered})
    text = '; '.join(f'{topic}: {", ".join(kinds)}' for topic, kinds in offered.items() if kinds)
    return Check('qos', PASS, f'the control nodes match ({text})', {'offered': offered})


def check_joint_names(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.joints:
        return Check('joint_names', FAIL, 'no /joint_states received')
    expected = list(expect.joint_names)
    seen = sorted({record.names for record in recording.joints})
    problems = []
    for names in seen:
        names = list(names)
        duplicated = sorted({name for name in names if names.count(name) > 1})
        missing = [name for name in expected if name not in names]
        extra = [name for name in names if name not in expected]
        if duplicated:
            problems.append(f'duplicated {duplicated}')
        if missing:
            problems.append(f'missing {missing}')
        if extra:
            problems.append(f'extra {extra}')
        if not (duplicated or missing or extra) and names != expected:
            problems.append(f'wrong order {names}, the contract is {expected} (arrays such as the '
                            'ros2_control effort command rely on it)')
    if problems:
        return Check('joint_names', FAIL, '; '.join(problems))
    return Check('joint_names', PASS, 'the six contract names in contract order')


def _joint_columns(recording: DriverRecording, expect: Expectations, attribute: str) -> dict[str, np.ndarray]:
    """Per contract joint name: its values over the records that name it once with a full array."""
    columns: dict[str, list[float]] = {name: [] for name in expect.joint_names}
    for record in recording.joints:
        values = getattr(record, attribute)
        if len(values) != len(record.names):
            continue
        for name, value in zip(record.names, values):
            if name in columns and record.names.count(name) == 1:
                columns[name].append(value)
    return {name: np.array(values, dtype=float) for name, values in columns.items()}


def check_joint_limits(recording: DriverRecording, expect: Expectations) -> Check:
    positions = _joint_columns(recording, expect, 'position')
    if not any(len(values) for values in positions.values()):
        return Check('joint_limits', FAIL, 'no joint positions received')
    problems = []
    worst = {}
    for index, name in enumerate(expect.joint_names):
        values = positions[name][np.isfinite(positions[name])]
        if not len(values):
            continue
        low, high = expect.position_lower[index], expect.position_upper[index]
        worst[name] = (float(values.min()), float(values.max()))
        if values.min() < low - LIMIT_TOLERANCE_RAD or values.max() > high + LIMIT_TOLERANCE_RAD:
            problems.append(f'{name} {values.min():.3f}..{values.max():.3f} rad outside [{low}, {high}] '
                            '(units? zero offset? direction?)')
    if problems:
        return Check('joint_limits', FAIL, '; '.join(problems), {'range_rad': worst})
    return Check('joint_limits', PASS, f'every position within the model limits (+-{LIMIT_TOLERANCE_RAD} rad)',
                 {'range_rad': worst})


def check_joint_values(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.joints:
        return Check('joint_values', FAIL, 'no /joint_states received')
    problems = []
    for attribute in ('position', 'velocity', 'effort'):
        wrong_length = sum(len(getattr(r, attribute)) != len(r.names) for r in recording.joints)
        not_finite = sum(not np.all(np.isfinite(getattr(r, attribute))) for r in recording.joints)
        if wrong_length:
            problems.append(f'{attribute} missing or not one per name in {wrong_length} messages')
        if not_finite:
            problems.append(f'{attribute} not finite in {not_finite} messages')
    if problems:
        return Check('joint_values', FAIL, '; '.join(problems))
    return Check('joint_values', PASS, 'position, velocity and effort present and finite')


def check_imu_frame(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.imu:
        return Check('imu_frame', FAIL, 'no /imu/data received')
    frames = sorted({record.frame_id for record in recording.imu})
    if frames != [BASE_FRAME]:
        return Check('imu_frame', FAIL, f'frame_id {frames}, expected {BASE_FRAME!r} (mount the IMU '
                                        f'frame on the torso or rotate into {BASE_FRAME})')
    return Check('imu_frame', PASS, f'frame_id {BASE_FRAME!r}')


def _quaternions(recording: DriverRecording) -> np.ndarray:
    return np.array([record.orientation for record in recording.imu], dtype=float).reshape(-1, 4)


def check_imu_quaternion(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.imu:
        return Check('imu_quaternion', FAIL, 'no /imu/data received')
    norms = np.linalg.norm(_quaternions(recording), axis=1)
    bad = ~(np.abs(norms - 1.0) <= QUATERNION_TOLERANCE)
    if bad.any():
        return Check('imu_quaternion', FAIL, f'{int(bad.sum())} of {len(norms)} orientations are not unit '
                                             f'quaternions (norm {float(norms[bad][0]):.4f}; an IMU without '
                                             'orientation must still fill it, ROS uses all zeros only '
                                             'with covariance[0] = -1, which the estimator cannot use)')
    return Check('imu_quaternion', PASS, f'unit quaternions (|q| - 1 within {QUATERNION_TOLERANCE:g})')


def _ordered_imu(recording: DriverRecording) -> list[ImuRecord]:
    """IMU records with finite unit quaternions, in arrival order."""
    return [record for record in recording.imu
            if np.all(np.isfinite(record.orientation)) and np.all(np.isfinite(record.angular_velocity))
            and np.all(np.isfinite(record.linear_acceleration))
            and abs(np.linalg.norm(record.orientation) - 1.0) <= QUATERNION_TOLERANCE]


def orientation_rates(records: Sequence[ImuRecord], max_dt_ns: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body angular velocity (rad/s, base_link) from consecutive orientations, with the gyro reading
    averaged over each pair and the index of each pair's second sample; pairs whose stamps go back
    or are more than ``max_dt_ns`` apart are skipped. Small-angle: omega = 2 vec(q_k^-1 q_k+1) / dt."""
    rates, gyros, indices = [], [], []
    for index in range(1, len(records)):
        first, second = records[index - 1], records[index]
        dt_ns = second.stamp_ns - first.stamp_ns
        if not 0 < dt_ns <= max_dt_ns:
            continue
        relative = rotation_matrix(np.array(first.orientation)).T @ rotation_matrix(np.array(second.orientation))
        # The axis-angle vector of the relative rotation, from its skew-symmetric part.
        skew = 0.5 * np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0],
                               relative[1, 0] - relative[0, 1]])
        rates.append(skew / (dt_ns * 1e-9))
        gyros.append(0.5 * (np.array(first.angular_velocity) + np.array(second.angular_velocity)))
        indices.append(index)
    return (np.array(rates).reshape(-1, 3), np.array(gyros).reshape(-1, 3), np.array(indices, dtype=int))


def check_imu_gravity(recording: DriverRecording, expect: Expectations) -> Check:
    records = _ordered_imu(recording)
    rates, _, indices = orientation_rates(records, 5 * expect.period_ns)
    if not len(rates):
        return Check('imu_gravity', FAIL, 'no usable consecutive IMU samples')
    resting = indices[np.linalg.norm(rates, axis=1) < REST_RATE_RAD_S]
    if not len(resting):
        return Check('imu_gravity', WARN, 'the torso never came to rest: cannot compare with g')
    accel = np.array([records[i].linear_acceleration for i in resting])
    up_body = np.array([rotation_matrix(np.array(records[i].orientation))[2, :] for i in resting])
    magnitude = float(np.median(np.linalg.norm(accel, axis=1)))
    cosines = np.sum(accel * up_body, axis=1) / np.maximum(np.linalg.norm(accel, axis=1), 1e-9)
    angle = float(np.degrees(np.arccos(np.clip(np.median(cosines), -1.0, 1.0))))
    values = {'magnitude_m_s2': magnitude, 'angle_from_up_deg': angle, 'rest_samples': int(len(resting))}
    if abs(magnitude - expect.gravity) > GRAVITY_TOLERANCE * expect.gravity:
        hint = ' (in g instead of m/s^2?)' if abs(magnitude - 1.0) < 0.2 else ''
        return Check('imu_gravity', FAIL, f'at rest |a| = {magnitude:.2f} m/s^2, expected g = '
                                          f'{expect.gravity:.2f}{hint}', values)
    if angle > 180.0 - GRAVITY_ANGLE_DEG:
        return Check('imu_gravity', FAIL, f'at rest the acceleration points down ({angle:.0f} deg from up): '
                                          'gravity, not the proper acceleration (sign)', values)
    if angle > GRAVITY_ANGLE_DEG:
        return Check('imu_gravity', FAIL, f'at rest the acceleration is {angle:.0f} deg from the vertical the '
                                          'orientation gives (IMU axes not base_link?)', values)
    return Check('imu_gravity', PASS, f'at rest |a| = {magnitude:.2f} m/s^2, {angle:.1f} deg from up', values)


def check_imu_gyro_units(recording: DriverRecording, expect: Expectations) -> Check:
    rates, gyros, _ = orientation_rates(_ordered_imu(recording), 5 * expect.period_ns)
    if not len(rates):
        return Check('imu_gyro_units', FAIL, 'no usable consecutive IMU samples')
    motion = float(np.sqrt(np.mean(np.sum(rates * rates, axis=1))))
    if motion < MOTION_RMS_RAD_S:
        peak = float(np.abs(gyros).max())
        if peak > 1.0:
            return Check('imu_gyro_units', FAIL, f'the orientation is still but the gyro reads up to {peak:.2f}: '
                                                 'deg/s, or a large bias', {'motion_rms_rad_s': motion})
        return Check('imu_gyro_units', WARN, f'the torso turned too little ({motion:.3f} rad/s RMS) to confirm '
                                             'rad/s: sway it by hand and run again', {'motion_rms_rad_s': motion})
    scale = float(np.sum(gyros * rates) / np.sum(rates * rates))
    residual = float(np.sqrt(np.mean(np.sum((gyros - scale * rates) ** 2, axis=1))) / (abs(scale) * motion))
    values = {'gyro_over_orientation_rate': scale, 'residual': residual, 'motion_rms_rad_s': motion}
    if 0.6 * DEG_PER_RAD < scale < 1.4 * DEG_PER_RAD:
        return Check('imu_gyro_units', FAIL, f'the gyro reads {scale:.1f} x the rotation rate: deg/s '
                                             'instead of rad/s', values)
    if not 0.7 < scale < 1.4:
        return Check('imu_gyro_units', FAIL, f'the gyro reads {scale:.2f} x the rotation rate the orientation '
                                             'gives (units, sign or frame)', values)
    if residual > 0.5:
        return Check('imu_gyro_units', FAIL, f'the gyro does not follow the orientation (residual {residual:.2f}): '
                                             'axes not base_link, or a world-frame rate', values)
    return Check('imu_gyro_units', PASS, f'rad/s: the gyro reads {scale:.2f} x the rotation rate of the '
                                         'orientation', values)


def _stamps(records) -> np.ndarray:
    return np.array([record.stamp_ns for record in records], dtype=np.int64)


def _arrivals(records) -> np.ndarray:
    return np.array([record.received_ns for record in records], dtype=np.int64)


def check_rate(recording: DriverRecording, expect: Expectations) -> Check:
    """The driver's rate from its stamps (the median interval: immune to this machine's load and to
    lost messages), judged against the control rate; it warns when the messages arrive slower in wall
    time than their stamps advance, or cycles are missing (the driver falls behind real time or skips cycles, or
    the checking machine dropped them: run it again on an idle machine to tell)."""
    values, problems, warnings = {}, [], []
    for topic, records in ((JOINT_STATES.name, recording.joints), (IMU.name, recording.imu)):
        stamps, arrivals = np.unique(_stamps(records)), _arrivals(records)
        if len(stamps) < 3:
            problems.append(f'{topic}: {len(records)} messages')
            continue
        rate = 1e9 / float(np.median(np.diff(stamps)))
        stamp_span = float(stamps[-1] - stamps[0])
        slowdown = float(arrivals.max() - arrivals.min()) / stamp_span
        delivered = (len(stamps) - 1) / (stamp_span / expect.period_ns)
        values[topic] = {'rate_hz': rate, 'wall_per_stamp_time': slowdown, 'delivered_fraction': delivered}
        if abs(rate - expect.control_rate_hz) > RATE_TOLERANCE * expect.control_rate_hz:
            problems.append(f'{topic} at {rate:.0f} Hz, expected {expect.control_rate_hz:g} Hz')
        elif slowdown > 1.0 / (1.0 - RATE_TOLERANCE):
            warnings.append(f'{topic} arrives {slowdown:.2f} x slower than its stamps advance (the driver falls '
                            'behind real time, or this machine is loaded)')
        elif delivered < 1.0 - RATE_TOLERANCE:
            warnings.append(f'{topic}: {1.0 - delivered:.0%} of the cycles missing (skipped by the driver, '
                            'or dropped on a loaded machine)')
    if problems:
        return Check('rate', FAIL, '; '.join(problems), values)
    if warnings:
        return Check('rate', WARN, '; '.join(warnings), values)
    return Check('rate', PASS, ', '.join(f'{topic} {v["rate_hz"]:.0f} Hz' for topic, v in values.items())
                 + f' (expected {expect.control_rate_hz:g} +- {RATE_TOLERANCE:.0%})', values)


def check_jitter(recording: DriverRecording, expect: Expectations) -> Check:
    period = expect.period_ns
    values, problems, warnings = {}, [], []
    for topic, records in ((JOINT_STATES.name, recording.joints), (IMU.name, recording.imu)):
        steps = np.diff(_stamps(records)).astype(float)
        # Judged on the forward-going stamps: a step back, and the jump forward right after it, are
        # the stamps check's.
        after_back = np.concatenate(([False], steps[:-1] < 0))
        steps = steps[(steps > 0) & ~after_back]
        arrivals = np.diff(_arrivals(records)).astype(float)
        if len(steps) < 2:
            continue
        median = float(np.median(steps))
        stamp_jitter = _p99(np.abs(steps - median))
        arrival_jitter = _p99(np.abs(arrivals - median))
        values[topic] = {'stamp_step_median_ms': median / 1e6, 'stamp_jitter_p99_ms': stamp_jitter / 1e6,
                         'arrival_jitter_p99_ms': arrival_jitter / 1e6}
        if stamp_jitter > STAMP_JITTER_FAIL_PERIODS * period:
            problems.append(f'{topic} stamp jitter p99 {stamp_jitter / 1e6:.2f} ms > '
                            f'{STAMP_JITTER_FAIL_PERIODS * period / 1e6:.1f} ms')
        elif arrival_jitter > ARRIVAL_JITTER_WARN_PERIODS * period:
            warnings.append(f'{topic} arrival jitter p99 {arrival_jitter / 1e6:.2f} ms (this machine\'s load '
                            'counts too)')
    if not values:
        return Check('jitter', FAIL, 'too few messages to measure')
    summary = ', '.join(f'{topic} p99 stamps {v["stamp_jitter_p99_ms"]:.2f} ms, arrivals '
                        f'{v["arrival_jitter_p99_ms"]:.2f} ms' for topic, v in values.items())
    if problems:
        return Check('jitter', FAIL, '; '.join(problems), values)
    if warnings:
        return Check('jitter', WARN, '; '.join(warnings), values)
    return Check('jitter', PASS, summary, values)


def check_stamps(recording: DriverRecording, expect: Expectations) -> Check:
    problems, values = [], {}
    for topic, records in ((JOINT_STATES.name, recording.joints), (IMU.name, recording.imu)):
        steps = np.diff(_stamps(records))
        back, repeated = int((steps < 0).sum()), int((steps == 0).sum())
        values[topic] = {'back': back, 'repeated': repeated}
        if back:
            problems.append(f'{topic} stamps went back {back} times (by up to {-steps.min() / 1e6:.2f} ms)')
        if repeated:
            problems.append(f'{topic} repeated a stamp {repeated} times')
    if problems:
        return Check('stamps', FAIL, '; '.join(problems), values)
    return Check('stamps', PASS, 'stamps only go forward', values)


def _nearest(sorted_values: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Index into ``sorted_values`` of the entry nearest to each of ``values``."""
    right = np.clip(np.searchsorted(sorted_values, values), 0, len(sorted_values) - 1)
    left = np.maximum(right - 1, 0)
    return np.where(np.abs(values - sorted_values[left]) <= np.abs(values - sorted_values[right]), left, right)


def check_pairing(recording: DriverRecording, expect: Expectations) -> Check:
    """Two figures: the stamp gap between each joint state and the IMU sample that arrived nearest in
    time (median: a systematic offset, e.g. the IMU stamped on another clock or a tick late), and to the
    IMU sample nearest in stamp (p99: joint states without an IMU sample of their tick)."""
    if not recording.joints or not recording.imu:
        return Check('pairing', FAIL, 'needs both /joint_states and /imu/data')
    joints = _stamps(recording.joints)
    order = np.argsort(_arrivals(recording.imu), kind='stable')
    imu_arrivals, imu_by_arrival = _arrivals(recording.imu)[order], _stamps(recording.imu)[order]
    arrival_gap = float(np.median(np.abs(joints - imu_by_arrival[_nearest(imu_arrivals, _arrivals(recording.joints))])))
    imu_stamps = np.sort(_stamps(recording.imu))
    stamp_gap = _p99(np.abs(joints - imu_stamps[_nearest(imu_stamps, joints)]).astype(float))
    values = {'arrival_paired_gap_median_ms': arrival_gap / 1e6, 'nearest_stamp_gap_p99_ms': stamp_gap / 1e6}
    limit = PAIRING_PERIODS * expect.period_ns
    if arrival_gap > limit:
        return Check('pairing', FAIL, f'joint states and the IMU samples arriving with them are stamped '
                                      f'{arrival_gap / 1e6:.2f} ms apart (median), more than one period: stamp '
                                      'both with the time of one bus cycle', values)
    if stamp_gap > limit:
        return Check('pairing', FAIL, f'{stamp_gap / 1e6:.2f} ms (p99) from a joint state to the nearest IMU '
                                      'stamp: IMU samples missing', values)
    return Check('pairing', PASS, f'joint states and IMU {arrival_gap / 1e6:.2f} ms apart (median of arrival '
                                  f'pairs), {stamp_gap / 1e6:.2f} ms to the nearest stamp (p99)', values)


def _reflected(effort: np.ndarray, torques: np.ndarray) -> np.ndarray:
    return np.abs(effort - torques) <= EFFORT_TOLERANCE * np.abs(torques) + EFFORT_TOLERANCE_NM


def _effort_matrix(records: Sequence[JointRecord], names: Sequence[str]) -> np.ndarray:
    """(N, 6) efforts in contract order (NaN where a record does not name a joint once)."""
    rows = []
    for record in records:
        row = np.full(len(names), np.nan)
        if len(record.effort) == len(record.names):
            for index, name in enumerate(names):
                if record.names.count(name) == 1:
                    row[index] = record.effort[record.names.index(name)]
        rows.append(row)
    return np.array(rows).reshape(-1, len(names))


def check_command_effort(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.commands:
        return Check('command_effort', FAIL, 'no command was sent (no joint states to answer)')
    torques = expect.check_torques()
    first_ns, last_ns = recording.commands[0].stamp_ns, recording.commands[-1].stamp_ns
    window = [r for r in recording.joints if first_ns + SETTLE_S * 1e9 <= r.stamp_ns <= last_ns]
    if not window:
        return Check('command_effort', FAIL, 'no joint states while commanding')
    columns = _effort_matrix(window, expect.joint_names).T
    effort = np.array([np.median(column[np.isfinite(column)]) if np.isfinite(column).any() else np.nan
                       for column in columns])
    values = {'commanded_nm': torques.tolist(), 'reported_nm': effort.tolist()}
    ok = _reflected(effort, torques)
    if ok.all():
        return Check('command_effort', PASS, f'effort follows a {np.abs(torques).max():.2f} N m command on '
                                             'every joint (zero thrust)', values)
    problems = []
    for index in np.flatnonzero(~ok):
        name = expect.joint_names[index]
        if not np.isfinite(effort[index]):
            problems.append(f'{name}: no effort')
            continue
        others = [j for j in range(len(torques))
                  if j != index and _reflected(np.array([effort[index]]), torques[j:j + 1])[0]]
        if _reflected(np.array([-effort[index]]), torques[index:index + 1])[0]:
            problems.append(f'{name} shows the command with the opposite sign (direction convention)')
        elif others:
            closest = min(others, key=lambda j: abs(effort[index] - torques[j]))
            problems.append(f'{name} shows the command of {expect.joint_names[closest]} (joint mapping)')
        else:
            problems.append(f'{name} {effort[index]:+.3f} N m for {torques[index]:+.3f} commanded')
    return Check('command_effort', FAIL, 'effort does not follow the command: ' + '; '.join(problems), values)


def check_watchdog(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.commands:
        return Check('watchdog', FAIL, 'no command was sent')
    torques = expect.check_torques()
    last_ns = recording.commands[-1].stamp_ns
    after = [r for r in recording.joints if r.stamp_ns > last_ns]
    timeout_ns = expect.command_timeout_s * 1e9
    # Slack in the driver's own period (a slow driver reacts in its steps: that is the rate check's).
    steps = np.diff(np.unique(_stamps(recording.joints)))
    period_ns = max(expect.period_ns, float(np.median(steps))) if len(steps) else expect.period_ns
    limit_ns = timeout_ns + max(WATCHDOG_SLACK_PERIODS * period_ns, 0.2 * timeout_ns)
    if not after or after[-1].stamp_ns - last_ns < limit_ns:
        return Check('watchdog', FAIL, f'too short a recording after the last command to see the safe state '
                                       f'(needs {limit_ns / 1e9:.3f} s)')
    efforts = _effort_matrix(after, expect.joint_names)
    safe = ~np.all(_reflected(efforts, torques), axis=1)
    values = {'command_timeout_s': expect.command_timeout_s}
    if not safe[-1]:
        span = (after[-1].stamp_ns - last_ns) / 1e9
        return Check('watchdog', FAIL, f'no watchdog: the last command still applies {span:.2f} s after commands '
                                       f'stopped (command_timeout {expect.command_timeout_s:g} s)', values)
    # The last entry into the safe state (a command delivered late may take the driver out of it once
    # more: that is not the watchdog's fault).
    applying = np.flatnonzero(~safe)
    entered = int(applying[-1]) + 1 if len(applying) else 0
    delay_ns = after[entered].stamp_ns - last_ns
    values['safe_after_s'] = delay_ns / 1e9
    if delay_ns > limit_ns:
        return Check('watchdog', FAIL, f'safe state {delay_ns / 1e6:.1f} ms after the last command, later than '
                                       f'command_timeout {expect.command_timeout_s * 1e3:g} ms', values)
    return Check('watchdog', PASS, f'safe state {delay_ns / 1e6:.1f} ms after the last command '
                                   f'(command_timeout {expect.command_timeout_s * 1e3:g} ms)', values)


def check_diagnostics(recording: DriverRecording, expect: Expectations) -> Check:
    if not recording.diagnostics:
        return Check('diagnostics', FAIL, 'no /diagnostics received: report the driver\'s state (watchdog, '
                                          'bus errors, rejected commands) there')
    names = sorted({name for _, statuses in recording.diagnostics for name in statuses})
    return Check('diagnostics', PASS, f'{len(recording.diagnostics)} /diagnostics messages ({", ".join(names)})')


_CHECKS = (check_topics, check_qos, check_joint_names, check_joint_limits, check_joint_values, check_imu_frame,
           check_imu_quaternion, check_imu_gravity, check_imu_gyro_units, check_rate, check_jitter, check_stamps,
           check_pairing, check_command_effort, check_watchdog, check_diagnostics)


def evaluate(recording: DriverRecording, expect: Expectations) -> DriverReport:
    """Every check of :data:`CHECK_NAMES` on ``recording``."""
    return DriverReport(tuple(check(recording, expect) for check in _CHECKS))
