"""ROS 2 shell around :class:`harpy_leg_control.estimator.StateEstimator` (node ``harpy_state_estimator``).

Subscribes /imu/data, /joint_states and /gait/stance_foot; publishes /state_estimate/odom (odom ->
base_link; the leg controller's input) and then /state_estimate/com (odom -> com; the planner's),
stamped with the joint-state stamp, as raw CDR
(:mod:`harpy_msgs_py.wire`). Pairing is :class:`harpy_msgs_py.synchronizer.StampSynchronizer`,
triggered by the joint states: with ``lockstep: true`` one estimate per tick, once the IMU sample and
the joint state of the same stamp have both arrived (in either order); with ``lockstep: false`` (the
default: hardware) every joint state is estimated at once with the latest IMU sample, unless that is
older than ``max_imu_age_s`` (stale: counted, no estimate). The latest stance foot received is used.
A complete tick older than the last one means time restarted (sim reset): the estimator starts again
from it. The sensors are subscribed with the ``sensor_qos`` reliability (best effort matches every
driver). Malformed messages are rejected, counted per topic and reason, and reported on
/diagnostics, as are the synchroniser's drops and the contact-foot updates the slip gate released
(``slipping_foot_updates``). Never uses /sim/... topics.

Parameters (config/state_estimator_node.yaml): the settings of
:class:`~harpy_leg_control.estimator.EstimatorConfig` (changeable at run time; a bad value is
refused with the reason); ``lockstep``, ``sensor_qos``, ``max_imu_age_s``, ``diagnostics_period_s``
and ``max_pending`` (read only).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import fields, replace
from typing import Any, Sequence

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from harpy_msgs_py import contract
from harpy_msgs_py import wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   stance_foot_from_msg)
from harpy_msgs_py.diagnostic_keys import counter_values, rejection_key, rejection_values
from harpy_msgs_py.log_throttle import REPEAT_LOG_PERIOD_S, LogThrottle
from harpy_msgs_py.model import HarpyModel, load_model
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ESTIMATOR_NODE, ODOM_FRAME
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, declare_parameters
from harpy_msgs_py.synchronizer import Match, StampSynchronizer, synchronized_callback
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.work_timing import ANSWER, CORE, WorkTiming

from harpy_leg_control.estimator import EstimatorConfig, StateEstimator

_DESCRIPTIONS = {
    'accel_noise_density': 'IMU acceleration noise density, m/s^2/sqrt(Hz)',
    'base_position_noise_density': 'base position process noise density, m/sqrt(s)',
    'stance_foot_noise_density': 'contact foot process noise density (slip), m/sqrt(s)',
    'swing_foot_noise_density': 'swing foot process noise density, m/sqrt(s)',
    'foot_position_noise': 'leg odometry relative foot position noise (std), m',
    'foot_velocity_noise': 'leg odometry base velocity noise (std), m/s',
    'foot_height_noise': 'contact foot height above ground noise (std), m',
    'contact_height_tolerance_m': ('without a gait stance foot: feet within this of the lowest are in '
                                   'contact, m'),
    'initial_position_std': 'initial base position uncertainty (std), m',
    'initial_velocity_std': 'initial base velocity uncertainty (std), m/s',
    'rolling_feet': 'contact feet roll without slipping (false: foot centres held fixed)',
    'gyro_bias_time_constant_s': 'averaging time of the gyro bias estimate (from the IMU orientation), s',
    'slip_gate': ('slip-aware leg odometry: a contact foot failing the no-slip test is released like a '
                  'swing foot for that update (false: every contact foot is trusted)'),
    'slip_gate_threshold': ('no-slip test: d^2 = y^T S^-1 y of a contact foot\'s three velocity rows above '
                            'this is a slide (dimensionless; 16.27 = chi-square 3 dof, 99.9 %)'),
}
_DEFAULTS = EstimatorConfig()
ESTIMATOR_PARAMETERS: tuple[str, ...] = tuple(field.name for field in fields(EstimatorConfig))


def _spec(name: str) -> ParamSpec:
    default = getattr(_DEFAULTS, name)
    if isinstance(default, bool):
        return ParamSpec(name, default, _DESCRIPTIONS[name])
    return ParamSpec(name, float(default), _DESCRIPTIONS[name], minimum=1e-9, maximum=100.0)


PARAMETERS: tuple[ParamSpec, ...] = tuple(_spec(name) for name in ESTIMATOR_PARAMETERS) + (
    ParamSpec('lockstep', False, 'estimate once the IMU sample and joint state of one stamp are here; '
              'false: each joint state with the latest IMU sample', read_only=True),
    ParamSpec('sensor_qos', 'best_effort', 'reliability of the /joint_states and /imu/data subscriptions '
              '(best_effort matches reliable and best-effort drivers)',
              choices=tuple(contract.SENSOR_RELIABILITY), read_only=True),
    ParamSpec('max_imu_age_s', 0.02, 'realtime: an IMU sample older than this (against the joint state '
              'stamp) is stale, s', minimum=0.0, maximum=10.0, read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'period of the /diagnostics report, steady (wall) time, s',
              minimum=0.01, maximum=60.0, read_only=True),
    ParamSpec('max_pending', 50, 'unpaired samples kept per sensor while waiting for the partner',
              minimum=1, maximum=10000, read_only=True),
)


def _config_from(values: dict[str, Any]) -> EstimatorConfig:
    return EstimatorConfig(**{name: values[name] if isinstance(values[name], bool) else float(values[name])
                              for name in ESTIMATOR_PARAMETERS})


class StateEstimatorNode(Node):
    """The ``harpy_state_estimator`` node; ``node_kwargs`` go to rclpy's Node (context,
    parameter_overrides, ...), ``model`` defaults to config/harpy.yaml."""

    def __init__(self, model: HarpyModel | None = None, **node_kwargs: Any) -> None:
        super().__init__(ESTIMATOR_NODE, **node_kwargs)
        self._values = declare_parameters(self, PARAMETERS, check=self._check_parameters,
                                          apply=self._apply_parameters)
        self._estimator = StateEstimator(model if model is not None else load_model(),
                                         _config_from(self._values))
        values = self._values
        self._sync = StampSynchronizer(
            ('joints', 'imu'), trigger='joints', mode='exact' if values['lockstep'] else 'latest',
            max_pending=int(values['max_pending']), max_age_ns=round(values['max_imu_age_s'] * 1e9))
        self._stance_foot: str | None = None
        self._estimates = 0
        self._rejected: Counter[str] = Counter()
        self._reject_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self._update_seconds = 0.0
        self._timing = WorkTiming((CORE, ANSWER))
        self._last_answer: tuple[bytes, bytes] | None = None     # odom and com of the last estimate
        self.repeated_answers = 0

        self._odom_pub = contract.STATE_ESTIMATE.publisher(self)
        self._com_pub = contract.COM_ESTIMATE.publisher(self)
        self._diag_pub = contract.DIAGNOSTICS.publisher(self)
        # The stance foot first: rclpy's executors take ready subscriptions in creation order, so a
        # stance change waiting together with the next tick's sensors is applied before they are.
        contract.STANCE_FOOT.subscribe(self, self._on_stance_foot)
        sensor_qos = contract.per_tick_qos(contract.sensor_subscription_qos(values['sensor_qos']),
                                           bool(values['lockstep']))
        contract.IMU.subscribe(self, self._make_callback(contract.IMU.name, 'imu', wire.decode_imu),
                               qos=sensor_qos, raw=True)
        contract.JOINT_STATES.subscribe(
            self, self._make_callback(contract.JOINT_STATES.name, 'joints', wire.decode_joint_state),
            qos=sensor_qos, raw=True)
        self.create_timer(float(values['diagnostics_period_s']), self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def estimator(self) -> StateEstimator:
        """The pure core this node runs."""
        return self._estimator

    # ------------------------------------------------------------ parameters

    @staticmethod
    def _check_parameters(values: dict[str, Any]) -> str | None:
        """Why the estimator would refuse these values, or None (no side effects)."""
        try:
            _config_from(values)
        except ValueError as error:
            return str(error)
        return None

    def _apply_parameters(self, values: dict[str, Any]) -> None:
        """Reconfigure the estimator with accepted values."""
        self._estimator.configure(_config_from(values))

    # ------------------------------------------------------------ inputs

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        self._rejected[rejection_key(topic, reason)] += 1
        if self._reject_log.ready(time.monotonic()):
            self.get_logger().warning(f'rejected {topic}: {detail}')

    def _make_callback(self, topic: str, name: str, decode):
        def reject(error: ValueError) -> None:
            self._reject(topic, getattr(error, 'reason', 'invalid'), str(error))
        return synchronized_callback(self._sync, name, decode, self._estimate, reject,
                                     on_repeat=self._repeat_answer, timing=self._timing)

    def _repeat_answer(self) -> None:
        """Lockstep: the sim sent the last tick again (its answer was lost): send the estimate again."""
        if self._last_answer is None:
            return
        self.repeated_answers += 1
        odom, com = self._last_answer
        self._odom_pub.publish(odom)
        self._com_pub.publish(com)

    def _on_stance_foot(self, msg) -> None:
        try:
            self._stance_foot = stance_foot_from_msg(msg).foot
        except MessageValidationError as error:
            self._reject(contract.STANCE_FOOT.name, error.reason, str(error))

    def _estimate(self, match: Match) -> None:
        if match.restarted:
            # A complete tick older than the last one: time restarted (e.g. the sim was reset).
            self.get_logger().info(f'sensor time went back to {match.stamp_ns} ns: '
                                   'estimator reset, stance foot forgotten')
            self._estimator.reset()
            self._stance_foot = None
        samples = match.samples
        imu = samples['imu']
        reading_stamp_ns = imu.stamp_ns
        if imu.stamp_ns != match.stamp_ns:
            # Realtime: the latest IMU reading, held until the joint state's time. The core takes
            # its time from the IMU stamp, so without this a joint state paired with an IMU sample
            # already used would not be estimated (the core repeats its previous output) and the
            # estimate would carry the IMU's stamp instead of the joint state's.
            imu = replace(imu, stamp_ns=match.stamp_ns)
        start = time.perf_counter()
        try:
            output = self._estimator.update(imu, samples['joints'], self._stance_foot, reading_stamp_ns)
        except ValueError as error:
            self._reject('estimator', 'invalid_input', str(error))
            return
        answer_start = time.perf_counter()
        self._update_seconds = answer_start - start
        self._estimates += 1
        pose_covariance, twist_covariance = _covariances(output.covariance,
                                                         rotation_matrix(output.base.orientation))
        odom = wire.encode_odometry(output.base, ODOM_FRAME, BASE_FRAME, pose_covariance, twist_covariance)
        self._odom_pub.publish(odom)
        # The CoM estimate after the odometry is out: the leg controller's command waits only for the
        # odometry (it computes the CoM itself), the planner's plan for this.
        com = wire.encode_odometry(output.com, ODOM_FRAME, COM_FRAME)
        self._com_pub.publish(com)
        self._last_answer = (odom, com)
        timing = self._timing
        timing.add(CORE, self._update_seconds)
        timing.add(ANSWER, time.perf_counter() - answer_start)
        timing.tick()

    # ------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        rejected_total = sum(self._rejected.values())
        output = self._estimator.last_output
        values: dict[str, object] = {
            'estimates': self._estimates,
            'repeated_answers': self.repeated_answers,
            'time_resets': self._sync.restarts,
            'last_stamp_ns': self._sync.last_stamp_ns if self._sync.last_stamp_ns is not None else 'none',
            'stance_foot': self._stance_foot or 'unknown (from kinematics)',
            'contact_left': output.contact[0] if output else 'none',
            'contact_right': output.contact[1] if output else 'none',
            'update_time_us': self._update_seconds * 1e6,
            'gyro_bias_rad_s': (' '.join(f'{value:.6f}' for value in output.gyro_bias) if output
                                else 'none'),
            'slipping_foot_updates': self._estimator.slipping_foot_updates,
            **self._timing.diagnostic_values(),
        }
        values.update(counter_values('pending', self._sync.pending_counts()))
        values.update(rejection_values(self._rejected))
        values.update(counter_values('sync', self._sync.counters))
        level = 'warn' if rejected_total else 'ok'
        message = f'{rejected_total} inputs rejected' if rejected_total else 'ok'
        status = diagnostic_status(f'{ESTIMATOR_NODE}: estimate', 'harpy', level, message, values)
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def _covariances(covariance: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose and twist covariances (36,) of the Odometry message from the filter's: position (odom)
    and linear velocity (base_link, as the twist is); orientation and angular rates are the IMU's
    and stay 0 (not estimated)."""
    pose = np.zeros((6, 6))
    pose[:3, :3] = covariance[:3, :3]
    twist = np.zeros((6, 6))
    twist[:3, :3] = rotation.T @ covariance[3:6, 3:6] @ rotation
    return pose.reshape(-1), twist.reshape(-1)


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``harpy-state-estimator`` (``ros2 run harpy_leg_control
    harpy-state-estimator``)."""
    return run_node(StateEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
