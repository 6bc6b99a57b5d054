"""Virtual-buoyancy VLIP and capture point (paper Section III-A, B). Pure numpy, no ROS.

Equation numbers count every numbered equation of the paper in order of appearance (Section II
holds (1)-(7)); Section III then reads:

- (8)  sagittal VLIP force balance with leg force lambda and thruster angle theta_T
- (9)  leg force magnitude |lambda| = (m g - |u_t,c| cos theta_T) |r| / z0
- (10) general sagittal dynamics  m p''_x = (x / z0)(m g - |u_t,c| cos theta_T) + |u_t,c| sin theta_T
- (11), (12) sagittal / frontal VLIP with theta_T = 0:  p'' = (g - |u_t,c| / m) p / z0
- (13) orbital energy, (14) the two eigenvectors p' = +/- omega p
- (15), (16) capture point sagittal / frontal, (17) velocity-tracking capture point xi
- (18) xi' = K omega p, then omega = sqrt((g - |u_t,c| / m) / z0) defined right after it

(design.md groups these as "VLIP + capture point (eqs. 10-16)"; the issue text numbers some of
them one or two lower. The numbers above are the paper's own order.)

``p`` is the CoM position relative to the centre of pressure (the stance foot), m; ``p_dot`` its
velocity, m/s. Every function checks its inputs and raises ``ValueError`` with a clear message
instead of returning NaN.
"""

from __future__ import annotations

import math

import numpy as np

from harpy_msgs_py.finite import finite_array, finite_float
from harpy_msgs_py.model import GRAVITY


def check_thrust_below_weight(thrust_n: float, mass: float, g: float = GRAVITY,
                              what: str = 'combined thrust') -> float:
    """``thrust_n`` (N, vertical) if it is finite and below the weight m g, else ``ValueError``.

    The one statement of the rule every layer checks: at or above m g the VLIP has no real omega
    (g - u_t / m <= 0) and the stance leg, which can only push, would have to pull. Callers that also
    need u_t >= 0 (thrusters only push) check that themselves.
    """
    thrust_n = finite_float(what, thrust_n)
    weight = finite_float('mass', mass) * finite_float('g', g)
    if thrust_n >= weight:
        raise ValueError(f'{what} {thrust_n:.4g} N must stay below the weight m g = {weight:.4g} N: at '
                         f'or above it the VLIP has no real omega (the leg cannot pull)')
    return thrust_n


def _check_mass_height(mass: float, z0: float) -> tuple[float, float]:
    mass = finite_float('mass', mass)
    z0 = finite_float('z0', z0)
    if mass <= 0.0:
        raise ValueError(f'mass must be > 0 kg, got {mass}')
    if z0 <= 0.0:
        raise ValueError(f'z0 (pendulum height) must be > 0 m, got {z0}')
    return mass, z0


def _check_omega(omega_value: float) -> float:
    omega_value = finite_float('omega', omega_value)
    if omega_value <= 0.0:
        raise ValueError(f'omega must be > 0 rad/s, got {omega_value}')
    return omega_value


def buoyancy_stiffness(thrust: float, mass: float, g: float = GRAVITY) -> float:
    """The negative stiffness rate g - |u_t,c| / m of eqs. (11)-(12), m/s^2.

    Raises ``ValueError`` when the thrust carries the whole weight (|u_t,c| >= m g): the pendulum
    then has no real natural frequency.
    """
    thrust = finite_float('thrust', thrust)
    mass = finite_float('mass', mass)
    g = finite_float('g', g)
    if mass <= 0.0:
        raise ValueError(f'mass must be > 0 kg, got {mass}')
    if g <= 0.0:
        raise ValueError(f'g must be > 0 m/s^2, got {g}')
    check_thrust_below_weight(abs(thrust), mass, g, 'combined thrust |u_t,c|')
    return g - abs(thrust) / mass


