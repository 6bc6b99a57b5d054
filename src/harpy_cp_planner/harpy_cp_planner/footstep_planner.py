"""Footstep planner core: capture point (eq. 17) + condensed QP (eqs. 19-25) -> next foothold. No ROS.

Every control tick :meth:`FootstepPlanner.plan` takes the whole-body CoM estimate (odom), the stance
foot, the commanded velocity (odom, m/s) and the combined thrust (N) and returns the swing foot's
foothold:

1. omega from the thrust (after eq. 18).
2. Touchdown prediction (``predict_touchdown``, off by default; only while ``stepping``): the step
   is taken to end at step_start + T (T = step period). The CoM state (p, p') is carried there with the
   exact LIP flow about the stance foot (eqs. 11-12: p - f -> (p - f) cosh(omega s) +
   p' sinh(omega s) / omega, p' -> (p - f) omega sinh(omega s) + p' cosh(omega s), s = time left)
   and everything below uses the predicted state. The capture point grows like e^(omega t) during a
   step, so the instantaneous one is only right at touchdown: on the LIP, footholds frozen at 75 %
   of the swing from the instantaneous capture point make the in-place gait drift off by ~0.15 m
   (plain capture point) or diverge (with the QP); with the prediction the foothold is the same at
   every tick of a step on the gait orbit. It is off by default because the leg controller's gait
   clock does not end steps at step_start + T (a shortened first step, touchdown detected from 75 %
   of the step on): in the full simulation (direct loop, 0 N) the prediction then overshoots and
   the robot falls in its first step, while the instantaneous capture point, the paper's form, steps
   in place. ``False`` (or ``stepping=False``) plans from the current state.
3. Reference: r(t) starts at the first CoM ground position and moves with the commanded velocity
   (r += cmd_vel * elapsed time); a stamp going backwards restarts it. The QP state is
   x_0 = [p - r; xi] with xi = K (p' - cmd_vel) / omega (eq. 17 with x'_ref = cmd_vel), so the QP
   regulates the deviation of the CoM from a reference that moves with the command (x_d = 0: on it).
   With ``track_gait_orbit`` (default) the lateral part of the periodic in-place gait of item 5 is
   subtracted too: at time t into a step with the stance foot on side s (+1 left, -1 right), that
   orbit has p_y = s w (1 - cosh(omega (t - T/2)) / cosh(omega T/2)) from the centre line and
   xi_y = -K_y s w sinh(omega (t - T/2)) / cosh(omega T/2) (heading frame). Without it the QP treats
   the gait's own side-to-side sway as an error and, on the LIP, widens the in-place gait until its
   input bound (+/- 0.27 m steps instead of +/- 0.10 m at u_max = 0.5 m/s); with it the QP is idle on
   the orbit and only corrects deviations from it.
3b. Acceleration limit (beyond the paper): the command the planner follows moves towards cmd_vel by
   at most ``max_cmd_acceleration`` (m/s^2) times the sim time since the last plan, from rest on the
   first plan (:func:`ramp_velocity`); the reference, the orbit and the foothold all use the ramped
   command, so a step on /cmd_vel never asks for a step the gait cannot take (from rest at 0.5 m/s
   the unramped planner fell in 0.5 s in the direct loop).
4. The QP's first input u_0 is an extra velocity reference: the capture point used for the foot is
   xi = K (p' - (cmd_vel + u_0)) / omega (eq. 17), placed relative to the CoM ground projection:
   capture_point = [p_x + xi_x, p_y + xi_y, 0] in odom (at the predicted touchdown, item 2).
   ``use_qp=False`` gives u_0 = 0 (plain velocity capture point, the paper's "without QP" case).
5. Nominal lateral offset: stepping in place with a periodic LIP gait of step period T and feet at
   +/- w (w = stance half-width, lateral distance of each foot from the centre line) has the CoM cross
   the centre line at speed w omega tanh(omega T / 2) at every touchdown, whose capture point is
   w tanh(omega T / 2); the foot must land at w, so the swing foot gets an extra
   w (1 - tanh(omega T / 2)) towards its own side (in the heading frame, from the base yaw).
5b. Walking at speed (``walking_orbit``, beyond the paper; on by default): a periodic LIP gait at
   mean velocity v (per axis, superposed on item 5 by linearity) lands each foot v T / 2 ahead of
   the CoM, and at touchdown the CoM moves at v_td = (v T / 2) omega coth(omega T / 2), so the
   capture point of eq. 17 alone places the foot K (v_td - v) / omega ahead: short by
   :func:`walking_step_offset`, v (T/2 - K (T/2 coth(omega T/2) - 1/omega)) (0.10 s times v at 0 N),
   which is added. Without it the gait runs faster than commanded until the QP's bound stops it
   (direct loop: 0.40 m/s at a 0.3 m/s command, i.e. cmd + u_max). With ``track_gait_orbit`` the
   QP state also has that orbit subtracted, tau = t - T/2 into the step: p - r = A sinh(omega tau)
   - v tau and xi = K (A omega cosh(omega tau) - v) / omega with A = (v T / 2) / sinh(omega T / 2),
   so the QP is idle on the walking gait too.
6. Limits (``clipped`` and ``clip_reason`` report them): the swing foot keeps at least
   ``min_foot_separation`` on its own side of the stance foot (no leg crossing), and lies within
   ``reach_limit`` horizontally of the swing leg's hip sagittal joint H. H is taken at the (predicted)
   CoM ground position plus the yaw-rotated base-frame offset l1 + l2 (the whole-body CoM stays
   within a few cm of the torso centre). The default reach is the horizontal distance at which the
   H -> foot distance is 90 % of the stretched leg (l3 + l4a + l4b) with H at z0 and the foot centre
   one foot radius above the ground. First of all the foothold lies within ``friction_reach`` of the
   CoM (horizontally; clip reason 'friction'): the stance leg's force runs along the foot -> CoM
   line, so its horizontal / vertical ratio is d / z0, and beyond the friction coefficient mu the
   foot slides (mu = 0.5 here: after a lateral push the second step landed 0.24 m from the CoM, the
   foot slid 0.27 m outwards in 0.12 s, the leg odometry lost the CoM velocity and the robot fell).
   The default is FRICTION_MARGIN mu z0 (0.2 m): not reached stepping in place or walking forward
   (at most 0.176 m, at 0.7 m/s); walking sideways at the 0.25 m/s limit reaches it.

7. Thrust inside the QP (``thrust_in_qp``, beyond the paper; off by default): the QP also chooses the
   horizontal combined thrust f (odom x, y, N; :mod:`harpy_cp_planner.condensed_qp`), weighted by
   ``thrust_r_diag``. Each of the two thrusters carries half the vertical thrust u_t and half of f,
   and keeps ``thrust_reserve_n`` of its magnitude limit T (config/harpy.yaml) free for the leg
   controller's roll and yaw differential, so |f| <= 2 sqrt((T - reserve)^2 - (u_t / 2)^2)
   (:func:`horizontal_thrust_budget`). The plan's ``horizontal_thrust`` is the first step's f; the
   foothold is planned as without it (u_0 only).

8. Thrusters fixed to the torso (``thrust_frame`` 'body', the model's ``thrusters.frame``; beyond
   the paper): the combined thrust acts along the estimated torso z axis, so theta_T of eq. (10) is
   the estimated torso tilt, low-passed with a time constant of one step period (the foothold
   governs the next stance, over which the within-step torso wobble averages out: with the
   instantaneous tilt, 1 deg moved the foot by 1.1 cm at 25 N and the pitch wobble, fed into foot
   placement, made the robot fall in 2.3 s). omega then comes from its vertical part u_t cos theta_T
   and the capture point gains the shift u_t sin theta_T / (m omega^2) along the tilt
   (:func:`harpy_cp_planner.vlip.body_thrust_capture_terms`); the QP's state is that of the same
   omega. The touchdown prediction (item 2) flows the plain VLIP without the shift. Horizontal
   thrust cannot be made then: ``thrust_in_qp`` with 'body' is refused.

9. Thrust slew (``thrust_slew_n_per_s``, off by default; the planner node and the direct loop set the
   model's ``thrusters.slew_rate_n_per_s``): the leg controller raises the applied thrust from zero
   towards its setpoint at a limited rate; the planner then takes the given thrust as that setpoint
   and plans with the same slewed value (:func:`harpy_cp_planner.vlip.slewed_thrust`, from zero at its
   first plan), so omega matches the thrust that acts.

The footstep's stamp is the estimate's stamp (lockstep pairing); z is the ground height, 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from harpy_msgs_py.finite import finite_array
from harpy_msgs_py.model import THRUST_FRAMES, HarpyModel
from harpy_msgs_py.names import FOOT_FRAMES, LEGS
from harpy_msgs_py.samples import BaseState, Footstep, StanceFoot
from harpy_msgs_py.spatial import rotation_matrix, yaw_angle

from harpy_cp_planner import vlip
from harpy_cp_planner.condensed_qp import (DEFAULT_GAIN, DEFAULT_Q, DEFAULT_R, NUM_INPUTS, CondensedQP,
                                           SolverSettings)

REACH_MARGIN = 0.9
"""Fraction of the stretched leg length (l3 + l4a + l4b) allowed between H and the foot."""

NO_HORIZONTAL_THRUST = np.zeros(NUM_INPUTS)
NO_HORIZONTAL_THRUST.flags.writeable = False
"""The plan's horizontal thrust with ``thrust_in_qp`` off (shared, read only: nothing allocated per plan)."""


