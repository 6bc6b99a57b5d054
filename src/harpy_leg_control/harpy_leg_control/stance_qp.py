"""Stance QP: the stance foot's ground force and the two thruster forces of one tick (issue 31).

Pure numpy/scipy/OSQP, no ROS; not yet wired into the leg controller. All vectors are in the world
frame (z up, gravity g along -z), forces in N, moments in N m, about the whole-body CoM c.

Variables x = [f, t_L, t_R]: f (3,) the ground's force on the stance foot; with the model's
``thrust_frame`` 'world' each thruster force t_i (3,) is free (x has 9 entries); with 'body' it is
t_i = s_i z_b along the torso's z axis z_b with s_i >= 0 (x = [f, s_L, s_R], 5 entries). T_i is the
(3, 1 or 3) map from thruster i's variables to its force (I or z_b).

Newton-Euler of the whole body with the foot at r_f = p_foot - c and thruster i at r_i:
    m a = f + t_L + t_R - m g e_z,     M = r_f x f + r_L x t_L + r_R x t_R,
so the wrench map A_w = [[I, T_L, T_R], [[r_f]x, [r_L]x T_L, [r_R]x T_R]] (6, n) must give the
desired w_d = [m (a_d + g e_z), M_d] (a_d the desired CoM acceleration, M_d the desired angular
moment, e.g. a torso attitude PD). Cost, weighted least squares plus small force regularisers:
    J(x) = (A_w x - w_d)' W (A_w x - w_d) + w_f |f - f_ref|^2 + w_t |x_t|^2,   W = diag(w_F I3, w_M I3),
with f_ref = m (a_d + g e_z), the foot carrying the whole force (so the regulariser costs nothing
when the foot alone can: no thrust then) and x_t the thrust variables; with D = diag(w_f I3, w_t I)
OSQP's 1/2 x' P x + q' x has P = 2 (A_w' W A_w + D), q = -2 A_w' W w_d - 2 w_f [f_ref; 0].
Constraints (l <= A x <= u), each row block fixed in shape, its values updated per tick:
- friction: with the unit normal n, the uphill tangent t1 = (e_z - (e_z.n) n) / |.| (x instead of
  e_z on flat ground) and t2 = n x t1, the 4-sided pyramid s1 (t1.f) + s2 (t2.f) - mu' (n.f) <= 0
  (s1, s2 = +-1), mu' = margin mu: the square inscribed in the cone |f_t| <= mu' f_n with its
  corners on t1 and t2, so it never leaves that cone and is exact along the uphill direction (where
  gravity pulls) and across it;
- minimum normal force n.f >= f_min (the foot stays loaded);
- joint torques |J' f| <= tau_max per joint (tau = J' f, J the (3, 3) input);
- thrust limit |t_i| <= T_max: in 'world', t_i in the convex hull of 26 points on the sphere of
  radius T_max (poles, 8 azimuths at elevations 0 and +-45 deg): 32 faces n_k.t_i <= b_k T_max,
  b_k in [0.863, 0.912], in 16 rows -b_k T_max <= n_k.t_i <= b_k T_max (the hull is centrally
  symmetric), so the hull lies inside the ball, touches it at those points (straight up
  included) and reaches at least 0.863 T_max in any direction; in 'body', 0 <= s_i <= T_max;
- slew: each thrust variable within dt x slew of the previous solution (rate from the model, per
  component; 0 = no limit).
Friction use reported: |f_t| / (mu f_n), f_t = f - (n.f) n (mu, not mu': 1 is the cone's edge).
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sparse
from scipy.spatial import ConvexHull

from harpy_cp_planner.condensed_qp import ACCEPTED_STATUSES, SolverSettings
from harpy_msgs_py.model import GRAVITY, HarpyModel
from harpy_msgs_py.spatial import cross3

FOOT = 3
"""Entries of f in x."""
FRICTION_ROWS = 4
FOOT_ROWS = FRICTION_ROWS + 1 + 3
"""Constraint rows on f alone: pyramid, minimum normal force, joint torques."""
_INPUT_SIZES = [3, 3, 3, 6, 3, 9, 3]
DEFAULT_SETTINGS = SolverSettings(eps_abs=1e-3, eps_rel=1e-3, max_iter=400)
"""OSQP tolerances of the control loop: residuals of 1e-3 N (N m) absolute, 1e-3 relative (forces
within about 0.1 N of the optimum, measured by bench/stance_qp_speed.py against 1e-9)."""


def ball_polytope() -> tuple[np.ndarray, np.ndarray]:
    """(16, 3) unit face normals n_k and (16,) offsets b_k of the hull inside the unit ball
    (module docstring): x is in the hull iff -b_k <= n_k.x <= b_k for every k (the hull is
    centrally symmetric, so each row stands for two opposite faces)."""
    points = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
    for elevation in (-0.25 * math.pi, 0.0, 0.25 * math.pi):
        points += [(math.cos(elevation) * math.cos(a), math.cos(elevation) * math.sin(a), math.sin(elevation))
                   for a in np.arange(8) * 0.25 * math.pi]
    faces = np.unique(np.round(ConvexHull(np.array(points)).equations, 12), axis=0)   # [n, -b]
    first = faces[:, :3][np.arange(len(faces)), np.argmax(np.abs(faces[:, :3]) > 1e-9, axis=1)]
    kept = faces[first > 0.0]                                    # one face of each opposite pair
    return kept[:, :3], -kept[:, 3]


def skew(r: np.ndarray) -> np.ndarray:
    """[r]x (3, 3): [r]x v = r x v."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def pyramid_tangents(normal: list[float]) -> tuple[list[float], list[float]]:
    """t1 (uphill; world x projected on flat ground) and t2 = n x t1, unit, for the unit ``normal``
    (plain floats: numpy's per-call cost exceeds this arithmetic)."""
    nx, ny, nz = normal
    t1 = [-nz * nx, -nz * ny, 1.0 - nz * nz]                       # e_z - (e_z.n) n
    if t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2] < 1e-18:
        t1 = [1.0 - nx * nx, -nx * ny, -nx * nz]                   # e_x - (e_x.n) n
    length = math.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
    t1 = [value / length for value in t1]
    return t1, [ny * t1[2] - nz * t1[1], nz * t1[0] - nx * t1[2], nx * t1[1] - ny * t1[0]]


