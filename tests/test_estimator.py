"""State estimator against synthesised motion whose truth is known in closed form, then against
the PyBullet simulation's ground truth.

Synthesised: sensor samples generated from a prescribed base trajectory and fixed (or prescribed)
foot positions: joint angles from the inverse kinematics, joint rates from the foot Jacobian, the
IMU's proper acceleration f = R^T (a - g_vec). The expected estimate is then the trajectory itself.

Simulated: HarpyWorld standing under a joint PD (swaying, or pushed), the estimator fed only the
IMU and encoders; errors against ground truth must meet issue 4's limits (ESTIMATION_LIMITS).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.samples import BaseState, ImuSample, JointStateSample
from harpy_msgs_py.spatial import rotation_matrix, tilt_angle

from harpy_bringup.metrics import ESTIMATION_LIMITS, estimation_errors, estimation_violations
from harpy_leg_control.estimator import (EstimatorConfig, GyroBiasEstimator, StateEstimator,
                                         relative_rotation_vector)
from harpy_leg_control.kinematics import foot_jacobian, foot_position, inverse_kinematics, whole_body_com
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

DT_NS = 2_000_000   # 500 Hz control tick
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
POINT_FEET = EstimatorConfig(rolling_feet=False)
"""For synthesised motions whose stance foot centre stays put while the leg turns (a foot pivoting
about its centre); the rolling sphere foot is tested on its own below."""


def quaternion_about(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle / 2) * axis, [np.cos(angle / 2)]])


def synthesise(model, stamp_ns, position, velocity, acceleration, quaternion, omega_body,
               feet, feet_velocity):
    """IMU and joint samples of a robot whose base moves as given (odom/world) and whose feet are at
    ``feet`` (2, 3) moving with ``feet_velocity`` (2, 3)."""
    rotation = rotation_matrix(quaternion)
    q = np.empty(6)
    q_dot = np.empty(6)
    for leg in range(2):
        r = rotation.T @ (feet[leg] - position)
        q_leg = inverse_kinematics(model, leg, r)
        # f = p + R r  =>  r_dot = R^T (f_dot - v) - omega x r
        r_dot = rotation.T @ (feet_velocity[leg] - velocity) - np.cross(omega_body, r)
        q[3 * leg:3 * leg + 3] = q_leg
        q_dot[3 * leg:3 * leg + 3] = np.linalg.solve(foot_jacobian(model, leg, q_leg), r_dot)
    proper = rotation.T @ (np.asarray(acceleration) + np.array([0.0, 0.0, GRAVITY]))
    imu = ImuSample(stamp_ns, np.array(quaternion, float), np.array(omega_body, float), proper)
    joints = JointStateSample(stamp_ns, q, q_dot, np.zeros(6))
    return imu, joints


def standing_feet(model, base_position, quaternion=IDENTITY):
    """World foot positions of the standing pose with the base at ``base_position``."""
    rotation = rotation_matrix(quaternion)
    q = model.standing_joint_positions
    return np.array([base_position + rotation @ foot_position(model, leg, q[3 * leg:3 * leg + 3])
                     for leg in range(2)])


def standing_height(model) -> float:
    """Base height that puts the standing feet on the ground (foot centre at z = foot_radius)."""
    q = model.standing_joint_positions
    return model.foot_radius - foot_position(model, 0, q[0:3])[2]


def test_robot_at_rest_has_zero_velocity_and_standing_height(model):
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    for k in range(500):
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY,
                                 np.zeros(3), feet, np.zeros((2, 3)))
        out = estimator.update(imu, joints, None)
    np.testing.assert_allclose(out.base.linear_velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.base.position, base, atol=1e-9)
    # The standing pose of config/harpy.yaml is meant to have the base at standing.base_height_m.
    assert out.base.position[2] == pytest.approx(model.standing_base_height, abs=0.005)
    assert out.contact == (True, True)     # both feet equally low: double support
    np.testing.assert_allclose(out.feet[:, 2], model.foot_radius, atol=1e-9)
    com_base, _ = whole_body_com(model, model.standing_joint_positions)
    np.testing.assert_allclose(out.com.position, base + com_base, atol=1e-9)
    np.testing.assert_allclose(out.com.linear_velocity, 0.0, atol=1e-9)


def test_tilted_robot_at_rest_does_not_accelerate(model):
    # Torso pitched by 10 deg, feet on the ground: the IMU reads g along the tilted body z. If the
    # acceleration were not rotated into odom correctly, a spurious g sin(10 deg) = 1.7 m/s^2 would
    # appear; the filter must keep v = 0.
    quaternion = quaternion_about([0, 1, 0], np.radians(10.0))
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)          # feet where the upright standing pose puts them
    estimator = StateEstimator(model)
    for k in range(500):
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), quaternion,
                                 np.zeros(3), feet, np.zeros((2, 3)))
        out = estimator.update(imu, joints, None)
    np.testing.assert_allclose(out.base.linear_velocity, 0.0, atol=1e-6)
    np.testing.assert_allclose(out.base.position, base, atol=1e-6)
    assert tilt_angle(out.base.orientation) == pytest.approx(np.radians(10.0), abs=1e-9)


@pytest.mark.parametrize('velocity', [[0.2, 0.0, 0.0], [0.0, -0.1, 0.0], [0.15, 0.05, 0.0]])
def test_constant_velocity_with_fixed_stance_foot_converges(model, velocity):
    # Base translating at v over a fixed left foot; the right (swing) foot is carried along with the
    # base 3 cm above the ground. The filter starts believing v = 0 and must converge to v.
    velocity = np.array(velocity)
    start = np.array([0.0, 0.0, standing_height(model) - 0.01])
    feet0 = standing_feet(model, start)
    feet0[:, 2] = model.foot_radius
    swing_offset = feet0[1] - start + np.array([0.0, 0.0, 0.03])
    estimator = StateEstimator(model, POINT_FEET)
    estimator.reset(BaseState(0, start, IDENTITY, np.zeros(3), np.zeros(3)))
    velocities = []
    for k in range(300):
        t = k * DT_NS * 1e-9
        base = start + velocity * t
        feet = np.array([feet0[0], base + swing_offset])
        imu, joints = synthesise(model, k * DT_NS, base, velocity, np.zeros(3), IDENTITY, np.zeros(3),
                                 feet, np.array([np.zeros(3), velocity]))
        out = estimator.update(imu, joints, 'left_foot')
        velocities.append(out.base.linear_velocity)
    assert out.contact == (True, False)
    # Converged within 0.2 s (100 ticks) and stays there.
    np.testing.assert_allclose(np.array(velocities[100:]), np.tile(velocity, (200, 1)), atol=2e-3)
    np.testing.assert_allclose(out.base.position, start + velocity * 299 * DT_NS * 1e-9, atol=2e-3)
    np.testing.assert_allclose(out.feet[0], feet0[0], atol=2e-3)


def test_constant_acceleration_is_tracked(model):
    # p = p0 + a t^2 / 2 over a fixed stance foot: v(t) = a t from both the IMU and the legs.
    acceleration = np.array([0.5, -0.3, 0.0])
    start = np.array([0.0, 0.0, standing_height(model)])
    feet0 = standing_feet(model, start)
    estimator = StateEstimator(model, POINT_FEET)
    for k in range(250):
        t = k * DT_NS * 1e-9
        base = start + 0.5 * acceleration * t * t
        velocity = acceleration * t
        feet = np.array([feet0[0], base + feet0[1] - start + np.array([0.0, 0.0, 0.04])])
        imu, joints = synthesise(model, k * DT_NS, base, velocity, acceleration, IDENTITY, np.zeros(3),
                                 feet, np.array([np.zeros(3), velocity]))
        out = estimator.update(imu, joints, 'left_foot')
    np.testing.assert_allclose(out.base.linear_velocity, acceleration * 249 * DT_NS * 1e-9, atol=2e-3)


def test_yawing_in_place_has_zero_linear_velocity(model):
    # The base spins about z at 0.5 rad/s above a fixed stance foot: the relative foot velocity is
    # then -omega x r, which the omega x r term of the leg odometry must cancel (else |v| ~ 0.05 m/s).
    yaw_rate = 0.5
    base = np.array([0.0, 0.0, standing_height(model)])
    feet0 = standing_feet(model, base)
    omega = np.array([0.0, 0.0, yaw_rate])
    estimator = StateEstimator(model, POINT_FEET)
    for k in range(400):
        t = k * DT_NS * 1e-9
        quaternion = quaternion_about([0, 0, 1], yaw_rate * t)
        rotation = rotation_matrix(quaternion)
        swing = base + rotation @ (feet0[1] - base + np.array([0.0, 0.0, 0.03]))
        swing_velocity = np.cross(rotation @ omega, swing - base)
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), quaternion, omega,
                                 np.array([feet0[0], swing]), np.array([np.zeros(3), swing_velocity]))
        out = estimator.update(imu, joints, None)
    assert out.contact == (True, False)    # the lower foot, from kinematics
    np.testing.assert_allclose(out.base.linear_velocity, 0.0, atol=1e-6)
    np.testing.assert_allclose(out.base.position, base, atol=1e-6)
    np.testing.assert_allclose(out.base.angular_velocity, omega)


def rolling_stance_samples(model, stamp_ns, start, velocity, contact_x, swing_offset):
    """Base translating at ``velocity`` (x only, level) over a left foot sphere that rolls without
    slipping: the leg pitches by phi_h, so the foot centre sits at x = contact_x + r (phi_h - phi_h0)
    (rolling on flat ground). Solved by fixed-point iteration (contraction ~ r |d phi_h / d x| < 0.1);
    joint rates and the foot centre velocity by central differences."""
    def pose(t):
        base = start + velocity * t
        foot = np.array([contact_x, start[1] + standing_feet(model, start)[0][1] - start[1],
                         model.foot_radius])
        phi_h0 = inverse_kinematics(model, 0, np.array([contact_x, foot[1], foot[2]]) - start)[1]
        for _ in range(30):
            phi_h = inverse_kinematics(model, 0, foot - base)[1]
            foot[0] = contact_x + model.foot_radius * (phi_h - phi_h0)
        swing = base + swing_offset
        return base, foot, swing
    t = stamp_ns * 1e-9
    h = 1e-6
    base, foot, swing = pose(t)
    foot_velocity = (pose(t + h)[1] - pose(t - h)[1]) / (2 * h)
    samples = synthesise(model, stamp_ns, base, velocity, np.zeros(3), IDENTITY, np.zeros(3),
                         np.array([foot, swing]), np.array([foot_velocity, velocity]))
    return samples, base, foot, foot_velocity


def test_rolling_sphere_foot_is_followed(model):
    # As the base moves forward at 0.2 m/s over the foot, the leg (and with it the foot, which keeps the
    # femur's orientation) pitches forward at phi_h_dot > 0, so the sphere rolls forward and its centre
    # moves at r phi_h_dot (about 1 cm/s here). The rolling model must follow the truth; holding
    # the centre fixed instead makes the base velocity wrong by that rolling speed.
    velocity = np.array([0.2, 0.0, 0.0])
    start = np.array([-0.03, 0.0, standing_height(model) - 0.01])
    contact_x = standing_feet(model, start)[0][0]
    swing_offset = standing_feet(model, start)[1] - start + np.array([0.0, 0.0, 0.03])
    rolling = StateEstimator(model)
    pivoting = StateEstimator(model, POINT_FEET)
    for estimator in (rolling, pivoting):
        estimator.reset(BaseState(0, start, IDENTITY, velocity, np.zeros(3)))
    for k in range(300):
        (imu, joints), base, foot, foot_velocity = rolling_stance_samples(
            model, k * DT_NS, start, velocity, contact_x, swing_offset)
        out = rolling.update(imu, joints, 'left_foot')
        pivot = pivoting.update(imu, joints, 'left_foot')
    rolling_speed = foot_velocity[0]
    assert rolling_speed > 0.005
    np.testing.assert_allclose(out.base.linear_velocity, velocity, atol=1e-3)
    np.testing.assert_allclose(out.base.position, base, atol=1e-3)
    np.testing.assert_allclose(out.feet[0], foot, atol=1e-3)
    assert pivot.base.linear_velocity[0] == pytest.approx(velocity[0] - rolling_speed, abs=1e-3)


def test_com_velocity_is_the_derivative_of_com_position(model):
    # Base moving and both legs moving (swing foot tracing a circle): the estimated CoM velocity must
    # equal the central finite difference of the estimated CoM positions.
    velocity = np.array([0.1, 0.05, 0.0])
    start = np.array([0.0, 0.0, standing_height(model)])
    feet0 = standing_feet(model, start)
    estimator = StateEstimator(model, POINT_FEET)
    estimator.reset(BaseState(0, start, IDENTITY, velocity, np.zeros(3)))
    positions, velocities = [], []
    omega_swing = 2 * np.pi * 2.0
    for k in range(200):
        t = k * DT_NS * 1e-9
        base = start + velocity * t
        circle = 0.03 * np.array([np.cos(omega_swing * t), 0.0, 1.0 + np.sin(omega_swing * t)])
        circle_rate = 0.03 * omega_swing * np.array([-np.sin(omega_swing * t), 0.0,
                                                     np.cos(omega_swing * t)])
        swing = base + feet0[1] - start + circle
        imu, joints = synthesise(model, k * DT_NS, base, velocity, np.zeros(3), IDENTITY, np.zeros(3),
                                 np.array([feet0[0], swing]),
                                 np.array([np.zeros(3), velocity + circle_rate]))
        out = estimator.update(imu, joints, 'left_foot')
        positions.append(out.com.position)
        velocities.append(out.com.linear_velocity)
    positions = np.array(positions)
    numeric = (positions[2:] - positions[:-2]) / (2 * DT_NS * 1e-9)
    np.testing.assert_allclose(np.array(velocities)[1:-1], numeric, atol=1e-3)
    # The legs move relative to the base, so the CoM velocity differs from the base velocity.
    assert np.abs(np.array(velocities) - velocity).max() > 0.02


def test_repeated_or_older_stamp_is_ignored(model):
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    rest = synthesise(model, 10 * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                      feet, np.zeros((2, 3)))
    first = estimator.update(*rest, None)
    moving = synthesise(model, 10 * DT_NS, base + 0.05, np.ones(3), np.ones(3), IDENTITY, np.ones(3),
                        feet, np.zeros((2, 3)))
    assert estimator.update(*moving, None) is first
    older = synthesise(model, 9 * DT_NS, base + 0.05, np.ones(3), np.ones(3), IDENTITY, np.ones(3),
                       feet, np.zeros((2, 3)))
    assert estimator.update(*older, None) is first
    np.testing.assert_allclose(first.base.position, base, atol=1e-12)


@pytest.mark.parametrize('field', ['orientation', 'angular_velocity', 'linear_acceleration',
                                   'position', 'velocity'])
def test_non_finite_input_is_rejected_and_leaves_the_state_alone(model, field):
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    samples = [synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                          feet, np.zeros((2, 3))) for k in range(3)]
    estimator.update(*samples[0], None)
    imu, joints = synthesise(model, DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                             feet, np.zeros((2, 3)))
    target = imu if hasattr(imu, field) else joints
    getattr(target, field)[1] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        estimator.update(imu, joints, None)
    # The rejected tick did not advance time: the same stamp, valid, is still accepted.
    out = estimator.update(*samples[1], None)
    assert out.base.stamp_ns == DT_NS
    np.testing.assert_allclose(out.base.position, base, atol=1e-9)


def test_bad_stance_foot_and_bad_config_are_rejected(model):
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    samples = synthesise(model, 0, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                         standing_feet(model, base), np.zeros((2, 3)))
    with pytest.raises(ValueError, match='stance_foot'):
        estimator.update(*samples, 'left_hand')
    with pytest.raises(ValueError, match='accel_noise_density'):
        EstimatorConfig(accel_noise_density=float('nan'))
    with pytest.raises(ValueError, match='foot_velocity_noise'):
        EstimatorConfig(foot_velocity_noise=0.0)
    for threshold in (0.0, -16.27, float('inf'), float('nan')):
        with pytest.raises(ValueError, match='slip_gate_threshold'):
            EstimatorConfig(slip_gate_threshold=threshold)


SLIDE_VELOCITY = np.array([1.0, 0.0, 0.0])
"""A stance foot sliding forward at 1 m/s: the landing foot of issue 9's fall slid about this fast
(18 cm in a step), ten times the configured velocity noise (foot_velocity_noise, 0.1 m/s)."""
SLIDE_TICKS = (100, 150)


def sliding_stance_run(model, config):
    """The base at rest over a left stance foot that slides at SLIDE_VELOCITY from tick 100 to 150
    (0.1 s, 10 cm), then holds; the right foot is carried 3 cm above the ground. Joint angles and
    rates are those of the sliding foot (inverse kinematics and the foot Jacobian); the IMU reads
    the resting base (zero acceleration). Returns the estimator and its outputs per tick."""
    base = np.array([0.0, 0.0, standing_height(model) - 0.01])
    feet0 = standing_feet(model, base)
    feet0[:, 2] = model.foot_radius
    feet0[1, 2] += 0.03
    estimator = StateEstimator(model, config)
    outputs = []
    for k in range(250):
        slid_ticks = min(max(k - SLIDE_TICKS[0], 0), SLIDE_TICKS[1] - SLIDE_TICKS[0])
        sliding = SLIDE_TICKS[0] <= k < SLIDE_TICKS[1]
        feet = feet0.copy()
        feet[0] += SLIDE_VELOCITY * slid_ticks * DT_NS * 1e-9
        feet_velocity = np.array([SLIDE_VELOCITY if sliding else np.zeros(3), np.zeros(3)])
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                                 feet, feet_velocity)
        outputs.append(estimator.update(imu, joints, 'left_foot'))
    return estimator, outputs, base


def test_a_sliding_stance_foot_is_released_and_the_velocity_rests_on_the_imu(model):
    # The base does not move and the IMU reads no horizontal acceleration, so the IMU-integrated
    # velocity is exactly 0 throughout. Leg odometry that takes the stance foot as fixed reads the
    # slide as the base moving backwards at 1 m/s. The foot's velocity innovation is then 1 m/s
    # against S ~ 0.1^2 (m/s)^2: d^2 ~ 100, far above the chi-square threshold of 16.27, on every
    # tick of the slide.
    gated, gated_outputs, base = sliding_stance_run(model, replace(POINT_FEET, slip_gate=True))
    trusting, trusting_outputs, _ = sliding_stance_run(model, POINT_FEET)
    start, end = SLIDE_TICKS
    slide_m = np.linalg.norm(SLIDE_VELOCITY) * (end - start) * DT_NS * 1e-9
    # Before the slide both are the same filter on the same data, bit for bit.
    for first, second in zip(gated_outputs[:start], trusting_outputs[:start]):
        np.testing.assert_array_equal(first.base.linear_velocity, second.base.linear_velocity)
    # Trusting the foot, the estimate follows the slide: more than half of -1 m/s by its end, and
    # the base position drifts back by most of the 10 cm slide.
    assert trusting_outputs[end - 1].base.linear_velocity[0] < -0.5 * SLIDE_VELOCITY[0]
    assert trusting_outputs[-1].base.position[0] < base[0] - 0.5 * slide_m
    assert trusting.slipping_foot_updates == 0
    # Gated, every tick of the slide releases the foot and the velocity stays with the IMU's 0:
    # within a twentieth of the slide speed (half the velocity noise), the position within 5 mm.
    assert gated.slipping_foot_updates == end - start
    for output in gated_outputs[start:end]:
        assert output.contact == (False, False)
    velocities = np.array([output.base.linear_velocity for output in gated_outputs])
    assert np.abs(velocities).max() < 0.05 * np.linalg.norm(SLIDE_VELOCITY)
    assert np.abs(gated_outputs[-1].base.position - base).max() < 0.005
    # Once the foot holds again it is taken as fixed where it came to rest (10 cm further on).
    assert gated_outputs[-1].contact == (True, False)
    np.testing.assert_allclose(gated_outputs[-1].feet[0, 0], base[0] + (gated_outputs[0].feet[0, 0] - base[0])
                               + slide_m, atol=0.005)


def test_noisy_sensors_at_rest_stay_near_zero_velocity(model):
    # Zero-mean sensor noise (encoders 1e-3 rad, rates 0.05 rad/s, accel 0.2 m/s^2) on a robot at
    # rest: the velocity estimate must average out to well below the 0.1 m/s acceptance limit.
    rng = np.random.default_rng(0)
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    errors = []
    for k in range(2500):
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                                 feet, np.zeros((2, 3)))
        imu.linear_acceleration += rng.normal(0.0, 0.2, 3)
        joints.position += rng.normal(0.0, 1e-3, 6)
        joints.velocity += rng.normal(0.0, 0.05, 6)
        out = estimator.update(imu, joints, None)
        errors.append(np.concatenate([out.base.position - base, out.base.linear_velocity]))
    errors = np.array(errors)
    assert np.sqrt(np.mean(np.sum(errors[:, 3:] ** 2, axis=1))) < 0.03
    assert np.abs(errors[:, :3]).max() < 0.005


# ---------------------------------------------------------------- against the simulation

REALISTIC_NOISE = SensorNoise(gyro_std=0.005, gyro_bias=(0.002, -0.001, 0.001), accel_std=0.05,
                              accel_bias=(0.03, -0.02, 0.05), encoder_std=5e-4,
                              encoder_velocity_std=0.05)
"""A MEMS IMU at 500 Hz (gyro ~0.3 deg/s, accel ~5 mg per sample, small biases) and 12-bit encoders."""


def simulate_standing(model, noise, scenario, seconds=10.0):
    """Run HarpyWorld standing for ``seconds`` and the estimator on its IMU and encoders only.

    The test harness (not the estimator) holds the joints by PD around the standing pose and, as in
    tests/test_world.py, balances the point-footed robot in pitch with a fore-aft thrust from the
    true CoM. ``scenario``: 'sway' moves the joint targets sinusoidally (hip frontal 0.04 rad at
    0.5 Hz: lateral sway; knees 0.1 rad at 0.7 Hz: bobbing; hip sagittal 0.04 rad at 0.3 Hz: pitch);
    'push' pushes the torso 1 N s sideways and then 1 N s forwards (10 N for 0.1 s each).
    Returns estimates and truths (base), estimated and true CoM positions/velocities.
    """
    world = HarpyWorld(model, SimConfig(noise=noise, seed=0))
    estimator = StateEstimator(model)
    mass = model.total_mass
    thrust_height = world.ground_truth().position[2] + model.thruster_mount[0, 2]
    estimates, truths, com_estimates, com_truths = [], [], [], []
    steps = int(round(seconds * 1e9 / world.control_period_ns))
    try:
        for k in range(steps):
            t = world.time_ns * 1e-9
            out = estimator.update(world.imu(), world.joint_states(), None)
            truth = world.ground_truth()
            com, com_velocity = world.whole_body_com()
            estimates.append(out.base)
            truths.append(truth)
            com_estimates.append(np.concatenate([out.com.position, out.com.linear_velocity]))
            com_truths.append(np.concatenate([com, com_velocity]))

            target = np.array(model.standing_joint_positions)
            if scenario == 'sway':
                target[[0, 3]] += 0.04 * np.sin(2 * np.pi * 0.5 * t)
                target[[2, 5]] += 0.10 * np.sin(2 * np.pi * 0.7 * t)
                target[[1, 4]] += 0.04 * np.sin(2 * np.pi * 0.3 * t)
            elif scenario == 'push' and k in (500, 2500):
                world.push(np.array([0.0, 10.0, 0.0]) if k == 500 else np.array([10.0, 0.0, 0.0]), 0.1)
            feet = world.foot_positions()
            error = com[0] - feet[:, 0].mean()
            force_x = -(mass * GRAVITY / thrust_height) * (3.0 * error + 0.5 * com_velocity[0])
            force_body = rotation_matrix(truth.orientation).T @ np.array([force_x, 0.0, 0.0])
            joints = world.joint_states()
            torques = 150.0 * (target - joints.position) - 3.0 * joints.velocity
            world.step(torques, np.array([force_body / 2, force_body / 2]))
    finally:
        world.close()
    return estimates, truths, np.array(com_estimates), np.array(com_truths)


@pytest.mark.slow
@pytest.mark.parametrize('noise', [SensorNoise(), REALISTIC_NOISE], ids=['exact', 'noisy'])
@pytest.mark.parametrize('scenario', ['sway', 'push'])
def test_estimate_meets_the_limits_against_simulated_ground_truth(model, scenario, noise):
    estimates, truths, com_estimates, com_truths = simulate_standing(model, noise, scenario)
    true_velocity = np.array([state.linear_velocity for state in truths])
    # The motion is real (so the check can fail): the base moves sideways at > 0.1 m/s at times,
    # and the robot stays up (torso below 15 deg of tilt, base above 0.4 m).
    assert np.abs(true_velocity[:, 1]).max() > 0.1
    assert max(tilt_angle(state.orientation) for state in truths) < np.radians(15.0)
    assert min(state.position[2] for state in truths) > 0.4
    errors = estimation_errors(estimates, truths)
    assert estimation_violations(errors) == [], errors
    assert errors['duration_s'] == pytest.approx(10.0, abs=0.01)
    assert errors['height_error_max_m'] < 0.01
    # Whole-body CoM (the capture point's input) against PyBullet's mass-weighted link states.
    com_error = com_estimates - com_truths
    com_velocity_rms = np.sqrt(np.mean(np.sum(com_error[:, 3:] ** 2, axis=1)))
    assert com_velocity_rms < ESTIMATION_LIMITS['velocity_rms_m_s']
    assert np.linalg.norm(com_error[:, :3] - com_error[0, :3], axis=1).max() < 0.02


# ---------------------------------------------------------------- gyro bias

MEMS_GYRO_BIAS = np.radians([1.0, -1.0, 0.5])
"""rad/s: a MEMS gyro's zero-rate offset of up to 1 deg/s per axis (e.g. Bosch BMI088 datasheet)."""
MEMS_GYRO_STD = 0.0055
"""rad/s per 500 Hz sample: 0.014 deg/s/sqrt(Hz) noise density (BMI088) times sqrt(500 Hz)."""


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of quaternions (x, y, z, w)."""
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def test_relative_rotation_vector_inverts_the_axis_angle_turn():
    # q_to = q_from exp(angle axis): the turn seen in q_from's body frame is angle * axis, whichever
    # sign the quaternions carry.
    rng = np.random.default_rng(4)
    start = quaternion_about(np.array([0.3, -1.0, 0.2]), 0.8)
    for angle in (0.0, 1e-8, 1e-3, 0.3, 2.0, 3.0):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        end = quaternion_multiply(start, quaternion_about(axis, angle) if angle else IDENTITY)
        for sign in (1.0, -1.0):
            np.testing.assert_allclose(relative_rotation_vector(start, sign * end), axis * angle,
                                       atol=1e-9)


ROCKING_AMPLITUDE, ROCKING_RATE = 0.2, 2 * np.pi * 1.0      # rad, rad/s


def rocking_motion(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Torso rocking about a fixed tilted axis: angle A sin(W t), body rate = angle rate x axis."""
    axis = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])
    angle = ROCKING_AMPLITUDE * np.sin(ROCKING_RATE * t)
    rate = ROCKING_AMPLITUDE * ROCKING_RATE * np.cos(ROCKING_RATE * t)
    return quaternion_about(axis, angle), rate * axis