def horizontal_thrust_budget(vertical_thrust_n: float, max_per_thruster_n: float, reserve_n: float) -> float:
    """Largest combined horizontal thrust |f|, N, that two thrusters sharing the vertical thrust
    ``vertical_thrust_n`` and f equally can add while each stays ``reserve_n`` below its limit
    ``max_per_thruster_n``: |(f / 2, u_t / 2)| <= T - reserve. 0 when the vertical share uses it all."""
    available = max_per_thruster_n - reserve_n
    half_vertical = 0.5 * abs(float(vertical_thrust_n))
    if available <= half_vertical:
        return 0.0
    return 2.0 * math.sqrt(available * available - half_vertical * half_vertical)


def default_reach_limit(model: HarpyModel, z0: float, margin: float = REACH_MARGIN) -> float:
    """Horizontal reach of a leg from its hip joint H, m, for H at height z0 (see module docstring)."""
    leg = margin * (model.femur_length + model.tibia_length + model.tarsus_length)
    drop = z0 - model.foot_radius
    if leg <= drop:
        raise ValueError(f'a leg of {leg:.3f} m ({margin:.0%} stretched) cannot reach the ground from '
                         f'z0 = {z0} m')
    return math.sqrt(leg * leg - drop * drop)


def ramp_velocity(current: np.ndarray, target: np.ndarray, max_acceleration: float,
                  elapsed_s: float) -> np.ndarray:
    """``current`` (2,) m/s moved towards ``target`` by at most ``max_acceleration`` (m/s^2, on the
    vector's length) times ``elapsed_s`` (s); ``target`` itself once within reach. ``math.inf``
    gives ``target`` at once; a negative elapsed time is treated as none."""
    current, target = np.asarray(current, dtype=float), np.asarray(target, dtype=float)
    change = target - current
    distance = float(np.hypot(change[0], change[1]))
    if math.isinf(max_acceleration):
        return target.copy()
    budget = max_acceleration * max(elapsed_s, 0.0)
    if distance <= budget:
        return target.copy()
    return current + change * (budget / distance)


