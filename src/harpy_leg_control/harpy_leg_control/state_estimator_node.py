"""ROS 2 shell around :class:`harpy_leg_control.estimator.StateEstimator` (node ``harpy_state_estimator``).

Subscribes /imu/data, /joint_states and /gait/stance_foot; publishes /state_estimate/odom (odom ->
base_link) and /state_estimate/com (odom -> com), stamped with the sensor stamp. Lockstep: one estimate
per tick, computed when the IMU sample and the joint state with the same stamp have both arrived (in
either order), with the latest stance foot received. A repeated tick is dropped; a complete tick
older than the last one means time restarted (sim reset): the estimator starts again from it.
Malformed messages are rejected, counted per topic and reason, and reported on /diagnostics.
Never uses /sim/... topics.

Parameters (config/state_estimator_node.yaml): the settings of
:class:`~harpy_leg_control.estimator.EstimatorConfig` (changeable at run time; a bad value is
refused with the reason), ``diagnostics_period_s`` and ``max_pending`` (read only).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import fields
from typing import Any, Sequence

import numpy as np
from rclpy.node import Node

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   imu_from_msg, joint_state_from_msg, odometry_to_msg,
                                   stance_foot_from_msg)
from harpy_msgs_py.model import HarpyModel, load_model
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ESTIMATOR_NODE, ODOM_FRAME
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, declare_parameters
from harpy_msgs_py.samples import ImuSample, JointStateSample
from harpy_msgs_py.spatial import rotation_matrix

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
}
_DEFAULTS = EstimatorConfig()
ESTIMATOR_PARAMETERS: tuple[str, ...] = tuple(field.name for field in fields(EstimatorConfig))


def _spec(name: str) -> ParamSpec:
    default = getattr(_DEFAULTS, name)
    if isinstance(default, bool):
        return ParamSpec(name, default, _DESCRIPTIONS[name])
    return ParamSpec(name, float(default), _DESCRIPTIONS[name], minimum=1e-9, maximum=100.0)


PARAMETERS: tuple[ParamSpec, ...] = tuple(_spec(name) for name in ESTIMATOR_PARAMETERS) + (
    ParamSpec('diagnostics_period_s', 0.5, 'period of the /diagnostics report, s',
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
        self._values = declare_parameters(self, PARAMETERS, on_change=self._on_parameters)
        self._estimator = StateEstimator(model if model is not None else load_model(),
                                         _config_from(self._values))
        self._max_pending = int(self._values['max_pending'])
        self._pending_imu: dict[int, ImuSample] = {}
        self._pending_joints: dict[int, JointStateSample] = {}
        self._stance_foot: str | None = None
        self._last_stamp: int | None = None
        self._estimates = 0
        self._time_resets = 0
        self._rejected: Counter[str] = Counter()
        self._update_seconds = 0.0

        self._odom_pub = contract.STATE_ESTIMATE.publisher(self)
        self._com_pub = contract.COM_ESTIMATE.publisher(self)
        self._diag_pub = contract.DIAGNOSTICS.publisher(self)
        # The stance foot first: rclpy's executors take ready subscriptions in creation order, so a
        # stance change waiting together with the next tick's sensors is applied before they are.
        contract.STANCE_FOOT.subscribe(self, self._on_stance_foot)
        contract.IMU.subscribe(self, self._on_imu)
        contract.JOINT_STATES.subscribe(self, self._on_joint_states)
        self.create_timer(float(self._values['diagnostics_period_s']), self._publish_diagnostics)

    @property
    def estimator(self) -> StateEstimator:
        """The pure core this node runs."""
        return self._estimator

    # ------------------------------------------------------------ parameters

    def _on_parameters(self, values: dict[str, Any]) -> str | None:
        try:
            config = _config_from(values)
        except ValueError as error:
            return str(error)
        if hasattr(self, '_estimator'):
            self._estimator.configure(config)
        return None

    # ------------------------------------------------------------ inputs

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        self._rejected[f'{topic}/{reason}'] += 1
        self.get_logger().warning(f'rejected {topic}: {detail}', throttle_duration_sec=1.0)

    def _on_imu(self, msg) -> None:
        try:
            sample = imu_from_msg(msg)
        except MessageValidationError as error:
            self._reject(contract.IMU.name, error.reason, str(error))
            return
        self._arrive(sample.stamp_ns, sample, self._pending_imu)

    def _on_joint_states(self, msg) -> None:
        try:
            sample = joint_state_from_msg(msg)
        except MessageValidationError as error:
            self._reject(contract.JOINT_STATES.name, error.reason, str(error))
            return
        self._arrive(sample.stamp_ns, sample, self._pending_joints)

    def _on_stance_foot(self, msg) -> None:
        try:
            self._stance_foot = stance_foot_from_msg(msg).foot
        except MessageValidationError as error:
            self._reject(contract.STANCE_FOOT.name, error.reason, str(error))

    def _arrive(self, stamp: int, sample, pending: dict) -> None:
        """Store a validated sample; estimate once both samples of its stamp are here."""
        pending[stamp] = sample
        if len(pending) > self._max_pending:
            del pending[min(pending)]
            self._rejected['sensors/unpaired_dropped'] += 1
        if stamp in self._pending_imu and stamp in self._pending_joints:
            self._estimate(stamp)

    def _estimate(self, stamp: int) -> None:
        imu = self._pending_imu.pop(stamp)
        joints = self._pending_joints.pop(stamp)
        if self._last_stamp is not None and stamp == self._last_stamp:
            self._rejected['sensors/repeated_stamp'] += 1
            return
        if self._last_stamp is not None and stamp < self._last_stamp:
            # A complete tick older than the last one: time restarted (e.g. the sim was reset).
            self.get_logger().info(f'sensor time went back from {self._last_stamp} to {stamp} ns: '
                                   'estimator reset, stance foot forgotten')
            self._time_resets += 1
            self._estimator.reset()
            self._stance_foot = None
            self._pending_imu.clear()
            self._pending_joints.clear()
        for pending in (self._pending_imu, self._pending_joints):
            for old in [key for key in pending if key < stamp]:
                del pending[old]
                self._rejected['sensors/unpaired_dropped'] += 1
        self._last_stamp = stamp
        start = time.perf_counter()
        try:
            output = self._estimator.update(imu, joints, self._stance_foot)
        except ValueError as error:
            self._reject('estimator', 'invalid_input', str(error))
            return
        self._update_seconds = time.perf_counter() - start
        self._estimates += 1
        odom = odometry_to_msg(output.base, ODOM_FRAME, BASE_FRAME)
        _set_covariances(odom, output.covariance, rotation_matrix(output.base.orientation))
        self._odom_pub.publish(odom)
        self._com_pub.publish(odometry_to_msg(output.com, ODOM_FRAME, COM_FRAME))

    # ------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        rejected_total = sum(self._rejected.values())
        output = self._estimator.last_output
        values: dict[str, object] = {
            'estimates': self._estimates,
            'time_resets': self._time_resets,
            'rejected_total': rejected_total,
            'last_stamp_ns': self._last_stamp if self._last_stamp is not None else 'none',
            'stance_foot': self._stance_foot or 'unknown (from kinematics)',
            'contact_left': output.contact[0] if output else 'none',
            'contact_right': output.contact[1] if output else 'none',
            'pending_imu': len(self._pending_imu),
            'pending_joint_states': len(self._pending_joints),
            'update_time_us': self._update_seconds * 1e6,
        }
        values.update({f'rejected {key}': count for key, count in sorted(self._rejected.items())})
        level = 'warn' if rejected_total else 'ok'
        message = f'{rejected_total} inputs rejected' if rejected_total else 'ok'
        status = diagnostic_status(f'{ESTIMATOR_NODE}: estimate', 'harpy', level, message, values)
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def _set_covariances(msg, covariance: np.ndarray, rotation: np.ndarray) -> None:
    """Position (odom) and linear velocity (base_link, as the twist is) covariances of the filter into
    the Odometry message; orientation and angular rates are the IMU's and stay 0 (not estimated)."""
    pose = np.zeros((6, 6))
    pose[:3, :3] = covariance[:3, :3]
    twist = np.zeros((6, 6))
    twist[:3, :3] = rotation.T @ covariance[3:6, 3:6] @ rotation
    msg.pose.covariance = pose.reshape(-1).tolist()
    msg.twist.covariance = twist.reshape(-1).tolist()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``harpy-state-estimator`` (``ros2 run harpy_leg_control
    state_estimator_node``)."""
    return run_node(StateEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
