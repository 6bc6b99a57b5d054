"""StanceQP against statics: every expectation comes from Newton-Euler of the whole robot (m g, the
slope's m g sin(theta) and cos(theta)), Coulomb friction, the limits in config/harpy.yaml and the
joint-torque relation tau = J' f, or from an independent solver (SLSQP) on the problem written out
here, never from an earlier run of the QP."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from harpy_cp_planner.condensed_qp import SolverSettings
from harpy_leg_control.stance_qp import StanceQP, StanceWeights, ball_polytope
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.terrain import SlopeTerrain

TIGHT = SolverSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=200_000)
FORCE_ONLY = StanceWeights(force=1.0, moment=0.0, foot=1e-2, thrust=1e-2)
"""Only the force balance is tracked (and the regularisers)."""
THRUST_BIAS = FORCE_ONLY.thrust / FORCE_ONLY.force
"""Stationarity in a thrust variable free of its limits: 2 w_F r + 2 w_t t_i = 0, so the force
residual r = f + t_L + t_R - m (a_d + g e_z) is -(w_t / w_F) t_i (world frame; in 'body' its
component along z_b is -(w_t / w_F) s_i)."""
FOOT_BELOW_COM = np.array([0.0, 0.0, -0.45])
LIGHT_JACOBIAN = 0.3 * np.eye(3)
"""tau = 0.3 m x f: 13 N m at the robot's weight, inside the 20 N m limits."""
DT = 0.002
ZERO = np.zeros(3)


def levers(model):
    """Thruster force points from the CoM (taken at the torso centre), world = base_link, m."""
    return np.array(model.thruster_mount)


def static_model(model, max_thrust=None, frame='world'):
    """``model`` without the slew limit (static problems), with another thrust limit or frame."""
    changes = dict(thrust_slew_n_per_s=0.0, thrust_frame=frame)
    if max_thrust is not None:
        changes['max_thrust_per_thruster'] = max_thrust
    return dataclasses.replace(model, **changes)


def solve(qp, model, slope_deg=0.0, accel=ZERO, jacobian=LIGHT_JACOBIAN, moment=ZERO, ticks=1, dt=DT,
          torso_z=(0.0, 0.0, 1.0)):
    normal = SlopeTerrain(slope_deg).slope_normal()
    result = None
    for _ in range(ticks):
        result = qp.solve(np.asarray(accel, float), moment, FOOT_BELOW_COM, levers(model), normal, jacobian, dt,
                          np.asarray(torso_z, float))
    assert result.status == 'solved' and not result.fallback_used
    return result, normal


def weight(model):
    return model.total_mass * GRAVITY


@pytest.mark.parametrize('max_thrust', [0.0, 25.0])
def test_flat_ground_at_rest_the_foot_carries_the_weight(model, max_thrust):
    qp = StanceQP(static_model(model, max_thrust), weights=FORCE_ONLY, settings=TIGHT)
    result, _ = solve(qp, model)
    assert result.force[2] + result.thrust[:, 2].sum() == pytest.approx(weight(model), abs=1e-4)
    np.testing.assert_allclose(result.force, [0.0, 0.0, weight(model)], atol=1e-4)  # thrust costs
    np.testing.assert_allclose(result.thrust, 0.0, atol=1e-4)
    np.testing.assert_allclose(result.tau, LIGHT_JACOBIAN.T @ result.force, atol=1e-12)
    assert result.friction_use == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize('slope_deg', [10.0, 20.0])
def test_a_gentle_slope_needs_m_g_sin_theta_of_friction(model, slope_deg):
    # tan(theta) below mu x margin: the ground alone holds, f = m g e_z, i.e. m g sin(theta) along
    # the slope and m g cos(theta) on its normal.
    qp = StanceQP(static_model(model, 0.0), weights=FORCE_ONLY, settings=TIGHT)
    result, normal = solve(qp, model, slope_deg)
    theta, mg = math.radians(slope_deg), weight(model)
    normal_force = float(result.force @ normal)
    assert normal_force == pytest.approx(mg * math.cos(theta), abs=1e-4)
    assert np.linalg.norm(result.force - normal_force * normal) == pytest.approx(mg * math.sin(theta), abs=1e-4)
    mu = model.foot_friction * model.ground_friction
    assert result.friction_use == pytest.approx(math.tan(theta) / mu, abs=1e-6)