def walking_step_offset(velocity: np.ndarray, omega_value: float, period_s: float,
                        gain: np.ndarray) -> np.ndarray:
    """Foothold shift (2,) m, odom, that makes the velocity capture point (eq. 17) land the feet of
    a periodic LIP gait at the mean velocity ``velocity`` (2,) m/s, per axis (see item 5b of the
    module docstring): v (T/2 - K (T/2 coth(omega T/2) - 1/omega))."""
    half = 0.5 * period_s
    coth = 1.0 / math.tanh(omega_value * half)
    return np.asarray(velocity, dtype=float) * (half - np.asarray(gain) * (half * coth - 1.0 / omega_value))


def heading_matrix(yaw: float) -> np.ndarray:
    """2 x 2 rotation from the heading frame to odom."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def cmd_vel_to_odom(linear_xy: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """Commanded (vx, vy) in the robot's heading frame (as /cmd_vel gives it) -> odom, m/s."""
    return heading_matrix(yaw_angle(orientation)) @ np.asarray(linear_xy, dtype=float)


def swing_foot_of(stance_foot: str) -> str:
    """The other foot frame name (``left_foot`` <-> ``right_foot``)."""
    if stance_foot not in FOOT_FRAMES:
        raise ValueError(f'stance foot must be one of {FOOT_FRAMES}, got {stance_foot!r}')
    return FOOT_FRAMES[1 - FOOT_FRAMES.index(stance_foot)]


def side_sign(foot: str) -> float:
    """+1 for the left foot (+y in base_link), -1 for the right."""
    return 1.0 if foot == FOOT_FRAMES[0] else -1.0


def default_stance(com: BaseState, half_width: float) -> StanceFoot:
    """Stance assumed before the gait reports one: left foot at the CoM ground position offset by the
    half width to the left (heading frame), step starting at the estimate's stamp."""
    offset = heading_matrix(yaw_angle(com.orientation)) @ np.array([0.0, half_width])
    position = np.array([com.position[0] + offset[0], com.position[1] + offset[1], 0.0])
    return StanceFoot(step_start_ns=com.stamp_ns, foot=FOOT_FRAMES[0], position=position)


