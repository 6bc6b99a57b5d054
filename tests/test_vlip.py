"""VLIP and capture point (eqs. 9-18) against closed forms and an independent ODE integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from harpy_cp_planner import vlip
from harpy_msgs_py.model import GRAVITY

MASS = 4.5
Z0 = 0.5


def test_omega_matches_formula_and_design_values():
    weight = MASS * GRAVITY
    for fraction, design_value in ((0.0, 4.43), (0.25, 3.84), (0.5, 3.13)):
        expected = math.sqrt((GRAVITY - fraction * weight / MASS) / Z0)   # sqrt(g (1 - f) / z0)
        assert vlip.omega(fraction * weight, MASS, Z0) == pytest.approx(expected, rel=1e-12)
        assert vlip.omega(fraction * weight, MASS, Z0) == pytest.approx(design_value, abs=5e-3)
    assert vlip.omega(-10.0, MASS, Z0) == vlip.omega(10.0, MASS, Z0)     # |u_t,c|


def test_omega_decreases_with_thrust():
    thrusts = np.linspace(0.0, 0.99 * MASS * GRAVITY, 50)
    values = [vlip.omega(thrust, MASS, Z0) for thrust in thrusts]
    assert np.all(np.diff(values) < 0.0)


@pytest.mark.parametrize('args, message', [
    ((MASS * GRAVITY, MASS, Z0), 'below the weight'),
    ((60.0, MASS, Z0), 'below the weight'),
    ((0.0, MASS, 0.0), 'z0'),
    ((0.0, MASS, -0.1), 'z0'),
    ((0.0, 0.0, Z0), 'mass'),
    ((0.0, -1.0, Z0), 'mass'),
    ((float('nan'), MASS, Z0), 'finite'),
    ((0.0, MASS, float('inf')), 'finite'),
])
def test_omega_rejects_bad_inputs(args, message):
    with pytest.raises(ValueError, match=message):
        vlip.omega(*args)


def test_eigenvectors_are_those_of_the_vlip_state_matrix():
    omega = vlip.omega(15.0, MASS, Z0)
    # (p, p') dynamics of eq. (11): d/dt [p, p'] = [[0, 1], [omega^2, 0]] [p, p']
    values, vectors = np.linalg.eig(np.array([[0.0, 1.0], [omega ** 2, 0.0]]))
    stable, unstable = vlip.eigenvectors(omega)
    for value, vector in zip(values, vectors.T):
        ours = stable if value < 0.0 else unstable
        assert abs(value) == pytest.approx(omega, rel=1e-12)
        assert abs(float(np.dot(ours, vector))) == pytest.approx(1.0, abs=1e-12)   # parallel unit vectors
    assert stable[1] / stable[0] == pytest.approx(-omega)
    assert unstable[1] / unstable[0] == pytest.approx(omega)


def _integrate(thrust: float, p0: float, v0: float, duration: float, plane: str = 'sagittal'):
    acceleration = vlip.sagittal_acceleration if plane == 'sagittal' else vlip.frontal_acceleration

    def rhs(_t, state):
        return [state[1], acceleration(state[0], thrust, MASS, Z0)]

    return solve_ivp(rhs, (0.0, duration), [p0, v0], rtol=1e-11, atol=1e-13, dense_output=True)


@pytest.mark.parametrize('plane', ['sagittal', 'frontal'])
def test_orbital_energy_is_conserved_along_vlip_trajectory(plane):
    thrust = 11.0
    omega = vlip.omega(thrust, MASS, Z0)
    solution = _integrate(thrust, 0.04, -0.3, 1.0, plane)
    times = np.linspace(0.0, 1.0, 101)
    p, v = solution.sol(times)
    # Closed-form solution of p'' = omega^2 p.
    exact = 0.04 * np.cosh(omega * times) - 0.3 / omega * np.sinh(omega * times)
    np.testing.assert_allclose(p, exact, atol=1e-8)
    energy = vlip.orbital_energy(p, v, omega)
    expected = 0.5 * 0.3 ** 2 - 0.5 * omega ** 2 * 0.04 ** 2
    np.testing.assert_allclose(energy, expected, atol=1e-8)


@pytest.mark.parametrize('thrust', [0.0, 11.0, 22.0])
def test_capture_point_brings_vlip_to_rest_over_the_foot(thrust):
    omega = vlip.omega(thrust, MASS, Z0)
    com, velocity = 0.0, 0.35
    foot = com + vlip.capture_point(velocity, omega)
    p0 = com - foot
    assert vlip.orbital_energy(p0, velocity, omega) == pytest.approx(0.0, abs=1e-15)
    # The CoM on the stable eigenvector decays as e^(-omega t): after 6 / omega it is 0.25 % away.
    duration = 6.0 / omega
    end = _integrate(thrust, p0, velocity, duration).y[:, -1]
    assert abs(end[0]) < 3e-3 * abs(p0)
    assert abs(end[1]) < 3e-3 * velocity
    # A foot 10 % short of the capture point does not stop the CoM: it passes over the foot.
    short = _integrate(thrust, -0.9 * vlip.capture_point(velocity, omega), velocity, duration).y[:, -1]
    assert short[0] > 0.0 and short[1] > 0.0


def test_general_sagittal_equation_matches_force_balance():
    thrust, theta_t, x = 12.0, 0.2, 0.07
    acceleration = vlip.sagittal_acceleration_general(x, thrust, theta_t, MASS, Z0)
    # Eq. (8) with sin(theta_L) = x / r, cos(theta_L) = z0 / r and |lambda| of eq. (9).
    r = math.hypot(x, Z0)
    force = vlip.leg_force(thrust, theta_t, MASS, r, Z0)
    assert force * Z0 / r + thrust * math.cos(theta_t) - MASS * GRAVITY == pytest.approx(0.0, abs=1e-12)
    assert MASS * acceleration == pytest.approx(force * x / r + thrust * math.sin(theta_t), rel=1e-12)
    # theta_T = 0 gives eq. (11).
    assert vlip.sagittal_acceleration_general(x, thrust, 0.0, MASS, Z0) == pytest.approx(
        vlip.sagittal_acceleration(x, thrust, MASS, Z0), rel=1e-12)
    with pytest.raises(ValueError, match='cannot pull'):
        vlip.sagittal_acceleration_general(x, 50.0, 0.0, MASS, Z0)


def test_velocity_capture_point_and_its_rate():
    thrust = 8.0
    omega = vlip.omega(thrust, MASS, Z0)
    gain = np.array([0.8, 1.3])
    x_ref_dot = np.array([0.1, -0.05])
    # eq. (17) with x'_ref = 0 and K = 1 is the capture point (15)-(16)
    np.testing.assert_allclose(vlip.velocity_capture_point([0.3, -0.2], [0.0, 0.0], omega, [1.0, 1.0]),
                               vlip.capture_point(np.array([0.3, -0.2]), omega))
    # eq. (18): d xi / dt along the VLIP trajectory equals K omega p (central difference of eq. 17)
    solution = _integrate(thrust, 0.05, 0.1, 0.5)
    step = 1e-5
    for time in (0.1, 0.3):
        rates = []
        for offset in (-step, step):
            _, velocity = solution.sol(time + offset)
            rates.append(vlip.velocity_capture_point(np.array([velocity, velocity]), x_ref_dot, omega, gain))
        numeric = (rates[1] - rates[0]) / (2.0 * step)
        position = solution.sol(time)[0]
        np.testing.assert_allclose(numeric, vlip.capture_point_rate(np.array([position, position]),
                                                                    omega, gain), rtol=1e-5)
    with pytest.raises(ValueError, match='gains'):
        vlip.velocity_capture_point([0.1, 0.1], [0.0, 0.0], omega, [0.0, 1.0])


def test_no_nan_leaves():
    omega = vlip.omega(0.0, MASS, Z0)
    for call in (lambda: vlip.capture_point(float('nan'), omega),
                 lambda: vlip.orbital_energy(0.1, float('inf'), omega),
                 lambda: vlip.capture_point(0.1, float('nan')),
                 lambda: vlip.capture_point(0.1, -1.0),
                 lambda: vlip.velocity_capture_point([0.1, np.nan], [0.0, 0.0], omega, [1.0, 1.0])):
        with pytest.raises(ValueError):
            call()


def test_thrust_below_weight_rule():
    # m g = 4.5 kg * 9.81 m/s^2 = 44.145 N: anything up to just below it passes, it and above do not.
    weight = MASS * GRAVITY
    assert vlip.check_thrust_below_weight(0.999 * weight, MASS) == 0.999 * weight
    for bad, message in ((weight, 'below the weight'), (2 * weight, 'below the weight'),
                         (float('nan'), 'finite'), (float('inf'), 'finite')):
        with pytest.raises(ValueError, match=message):
            vlip.check_thrust_below_weight(bad, MASS)


def test_body_fixed_thrust_capture_point_brings_the_tilted_pendulum_to_rest():
    # Thrust |u| along a torso tilted by theta (theta_T = theta): eq. (10) in x reads
    # m p'' = (p / z0)(m g - |u| cos theta) + |u| sin theta. A foot placed at the returned capture
    # point (CoM + p'/omega + shift) must bring the CoM to rest: integrate eq. (10) independently
    # from p = -(p'_0 / omega + shift) and check p' -> 0 and p -> the equilibrium -shift.
    thrust, theta, velocity = 25.0, math.radians(8.0), 0.3
    up = np.array([math.sin(theta), 0.0, math.cos(theta)])
    omega_value, shift = vlip.body_thrust_capture_terms(thrust, up, MASS, Z0)
    assert omega_value == pytest.approx(vlip.omega(thrust * math.cos(theta), MASS, Z0), rel=1e-12)
    assert shift[1] == 0.0 and shift[0] > 0.0          # a forward tilt: the foot lands further ahead

    def eq10(_t, state):
        return [state[1], vlip.sagittal_acceleration_general(state[0], thrust, theta, MASS, Z0)]

    start = [-(velocity / omega_value + shift[0]), velocity]
    solution = solve_ivp(eq10, (0.0, 3.0), start, rtol=1e-11, atol=1e-12)
    assert solution.y[1, -1] == pytest.approx(0.0, abs=1e-3)
    assert solution.y[0, -1] == pytest.approx(-shift[0], abs=1e-3)
    # Without the shift (the world-vertical capture point) the same tilted pendulum runs away.
    plain = solve_ivp(eq10, (0.0, 3.0), [-velocity / omega_value, velocity], rtol=1e-11, atol=1e-12)
    assert abs(plain.y[1, -1]) > 1.0
    # Upright, it is the paper's VLIP: same omega, no shift.
    upright_omega, upright_shift = vlip.body_thrust_capture_terms(thrust, [0.0, 0.0, 1.0], MASS, Z0)
    assert upright_omega == vlip.omega(thrust, MASS, Z0)
    np.testing.assert_array_equal(upright_shift, 0.0)
    with pytest.raises(ValueError, match='3 values'):
        vlip.body_thrust_capture_terms(thrust, [0.0, 1.0], MASS, Z0)


def test_slewed_thrust_ramps_at_the_rate_and_stops_at_the_setpoint():
    # 30 N/s from 0 towards 20 N in 2 ms ticks: 0.06 N per tick, 20 N after 2/3 s, then held; down
    # the same way; rate 0: the setpoint at once; the first tick (no previous stamp) does not move.
    thrust, stamp = 0.0, None
    for tick in range(500):
        thrust = vlip.slewed_thrust(thrust, 20.0, 30.0, stamp, tick * 2_000_000)
        stamp = tick * 2_000_000
        expected = min(30.0 * tick * 0.002, 20.0)
        assert thrust == pytest.approx(expected, abs=1e-9)
    assert vlip.slewed_thrust(20.0, 0.0, 30.0, 0, 100_000_000) == pytest.approx(17.0)
    assert vlip.slewed_thrust(3.0, 20.0, 0.0, None, 0) == 20.0
