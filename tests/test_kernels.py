"""The compiled kernels of the cores (numba) against their plain-Python definitions (``kernel.py_func``,
the same source run by the interpreter), on random inputs around the robot's working range, and the
angle remainder against IEEE remainder. Agreement to 1e-13 relative (tests/test_core_recordings.py
holds the cores to the code before the kernels)."""

import math

import numpy as np
import pytest

from harpy_leg_control import estimator_kernels, kinematics_kernels, leg_kernels, thrust_allocation
from harpy_leg_control.kinematics import LegInertia, WholeBodyCom, model_leg_constants
from harpy_msgs_py.spatial import rotation_matrix

RTOL, ATOL = 1e-13, 1e-15
CASES = 50


@pytest.fixture(scope='module')
def rng():
    return np.random.default_rng(30)


def random_rotation(rng) -> np.ndarray:
    quaternion = np.array([*rng.normal(scale=0.1, size=3), 1.0])
    return rotation_matrix(quaternion / np.linalg.norm(quaternion))


def joints(model, rng) -> np.ndarray:
    return np.asarray(model.standing_joint_positions) + rng.uniform(-0.4, 0.4, 6)


def compare(kernel, *args) -> None:
    """Run ``kernel`` compiled and as Python on copies of ``args``; every array argument (the
    outputs written in place) and the return value must agree."""
    compiled_args = [np.copy(value) if isinstance(value, np.ndarray) else value for value in args]
    python_args = [np.copy(value) if isinstance(value, np.ndarray) else value for value in args]
    compiled, python = kernel(*compiled_args), kernel.py_func(*python_args)
    for got, expected in zip(compiled_args, python_args):
        if isinstance(got, np.ndarray):
            np.testing.assert_allclose(got, expected, rtol=RTOL, atol=ATOL)
    if isinstance(python, tuple):
        for got, expected in zip(compiled, python):
            np.testing.assert_allclose(got, expected, rtol=RTOL, atol=ATOL)
    elif python is None:
        assert compiled is None
    else:
        assert compiled == pytest.approx(python, rel=RTOL, abs=ATOL)


def test_kinematics_kernels_match_their_python(model, rng):
    legs = model_leg_constants(model)
    com_constants = WholeBodyCom(model)._constants
    for _ in range(CASES):
        q = joints(model, rng)
        for leg in range(2):
            compare(kinematics_kernels.foot_kinematics, legs[leg], q, 3 * leg, np.zeros(3), np.zeros((3, 3)))
            foot = np.zeros(3)
            kinematics_kernels.foot_kinematics(legs[leg], q, 3 * leg, foot, np.zeros((3, 3)))
            compare(kinematics_kernels.inverse_kinematics, legs[leg], *(foot + rng.normal(scale=0.05, size=3)),
                    np.zeros(3))
        compare(kinematics_kernels.whole_body_com, com_constants, q, np.zeros(3), np.zeros((3, 6)))
        compare(kinematics_kernels.com_state, com_constants, random_rotation(rng), rng.normal(size=3),
                rng.normal(size=3), rng.normal(size=3), q, rng.normal(size=6), np.zeros(3), np.zeros(3))
        inertia = LegInertia(model, 0)
        compare(kinematics_kernels.mass_matrix, inertia.constants, inertia.links, q[1], q[2], np.zeros((3, 3)))


def test_angle_remainder_is_ieee_remainder(rng):
    for value in rng.uniform(-2.0 * math.pi, 2.0 * math.pi, 2000):
        assert kinematics_kernels._remainder_tau(value) == math.remainder(value, math.tau)


def test_inverse_kinematics_kernel_reports_unreachable_targets(model):
    legs = model_leg_constants(model)
    q = np.zeros(3)
    assert kinematics_kernels.inverse_kinematics(legs[0], 0.0, 0.1, -2.0, q) == kinematics_kernels.IK_OUT_OF_REACH
    hip = legs[0][:3]
    assert kinematics_kernels.inverse_kinematics(legs[0], *hip, q) == kinematics_kernels.IK_TOO_CLOSE
    assert not q.any()                        # untouched when not solved