def _tuple(values, length: int, name: str) -> tuple[float, ...]:
    items = tuple(float(value) for value in np.asarray(values, dtype=float).reshape(-1))
    if len(items) != length:
        raise ValueError(f'{name} needs {length} values, got {len(items)}')
    if not all(math.isfinite(item) for item in items):
        raise ValueError(f'{name} must be finite, got {list(items)}')
    return items


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings. Robot-derived values (mass, z0, half width, step period, reach) come from
    :meth:`from_model`; the weights and gains default to the paper's.

    dt (QP step) defaults to a tenth of the 0.25 s step period: N = 20 steps then predict 0.5 s (two
    steps) of the capture-point dynamics, and the open-loop growth e^(omega N dt) ~ 9 keeps P well
    conditioned; dt = one step period would span 5 s (growth ~ e^22) and the 2 ms control tick would
    see only 40 ms.
    """

    mass: float                      # m, kg
    z0: float                        # pendulum height, m
    stance_half_width: float         # lateral distance of each foot from the centre line, m
    step_period: float               # T, s
    reach_limit: float               # max horizontal H -> foot distance, m
    q_diag: tuple[float, ...] = DEFAULT_Q
    r_diag: tuple[float, ...] = DEFAULT_R
    gain: tuple[float, ...] = DEFAULT_GAIN        # K_x, K_y
    horizon: int = 20
    dt: float = 0.025
    u_max: tuple[float, ...] = (0.1, 0.1)         # |u_k| bound per axis, m/s (paper's value unpublished)
    # 0.1 m/s: in the full simulation (direct loop, 0 N) bounds of 0.2 m/s and more let u_0, which
    # adds to a capture point that already holds the velocity error, double the foot-placement
    # reaction and grow a step-to-step oscillation into a fall; 0.1 and 0.05 m/s step in place.
    x_d: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    use_qp: bool = True
    track_gait_orbit: bool = True                 # QP regulates the deviation from the in-place orbit
    predict_touchdown: bool = False               # plan from the CoM state predicted at touchdown
    min_foot_separation: float = 0.05             # m; two foot radii plus 1 cm
    friction_reach: float = math.inf              # max horizontal foothold -> CoM distance, m (item 6)
    thrust_tolerance_n: float = 0.05              # rebuild QP matrices when thrust moves more than this
    solver: SolverSettings = field(default_factory=SolverSettings)
    thrust_in_qp: bool = False                    # horizontal thrust as QP inputs (item 7; not the paper)
    thrust_r_diag: tuple[float, ...] = (0.01, 0.01)   # R of f_x, f_y, per N^2
    thrust_reserve_n: float = 5.0                 # per thruster, kept for roll/yaw differential thrust, N
    max_cmd_acceleration: float = 1.0             # m/s^2 on the commanded velocity (item 3b); inf: none
    walking_orbit: bool = True                    # foothold shift and QP orbit of a gait at cmd_vel (5b)
    thrust_frame: str = THRUST_FRAMES[0]          # 'world' or 'body' (item 8; the model's thrusters.frame)
    thrust_slew_n_per_s: float = 0.0              # the leg controller's thrust slew (item 9; 0: the thrust given)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, 'q_diag', _tuple(self.q_diag, 4, 'q_diag'))
        set_(self, 'r_diag', _tuple(self.r_diag, 2, 'r_diag'))
        set_(self, 'gain', _tuple(self.gain, 2, 'gain'))
        set_(self, 'u_max', _tuple(self.u_max, 2, 'u_max'))
        set_(self, 'x_d', _tuple(self.x_d, 4, 'x_d'))
        set_(self, 'thrust_r_diag', _tuple(self.thrust_r_diag, 2, 'thrust_r_diag'))
        if any(value < 0.0 for value in self.q_diag):
            raise ValueError(f'q_diag must be >= 0, got {list(self.q_diag)}')
        for name in ('r_diag', 'gain', 'u_max', 'thrust_r_diag'):
            if any(value <= 0.0 for value in getattr(self, name)):
                raise ValueError(f'{name} must be > 0, got {list(getattr(self, name))}')
        if self.thrust_frame not in THRUST_FRAMES:
            raise ValueError(f'thrust_frame must be one of {list(THRUST_FRAMES)}, got {self.thrust_frame!r}')
        if self.thrust_in_qp and self.thrust_frame == 'body':
            raise ValueError('thrust_in_qp needs thrusters that can push sideways: with thrust_frame '
                             "'body' (fixed to the torso) there is no horizontal thrust to plan")
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f'horizon must be an integer >= 1, got {self.horizon}')
        for name in ('mass', 'z0', 'step_period', 'reach_limit', 'dt', 'friction_reach'):
            value = float(getattr(self, name))
            if not (value > 0.0 and (math.isfinite(value) or name == 'friction_reach')):
                raise ValueError(f'{name} must be > 0 and finite, got {value}')
        if not float(self.max_cmd_acceleration) > 0.0:
            raise ValueError(f'max_cmd_acceleration must be > 0 (inf: no ramp), got {self.max_cmd_acceleration}')
        for name in ('stance_half_width', 'min_foot_separation', 'thrust_tolerance_n', 'thrust_reserve_n',
                     'thrust_slew_n_per_s'):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be >= 0 and finite, got {value}')

    @classmethod
    def from_model(cls, model: HarpyModel, **overrides) -> 'PlannerConfig':
        """Config with the robot's mass, z0, hip half width, step period and derived reach limit."""
        z0 = float(overrides.pop('z0', model.nominal_height))
        values = dict(mass=model.total_mass, z0=z0,
                      stance_half_width=float(model.hip_frontal_offset[0][1]),
                      step_period=model.step_period, thrust_frame=model.thrust_frame)
        values.update(overrides)
        if 'reach_limit' not in values:
            values['reach_limit'] = default_reach_limit(model, z0)
        if 'friction_reach' not in values:
            values['friction_reach'] = default_friction_reach(model, z0)
        return cls(**values)