def spinning_motion(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A constant body rate from a tilted start: q(t) = q0 exp(omega t) in closed form."""
    rate = np.array([0.3, -0.2, 0.5])
    start = quaternion_about(np.array([0.0, 1.0, 0.0]), 0.3)
    return quaternion_multiply(start, quaternion_about(rate, np.linalg.norm(rate) * t)), rate


@pytest.mark.parametrize('motion, model_error', [
    (spinning_motion, 0.0),
    # Trapezoid rule against the exact integral of a sinusoidal rate: at most dt^2 A W^3 / 12.
    (rocking_motion, (DT_NS * 1e-9) ** 2 * ROCKING_AMPLITUDE * ROCKING_RATE ** 3 / 12)],
    ids=['spinning', 'rocking'])
def test_gyro_bias_converges_to_an_injected_constant_bias(motion, model_error):
    # Exact orientations, gyro = true body rate + constant bias + white noise. The estimate's error
    # is the averaged noise, std sigma sqrt(dt / (2 tau)) (see GyroBiasEstimator), plus the
    # trapezoid rule's error for a non-constant rate: 4 std + that bound, from 3 tau on.
    tau, dt = 2.0, DT_NS * 1e-9
    tolerance = 4.0 * MEMS_GYRO_STD * np.sqrt(dt / (2.0 * tau)) + model_error
    rng = np.random.default_rng(11)
    estimator = GyroBiasEstimator(tau)
    for k in range(int(12.0 / dt)):
        quaternion, rate = motion(k * dt)
        gyro = rate + MEMS_GYRO_BIAS + rng.normal(0.0, MEMS_GYRO_STD, 3)
        bias = estimator.update(k * DT_NS, quaternion, gyro)
        if k * dt >= 3 * tau and k % 500 == 0:
            assert np.abs(bias - MEMS_GYRO_BIAS).max() < tolerance, (k * dt, bias - MEMS_GYRO_BIAS)
    assert estimator.samples == int(12.0 / dt) - 1


def test_gyro_bias_takes_each_reading_once_at_its_own_time_and_skips_gaps(model):
    # A constant rate with a bias, no noise: every difference gives the bias exactly. A reading
    # reused (restamped) for a later joint state must not count as "no rotation": it is skipped by
    # its own stamp. A gap longer than MAX_GAP_S is not differenced.
    bias = np.array([0.01, -0.02, 0.005])
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)

    def feed(stamp_ns, reading_stamp_ns):
        quaternion, rate = spinning_motion(reading_stamp_ns * 1e-9)
        imu, joints = synthesise(model, stamp_ns, base, np.zeros(3), np.zeros(3), quaternion,
                                 rate, feet, np.zeros((2, 3)))
        imu.angular_velocity += bias
        return estimator.update(imu, joints, None, imu_reading_stamp_ns=reading_stamp_ns)
    feed(0, 0)
    feed(DT_NS, DT_NS)
    feed(2 * DT_NS, DT_NS)                              # the previous reading, restamped
    out = feed(3 * DT_NS, 3 * DT_NS)
    assert estimator.gyro_bias.samples == 2
    np.testing.assert_allclose(out.gyro_bias, bias, atol=1e-9)
    gap_ns = int(GyroBiasEstimator.MAX_GAP_S * 1e9) + DT_NS
    feed(3 * DT_NS + gap_ns, 3 * DT_NS + gap_ns)
    assert estimator.gyro_bias.samples == 2


def test_estimator_removes_the_gyro_bias_from_rates_and_leg_odometry(model):
    # At rest with a biased gyro the orientation does not change, so the bias is the reading itself.
    # The estimate must report zero angular velocity and zero base velocity; uncorrected, the
    # leg-odometry velocity would be off by |b x r| (about 1 cm/s at this bias and leg length).
    estimator = StateEstimator(model)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    for k in range(200):
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY,
                                 np.zeros(3), feet, np.zeros((2, 3)))
        imu.angular_velocity += MEMS_GYRO_BIAS
        out = estimator.update(imu, joints, None)
    np.testing.assert_allclose(out.gyro_bias, MEMS_GYRO_BIAS, atol=1e-12)
    np.testing.assert_allclose(out.base.angular_velocity, np.zeros(3), atol=1e-12)
    assert np.linalg.norm(out.base.linear_velocity) < 1e-6
    lever = np.linalg.norm(feet[0] - base)
    assert np.linalg.norm(np.cross(MEMS_GYRO_BIAS, feet[0] - base)) > 0.5 * 0.017 * lever
    estimator.reset()
    assert not estimator.gyro_bias.bias.any() and estimator.gyro_bias.samples == 0


def test_gyro_bias_estimate_while_stepping_in_the_simulation():
    # The direct loop stepping in place (impacts, the sim's own integrator) with a MEMS gyro's bias
    # and noise. Requirement: from 2 s on the estimate removes at least 90 % of the bias on every
    # axis (then leg odometry errs by < 1 mm/s from it).
    from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
    noise = SensorNoise(gyro_std=MEMS_GYRO_STD, gyro_bias=tuple(MEMS_GYRO_BIAS))
    result = run_direct_loop(DirectLoopConfig(duration_s=6.0, noise=noise, seed=1))
    assert result.survived
    settled = result.t >= 2.0
    error = np.abs(result.estimate_gyro_bias[settled] - MEMS_GYRO_BIAS)
    assert np.all(error < 0.1 * np.abs(MEMS_GYRO_BIAS)), error.max(axis=0)


def test_a_wrong_velocity_locks_the_legs_out_only_until_its_uncertainty_has_grown(model):
    # Reset with a velocity 1 m/s wrong over a resting stance foot: every contact update fails the
    # slip test at first, so only the IMU's prediction acts and P_vv grows as P0 + q t (q =
    # accel_noise_density^2). The test passes again once e^2 / (P0 + q t + R) < threshold, i.e.
    # after t* = (e^2 / threshold - P0 - R) / q = (1 / 16.27 - 0.01 - 0.01) / 0.04 = 1.04 s; from then
    # on the legs correct the velocity to the true 0.
    config = EstimatorConfig(slip_gate=True)
    error = 1.0
    expected_s = ((error ** 2 / config.slip_gate_threshold - config.initial_velocity_std ** 2
                   - config.foot_velocity_noise ** 2) / config.accel_noise_density ** 2)
    base = np.array([0.0, 0.0, standing_height(model)])
    feet = standing_feet(model, base)
    estimator = StateEstimator(model, config)
    estimator.reset(BaseState(0, base, IDENTITY, np.array([error, 0.0, 0.0]), np.zeros(3)))
    released_until_s = 0.0
    for k in range(int(1.5 * expected_s / (DT_NS * 1e-9))):
        imu, joints = synthesise(model, k * DT_NS, base, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3),
                                 feet, np.zeros((2, 3)))
        released = estimator.slipping_foot_updates
        out = estimator.update(imu, joints, 'left_foot')
        if estimator.slipping_foot_updates > released:
            released_until_s = k * DT_NS * 1e-9
    assert released_until_s == pytest.approx(expected_s, rel=0.1)
    np.testing.assert_allclose(out.base.linear_velocity, 0.0, atol=0.01)