@pytest.mark.parametrize('slope_deg', [30.0, 35.0])
def test_a_steep_slope_without_thrust_hits_the_friction_pyramid(model, slope_deg):
    # mu x margin < tan(theta): the nearest force the pyramid allows to m g e_z lies on its uphill
    # corner ray d = n + mu' e: f = (m g e_z . d / |d|^2) d, so f_n = m g (cos + mu' sin) / (1 + mu'^2)
    # and friction use = margin.
    qp = StanceQP(static_model(model, 0.0), weights=FORCE_ONLY, settings=TIGHT)
    result, normal = solve(qp, model, slope_deg)
    theta, margin = math.radians(slope_deg), qp.friction_margin
    mu_prime = margin * model.foot_friction * model.ground_friction
    assert math.tan(theta) > mu_prime
    uphill = SlopeTerrain(slope_deg).uphill_tangent()
    normal_force = weight(model) * (math.cos(theta) + mu_prime * math.sin(theta)) / (1.0 + mu_prime ** 2)
    np.testing.assert_allclose(result.force, normal_force * (normal + mu_prime * uphill), atol=1e-4)
    assert result.friction_use == pytest.approx(margin, abs=1e-6)
    np.testing.assert_allclose(result.thrust, 0.0, atol=1e-6)


@pytest.mark.parametrize('frame', ['world', 'body'])
@pytest.mark.parametrize('slope_deg', [35.0, 45.0])
def test_thrust_carries_what_friction_cannot_above_atan_mu(model, slope_deg, frame):
    # With the thrusters allowed the force balance f + t_L + t_R = m g e_z holds again up to the
    # regulariser's bias (THRUST_BIAS), with the foot inside the pyramid (|f_t| <= mu' f_n) and each
    # thruster inside its limit. Body-fixed thrusters push along the torso axis only, so the torso
    # leans 30 deg into the slope (upright, their thrust would leave the foot force vertical, at
    # tan(theta) of friction whatever its size).
    mu = model.foot_friction * model.ground_friction
    assert math.radians(slope_deg) > math.atan(mu)
    lean = math.radians(30.0)
    torso_z = np.array([math.sin(lean), 0.0, math.cos(lean)]) if frame == 'body' else np.array([0.0, 0.0, 1.0])
    qp = StanceQP(static_model(model, frame=frame), weights=FORCE_ONLY, settings=TIGHT)
    result, normal = solve(qp, model, slope_deg, torso_z=torso_z)
    residual = result.force + result.thrust.sum(axis=0) - [0.0, 0.0, weight(model)]
    if frame == 'world':
        np.testing.assert_allclose(residual, -THRUST_BIAS * result.thrust[0], atol=1e-5)
        np.testing.assert_allclose(result.thrust[0], result.thrust[1], atol=1e-5)
    else:
        thrust = result.thrust @ torso_z                          # s_L, s_R
        np.testing.assert_allclose(result.thrust, np.outer(thrust, torso_z), atol=1e-9)
        assert residual @ torso_z == pytest.approx(-THRUST_BIAS * thrust[0], abs=1e-5)
        assert np.linalg.norm(residual) < 0.5
    assert result.friction_use <= qp.friction_margin + 1e-6
    assert np.linalg.norm(result.thrust, axis=1).max() <= model.max_thrust_per_thruster + 1e-6
    assert result.force @ normal >= qp.min_normal_force - 1e-6
    assert np.linalg.norm(result.thrust.sum(axis=0)) > 5.0