FRICTION_MARGIN = 0.8
"""Fraction of the foot-ground friction coefficient the stance leg's force may use (item 6)."""


def default_friction_reach(model: HarpyModel, z0: float) -> float:
    """Horizontal foothold -> CoM distance, m, at which the VLIP leg force (along the foot -> CoM
    line, horizontal / vertical = d / z0) uses FRICTION_MARGIN of the friction coefficient
    (PyBullet's contact friction is the product of the foot's and the ground's)."""
    return FRICTION_MARGIN * model.foot_friction * model.ground_friction * z0


@dataclass(frozen=True)
class PlanResult:
    """One plan. Positions in odom, m; ``control_effort`` is u_0 (2,) m/s; ``state`` the QP's x_0;
    ``horizontal_thrust`` the QP's first f (2,) odom, N (zero, read only, with ``thrust_in_qp`` off)."""

    footstep: Footstep
    capture_point: np.ndarray
    control_effort: np.ndarray
    omega: float
    swing_foot: str
    state: np.ndarray
    touchdown_in_s: float            # prediction horizon used (0: planned from the current state)
    qp_status: str
    qp_iterations: int
    qp_solve_time_s: float
    fallback_used: bool
    clipped: bool
    clip_reason: str                 # '' or 'crossing', 'reach', 'crossing+reach'
    horizontal_thrust: np.ndarray = field(default_factory=lambda: NO_HORIZONTAL_THRUST)