def test_estimator_kernels_match_their_python(model, rng):
    legs = model_leg_constants(model)
    for _ in range(CASES):
        compare(estimator_kernels.leg_odometry, legs, random_rotation(rng), rng.normal(size=3), joints(model, rng),
                rng.normal(size=6), rng.normal(size=3), -9.81, model.foot_radius, True, np.zeros((7, 3)))
        covariance = np.cov(rng.normal(size=(12, 40))) + 1e-3 * np.eye(12)
        contact = np.array([True, False])
        compare(estimator_kernels.predict, rng.normal(size=12), covariance, 0.002, rng.normal(size=3),
                rng.normal(size=(2, 3)), contact, rng.uniform(0.0, 1.0, 12))
        plus = np.array([6, 7, 8, 9, 10, 11, 3, 4, 5, 8])
        minus = np.array([0, 1, 2, 0, 1, 2, -1, -1, -1, -1])
        variances = rng.uniform(1e-5, 1e-2, 10)
        state, measured = rng.normal(size=12), rng.normal(size=10)
        compare(estimator_kernels.innovation, state, covariance, measured, plus, minus, variances)
        residual, ph_t, s = estimator_kernels.innovation(state, covariance, measured, plus, minus, variances)
        compare(estimator_kernels.apply_gain, state, covariance, residual, ph_t, s)
        odometry, contacts = rng.normal(size=(7, 3)), np.array([1])
        compare(estimator_kernels.measurement, odometry, 0.02, contacts)
        compare(estimator_kernels.correct, state, covariance, odometry, 0.02, contacts, plus[:10], minus[:10],
                variances)


def test_leg_kernels_match_their_python(model, rng):
    legs = model_leg_constants(model)
    inertia = LegInertia(model, 1)
    for _ in range(CASES):
        q, rotation = joints(model, rng), random_rotation(rng)
        positions, jacobians = np.zeros((2, 3)), np.zeros((2, 3, 3))
        compare(leg_kernels.feet, legs, q, rotation, rng.normal(size=3), positions, jacobians, np.zeros((2, 3)),
                np.zeros((2, 3)))
        leg_kernels.feet(legs, q, rotation, np.zeros(3), positions, jacobians, np.zeros((2, 3)), np.zeros((2, 3)))
        lift_off = positions[1] + rng.normal(scale=0.02, size=3)
        target = positions[1] + rng.normal(scale=0.05, size=3)
        far = positions[1] + [0.0, 0.0, -0.5]                   # out of reach: IK towards the current foot
        outcome = leg_kernels.swing_targets(legs[1], 1.0, 0.25, lift_off, far, 0.05, np.eye(3), np.zeros(3),
                                            np.zeros(3), np.zeros(3), positions[1], jacobians[1], np.zeros(3),
                                            np.zeros(3))
        assert outcome == leg_kernels.SWING_CLIPPED
        for phase in (rng.uniform(-0.1, 1.2), 1.0):
            for aim in (target, far):
                compare(leg_kernels.swing_targets, legs[1], phase, 0.25, lift_off, aim, 0.05, rotation, np.zeros(3),
                        rng.normal(scale=0.2, size=3), rng.normal(scale=0.5, size=3), positions[1], jacobians[1],
                        np.zeros(3), np.zeros(3))
        compare(leg_kernels.swing_torques, inertia.constants, inertia.links, 2500.0, 100.0, rng.normal(size=3),
                rng.normal(size=3), q[3:], rng.normal(size=3), np.zeros(3), np.zeros(3))
        gains = np.array([43.0, 800.0, 60.0, 0.5, 0.02, 0.13, 30.0, 1.0, 40.0, 1.5, 0.0])
        compare(leg_kernels.stance_torques, gains, rotation, rng.normal(size=3), rng.normal(size=3),
                rng.normal(size=3) + [0.0, 0.0, 0.5], positions[0], jacobians[0], rng.normal(size=3),
                rotation @ positions[0], 5.0, 0.02, -0.01, np.zeros(3))
        compare(leg_kernels.stance_foot_force, rotation, jacobians[0], rng.normal(scale=5.0, size=3), np.zeros(3))
        compare(leg_kernels.stance_torques_of_force, rotation, jacobians[0], *rng.normal(size=3), np.zeros(3))


def test_thrust_allocation_kernel_matches_its_python(rng):
    for _ in range(CASES):
        rotation = random_rotation(rng)
        for horizontal in ((0.0, 0.0), tuple(rng.normal(scale=5.0, size=2))):
            compare(thrust_allocation._allocate, rotation, rng.uniform(0.0, 40.0), rng.normal(), rng.normal(),
                    *horizontal, -0.05, 0.16, 0.2, 20.0, np.zeros((2, 3)))