def omega(thrust: float, mass: float, z0: float, g: float = GRAVITY) -> float:
    """Natural frequency omega = sqrt((g - |u_t,c| / m) / z0) of the VLIP (after eq. 18), rad/s.

    ``thrust`` is the combined vertical thrust |u_t,c|, N; ``mass`` kg; ``z0`` pendulum height, m.
    """
    mass, z0 = _check_mass_height(mass, z0)
    return math.sqrt(buoyancy_stiffness(thrust, mass, g) / z0)


def leg_force(thrust: float, theta_t: float, mass: float, r: float, z0: float,
              g: float = GRAVITY) -> float:
    """|lambda| of eq. (9), N: the leg force that keeps the CoM at height z0.

    ``theta_t`` is the thruster angle from the vertical, rad; ``r`` the leg length |r|, m. The leg can
    only push, so |u_t,c| cos theta_T >= m g is an input error.
    """
    mass, z0 = _check_mass_height(mass, z0)
    thrust, theta_t, r = finite_float('thrust', thrust), finite_float('theta_T', theta_t), finite_float('r', r)
    vertical = check_thrust_below_weight(abs(thrust) * math.cos(theta_t), mass, g, 'vertical thrust')
    return (mass * g - vertical) * r / z0


def sagittal_acceleration_general(p_x: float, thrust: float, theta_t: float, mass: float, z0: float,
                                  g: float = GRAVITY) -> float:
    """p''_{B,x} of eq. (10), m/s^2, for a thruster tilted by ``theta_t`` (rad) from the vertical."""
    mass, z0 = _check_mass_height(mass, z0)
    p_x, thrust, theta_t = finite_float('p_x', p_x), finite_float('thrust', thrust), finite_float('theta_T', theta_t)
    vertical = check_thrust_below_weight(abs(thrust) * math.cos(theta_t), mass, g, 'vertical thrust')
    return (p_x / z0 * (mass * g - vertical) + abs(thrust) * math.sin(theta_t)) / mass  # eq. (10)


def sagittal_acceleration(p_x: float, thrust: float, mass: float, z0: float, g: float = GRAVITY) -> float:
    """p''_{B,x} of eq. (11) (theta_T = 0), m/s^2."""
    mass, z0 = _check_mass_height(mass, z0)
    return buoyancy_stiffness(thrust, mass, g) * finite_float('p_x', p_x) / z0   # eq. (11)


def frontal_acceleration(p_y: float, thrust: float, mass: float, z0: float, g: float = GRAVITY) -> float:
    """p''_{B,y} of eq. (12) (theta_T = 0), m/s^2."""
    mass, z0 = _check_mass_height(mass, z0)
    return buoyancy_stiffness(thrust, mass, g) * finite_float('p_y', p_y) / z0   # eq. (12)


def orbital_energy(p, p_dot, omega_value: float):
    """Orbital energy E = p'^2 / 2 - omega^2 p^2 / 2 of eq. (13), m^2/s^2 (per unit mass).

    omega^2 = (g - |u_t,c| / m) / z0. Works element-wise on arrays.
    """
    omega_value = _check_omega(omega_value)
    p, p_dot = finite_array('p', p), finite_array('p_dot', p_dot)
    return 0.5 * p_dot ** 2 - 0.5 * omega_value ** 2 * p ** 2                 # eq. (13)


def eigenvectors(omega_value: float) -> tuple[np.ndarray, np.ndarray]:
    """The (stable, unstable) eigenvectors of eq. (14) as unit vectors in the (p, p') plane.

    Stable: p' = -omega p (the CoM approaches the foot); unstable: p' = +omega p.
    """
    omega_value = _check_omega(omega_value)
    norm = math.hypot(1.0, omega_value)
    return (np.array([1.0, -omega_value]) / norm,                                # eq. (14), stable
            np.array([1.0, omega_value]) / norm)                                 # eq. (14), unstable