@dataclass(frozen=True)
class StanceWeights:
    """Cost weights: ``force`` per N^2 and ``moment`` per (N m)^2 of the wrench residual, ``foot``
    per N^2 of f - f_ref, ``thrust`` per N^2 of each thrust variable (module docstring).

    The regularisers set the conditioning: the wrench fixes 6 combinations of the 9 (world) forces
    and only they fix the other 3, so OSQP resolves those to about its tolerance / their weight. The
    price is a bias: where a thruster is free of its limits, stationarity gives a force residual of
    -(thrust / force) t_i (1 % of the thrust at the defaults, e.g. 0.2 N at 20 N)."""

    force: float = 1.0
    moment: float = 1.0
    foot: float = 1e-2
    thrust: float = 1e-2

    def __post_init__(self) -> None:
        for name in ('force', 'moment', 'foot', 'thrust'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'weight {name} must be finite and >= 0, got {value}')
        if self.foot <= 0.0 or self.thrust <= 0.0:
            raise ValueError('the foot and thrust weights must be > 0 (they keep P positive definite)')


@dataclass(frozen=True)
class StanceResult:
    """One solve: ``force`` (3,) ground on the stance foot, N, world; ``thrust`` (2, 3) left, right
    thruster forces, N, world; ``tau`` (3,) = J' f, N m; OSQP ``status`` text and ``iterations``;
    wall time of the call ``solve_time_s``; ``friction_use`` |f_t| / (mu f_n); ``fallback_used``:
    the solve failed and these are the last good values (zero before any)."""

    force: np.ndarray
    thrust: np.ndarray
    tau: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    friction_use: float
    fallback_used: bool