def test_torque_limits_bind_when_the_jacobian_is_scaled(model):
    # tau = J' f with J = k R (R a rotation, k = 1.2 m): |tau| = k |f| <= 20 N m caps the foot, so
    # with no thrust it gives the weight only up to a torque limit; with thrust the rest is thrust.
    rotation = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    jacobian = 1.2 * rotation
    limit = model.torque_limits[:3]
    for max_thrust in (0.0, 25.0):
        qp = StanceQP(static_model(model, max_thrust), weights=FORCE_ONLY, settings=TIGHT)
        result, _ = solve(qp, model, jacobian=jacobian)
        assert np.all(np.abs(result.tau) <= limit + 1e-6)
        assert np.abs(result.tau).max() == pytest.approx(limit.max(), abs=1e-6)     # a limit binds
        np.testing.assert_allclose(result.tau, jacobian.T @ result.force, atol=1e-12)
        if max_thrust > 0.0:
            residual = result.force + result.thrust.sum(axis=0) - [0, 0, weight(model)]
            np.testing.assert_allclose(residual, -THRUST_BIAS * result.thrust[0], atol=1e-5)
        else:
            assert result.force[2] < weight(model) - 1.0


def test_minimum_normal_force_binds_when_free_fall_is_asked(model):
    # a_d = -g e_z asks for no ground force at all; the foot keeps f_min, and the world-frame
    # thrusters pull down by f_min so that the force balance still holds.
    qp = StanceQP(static_model(model), weights=FORCE_ONLY, settings=TIGHT, min_normal_force_n=3.0)
    result, normal = solve(qp, model, accel=[0.0, 0.0, -GRAVITY])
    assert result.force @ normal == pytest.approx(3.0, abs=1e-6)
    residual = result.force + result.thrust.sum(axis=0)
    np.testing.assert_allclose(residual, -THRUST_BIAS * result.thrust[0], atol=1e-5)
    assert result.thrust[:, 2].sum() == pytest.approx(-3.0, abs=0.05)


@pytest.mark.parametrize('frame', ['world', 'body'])
def test_each_thruster_saturates_at_its_model_limit(model, frame):
    # a_d = +g e_z asks for 2 m g = 88 N; the foot gives at most 20 N (J = I, 20 N m) and each
    # thruster at most its 25 N straight up (a vertex of the world-frame hull, the body-frame bound).
    qp = StanceQP(static_model(model, frame=frame), weights=FORCE_ONLY, settings=TIGHT)
    result, _ = solve(qp, model, accel=[0.0, 0.0, GRAVITY], jacobian=np.eye(3))
    limit = model.max_thrust_per_thruster
    np.testing.assert_allclose(result.thrust, [[0.0, 0.0, limit]] * 2, atol=1e-4)
    assert result.force[2] == pytest.approx(model.torque_limits[2], abs=1e-4)


@pytest.mark.parametrize('frame', ['world', 'body'])
def test_thrust_rises_no_faster_than_the_model_slew_rate(model, frame):
    # J = I caps the foot at 20 N: 24 N of thrust is needed, but each thrust variable moves at most
    # slew x dt (30 N/s x 2 ms = 0.06 N) per solve from 0, so after k solves each is 0.06 k N.
    slewed = dataclasses.replace(model, thrust_frame=frame)
    qp = StanceQP(slewed, weights=FORCE_ONLY, settings=TIGHT)
    step = model.thrust_slew_n_per_s * DT
    for ticks in (1, 9):
        result, _ = solve(qp, model, jacobian=np.eye(3), ticks=ticks)
    np.testing.assert_allclose(result.thrust[:, 2], 10 * step, atol=1e-6)
    qp.reset()
    result, _ = solve(qp, model, jacobian=np.eye(3), dt=0.1)                # 3 N allowed this time
    np.testing.assert_allclose(result.thrust[:, 2], model.thrust_slew_n_per_s * 0.1, atol=1e-6)