def capture_point(p_dot, omega_value: float):
    """Capture point of eqs. (15)-(16): the foot offset ahead of the CoM, p' / omega, m.

    A foot placed at CoM + p'/omega puts the CoM (relative to the foot: -p'/omega, moving at p') on
    the stable eigenvector (14), so it comes to rest over the foot (E = 0). Element-wise.
    """
    omega_value = _check_omega(omega_value)
    return finite_array('p_dot', p_dot) / omega_value                           # eqs. (15)-(16)


def velocity_capture_point(p_dot, x_ref_dot, omega_value: float, gain):
    """Velocity-tracking capture point xi = K (p' - x'_ref) / omega of eq. (17), m.

    ``p_dot`` and ``x_ref_dot`` m/s, ``gain`` K (K_x, K_y) > 0; element-wise over the axes.
    """
    omega_value = _check_omega(omega_value)
    gain = finite_array('K', gain)
    if (gain <= 0.0).any():
        raise ValueError(f'capture point gains K must be > 0, got {gain.tolist()}')
    return gain * (finite_array('p_dot', p_dot) - finite_array('x_ref_dot', x_ref_dot)) / omega_value  # eq. (17)


def capture_point_rate(p, omega_value: float, gain):
    """xi' = K omega p of eq. (18), m/s (constant x'_ref; p relative to the foot)."""
    omega_value = _check_omega(omega_value)
    return finite_array('K', gain) * omega_value * finite_array('p', p)         # eq. (18)


def body_thrust_capture_terms(thrust: float, torso_up, mass: float, z0: float,
                              g: float = GRAVITY) -> tuple[float, np.ndarray]:
    """omega (rad/s) and capture-point shift (2,) (m, world x, y) for thrust fixed to the torso.

    ``torso_up`` is the torso's z axis in the world, R_B e_z (unit, 3,); the combined thrust
    |u_t,c| = ``thrust`` (N) acts along it, so theta_T is the torso tilt. Eq. (10) in both
    horizontal axes reads p'' = omega_T^2 p + a with omega_T^2 = (g - |u_t,c| cos theta_T / m) / z0
    (cos theta_T = up_z) and a = |u_t,c| up_xy / m (|u_t,c| sin theta_T along the tilt). In
    q = p + a / omega_T^2 this is the VLIP q'' = omega_T^2 q, whose capture point (15)-(16) puts
    the foot at CoM + p' / omega_T + a / omega_T^2: the shift returned is a / omega_T^2, along the
    tilt (a torso leaning forward pushes the CoM forward, so the foot must land further ahead).
    """
    mass, z0 = _check_mass_height(mass, z0)
    up = finite_array('torso_up', torso_up).reshape(-1)
    if up.size != 3:
        raise ValueError(f'torso_up needs 3 values, got {up.size}')
    thrust = abs(finite_float('thrust', thrust))
    omega_value = omega(thrust * float(up[2]), mass, z0, g)
    return omega_value, up[:2] * (thrust / (mass * omega_value * omega_value))


def slewed_thrust(current_n: float, setpoint_n: float, rate_n_per_s: float, last_stamp_ns: int | None,
                  stamp_ns: int) -> float:
    """The combined thrust (N) one tick on: ``current_n`` moved towards ``setpoint_n`` by at most
    ``rate_n_per_s`` times the time since ``last_stamp_ns`` (ns; None: the first tick, no move).
    A rate of 0 means no limit (the setpoint at once). The leg controller applies this thrust and
    the planner predicts it with the same function, so both use the same u_t tick by tick."""
    if rate_n_per_s <= 0.0:
        return float(setpoint_n)
    if last_stamp_ns is None:
        return float(current_n)
    step = rate_n_per_s * max(int(stamp_ns) - int(last_stamp_ns), 0) * 1e-9
    return float(current_n) + max(-step, min(step, float(setpoint_n) - float(current_n)))