class FootstepPlanner:
    """Stateful planner (it holds the moving reference and the warm-started QP)."""

    def __init__(self, model: HarpyModel, config: PlannerConfig) -> None:
        self.model = model
        self._hip_offsets = {foot: np.asarray(model.hip_frontal_offset[leg][:2]
                                              + model.hip_sagittal_offset[leg][:2])
                             for leg, foot in zip(range(len(LEGS)), FOOT_FRAMES)}
        self._reference: np.ndarray | None = None
        self._last_stamp_ns = 0
        self._ramped_cmd = np.zeros(NUM_INPUTS)
        self._slewed_thrust_n = 0.0
        self._slew_stamp_ns: int | None = None
        self._torso_up: np.ndarray | None = None
        self._torso_up_stamp_ns = 0
        self.reconfigure(config)

    @property
    def reference(self) -> np.ndarray | None:
        """Current reference position r (2,) in odom, m (None before the first plan)."""
        return None if self._reference is None else self._reference.copy()

    @property
    def qp(self) -> CondensedQP:
        """The condensed QP in use."""
        return self._qp

    def reconfigure(self, config: PlannerConfig) -> None:
        """New settings: rebuild the QP (new solver object); the moving reference is kept."""
        self.config = config
        self._gain = np.array(config.gain)
        self._omega_thrust_n, self._omega_value = math.nan, math.nan      # see _omega
        self._qp_thrust = 0.0
        thrust_inputs = {}
        if config.thrust_in_qp:
            thrust_inputs = dict(thrust_mass=config.mass, thrust_r_diag=config.thrust_r_diag,
                                 thrust_max_n=self.horizontal_thrust_budget(0.0))
        self._qp = CondensedQP(vlip.omega(0.0, config.mass, config.z0), config.horizon, config.dt,
                               config.q_diag, config.r_diag, config.gain, config.x_d,
                               u_min=-np.array(config.u_max), u_max=np.array(config.u_max),
                               settings=config.solver, **thrust_inputs)

    def horizontal_thrust_budget(self, vertical_thrust_n: float) -> float:
        """Bound on the QP's |f|, N, at this combined vertical thrust (see item 7)."""
        return horizontal_thrust_budget(vertical_thrust_n, self.model.max_thrust_per_thruster,
                                        self.config.thrust_reserve_n)

    @property
    def ramped_cmd_vel(self) -> np.ndarray:
        """The commanded velocity after the acceleration limit (2,) odom, m/s, as last planned."""
        return self._ramped_cmd.copy()

    def reset(self) -> None:
        """Forget the reference and the ramped command; the next plan restarts them at the CoM and
        at rest."""
        self._reference = None
        self._ramped_cmd = np.zeros(NUM_INPUTS)

    def _filtered_torso_up(self, torso_up: np.ndarray, stamp_ns: int) -> np.ndarray:
        """The torso z axis (world, unit) low-passed with a time constant of one step period (item 8);
        restarts on the first plan or when time went back."""
        if self._torso_up is None or stamp_ns < self._torso_up_stamp_ns:
            self._torso_up = torso_up.copy()
        else:
            dt = (stamp_ns - self._torso_up_stamp_ns) * 1e-9
            blend = dt / (self.config.step_period + dt)
            mixed = self._torso_up + blend * (torso_up - self._torso_up)
            self._torso_up = mixed / np.linalg.norm(mixed)
        self._torso_up_stamp_ns = stamp_ns
        return self._torso_up

    def _omega(self, thrust_n: float) -> float:
        """vlip.omega of the combined thrust (N), rad/s, recomputed only when the thrust changes."""
        if thrust_n != self._omega_thrust_n:
            self._omega_value = vlip.omega(thrust_n, self.config.mass, self.config.z0)
            self._omega_thrust_n = thrust_n
        return self._omega_value

    def _slew(self, setpoint_n: float, stamp_ns: int) -> float:
        """The thrust the leg controller applies at ``stamp_ns`` for this setpoint (item 9), N;
        ValueError for a non-finite setpoint or one at or above the weight."""
        vlip.check_thrust_below_weight(abs(setpoint_n), self.config.mass)
        self._slewed_thrust_n = vlip.slewed_thrust(self._slewed_thrust_n, setpoint_n, self.config.thrust_slew_n_per_s,
                                                   self._slew_stamp_ns, stamp_ns)
        self._slew_stamp_ns = stamp_ns
        return self._slewed_thrust_n

    def _nominal_orbit(self, elapsed: float, stance_foot: str, omega: float,
                       heading: tuple[float, float]) -> tuple[float, float, float, float]:
        """[p; xi] (4,) of the periodic in-place gait ``elapsed`` s into a step (odom axes; ``heading``
        (cos, sin) of the yaw): the lateral part along the heading frame's y axis (-sin, cos)."""
        config = self.config
        to_mid_step = omega * (elapsed - 0.5 * config.step_period)
        half_cosh = math.cosh(0.5 * omega * config.step_period)
        width = side_sign(stance_foot) * config.stance_half_width
        lateral_p = width * (1.0 - math.cosh(to_mid_step) / half_cosh)
        lateral_xi = -config.gain[1] * width * math.sinh(to_mid_step) / half_cosh
        cos_yaw, sin_yaw = heading
        return -sin_yaw * lateral_p, cos_yaw * lateral_p, -sin_yaw * lateral_xi, cos_yaw * lateral_xi

    def _walking_orbit(self, elapsed: float, omega: float,
                       velocity: tuple[float, float]) -> tuple[float, float, float, float]:
        """[p - r; xi] (4,) odom of the periodic walking gait at mean ``velocity`` (2,) m/s,
        ``elapsed`` s into a step, beyond the in-place orbit (item 5b)."""
        config = self.config
        half = 0.5 * config.step_period
        tau = elapsed - half
        spread, rise, swell = half / math.sinh(omega * half), math.sinh(omega * tau), math.cosh(omega * tau)
        position, capture = [], []
        for v, gain in zip(velocity, config.gain):
            amplitude = v * spread
            position.append(amplitude * rise - v * tau)
            capture.append(gain * (amplitude * swell - v / omega))
        return position[0], position[1], capture[0], capture[1]

    def _qp_state(self, com_xy: np.ndarray, com_velocity: np.ndarray, reference: np.ndarray, cmd: np.ndarray,
                  omega: float, heading: tuple[float, float], elapsed: float, stance_foot: str,
                  stepping: bool) -> np.ndarray:
        """The QP's x_0 = [p - r; xi] (4,) with xi = K (p' - x'_ref) / omega (eq. 17), less the gait
        orbits (items 3 and 5b) while stepping; on floats (a plan's numpy calls on 2-vectors cost more
        than its arithmetic)."""
        config = self.config
        (p_x, p_y), (v_x, v_y) = com_xy.tolist(), com_velocity.tolist()
        (r_x, r_y), (c_x, c_y) = reference.tolist(), cmd.tolist()
        k_x, k_y = config.gain
        state = [p_x - r_x, p_y - r_y, k_x * (v_x - c_x) / omega, k_y * (v_y - c_y) / omega]
        if config.track_gait_orbit and stepping:
            state = [value - orbit for value, orbit in
                     zip(state, self._nominal_orbit(elapsed, stance_foot, omega, heading))]
            if config.walking_orbit:
                state = [value - orbit for value, orbit in zip(state, self._walking_orbit(elapsed, omega, (c_x, c_y)))]
        return np.array(state)

    def _ramp_command(self, cmd: np.ndarray, stamp_ns: int) -> np.ndarray:
        """The command after the acceleration limit ``max_cmd_acceleration`` over the sim time since
        the last plan (from rest on the first plan or when time went back)."""
        if self._reference is None or stamp_ns < self._last_stamp_ns:
            self._ramped_cmd = np.zeros(NUM_INPUTS)
        elapsed = 0.0 if self._reference is None else (stamp_ns - self._last_stamp_ns) * 1e-9
        self._ramped_cmd = ramp_velocity(self._ramped_cmd, cmd, self.config.max_cmd_acceleration, elapsed)
        return self._ramped_cmd

    def _advance_reference(self, com_xy: np.ndarray, cmd: np.ndarray, stamp_ns: int) -> np.ndarray:
        """The reference position x_ref (odom, m): integrates ``cmd`` (m/s) over sim time, restarting
        at the CoM on the first plan or when time went back."""
        if self._reference is None or stamp_ns < self._last_stamp_ns:
            self._reference = com_xy.copy()
        else:
            self._reference += cmd * ((stamp_ns - self._last_stamp_ns) * 1e-9)
        self._last_stamp_ns = stamp_ns
        return self._reference

    def _control_effort(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, int, float, bool]:
        """QP correction u_0 (2,) m/s and horizontal thrust f_0 (2,) N for ``state``, with the
        solver's status, iterations, solve time (s) and whether its fallback was used; zero with
        ``use_qp`` off (f_0 also with ``thrust_in_qp`` off)."""
        if not self.config.use_qp:
            return np.zeros(NUM_INPUTS), NO_HORIZONTAL_THRUST, 'disabled', 0, 0.0, False
        result = self._qp.solve(state)
        if self.config.thrust_in_qp:
            u_0, f_0 = result.u[0, :NUM_INPUTS].copy(), result.u[0, NUM_INPUTS:].copy()
        else:
            u_0, f_0 = result.u[0].copy(), NO_HORIZONTAL_THRUST
        return u_0, f_0, result.status, result.iterations, result.solve_time_s, result.fallback_used

    def _limited(self, foothold: np.ndarray, stance_xy: np.ndarray, com_xy: np.ndarray,
                 heading: np.ndarray, swing: str) -> tuple[np.ndarray, list[str]]:
        """The foothold (odom x, y) kept off the stance foot's side (``min_foot_separation`` in the
        heading frame) and within ``reach_limit`` of the swing hip, and the reasons it was moved."""
        config = self.config
        side = side_sign(swing)
        reasons = []
        from_com = foothold - com_xy
        com_distance = float(np.hypot(from_com[0], from_com[1]))
        if com_distance > config.friction_reach:
            foothold = com_xy + from_com * (config.friction_reach / com_distance)
            reasons.append('friction')
        local = heading.T @ (foothold - stance_xy)
        if side * local[1] < config.min_foot_separation:
            local[1] = side * config.min_foot_separation
            foothold = stance_xy + heading @ local
            reasons.append('crossing')
        hip = com_xy + heading @ self._hip_offsets[swing]
        offset = foothold - hip
        distance = float(np.hypot(offset[0], offset[1]))
        if distance > config.reach_limit:
            foothold = hip + offset * (config.reach_limit / distance)
            reasons.append('reach')
        return foothold, reasons

    def plan(self, com: BaseState, stance: StanceFoot, cmd_vel: np.ndarray, thrust_n: float,
             stepping: bool = True) -> PlanResult:
        """Next foothold of the swing foot (see module docstring).

        ``com``: whole-body CoM in odom (orientation = base orientation, stamp = tick time);
        ``cmd_vel`` (2,) m/s in odom; ``thrust_n`` combined vertical thrust, N; ``stepping`` False
        while no gait runs yet (e.g. an assumed :func:`default_stance`): no touchdown to predict and
        no gait orbit to subtract then. Raises ``ValueError`` on non-finite inputs, an unknown stance foot or
        thrust >= m g; never returns NaN.
        """
        config = self.config
        position = finite_array('com.position', com.position)
        velocity = finite_array('com.linear_velocity', com.linear_velocity)
        orientation = finite_array('com.orientation', com.orientation)
        cmd = finite_array('cmd_vel', cmd_vel).reshape(-1)
        stance_xy = finite_array('stance.position', stance.position)[:2]
        if cmd.size != NUM_INPUTS:
            raise ValueError(f'cmd_vel needs 2 values (vx, vy), got {cmd.size}')
        swing = swing_foot_of(stance.foot)
        thrust_n = self._slew(float(thrust_n), com.stamp_ns)
        if config.thrust_frame == 'body':    # item 8: theta_T = the estimated torso tilt, low-passed
            torso_up = self._filtered_torso_up(rotation_matrix(orientation)[:, 2], com.stamp_ns)
            omega, tilt_shift = vlip.body_thrust_capture_terms(thrust_n, torso_up, config.mass, config.z0)
            qp_thrust = float(thrust_n) * float(torso_up[2])
        else:
            omega, tilt_shift = self._omega(thrust_n), None
            qp_thrust = float(thrust_n)
        if abs(qp_thrust - self._qp_thrust) > config.thrust_tolerance_n:
            self._qp.set_omega(omega)
            self._qp_thrust = qp_thrust
            if config.thrust_in_qp:
                self._qp.set_thrust_limit(self.horizontal_thrust_budget(thrust_n))

        com_xy, com_velocity = position[:2], velocity[:2]
        cmd = self._ramp_command(cmd, com.stamp_ns)
        reference = self._advance_reference(com_xy, cmd, com.stamp_ns)
        period = config.step_period
        elapsed = min(max((com.stamp_ns - stance.step_start_ns) * 1e-9, 0.0), period)
        touchdown_in = period - elapsed if (config.predict_touchdown and stepping) else 0.0
        if touchdown_in > 0.0:      # LIP flow about the stance foot up to touchdown, eqs. (11)-(12)
            relative = com_xy - stance_xy
            growth, rate = math.cosh(omega * touchdown_in), math.sinh(omega * touchdown_in)
            com_xy = stance_xy + relative * growth + com_velocity * (rate / omega)
            com_velocity = relative * (omega * rate) + com_velocity * growth
            reference = reference + cmd * touchdown_in
            elapsed = period

        heading = heading_matrix(yaw_angle(orientation))
        cos_sin = (float(heading[0, 0]), float(heading[1, 0]))
        state = self._qp_state(com_xy, com_velocity, reference, cmd, omega, cos_sin, elapsed, stance.foot, stepping)
        u_0, f_0, status, iterations, solve_time, fallback = self._control_effort(state)
        # Eq. (17), xi = K (p' - x'_ref) / omega, on inputs checked above (vlip.velocity_capture_point's
        # checks cost more than the formula).
        xi = self._gain * (com_velocity - (cmd + u_0)) / omega
        capture_xy = com_xy + xi if tilt_shift is None else com_xy + xi + tilt_shift

        lateral = side_sign(swing) * (config.stance_half_width * (1.0 - math.tanh(0.5 * omega * period)))
        nominal = capture_xy + heading @ np.array([0.0, lateral])
        if config.walking_orbit:
            nominal = nominal + walking_step_offset(cmd, omega, period, self._gain)
        foothold, reasons = self._limited(nominal, stance_xy, com_xy, heading, swing)
        footstep = Footstep(stamp_ns=com.stamp_ns, position=np.array([foothold[0], foothold[1], 0.0]))
        return PlanResult(footstep=footstep,
                          capture_point=np.array([capture_xy[0], capture_xy[1], 0.0]),
                          control_effort=u_0, omega=omega, swing_foot=swing, state=state,
                          touchdown_in_s=touchdown_in,
                          qp_status=status, qp_iterations=iterations, qp_solve_time_s=solve_time,
                          fallback_used=fallback, clipped=bool(reasons), clip_reason='+'.join(reasons),
                          horizontal_thrust=f_0)