def test_the_thrust_hull_lies_inside_the_ball_and_reaches_it(model):
    normals, offsets = ball_polytope()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    directions = np.random.default_rng(2).normal(size=(20000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # Largest radius of the hull along each direction: min over rows of b_k / |n_k . u|.
    reach = np.min(offsets[None, :] / np.maximum(np.abs(directions @ normals.T), 1e-15), axis=1)
    assert reach.max() <= 1.0 + 1e-12
    assert reach.min() >= offsets.min() - 1e-12 and offsets.min() > 0.86
    for point in ([0, 0, 1], [1, 0, 0], [0, -1, 0], [math.sqrt(0.5), 0, math.sqrt(0.5)]):
        rows = np.abs(normals @ np.array(point, float)) - offsets
        assert rows.max() == pytest.approx(0.0, abs=1e-12)        # on the hull's boundary, inside


def _slsqp(model, qp, arguments, weights):
    """The same problem stated from its physics here and solved by SLSQP (world-frame thrust)."""
    a, moment, r_f, r_t, n, jacobian = (arguments[key] for key in
                                        ('accel', 'moment', 'foot_lever', 'thruster_levers', 'normal', 'jacobian'))
    m, mu_prime = model.total_mass, qp.friction_margin * qp.mu
    wanted = np.concatenate([m * (a + [0, 0, GRAVITY]), moment])

    def cost(x):
        f, t = x[:3], x[3:].reshape(2, 3)
        wrench = np.concatenate([f + t.sum(axis=0), np.cross(r_f, f) + np.cross(r_t, t).sum(axis=0)])
        residual = wrench - wanted
        return (weights.force * residual[:3] @ residual[:3] + weights.moment * residual[3:] @ residual[3:]
                + weights.foot * np.sum((f - wanted[:3]) ** 2) + weights.thrust * x[3:] @ x[3:])

    t1 = np.array([0, 0, 1.0]) - n[2] * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    normals, offsets = ball_polytope()
    bound = offsets * model.max_thrust_per_thruster
    limits = np.asarray(model.torque_limits[:3])
    constraints = [
        {'type': 'ineq', 'fun': lambda x: np.array([mu_prime * (n @ x[:3]) - s1 * (t1 @ x[:3]) - s2 * (t2 @ x[:3])
                                                     for s1 in (1, -1) for s2 in (1, -1)])},
        {'type': 'ineq', 'fun': lambda x: np.array([n @ x[:3] - qp.min_normal_force])},
        {'type': 'ineq', 'fun': lambda x: np.concatenate([limits - jacobian.T @ x[:3], limits + jacobian.T @ x[:3]])},
        {'type': 'ineq', 'fun': lambda x: np.concatenate(
            [bound - np.abs(normals @ x[3 + 3 * i:6 + 3 * i]) for i in range(2)])}]
    start = np.concatenate([wanted[:3] * 0.5, [0, 0, 5.0, 0, 0, 5.0]])
    answer = minimize(cost, start, method='SLSQP', constraints=constraints,
                      options={'ftol': 1e-14, 'maxiter': 2000})
    assert answer.success, answer.message
    return answer.x, cost


@pytest.mark.parametrize('seed', range(6))
def test_the_solution_is_optimal_against_an_independent_solver(model, seed):
    # Random slope, CoM offset, desired acceleration and moment; the full wrench tracked. The QP's
    # answer must satisfy every constraint and cost no more than SLSQP's answer (same optimum).
    rng = np.random.default_rng(seed)
    weights = StanceWeights(force=1.0, moment=4.0, foot=1e-3, thrust=1e-2)
    qp = StanceQP(static_model(model), weights=weights, settings=TIGHT)
    arguments = dict(accel=rng.normal(0.0, 1.0, 3), moment=rng.normal(0.0, 0.5, 3),
                     foot_lever=FOOT_BELOW_COM + rng.normal(0.0, 0.05, 3),
                     thruster_levers=levers(model) + rng.normal(0.0, 0.02, 3),
                     normal=SlopeTerrain(rng.uniform(0.0, 45.0), rng.uniform(-180, 180)).slope_normal(),
                     jacobian=0.4 * np.eye(3) + rng.normal(0.0, 0.1, (3, 3)), dt=DT)
    result = qp.solve(**arguments)
    assert result.status == 'solved'
    expected, cost = _slsqp(model, qp, arguments, weights)
    ours = np.concatenate([result.force, result.thrust.reshape(-1)])
    assert cost(ours) <= cost(expected) * (1.0 + 1e-6) + 1e-8
    np.testing.assert_allclose(ours, expected, atol=2e-3)
    assert result.friction_use <= qp.friction_margin + 1e-6
    assert np.all(np.abs(result.tau) <= model.torque_limits[:3] + 1e-6)


def test_the_control_loop_tolerances_stay_within_a_tenth_of_a_newton(model):
    # DEFAULT_SETTINGS (1e-3) against a 1e-9 solve of the same 200 random tick-like problems, each
    # started from the same previous thrust (the slew limit on).
    rng = np.random.default_rng(11)
    fast, exact = StanceQP(model), StanceQP(model, settings=TIGHT)
    accel, moment, slope, previous = np.zeros(3), np.zeros(3), 20.0, np.zeros((2, 3))
    for _ in range(200):
        accel, moment = accel + rng.normal(0.0, 0.1, 3), moment + rng.normal(0.0, 0.05, 3)
        slope = float(np.clip(slope + rng.normal(0.0, 1.0), 0.0, 45.0))
        arguments = (accel, moment, FOOT_BELOW_COM, levers(model), SlopeTerrain(slope).slope_normal(),
                     np.eye(3) * 0.5, DT)
        exact.reset(previous)
        ours, reference = fast.solve(*arguments), exact.solve(*arguments)
        previous = ours.thrust
        assert ours.status == reference.status == 'solved'
        np.testing.assert_allclose(ours.force, reference.force, atol=0.1)
        np.testing.assert_allclose(ours.thrust, reference.thrust, atol=0.1)


def test_a_repeated_problem_is_warm_started(model):
    qp = StanceQP(model)
    arguments = (np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.2, 0.0]), FOOT_BELOW_COM, levers(model),
                 SlopeTerrain(30.0).slope_normal(), LIGHT_JACOBIAN, DT)
    first = qp.solve(*arguments)
    again = qp.solve(*arguments)
    assert first.status == again.status == 'solved'
    assert again.iterations <= first.iterations