class StanceQP:
    """The stance QP of the module docstring, set up once for ``model`` (mass, friction mu = foot x
    ground, ``max_thrust_per_thruster``, ``thrust_slew_n_per_s``, ``thrust_frame``, the joint torque
    limits of stance leg ``leg``: 0 left, 1 right) and solved every tick with OSQP, warm-started from
    the previous solution; only values change between ticks, never the sparsity.

    ``friction_margin`` in (0, 1] scales mu into the pyramid's mu'; ``min_normal_force_n`` (N, >= 0)
    is f_min. ValueError for out-of-range settings.
    """

    def __init__(self, model: HarpyModel, leg: int = 0, friction_margin: float = 0.8,
                 min_normal_force_n: float = 2.0, weights: StanceWeights = StanceWeights(),
                 settings: SolverSettings = DEFAULT_SETTINGS) -> None:
        if leg not in (0, 1):
            raise ValueError(f'leg must be 0 (left) or 1 (right), got {leg}')
        if not (math.isfinite(friction_margin) and 0.0 < friction_margin <= 1.0):
            raise ValueError(f'friction_margin must be in (0, 1], got {friction_margin}')
        if not (math.isfinite(min_normal_force_n) and min_normal_force_n >= 0.0):
            raise ValueError(f'min_normal_force_n must be finite and >= 0 N, got {min_normal_force_n}')
        self.mass = model.total_mass
        self.mu = model.foot_friction * model.ground_friction
        self.friction_margin = float(friction_margin)
        self.min_normal_force = float(min_normal_force_n)
        self.max_thrust = model.max_thrust_per_thruster
        self.slew_n_per_s = model.thrust_slew_n_per_s
        self.body_frame = model.thrust_frame == 'body'
        self.torque_limits = model.torque_limits[3 * leg:3 * leg + 3].copy()
        self._per_thruster = 1 if self.body_frame else 3
        self.size = FOOT + 2 * self._per_thruster
        self._w = np.array([weights.force] * 3 + [weights.moment] * 3)
        self._d = np.array([weights.foot] * FOOT + [weights.thrust] * (2 * self._per_thruster))
        self._faces, offsets = ball_polytope()
        self._thrust_bound = offsets * self.max_thrust
        self._p_rows, self._p_cols = _dense_upper_csc(self.size)
        constraints, self._foot_idx = self._constraint_pattern()
        self._lower, self._upper = self._static_bounds(constraints.shape[0])
        options = dict(verbose=False, polishing=False, warm_starting=True, eps_abs=settings.eps_abs,
                       eps_rel=settings.eps_rel, max_iter=int(settings.max_iter))
        if settings.time_limit_s > 0.0:     # OSQP refuses 0; its default (1e10 s) means no limit
            options['time_limit'] = settings.time_limit_s
        self._solver = osqp.OSQP()
        placeholder_p = sparse.csc_matrix((np.ones(self._p_rows.size), (self._p_rows, self._p_cols)),
                                          shape=(self.size, self.size))
        self._solver.setup(placeholder_p, np.zeros(self.size), constraints, self._lower, self._upper, **options)
        self._previous = np.zeros(2 * self._per_thruster)
        self._last_good: StanceResult | None = None
        self._foot_values = np.zeros(FOOT_ROWS * FOOT)
        self._wrench = np.zeros((6, self.size))
        self._wrench[:3, :FOOT] = np.eye(3)
        if not self.body_frame:
            self._wrench[:3, FOOT:] = np.hstack([np.eye(3), np.eye(3)])
        self._gravity = np.array([0.0, 0.0, GRAVITY])
        self._regulariser = np.diag(self._d)

    def _constraint_pattern(self) -> tuple[sparse.csc_matrix, np.ndarray]:
        """A (m, n) with every entry that ever changes stored (placeholders 1), and the positions in
        A.data of the f block (the first FOOT_ROWS rows, row by row)."""
        entries = [(row, column, 1.0) for row in range(FOOT_ROWS) for column in range(FOOT)]
        row = FOOT_ROWS
        if not self.body_frame:                            # the hull's faces, per thruster
            for first in (FOOT, FOOT + 3):
                for face in self._faces.tolist():
                    entries += [(row, first + axis, face[axis]) for axis in range(3)]
                    row += 1
        for column in range(FOOT, self.size):              # slew (and, in 'body', 0 <= s <= T_max)
            entries.append((row, column, 1.0))
            row += 1
        rows, cols, values = zip(*entries)
        matrix = sparse.csc_matrix((values, (rows, cols)), shape=(row, self.size))
        matrix.sort_indices()
        # Columns 0-2 (f) hold only the f rows, so entry (r, c) is the r-th of column c.
        foot_idx = np.array([matrix.indptr[c] + r for r in range(FOOT_ROWS) for c in range(FOOT)])
        return matrix, foot_idx

    def _static_bounds(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """l and u with the rows that never change filled in (the rest set per solve)."""
        lower, upper = np.full(rows, -np.inf), np.full(rows, np.inf)
        upper[:FRICTION_ROWS] = 0.0
        lower[FRICTION_ROWS] = self.min_normal_force
        lower[FRICTION_ROWS + 1:FOOT_ROWS] = -self.torque_limits
        upper[FRICTION_ROWS + 1:FOOT_ROWS] = self.torque_limits
        if not self.body_frame:
            faces = slice(FOOT_ROWS, FOOT_ROWS + 2 * self._faces.shape[0])
            lower[faces], upper[faces] = -np.tile(self._thrust_bound, 2), np.tile(self._thrust_bound, 2)
        return lower, upper

    def reset(self, thrust: np.ndarray | None = None) -> None:
        """Start the slew limit from ``thrust`` (2, 3) N, world (None: zero); in 'body' from each
        row's magnitude (the force along z_b). Forgets the last good solution (the fallback)."""
        rows = np.zeros((2, 3)) if thrust is None else np.asarray(thrust, dtype=float).reshape(2, 3)
        self._previous = np.linalg.norm(rows, axis=1) if self.body_frame else rows.reshape(-1).copy()
        self._last_good = None

    def solve(self, accel: np.ndarray, moment: np.ndarray, foot_lever: np.ndarray,
              thruster_levers: np.ndarray, normal: np.ndarray, jacobian: np.ndarray, dt: float,
              torso_z: np.ndarray | None = None) -> StanceResult:
        """One tick; never raises. All world frame: ``accel`` a_d (3,) m/s^2, ``moment`` M_d (3,)
        N m about the CoM, ``foot_lever`` r_f (3,) m and ``thruster_levers`` (2, 3) m from the CoM
        to the foot contact and to the left and right thruster force points, ``normal`` (3,) the
        ground's normal at the foot (normalised here), ``jacobian`` J (3, 3) with tau = J' f (with
        the stance foot's Jacobian J_q, foot velocity = J_q q', the project's tau = -J_q' f makes
        J = -J_q), ``dt`` s since the previous solve (for the slew limit), ``torso_z`` (3,) z_b
        (needed with 'body' thrusters). Invalid input or a failed solve return the fallback.
        OSQP catches a SIGINT (Ctrl-C) during its solve and only stops early: that signal is raised
        again on return, as :meth:`harpy_cp_planner.condensed_qp.CondensedQP.solve` does."""
        start = time.perf_counter()
        arrays = _checked(accel, moment, foot_lever, thruster_levers, normal, jacobian,
                          torso_z if self.body_frame else np.array([0.0, 0.0, 1.0]))
        if arrays is None or not (math.isfinite(dt) and dt > 0.0):
            return self._fallback('invalid input', 0, start)
        accel, moment, foot_lever, thruster_levers, normal, jacobian, torso_z = arrays
        wrench_map = self._wrench_map(foot_lever, thruster_levers, torso_z)
        target = np.concatenate([self.mass * (accel + self._gravity), moment])
        weighted = wrench_map.T * self._w                                    # A_w' W
        p_full = 2.0 * (weighted @ wrench_map + self._regulariser)
        self._set_slew_bounds(float(dt))
        linear = -2.0 * (weighted @ target)
        linear[:FOOT] -= (2.0 * self._d[0]) * target[:3]                # foot regulariser about f_ref
        self._solver.update(q=linear, l=self._lower, u=self._upper,
                            Px=p_full[self._p_rows, self._p_cols],
                            Ax=self._foot_block(normal, jacobian), Ax_idx=self._foot_idx)
        result = self._solver.solve(raise_error=False)
        x = np.asarray(result.x, dtype=float)
        if result.info.status_val not in ACCEPTED_STATUSES or x.size != self.size or not np.isfinite(x).all():
            fallback = self._fallback(str(result.info.status), int(result.info.iter), start)
            if result.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
                signal.raise_signal(signal.SIGINT)
            return fallback
        self._previous = x[FOOT:].copy()
        force = x[:FOOT]
        thrust = (self._previous[:, None] * torso_z if self.body_frame else self._previous.reshape(2, 3))
        self._last_good = StanceResult(force, thrust, jacobian.T @ force, str(result.info.status),
                                       int(result.info.iter), time.perf_counter() - start,
                                       self.friction_use(force, normal), False)
        return self._last_good

    def _wrench_map(self, foot_lever: np.ndarray, thruster_levers: np.ndarray,
                    torso_z: np.ndarray) -> np.ndarray:
        """A_w (6, n): [[I, T_L, T_R], [[r_f]x, [r_L]x T_L, [r_R]x T_R]] (module docstring), in a
        preallocated array (the force rows of 'world' never change)."""
        wrench = self._wrench
        wrench[3:, :FOOT] = skew(foot_lever)
        if self.body_frame:
            wrench[:3, FOOT] = wrench[:3, FOOT + 1] = torso_z
            z = torso_z.tolist()
            wrench[3:, FOOT] = cross3(thruster_levers[0].tolist(), z)       # (np.cross costs ~10x)
            wrench[3:, FOOT + 1] = cross3(thruster_levers[1].tolist(), z)
        else:
            wrench[3:, FOOT:FOOT + 3] = skew(thruster_levers[0])
            wrench[3:, FOOT + 3:] = skew(thruster_levers[1])
        return wrench

    def _foot_block(self, normal: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
        """Values of the f rows, row by row: pyramid s1 t1 + s2 t2 - mu' n, the normal n, J'."""
        n = normal.tolist()
        t1, t2 = pyramid_tangents(n)
        mu = self.friction_margin * self.mu
        values = []
        for s1, s2 in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
            values += [s1 * a + s2 * b - mu * c for a, b, c in zip(t1, t2, n)]
        self._foot_values[:FRICTION_ROWS * FOOT] = values
        self._foot_values[FRICTION_ROWS * FOOT:(FRICTION_ROWS + 1) * FOOT] = normal
        self._foot_values[(FRICTION_ROWS + 1) * FOOT:] = jacobian.T.reshape(-1)
        return self._foot_values

    def _set_slew_bounds(self, dt: float) -> None:
        """Bounds of the slew rows: previous +- dt x slew (no limit at slew 0); in 'body' also
        within [0, T_max]."""
        first = FOOT_ROWS + (0 if self.body_frame else 2 * self._faces.shape[0])
        step = self.slew_n_per_s * dt if self.slew_n_per_s > 0.0 else np.inf
        lower, upper = self._previous - step, self._previous + step
        if self.body_frame:
            lower, upper = np.maximum(lower, 0.0), np.minimum(upper, self.max_thrust)
        self._lower[first:], self._upper[first:] = lower, upper

    def friction_use(self, force: np.ndarray, normal: np.ndarray) -> float:
        """|f_t| / (mu f_n) for ground force ``force`` (N) and unit ``normal``, world; inf when
        f_n <= 0."""
        (fx, fy, fz), (nx, ny, nz) = force.tolist(), normal.tolist()       # floats: cheaper here
        normal_force = fx * nx + fy * ny + fz * nz
        if normal_force <= 0.0:
            return math.inf
        tx, ty, tz = fx - normal_force * nx, fy - normal_force * ny, fz - normal_force * nz
        return math.sqrt(tx * tx + ty * ty + tz * tz) / (self.mu * normal_force)

    def _fallback(self, status: str, iterations: int, start: float) -> StanceResult:
        """The last good solution (zero forces before any), flagged, with this call's status."""
        good = self._last_good
        force, thrust, tau, use = ((good.force, good.thrust, good.tau, good.friction_use) if good is not None
                                   else (np.zeros(3), np.zeros((2, 3)), np.zeros(3), 0.0))
        return StanceResult(force.copy(), thrust.copy(), tau.copy(), status, iterations,
                            time.perf_counter() - start, use, True)


def _dense_upper_csc(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of every upper-triangular entry of a (size, size) matrix, CSC order."""
    rows, cols = np.triu_indices(size)
    order = np.lexsort((rows, cols))
    return rows[order], cols[order]


def _checked(accel, moment, foot_lever, thruster_levers, normal, jacobian, torso_z) -> tuple | None:
    """The inputs as float arrays of their shapes, ``normal`` and ``torso_z`` normalised; None if
    any is missing, non-finite, wrongly shaped or a zero direction."""
    arrays = [np.asarray(value, dtype=float) for value in
              (accel, moment, foot_lever, thruster_levers, normal, jacobian, torso_z)]
    if [array.size for array in arrays] != _INPUT_SIZES or arrays[3].shape != (2, 3) \
            or arrays[5].shape != (3, 3) or not np.isfinite(np.concatenate(arrays, axis=None)).all():
        return None
    for index in (4, 6):
        length = math.sqrt(float(arrays[index] @ arrays[index])) if arrays[index].ndim == 1 else 0.0
        if length == 0.0:
            return None
        arrays[index] = arrays[index] / length
    return tuple(arrays)
