"""State estimation of Harpy's base and whole-body CoM from the torso IMU and leg odometry (no ROS).

A linear Kalman filter in the style used on legged robots (contact-aided, feet in the state):

    x = [p, v, p_F,left, p_F,right]   (12,), all in odom, m and m/s

Predict (once per sample, dt from consecutive stamps), with the IMU's proper acceleration f (base_link)
rotated into odom by the IMU orientation R and gravity added back:

    a = R f + g_vec,   p += v dt + a dt^2 / 2,   v += a dt,   contact feet += v_roll,i dt

with process noise that is small for a foot in contact (it stays where it rolls to) and large for a
swing foot (it goes wherever the leg puts it). Update with leg odometry, from the joint encoders
through the forward kinematics of eqs. (1)-(2) (``kinematics.foot_position``) and the foot Jacobian:

    every foot:        p_F,i - p = R r_i(q)                               (relative position)
    each contact foot: v = v_roll,i - R (omega x r_i + J_i(q) q_dot_i)    (the foot does not slide)
                       p_F,i,z = foot_radius                              (flat ground at z = 0)

The foot is a sphere fixed to the tarsus, which the parallel linkage keeps parallel to the femur,
so a contact foot rolls as the leg pitches or rolls: its centre moves at v_roll = omega_F x (r e_z).
In the walking direct loop at 0.2 m/s this term is the difference between ~0.5 cm and ~10 cm of
position drift per 10 s (``EstimatorConfig.rolling_feet`` switches it off).

Slip: the no-slip rows are tested before they are used. A contact foot's velocity innovation
y = v_meas - v (its three rows) has covariance S = P_vv + R_v; a foot obeying the model gives a
normalised innovation squared d^2 = y^T S^-1 y distributed as chi-square with 3 degrees of freedom.
When d^2 exceeds ``EstimatorConfig.slip_gate_threshold`` the foot is sliding (or has not settled
after touchdown): for that update it is released like a swing foot (its velocity and height rows
dropped, its position process noise raised to the swing foot's, so its state follows the leg
odometry), the velocity rests on the IMU's prediction, and the update is counted
(``StateEstimator.slipping_foot_updates``). While no velocity row is used P_vv grows by
accel_noise_density^2 per second, so the test widens again: a state velocity wrong by 1 m/s (a
``reset`` with a wrong initial velocity) is corrected by the legs after about 1 s.

The measurement matrix is constant for a given set of contact feet, so the four possible matrices
(no foot, either, both) are built once, as are the matching process noise rates. Orientation is the
IMU's own (hardware IMUs estimate orientation); the angular velocity is the gyro's minus its bias, which
:class:`GyroBiasEstimator` estimates from the IMU orientation.

The update runs on every control tick, so the leg odometry, the prediction and the update run as
compiled kernels on preallocated arrays (:mod:`harpy_leg_control.estimator_kernels`; H as the
column indices of its +1 and -1 entries).

Contact: the gait's stance foot when given; otherwise (unknown) the lower foot in odom plus any foot
within ``contact_height_tolerance_m`` of it (double support when standing).

odom frame: axes are those of the IMU's reference frame (world: z up); the origin is the ground point
under the base at the first estimate, i.e. the first estimate is x = y = 0 and its height puts the
contact feet on the ground (z = foot_radius). When the robot starts with its base above the world
origin, odom == world at the start, so drift against ground truth is directly measurable.
``reset(initial)`` starts instead from a given base position and velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Sequence

import numpy as np

from harpy_msgs_py.finite import finite_array
from harpy_msgs_py.model import GRAVITY, HarpyModel
from harpy_msgs_py.names import FOOT_FRAMES
from harpy_msgs_py.samples import BaseState, ImuSample, JointStateSample
from harpy_msgs_py.spatial import rotation_matrix

from harpy_leg_control import estimator_kernels as kernels
from harpy_leg_control.kinematics import WholeBodyCom, model_leg_constants

_P, _V = slice(0, 3), slice(3, 6)
_FEET = (slice(6, 9), slice(9, 12))
_STATE_SIZE = 12
_CONTACT_SETS: tuple[tuple[int, ...], ...] = ((), (0,), (1,), (0, 1))
_SLIP_GATE_DOF = 3
"""Rows of a contact foot's no-slip velocity test (chi-square degrees of freedom)."""
_RELATIVE_ROWS = 6
"""Measurement rows of the two relative foot positions, first in H."""
_CONTACT_ROWS = _SLIP_GATE_DOF + 1
"""Measurement rows per contact foot after them: its three velocity rows, then its height row."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise settings of the filter. Densities are per sqrt(s) (continuous white noise: the variance
    added per step is density^2 dt); measurement noises are standard deviations per sample."""

    accel_noise_density: float = 0.2
    """IMU acceleration noise and model error, m/s^2/sqrt(Hz) -> velocity process noise."""
    base_position_noise_density: float = 0.001
    """Extra base position process noise, m/sqrt(s)."""
    stance_foot_noise_density: float = 0.002
    """Foot in contact (slip), m/sqrt(s)."""
    swing_foot_noise_density: float = 2.0
    """Foot in the air, m/sqrt(s): large, the foot follows the leg odometry."""
    foot_position_noise: float = 0.003
    """Relative foot position from the kinematics (encoders, model error), m."""
    foot_velocity_noise: float = 0.1
    """Base velocity from a contact foot's kinematics, m/s."""
    foot_height_noise: float = 0.003
    """Contact foot height above the flat ground, m."""
    contact_height_tolerance_m: float = 0.01
    """Without a gait stance foot: feet this close to the lowest foot are in contact, m."""
    initial_position_std: float = 0.001
    """Initial base position uncertainty, m."""
    initial_velocity_std: float = 0.1
    """Initial base velocity uncertainty, m/s."""
    rolling_feet: bool = True
    """Contact feet are spheres rolling without slipping (their centres move as the leg turns);
    False holds the foot centre fixed."""
    gyro_bias_time_constant_s: float = 2.0
    """Averaging time of the gyro bias estimate, s (:class:`GyroBiasEstimator`)."""
    slip_gate: bool = False
    """Slip-aware leg odometry: a contact foot whose no-slip velocity rows fail the test of
    ``slip_gate_threshold`` is released like a swing foot for that update; False (the default)
    trusts every contact foot. Off by default because the controller does worse with the truer
    estimate: with it the walking estimate no longer lags (velocity RMS 0.017 instead of 0.166 m/s
    at 0.5 m/s), but the robustness study's sagittal push limit at 15 N falls from 5.62 to 2.75 N s
    (forward at a touchdown, below issue 9's 3 N s), pushes that fall with ground truth in the loop
    too (README "Reliability")."""
    slip_gate_threshold: float = 16.27
    """Normalised innovation squared d^2 = y^T S^-1 y (dimensionless) of a contact foot's three
    velocity rows above which it is taken as sliding: 16.27 is the 99.9 % quantile of chi-square
    with 3 degrees of freedom, i.e. a foot obeying the no-slip model with the noises above fails it
    once in 1,000 updates. With S about foot_velocity_noise^2 (0.01 (m/s)^2) a foot is released
    once it moves at about 0.4 m/s. The noises are generous for a foot that holds: stepping in place
    (0-30 N) and turning reach d^2 <= 7, with MEMS sensor noise <= 10; a landing foot that still
    moves reaches 33 walking at 0.2 m/s and 262 at 0.5 m/s."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if isinstance(value, bool):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'EstimatorConfig.{name} must be a finite number > 0, got {value!r}')


@dataclass
class EstimatorOutput:
    """One estimate. ``base``: base_link pose and twist in odom (linear velocity in odom, angular in
    base_link). ``feet``: (2, 3) estimated foot centres in odom (left, right), m. ``contact``: which
    feet the update treated as fixed on the ground (left, right). ``covariance``: (6, 6) filter
    covariance of (base position, base linear velocity) in odom, m^2, m^2/s, m^2/s^2. ``gyro_bias``:
    (3,) estimated gyro bias in base_link, rad/s, already removed from the angular velocities.
    :attr:`com` follows from ``base`` and the tick's joints, computed when first asked for."""

    base: BaseState
    feet: np.ndarray
    contact: tuple[bool, bool]
    covariance: np.ndarray
    gyro_bias: np.ndarray
    _com_of_base: Callable[[], BaseState] = field(repr=False, compare=False)

    @cached_property
    def com(self) -> BaseState:
        """Whole-body CoM position and velocity in odom, with the base's orientation and angular
        velocity (:meth:`harpy_leg_control.kinematics.WholeBodyCom.com_state`). Computed on first
        access, so that a node can send the base estimate before it."""
        return self._com_of_base()