@pytest.mark.parametrize('change', [dict(accel=[np.nan, 0, 0]), dict(normal=[0, 0, 0]),
                                    dict(jacobian=np.eye(2)), dict(dt=0.0), dict(dt=float('inf')),
                                    dict(thruster_levers=[1.0, 2.0, 3.0])])
def test_invalid_input_returns_the_last_good_solution(model, change):
    qp = StanceQP(static_model(model), weights=FORCE_ONLY, settings=TIGHT)
    good, normal = solve(qp, model, slope_deg=20.0)
    arguments = dict(accel=ZERO, moment=ZERO, foot_lever=FOOT_BELOW_COM, thruster_levers=levers(model),
                     normal=normal, jacobian=LIGHT_JACOBIAN, dt=DT)
    arguments.update(change)
    result = qp.solve(**arguments)
    assert result.fallback_used and result.status == 'invalid input'
    np.testing.assert_array_equal(result.force, good.force)


def test_body_frame_thrust_needs_the_torso_axis(model):
    qp = StanceQP(static_model(model, frame='body'))
    result = qp.solve(ZERO, ZERO, FOOT_BELOW_COM, levers(model), np.array([0, 0, 1.0]), LIGHT_JACOBIAN, DT)
    assert result.fallback_used and result.status == 'invalid input'


@pytest.mark.parametrize('kwargs', [dict(leg=2), dict(friction_margin=0.0), dict(friction_margin=1.5),
                                    dict(min_normal_force_n=-1.0), dict(min_normal_force_n=float('nan'))])
def test_bad_settings_are_refused(model, kwargs):
    with pytest.raises(ValueError):
        StanceQP(model, **kwargs)


@pytest.mark.parametrize('kwargs', [dict(thrust=0.0), dict(foot=0.0), dict(force=-1.0), dict(moment=float('inf'))])
def test_bad_weights_are_refused(kwargs):
    with pytest.raises(ValueError):
        StanceWeights(**kwargs)


def test_a_sigint_during_a_solve_reaches_the_process_handler(model):
    # As for the condensed QP: OSQP swallows a Ctrl-C during its solve; the QP raises it again.
    import os
    import signal
    import threading

    qp = StanceQP(model, settings=SolverSettings(eps_abs=1e-300, eps_rel=1e-300, max_iter=20_000_000))
    seen = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: seen.append(number))
    sender = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        sender.start()
        result = qp.solve(np.array([0.5, 0.2, 0.0]), np.array([0.2, 0.0, 0.1]), FOOT_BELOW_COM, levers(model),
                          SlopeTerrain(35.0).slope_normal(), LIGHT_JACOBIAN, DT)
        sender.join()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert result.status == 'interrupted' and result.fallback_used
    assert seen == [signal.SIGINT]
