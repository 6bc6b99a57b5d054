"""Condensed QP (eqs. 19-25): discretisation, prediction, cost, OSQP against closed forms and KKT."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from harpy_cp_planner import vlip
from harpy_cp_planner.condensed_qp import (CondensedQP, SolverSettings, continuous_state_space,
                                           discretize_zoh, prediction_matrices, shifted)

MASS, Z0 = 4.5, 0.5
OMEGA = vlip.omega(0.0, MASS, Z0)
GAIN = (0.7, 1.4)


def test_state_space_eigenvalues_are_plus_minus_omega():
    a, b = continuous_state_space(OMEGA, GAIN)
    values = np.sort(np.linalg.eigvals(a).real)
    np.testing.assert_allclose(values, [-OMEGA, -OMEGA, OMEGA, OMEGA], rtol=1e-12)
    assert b.shape == (4, 2)


def test_zoh_matches_closed_form_and_ode():
    dt = 0.03
    a, b = continuous_state_space(OMEGA, GAIN)
    a_d, b_d = discretize_zoh(a, b, dt)
    ch, sh = math.cosh(OMEGA * dt), math.sinh(OMEGA * dt)
    for axis, k in enumerate(GAIN):
        p, xi = axis, axis + 2
        # e^(A dt) of [[0, w/K], [K w, 0]] and int_0^dt e^(A s) ds [1, 0]' by hand
        np.testing.assert_allclose(a_d[np.ix_([p, xi], [p, xi])],
                                   [[ch, sh / k], [k * sh, ch]], rtol=1e-12)
        np.testing.assert_allclose(b_d[[p, xi], axis], [sh / OMEGA, k * (ch - 1.0) / OMEGA], rtol=1e-12)
    # independent check: integrate x' = A x + B u with u held constant over dt
    x0, u = np.array([0.02, -0.01, 0.005, 0.03]), np.array([0.2, -0.1])
    ode = solve_ivp(lambda _t, x: a @ x + b @ u, (0.0, dt), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ode.y[:, -1], a_d @ x0 + b_d @ u, atol=1e-12)


def test_prediction_equals_step_by_step_rollout():
    horizon = 12
    a, b = continuous_state_space(OMEGA, GAIN)
    a_d, b_d = discretize_zoh(a, b, 0.025)
    f, g = prediction_matrices(a_d, b_d, horizon)
    rng = np.random.default_rng(3)
    x0, u = rng.normal(size=4), rng.normal(size=(horizon, 2))
    states = [x0]
    for k in range(horizon):
        states.append(a_d @ states[-1] + b_d @ u[k])      # eq. (20)
    np.testing.assert_allclose(f @ x0 + g @ u.reshape(-1), np.concatenate(states), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(g[:4], 0.0)


def test_quadratic_form_equals_the_cost_sum():
    x_d = np.array([0.01, -0.02, 0.0, 0.005])
    qp = CondensedQP(OMEGA, horizon=15, x_d=x_d)
    rng = np.random.default_rng(7)
    x0 = rng.normal(scale=0.05, size=4)
    c = qp.linear_term(x0)
    for _ in range(5):
        u = rng.normal(scale=0.2, size=(15, 2))
        flat = u.reshape(-1)
        # J(u) - J(0) = u' P u + c' u exactly (the constant term cancels)
        assert qp.cost(u, x0) - qp.cost(np.zeros_like(u), x0) == pytest.approx(
            flat @ qp.p @ flat + c @ flat, rel=1e-10, abs=1e-12)


def test_osqp_equals_closed_form_with_inactive_bounds():
    qp = CondensedQP(OMEGA, u_min=(-50.0, -50.0), u_max=(50.0, 50.0))
    for x0 in ([0.05, -0.02, 0.01, 0.0], [-0.1, 0.08, -0.03, 0.02]):
        result = qp.solve(np.array(x0))
        assert result.status == 'solved' and not result.fallback_used
        np.testing.assert_allclose(result.u, qp.solve_unconstrained(np.array(x0)), atol=1e-6)
        # the closed form is the stationary point of u'Pu + c'u
        u = qp.solve_unconstrained(np.array(x0)).reshape(-1)
        np.testing.assert_allclose(2.0 * qp.p @ u + qp.linear_term(np.array(x0)), 0.0, atol=1e-10)


def test_active_bounds_satisfy_bounds_and_kkt():
    bound = 0.3
    qp = CondensedQP(OMEGA, u_min=(-bound, -bound), u_max=(bound, bound))
    x0 = np.array([0.3, -0.25, 0.1, -0.05])
    assert np.max(np.abs(qp.solve_unconstrained(x0))) > bound      # the bounds really bind
    result = qp.solve(x0)
    assert result.status == 'solved'
    u = result.u.reshape(-1)
    assert np.all(np.abs(u) <= bound + 1e-12)
    gradient = 2.0 * qp.p @ u + qp.linear_term(x0)
    at_upper, at_lower = u > bound - 1e-6, u < -bound + 1e-6
    interior = ~(at_upper | at_lower)
    scale = np.max(np.abs(gradient))
    assert at_upper.any() and at_lower.any()
    # KKT for box constraints: zero gradient inside, pushing outwards on an active bound
    assert np.all(np.abs(gradient[interior]) < 1e-4 * scale)
    assert np.all(gradient[at_upper] < 1e-4 * scale)
    assert np.all(gradient[at_lower] > -1e-4 * scale)
    # an independent bounded solver finds no lower cost
    reference = minimize(lambda v: v @ qp.p @ v + qp.linear_term(x0) @ v, np.zeros(u.size),
                         jac=lambda v: 2.0 * qp.p @ v + qp.linear_term(x0), method='L-BFGS-B',
                         bounds=[(-bound, bound)] * u.size, options={'ftol': 1e-15, 'gtol': 1e-12})
    ours = u @ qp.p @ u + qp.linear_term(x0) @ u
    assert ours <= reference.fun + 1e-7 * abs(reference.fun)


def test_general_inequality_is_respected():
    horizon = 10
    a_in = np.zeros((1, 2 * horizon))
    a_in[0, 0::2] = 1.0                         # sum of the x inputs over the horizon
    qp = CondensedQP(OMEGA, horizon=horizon, a_in=a_in, b_in=np.array([-0.4]))
    x0 = np.array([-0.05, 0.0, 0.0, 0.0])       # unconstrained answer: positive x inputs
    assert a_in[0] @ qp.solve_unconstrained(x0).reshape(-1) > -0.4
    result = qp.solve(x0)
    assert result.status == 'solved'
    assert float(a_in[0] @ result.u.reshape(-1)) <= -0.4 + 1e-6
    reference = minimize(lambda v: v @ qp.p @ v + qp.linear_term(x0) @ v, np.zeros(2 * horizon),
                         method='SLSQP', bounds=[(-0.5, 0.5)] * (2 * horizon),
                         constraints=[{'type': 'ineq', 'fun': lambda v: -0.4 - a_in[0] @ v}],
                         options={'ftol': 1e-14, 'maxiter': 500})
    np.testing.assert_allclose(result.u.reshape(-1), reference.x, atol=1e-4)


def test_warm_started_solves_agree_with_cold_solves():
    warm = CondensedQP(OMEGA, u_min=(-0.2, -0.2), u_max=(0.2, 0.2))
    rng = np.random.default_rng(11)
    x0 = np.array([0.1, -0.1, 0.02, 0.0])
    for _ in range(20):
        x0 = x0 + rng.normal(scale=0.01, size=4)
        cold = CondensedQP(OMEGA, u_min=(-0.2, -0.2), u_max=(0.2, 0.2)).solve(x0)
        np.testing.assert_allclose(warm.solve(x0).u, cold.u, atol=1e-6)


def test_new_omega_updates_matrices_and_solution():
    qp = CondensedQP(OMEGA, u_min=(-50.0, -50.0), u_max=(50.0, 50.0))
    x0 = np.array([0.05, 0.03, -0.01, 0.02])
    before = qp.solve(x0).u
    omega_thrust = vlip.omega(22.0, MASS, Z0)
    old_p = qp.p.copy()
    qp.set_omega(omega_thrust)
    assert not np.allclose(qp.p, old_p)
    fresh = CondensedQP(omega_thrust, u_min=(-50.0, -50.0), u_max=(50.0, 50.0))
    np.testing.assert_allclose(qp.p, fresh.p, rtol=1e-12)
    after = qp.solve(x0)
    np.testing.assert_allclose(after.u, qp.solve_unconstrained(x0), atol=1e-6)
    np.testing.assert_allclose(after.u, fresh.solve(x0).u, atol=1e-6)
    assert not np.allclose(after.u, before, atol=1e-4)


def test_failures_fall_back_and_never_raise():
    horizon = 8
    a_in = np.zeros((1, 2 * horizon))
    a_in[0, 0] = 1.0
    qp = CondensedQP(OMEGA, horizon=horizon, a_in=a_in, b_in=np.array([10.0]))
    infeasible = np.array([-1.0])               # u_0x <= -1 against the box u_0x >= -0.5
    first = qp.solve(np.array([0.01, 0.0, 0.0, 0.0]), b_in=infeasible)
    assert first.fallback_used and 'infeasible' in first.status
    np.testing.assert_array_equal(first.u, 0.0)          # no good solution yet: zero
    good = qp.solve(np.array([0.02, -0.01, 0.0, 0.0]), b_in=np.array([10.0]))
    assert not good.fallback_used
    failed = qp.solve(np.array([0.02, -0.01, 0.0, 0.0]), b_in=infeasible)
    assert failed.fallback_used
    np.testing.assert_array_equal(failed.u, shifted(good.u))
    np.testing.assert_array_equal(failed.u[-1], good.u[-1])
    for bad in (np.array([np.nan, 0.0, 0.0, 0.0]), np.array([0.0, np.inf, 0.0, 0.0]), np.zeros(3)):
        result = qp.solve(bad)
        assert result.fallback_used and result.status == 'invalid input'
        assert np.all(np.isfinite(result.u))
    recovered = qp.solve(np.array([0.02, -0.01, 0.0, 0.0]), b_in=np.array([10.0]))
    np.testing.assert_allclose(recovered.u, good.u, atol=1e-6)


@pytest.mark.parametrize('settings, status', [
    (SolverSettings(max_iter=1), 'maximum iterations reached'),
    (SolverSettings(time_limit_s=1e-9), 'run time limit reached'),
])
def test_iteration_and_time_limits_fall_back(settings, status):
    qp = CondensedQP(OMEGA, settings=settings)
    result = qp.solve(np.array([0.3, -0.2, 0.1, 0.0]))
    assert result.status == status and result.fallback_used
    np.testing.assert_array_equal(result.u, 0.0)


def test_solver_prints_nothing(capfd):
    qp = CondensedQP(OMEGA)
    for index in range(5):
        qp.solve(np.array([0.01 * index, 0.0, 0.0, 0.0]))
    qp.set_omega(vlip.omega(10.0, MASS, Z0))
    qp.solve(np.array([0.02, 0.0, 0.0, 0.0]))
    captured = capfd.readouterr()
    assert captured.out == '' and captured.err == ''


@pytest.mark.parametrize('kwargs, message', [
    ({'horizon': 0}, 'horizon'),
    ({'dt': 0.0}, 'dt'),
    ({'q_diag': (1.0, 1.0, 1.0)}, 'q_diag'),
    ({'q_diag': (-1.0, 1.0, 1.0, 1.0)}, 'q_diag'),
    ({'r_diag': (0.0, 1.0)}, 'r_diag'),
    ({'u_min': (1.0, 0.0), 'u_max': (0.0, 0.0)}, 'u_min'),
])
def test_bad_construction_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CondensedQP(OMEGA, **kwargs)


# ---------------------------------------------------------------- horizontal thrust as an input


def test_thrust_zoh_matches_the_closed_form_of_the_vlip_with_thrust():
    # Per axis A = [[0, w/K], [K w, 0]] and the thrust column b_f = [0, K / (m w)]' (xi' = K w p +
    # K f / (m w)); int_0^dt e^(A s) ds b_f by hand = [(cosh - 1) / (m w^2), K sinh / (m w^2)].
    dt = 0.03
    a, b = continuous_state_space(OMEGA, GAIN, thrust_mass=MASS)
    assert b.shape == (4, 4)
    a_d, b_d = discretize_zoh(a, b, dt)
    a_paper, b_paper = discretize_zoh(*continuous_state_space(OMEGA, GAIN), dt)
    np.testing.assert_array_equal(a_d, a_paper)
    np.testing.assert_allclose(b_d[:, :2], b_paper, rtol=1e-12, atol=1e-15)
    ch, sh = math.cosh(OMEGA * dt), math.sinh(OMEGA * dt)
    for axis, k in enumerate(GAIN):
        column = b_d[:, 2 + axis]
        np.testing.assert_allclose(column[[axis, axis + 2]],
                                   [(ch - 1.0) / (MASS * OMEGA ** 2), k * sh / (MASS * OMEGA ** 2)], rtol=1e-10)
        np.testing.assert_allclose(np.delete(column, [axis, axis + 2]), 0.0, atol=1e-15)


def test_thrust_prediction_matches_integrated_com_dynamics_and_the_dcm_equation():
    # Independent physics: the CoM over a fixed foot at the origin with a piecewise-constant
    # horizontal thrust, c'' = w^2 c + f / m, integrated finely; K = 1 and x'_ref = 0, so the QP
    # state is p = c, xi = c' / w (eq. 17). The prediction F x0 + G u (u = 0, f_k given) must
    # reproduce it, and the absolute capture point c + c' / w must follow xi' = w (xi - p) + f / (m w)
    # in closed form over each step: xi_{k+1} = e^(w dt) xi_k + (e^(w dt) - 1) f_k / (m w^2).
    horizon, dt = 8, 0.025
    qp = CondensedQP(OMEGA, horizon=horizon, dt=dt, thrust_mass=MASS, thrust_max_n=100.0)
    rng = np.random.default_rng(11)
    forces = rng.uniform(-30.0, 30.0, size=(horizon, 2))
    c0, v0 = np.array([0.02, -0.01]), np.array([0.3, -0.2])
    state = np.concatenate([c0, v0])
    com = [c0]
    velocity = [v0]
    for k in range(horizon):
        ode = solve_ivp(lambda _t, y, f=forces[k]: np.concatenate([y[2:], OMEGA ** 2 * y[:2] + f / MASS]),
                        (0.0, dt), state, rtol=1e-12, atol=1e-14)
        state = ode.y[:, -1]
        com.append(state[:2])
        velocity.append(state[2:])
    com, velocity = np.array(com), np.array(velocity)
    inputs = np.column_stack([np.zeros((horizon, 2)), forces]).reshape(-1)
    x0 = np.concatenate([c0, v0 / OMEGA])
    predicted = (qp.f @ x0 + qp.g @ inputs).reshape(horizon + 1, 4)
    np.testing.assert_allclose(predicted[:, :2], com, atol=1e-10)
    np.testing.assert_allclose(predicted[:, 2:], velocity / OMEGA, atol=1e-10)
    dcm = com + velocity / OMEGA
    growth = math.exp(OMEGA * dt)
    np.testing.assert_allclose(dcm[1:], growth * dcm[:-1] + (growth - 1.0) * forces / (MASS * OMEGA ** 2),
                               atol=1e-10)


def test_thrust_qp_equals_its_closed_form_with_inactive_bounds():
    qp = CondensedQP(OMEGA, u_min=(-50.0, -50.0), u_max=(50.0, 50.0), thrust_mass=MASS,
                     thrust_r_diag=(0.02, 0.03), thrust_max_n=1e4)
    assert qp.inputs_per_step == 4 and qp.p.shape == (80, 80)
    x0 = np.array([0.05, -0.02, 0.1, 0.04])
    result = qp.solve(x0)
    assert result.status == 'solved' and result.u.shape == (20, 4)
    # OSQP's tolerances are relative (1e-7): f is in N, tens of them
    np.testing.assert_allclose(result.u, qp.solve_unconstrained(x0), rtol=1e-5, atol=1e-6)
    # J(u) - J(0) = u' P u + c' u with the thrust weights in R
    u = result.u.reshape(-1)
    assert qp.cost(result.u, x0) - qp.cost(np.zeros_like(result.u), x0) == pytest.approx(
        u @ qp.p @ u + qp.linear_term(x0) @ u, rel=1e-9)


def test_thrust_bound_is_the_octagon_inside_the_circle():
    # A large capture point error drives f onto its bound: every step's f lies inside |f| <= f_max,
    # on the octagon of apothem f_max cos(pi / 8), and the bound follows set_thrust_limit.
    qp = CondensedQP(OMEGA, thrust_mass=MASS, thrust_r_diag=(1e-4, 1e-4), thrust_max_n=40.0)
    x0 = np.array([0.0, 0.0, 0.6, 0.35])
    for limit in (40.0, 12.0, 0.0):
        qp.set_thrust_limit(limit)
        result = qp.solve(x0)
        assert not result.fallback_used
        f = result.u[:, 2:]
        apothem = math.cos(math.pi / 8.0) * limit
        tolerance = 1e-4 * max(limit, 1.0)
        assert np.all(np.hypot(f[:, 0], f[:, 1]) <= limit + tolerance)
        for direction in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 1.0]) / math.sqrt(2.0),
                          np.array([1.0, -1.0]) / math.sqrt(2.0)):
            assert np.all(np.abs(f @ direction) <= apothem + tolerance)
        if limit > 0.0:
            # the error pushes xi_x and xi_y up: f opposes it and saturates the octagon on step 0
            assert f[0, 0] < 0.0 and f[0, 1] < 0.0
            assert float(np.hypot(*f[0])) > apothem - tolerance


def test_thrust_with_zero_budget_leaves_the_papers_solution():
    paper = CondensedQP(OMEGA)
    with_thrust = CondensedQP(OMEGA, thrust_mass=MASS, thrust_max_n=0.0)
    for x0 in ([0.05, -0.02, 0.01, 0.0], [-0.3, 0.2, -0.1, 0.05]):
        expected, got = paper.solve(np.array(x0)), with_thrust.solve(np.array(x0))
        np.testing.assert_allclose(got.u[:, :2], expected.u, atol=1e-6)
        np.testing.assert_allclose(got.u[:, 2:], 0.0, atol=1e-9)
    with pytest.raises(ValueError, match='no thrust inputs'):
        paper.set_thrust_limit(10.0)
    for bad in (-1.0, float('nan')):
        with pytest.raises(ValueError, match='thrust_max_n'):
            with_thrust.set_thrust_limit(bad)
    with pytest.raises(ValueError, match='thrust_r_diag'):
        CondensedQP(OMEGA, thrust_mass=MASS, thrust_r_diag=(0.0, 1.0))


def test_a_sigint_during_a_solve_reaches_the_process_handler():
    # OSQP installs its own SIGINT handler while it solves and, on Ctrl-C, only stops early: the
    # process's handler (harpy run's stop, a node's shutdown) never heard of it, and a Ctrl-C that
    # came during a plan was lost. Tolerances no solve reaches keep OSQP iterating until the signal
    # (sent 0.2 s into the solve) stops it; the handler installed here must then have seen it.
    import os
    import signal
    import threading

    qp = CondensedQP(OMEGA, settings=SolverSettings(eps_abs=1e-300, eps_rel=1e-300, max_iter=20_000_000))
    seen = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: seen.append(number))
    sender = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        sender.start()
        result = qp.solve(np.array([0.02, -0.01, 0.05, 0.03]))
        sender.join()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert result.status == 'interrupted' and result.fallback_used
    assert seen == [signal.SIGINT]