def relative_rotation_vector(q_from: Sequence[float], q_to: Sequence[float]) -> list[float]:
    """Rotation vector (axis times angle, rad, in the ``q_from`` body frame) of the turn from unit
    quaternion ``q_from`` to ``q_to`` (x, y, z, w): the logarithm of q_from^-1 q_to, the shorter way
    round. Plain floats: this runs on every estimator tick."""
    x1, y1, z1, w1 = q_from
    x2, y2, z2, w2 = q_to
    x = w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2
    y = w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2
    z = w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    sine = math.sqrt(x * x + y * y + z * z)                 # sin(angle / 2)
    scale = 2.0 / w if sine < 1e-9 else 2.0 * math.atan2(sine, w) / sine
    return [scale * x, scale * y, scale * z]


class GyroBiasEstimator:
    """Constant gyro bias b (base_link, rad/s) from the IMU's own orientation output (no ROS).

    Between consecutive IMU samples the orientation turns by q_{k-1}^-1 q_k, whose rotation vector
    phi (:func:`relative_rotation_vector`) is the body rate integrated over the interval dt. The
    gyro reads omega + b + noise; the trapezoid mean of two readings integrates the rate to second
    order in dt, so

        r_k = (w_{k-1} + w_k) / 2 - phi / dt = b + noise + O(dt^2)

    and b is the running mean of r (the Kalman filter of a constant: gain 1/n) until n reaches
    tau / dt, then an exponential average over tau (gain dt / tau), which follows a slowly drifting
    bias. With white gyro noise of std sigma per sample the estimate's std is about
    sigma sqrt(dt / (2 tau)) (r is the mean of two samples, whose low-frequency power is a
    sample's).

    It needs an orientation that the bias does not corrupt: the sim's IMU (exact orientation), or
    an AHRS whose roll and pitch are referenced to gravity and its yaw to a magnetometer. Where the
    IMU's orientation is the integral of the same biased gyro, r is 0 and so is the estimate (no
    correction, no harm). After a gap longer than ``MAX_GAP_S``, or a turn of more than
    ``MAX_TURN_RAD`` between samples, the differencing starts again from the new sample. A reading
    not newer than the previous one (the same reading reused for a later joint state by realtime
    pairing, or an out-of-order one) is skipped.
    """

    MAX_GAP_S = 0.02
    MAX_TURN_RAD = 0.5

    def __init__(self, time_constant_s: float) -> None:
        self.time_constant_s = float(time_constant_s)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate and the previous sample."""
        self.bias = np.zeros(3)
        self.samples = 0
        """Differences averaged so far."""
        self._previous: tuple[int, list[float], list[float]] | None = None

    def update(self, stamp_ns: int, quaternion: np.ndarray, gyro: np.ndarray) -> np.ndarray:
        """Take one IMU reading (its own stamp, unit orientation quaternion x, y, z, w of base_link
        in odom, raw gyro rad/s in base_link); returns the bias estimate (3,) rad/s."""
        previous = self._previous
        if previous is not None and stamp_ns <= previous[0]:
            return self.bias
        reading = (stamp_ns, np.asarray(quaternion, dtype=float).tolist(),
                   np.asarray(gyro, dtype=float).tolist())
        self._previous = reading
        if previous is None:
            return self.bias
        dt = (stamp_ns - previous[0]) * 1e-9
        turn = relative_rotation_vector(previous[1], reading[1])
        if dt > self.MAX_GAP_S or math.hypot(*turn) > self.MAX_TURN_RAD:
            return self.bias
        self.samples += 1
        gain = max(1.0 / self.samples, dt / self.time_constant_s)
        bias = self.bias.tolist()
        self.bias = np.array([b + gain * (0.5 * (w0 + w1) - phi / dt - b)
                              for b, w0, w1, phi in zip(bias, previous[2], reading[2], turn)])
        return self.bias


class StateEstimator:
    """Contact-aided Kalman filter for the base (see the module docstring). Call :meth:`update` once
    per sensor tick; samples with a stamp not newer than the last one are ignored."""

    def __init__(self, model: HarpyModel, config: EstimatorConfig = EstimatorConfig()) -> None:
        self.model = model
        self._whole_body_com = WholeBodyCom(model)
        self._legs = model_leg_constants(model)
        self._odometry = np.empty((kernels.ODOMETRY_ROWS, 3))
        self.gyro_bias = GyroBiasEstimator(config.gyro_bias_time_constant_s)
        """The gyro bias estimate (reset with :meth:`reset`)."""
        self.slipping_foot_updates = 0
        """Contact-foot updates whose no-slip rows the slip gate dropped, since construction."""
        self.configure(config)
        self.reset()

    def configure(self, config: EstimatorConfig) -> None:
        """Use new noise settings from the next update on, keeping the current estimate."""
        self.config = config
        self._measurements = {contacts: self._measurement_model(contacts) for contacts in _CONTACT_SETS}
        self._process_noise = {contacts: self._process_noise_rates(contacts) for contacts in _CONTACT_SETS}
        self._contact_masks = {contacts: np.array([leg in contacts for leg in range(2)]) for contacts in _CONTACT_SETS}
        self._contact_indices = {contacts: np.array(contacts, dtype=np.int64) for contacts in _CONTACT_SETS}
        self.gyro_bias.time_constant_s = config.gyro_bias_time_constant_s

    def _measurement_model(self, contacts: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H and the measurement variances for a set of contact feet (rows: both relative foot
        positions, then per contact foot its velocity row block and its height row). H as the
        kernels take it: per row the state index of its +1 entry and of its -1 entry (-1: none)."""
        config = self.config
        plus, minus, variances = [], [], []
        for leg in range(2):                                   # p_F,i - p
            plus += range(_FEET[leg].start, _FEET[leg].stop)
            minus += range(_P.start, _P.stop)
            variances += [config.foot_position_noise ** 2] * 3
        for leg in contacts:                                   # v, then p_F,i,z
            plus += [*range(_V.start, _V.stop), _FEET[leg].start + 2]
            minus += [-1] * _CONTACT_ROWS
            variances += [config.foot_velocity_noise ** 2] * 3 + [config.foot_height_noise ** 2]
        return np.array(plus), np.array(minus), np.array(variances)

    def _process_noise_rates(self, contacts: tuple[int, ...]) -> np.ndarray:
        """Diagonal of the process noise per second (12,) for a set of contact feet (the variance
        added per step is this times dt): base position, base velocity, then per foot the stance
        or swing density squared."""
        config = self.config
        rates = np.empty(_STATE_SIZE)
        rates[_P] = config.base_position_noise_density ** 2
        rates[_V] = config.accel_noise_density ** 2
        for leg in range(2):
            density = (config.stance_foot_noise_density if leg in contacts
                       else config.swing_foot_noise_density)
            rates[_FEET[leg]] = density ** 2
        return rates

    def reset(self, initial: BaseState | None = None) -> None:
        """Forget the state. The next update initialises from leg odometry (odom origin under the
        base, contact feet on the ground), or from ``initial`` (position and linear velocity in odom)."""
        self._initial = initial
        self._state = np.zeros(_STATE_SIZE)
        self._covariance = np.zeros((_STATE_SIZE, _STATE_SIZE))
        self._last_stamp: int | None = None
        self._last_output: EstimatorOutput | None = None
        self.gyro_bias.reset()

    @property
    def last_output(self) -> EstimatorOutput | None:
        """The latest estimate, or None before the first update."""
        return self._last_output

    def update(self, imu: ImuSample, joints: JointStateSample, stance_foot: str | None,
               imu_reading_stamp_ns: int | None = None) -> EstimatorOutput:
        """Fuse one tick (time = the IMU stamp; the joint sample is taken as simultaneous).

        ``stance_foot``: the gait's stance foot ('left_foot' or 'right_foot'), or None to decide contact
        from the kinematics. ``imu_reading_stamp_ns``: when ``imu`` carries the joint state's stamp
        instead of its own (realtime pairing with the latest reading), the stamp the IMU gave it; the
        gyro bias estimate takes each reading once, at that time. Raises ValueError on non-finite or
        misshaped input (the state is then unchanged). A stamp not newer than the previous one returns
        the previous output unchanged.
        """
        if stance_foot is not None and stance_foot not in FOOT_FRAMES:
            raise ValueError(f'stance_foot must be one of {FOOT_FRAMES} or None, got {stance_foot!r}')
        quaternion = finite_array('imu.orientation', imu.orientation, (4,))
        x, y, z, w = quaternion.tolist()
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if norm < 0.5:
            raise ValueError(f'imu.orientation: not a unit quaternion (norm {norm})')
        omega = finite_array('imu.angular_velocity', imu.angular_velocity, (3,))
        specific_force = finite_array('imu.linear_acceleration', imu.linear_acceleration, (3,))
        q = finite_array('joints.position', joints.position, (6,))
        q_dot = finite_array('joints.velocity', joints.velocity, (6,))
        stamp = int(imu.stamp_ns)
        if self._last_output is not None and self._last_stamp is not None and stamp <= self._last_stamp:
            return self._last_output

        quaternion = quaternion / norm
        rotation = rotation_matrix(quaternion)
        bias = self.gyro_bias.update(stamp if imu_reading_stamp_ns is None else int(imu_reading_stamp_ns),
                                     quaternion, omega)
        omega = omega - bias
        odometry = self._leg_odometry(rotation, omega, q, q_dot, specific_force)
        rows = odometry.tolist()
        relative, velocity_from_foot = rows[0:2], rows[2:4]
        contacts = self._contacts(stance_foot, relative)

        if self._last_stamp is None:
            self._initialise(relative, velocity_from_foot, contacts)
        else:
            dt = (stamp - self._last_stamp) * 1e-9
            kernels.predict(self._state, self._covariance, dt, odometry[6], odometry[4:6],
                            self._contact_masks[contacts], self._process_noise[contacts])
            if self.config.slip_gate and contacts:
                contacts = self._correct(dt, relative, velocity_from_foot, contacts)
            else:
                kernels.correct(self._state, self._covariance, odometry, self.model.foot_radius,
                                self._contact_indices[contacts], *self._measurements[contacts])
        self._last_stamp = stamp
        self._last_output = self._output(stamp, quaternion, rotation, omega, q, q_dot, contacts)
        return self._last_output

    def _leg_odometry(self, rotation: np.ndarray, omega: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
                      specific_force: np.ndarray) -> np.ndarray:
        """Per leg (left, right), in odom, (7, 3) rows: the relative foot positions R r_i(q) (0-1), the
        base velocities v_roll,i - R (omega x r_i + J_i(q) q_dot_i) a contact foot implies (2-3) and
        the rolling velocities v_roll,i of their centres (4-5) (m, m/s; v_roll = omega_F x (r e_z),
        zero when the feet do not roll); the acceleration a = R f + g_vec, m/s^2 (6). ``omega``
        (rad/s) and ``specific_force`` (m/s^2) in base_link; ``q``, ``q_dot`` (6,) joints. The
        array is reused by the next update."""
        kernels.leg_odometry(self._legs, rotation, omega, q, q_dot, specific_force, -GRAVITY, self.model.foot_radius,
                             self.config.rolling_feet, self._odometry)
        return self._odometry

    def _contacts(self, stance_foot: str | None, relative: list[list[float]]) -> tuple[int, ...]:
        if stance_foot is not None:
            return (FOOT_FRAMES.index(stance_foot),)
        heights = [relative[leg][2] for leg in range(2)]
        lowest = min(heights)
        tolerance = self.config.contact_height_tolerance_m
        return tuple(leg for leg in range(2) if heights[leg] <= lowest + tolerance)

    def _initialise(self, relative: list[list[float]], velocity_from_foot: list[list[float]],
                    contacts: tuple[int, ...]) -> None:
        config = self.config
        state = self._state
        if self._initial is not None:
            state[_P] = finite_array('initial.position', self._initial.position, (3,))
            state[_V] = finite_array('initial.linear_velocity', self._initial.linear_velocity, (3,))
        else:
            contact_height = float(np.mean([relative[leg][2] for leg in contacts]))
            state[_P] = (0.0, 0.0, self.model.foot_radius - contact_height)
            state[_V] = np.mean([velocity_from_foot[leg] for leg in contacts], axis=0)
        for leg in range(2):
            state[_FEET[leg]] = state[_P] + relative[leg]
        variances = np.concatenate([np.full(3, config.initial_position_std ** 2),
                                    np.full(3, config.initial_velocity_std ** 2),
                                    np.full(6, config.foot_position_noise ** 2)])
        self._covariance = np.diag(variances)

    def _innovation(self, relative: list[list[float]], velocity_from_foot: list[list[float]],
                    contacts: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Innovation y, P H^T and S = H P H^T + R of the leg odometry for a set of contact feet."""
        measured = [*relative[0], *relative[1]]
        for leg in contacts:
            measured += velocity_from_foot[leg]
            measured.append(self.model.foot_radius)
        return kernels.innovation(self._state, self._covariance, np.array(measured), *self._measurements[contacts])

    def _slipping_feet(self, innovation: np.ndarray, innovation_covariance: np.ndarray,
                       contacts: tuple[int, ...]) -> tuple[int, ...]:
        """The contact feet whose velocity rows fail the chi-square test: d^2 = y^T S^-1 y over the
        foot's three velocity rows above ``slip_gate_threshold`` (3x3 Cholesky in plain floats)."""
        threshold = self.config.slip_gate_threshold
        slipping = []
        for index, leg in enumerate(contacts):
            row = _RELATIVE_ROWS + _CONTACT_ROWS * index
            (s11, s12, s13), (_, s22, s23), (_, _, s33) = \
                innovation_covariance[row:row + _SLIP_GATE_DOF, row:row + _SLIP_GATE_DOF].tolist()
            y1, y2, y3 = innovation[row:row + _SLIP_GATE_DOF].tolist()
            l11 = math.sqrt(s11)
            l21, l31 = s12 / l11, s13 / l11
            l22 = math.sqrt(s22 - l21 * l21)
            l32 = (s23 - l31 * l21) / l22
            l33 = math.sqrt(s33 - l31 * l31 - l32 * l32)
            z1 = y1 / l11
            z2 = (y2 - l21 * z1) / l22
            z3 = (y3 - l31 * z1 - l32 * z2) / l33
            if z1 * z1 + z2 * z2 + z3 * z3 > threshold:
                slipping.append(leg)
        return tuple(slipping)

    def _correct(self, dt: float, relative: list[list[float]], velocity_from_foot: list[list[float]],
                 contacts: tuple[int, ...]) -> tuple[int, ...]:
        """Kalman update with the leg odometry behind the slip gate; returns the contact feet it took
        as fixed (those the gate did not release). Without the gate, ``kernels.correct`` does it."""
        innovation, ph_t, innovation_covariance = self._innovation(relative, velocity_from_foot, contacts)
        slipping = self._slipping_feet(innovation, innovation_covariance, contacts)
        if slipping:
            # Released like a swing foot for this update: the swing density instead of the stance
            # density the prediction added, and no velocity or height rows.
            config = self.config
            extra = (config.swing_foot_noise_density ** 2 - config.stance_foot_noise_density ** 2) * dt
            for leg in slipping:
                for index in range(_FEET[leg].start, _FEET[leg].stop):
                    self._covariance[index, index] += extra
            self.slipping_foot_updates += len(slipping)
            contacts = tuple(leg for leg in contacts if leg not in slipping)
            innovation, ph_t, innovation_covariance = self._innovation(relative, velocity_from_foot,
                                                                       contacts)
        kernels.apply_gain(self._state, self._covariance, innovation, ph_t, innovation_covariance)
        return contacts

    def _output(self, stamp: int, quaternion: np.ndarray, rotation: np.ndarray, omega: np.ndarray,
                q: np.ndarray, q_dot: np.ndarray, contacts: tuple[int, ...]) -> EstimatorOutput:
        base = BaseState(stamp, self._state[_P].copy(), quaternion.copy(), self._state[_V].copy(), omega.copy())
        feet = self._state[_FEET[0].start:].reshape(2, 3).copy()
        com_state = self._whole_body_com.com_state
        return EstimatorOutput(base, feet, (0 in contacts, 1 in contacts), self._covariance[:6, :6].copy(),
                               self.gyro_bias.bias.copy(), lambda: com_state(base, rotation, q, q_dot))
