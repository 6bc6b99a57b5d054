"""Condensed QP for capture-point regulation (paper Section III-B, eqs. 19-25). Pure numpy/scipy/OSQP.

State x = [p_x, p_y, xi_x, xi_y] (body position relative to its reference, m; capture point of
eq. 17, m), input u = [x'_ref,x, x'_ref,y] (velocity reference, m/s).

Eq. (19), continuous state space, per axis:  p' = (omega / K) xi + x'_ref,  xi' = K omega p.
From eq. (17), p' = omega xi / K + x'_ref, so the upper right entry is omega / K; the paper prints
omega, which is the same at its K = 1. Eigenvalues are +/- omega for any K.

Eq. (20) x_{k+1} = A_d x_k + B_d u_k, exact zero-order hold: expm([[A, B], [0, 0]] dt) =
[[A_d, B_d], [0, I]].
Eqs. (21)-(23): stacked X = [x_0; ...; x_N] = F x_0 + G u with
u = [u_0; ...; u_{N-1}], F = [I; A_d; ...; A_d^N], G block lower triangular with a zero first row.

Cost and the linear term (derivation). The QP minimises
    J(u) = sum_{k=1..N} (x_k - x_d)' Q (x_k - x_d) + sum_{k=0..N-1} u_k' R u_k.
x_0 is not weighted (it does not depend on u, so including it changes J by a constant and not the
argmin). With Qbar = blkdiag(0, Q, ..., Q), Rbar = blkdiag(R, ..., R), X_d = [x_d; ...; x_d]:
    J = u' (G' Qbar G + Rbar) u + 2 (F x_0 - X_d)' Qbar G u + const,
so eq. (24) min u' P u + c' u holds with P = G' Qbar G + Rbar (the paper's P) and
c = 2 G' Qbar (F x_0 - X_d). The paper writes c = (x_0 - x_d0) F' Q G: that drops the factor 2 of
the cross term (its minimiser would be half the true one) and propagates the reference as F x_d;
at the paper's x_d = 0 the two differ only by that factor. OSQP minimises 1/2 u' P_o u + q' u, so it
gets P_o = 2 P and q = c. Constraints, eq. (25): box bounds u_min <= u_k <= u_max and an optional
general A_in u <= b_in.

Horizontal thrust as an input (beyond the paper, which names it as future work; off by default, then
everything above holds unchanged). With a horizontal combined thrust force f on the CoM the VLIP
reads c'' = omega^2 (c - p) + f / m, so the capture point obeys xi' = omega (xi - p) + f / (m omega).
In the paper's coordinates (eq. 17, xi = K (p' - x'_ref) / omega, p' = omega xi / K + x'_ref) that
is, per axis,
    p' = (omega / K) xi + x'_ref,   xi' = K omega p + (K / (m omega)) f,
i.e. B gains the columns [0, K / (m omega)]' for f_x and f_y, and the input of step k is
u_k = [x'_ref,x, x'_ref,y, f_x, f_y] (m/s, m/s, N, N). The zero-order hold is the same
expm([[A, B], [0, 0]] dt); per axis (omega, K = 1 shown; dt the QP step) it gives
    A_d = [[cosh(omega dt), sinh(omega dt)], [sinh(omega dt), cosh(omega dt)]],
    B_d f-column = [(cosh(omega dt) - 1), sinh(omega dt)]' / (m omega^2),
and F = [I; A_d; ...; A_d^N] is unchanged while G gains the f columns (same block rule, eq. 23).
R gains the thrust weights (per N^2). Each step's f lies in the regular octagon inscribed in the
circle |f| <= f_max (the thrusters' budget left by the vertical thrust, set by the caller):
|f_x|, |f_y|, |f_x + f_y| / sqrt(2), |f_x - f_y| / sqrt(2) <= f_max cos(pi / 8).
"""

from __future__ import annotations

import functools
import math
import signal
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sparse

NUM_STATES = 4
NUM_INPUTS = 2
STATE_NAMES = ('p_x', 'p_y', 'xi_x', 'xi_y')
DEFAULT_Q = (100.0, 100.0, 0.1, 0.1)   # paper, Section IV
DEFAULT_R = (50.0, 55.0)               # paper, Section IV
DEFAULT_GAIN = (1.0, 1.0)              # K_x, K_y, paper
NUM_THRUST_INPUTS = 2                  # f_x, f_y of the thrust input option, N
OCTAGON_APOTHEM = math.cos(math.pi / 8.0)   # octagon inscribed in the unit circle: distance to a side
ACCEPTED_STATUSES = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


def continuous_state_space(omega: float, gain=DEFAULT_GAIN,
                           thrust_mass: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A (4, 4) and B (4, 2) of eq. (19) for state [p_x, p_y, xi_x, xi_y] and input x'_ref.

    With ``thrust_mass`` (m, kg) B is (4, 4): the horizontal thrust inputs f_x, f_y (N) follow, with
    xi' = K omega p + K f / (m omega) (module docstring)."""
    kx, ky = (float(value) for value in gain)
    a = np.zeros((NUM_STATES, NUM_STATES))
    a[0, 2], a[1, 3] = omega / kx, omega / ky      # eq. (19): p' = omega xi / K + x'_ref
    a[2, 0], a[3, 1] = kx * omega, ky * omega      # eq. (19): xi' = K omega p  (eq. 18)
    columns = NUM_INPUTS if thrust_mass is None else NUM_INPUTS + NUM_THRUST_INPUTS
    b = np.zeros((NUM_STATES, columns))
    b[0, 0] = b[1, 1] = 1.0
    if thrust_mass is not None:                    # xi' += K f / (m omega)
        b[2, 2], b[3, 3] = kx / (thrust_mass * omega), ky / (thrust_mass * omega)
    return a, b


def discretize_zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (eq. 20) via the matrix exponential of [[A, B], [0, 0]]."""
    n, m = b.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = a
    augmented[:n, n:] = b
    exponential = scipy.linalg.expm(augmented * dt)
    return exponential[:n, :n], exponential[:n, n:]


def prediction_matrices(a_d: np.ndarray, b_d: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """F (4 (N+1), 4) and G (4 (N+1), 2 N) of eqs. (21)-(23): X = F x_0 + G u, X = [x_0; ...; x_N]."""
    n, m = b_d.shape
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(a_d @ powers[-1])
    f = np.vstack(powers)                                      # eq. (23)
    # eq. (23): block (k, j) = A_d^(k-1-j) B_d for j < k, else 0; each A_d^i B_d computed once
    # and copied into its places with one gather (index 0 of the stack: the zero block).
    blocks = np.stack([np.zeros((n, m))] + [power @ b_d for power in powers[:horizon]])
    return f, blocks.reshape(-1)[_toeplitz_gather(n, m, horizon)]


@functools.lru_cache(maxsize=8)
def _toeplitz_gather(n: int, m: int, horizon: int) -> np.ndarray:
    """Flat indices into the stack [0, B_d, A_d B_d, ...] (each block (n, m)) that lay out G of
    :func:`prediction_matrices` (n (N+1), m N)."""
    rows, cols = np.arange(n * (horizon + 1))[:, None], np.arange(m * horizon)[None, :]
    block_row, block_col = rows // n, cols // m
    power = np.where(block_col < block_row, block_row - block_col, 0)    # 1 + (k - 1 - j), or the zero block
    return (power * n + rows % n) * m + cols % m


def shifted(u: np.ndarray) -> np.ndarray:
    """Input sequence (N, 2) advanced by one step, the last step repeated."""
    return np.vstack([u[1:], u[-1:]])


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings. ``time_limit_s`` = 0 disables the time limit (keeps lockstep runs deterministic)."""

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000
    time_limit_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ('eps_abs', 'eps_rel'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be > 0, got {value}')
        if int(self.max_iter) < 1:
            raise ValueError(f'max_iter must be >= 1, got {self.max_iter}')
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s >= 0.0):
            raise ValueError(f'time_limit_s must be >= 0 (0 = off), got {self.time_limit_s}')


@dataclass(frozen=True)
class QPResult:
    """One solve: ``u`` (N, 2) m/s (row k = u_k; (N, 4) with thrust inputs, the last two f_k in N),
    OSQP status text, iterations, wall time of the call, and whether ``u`` is the fallback (last
    good solution shifted by one step, else zero)."""

    u: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    fallback_used: bool


class CondensedQP:
    """The condensed capture-point QP, built once, solved every tick with OSQP (warm-started).

    ``omega`` rad/s (eq. 18's natural frequency), ``horizon`` N steps of ``dt`` s, ``q_diag`` (4,) and
    ``r_diag`` (2,) the diagonals of Q and R, ``gain`` (K_x, K_y), ``x_d`` (4,) the state reference,
    ``u_min``/``u_max`` (2,) box bounds on every u_k (m/s), ``a_in`` (m, 2N) / ``b_in`` (m,) general
    inequalities on the stacked u = [u_0x, u_0y, u_1x, ...]. The OSQP solver object is set up once;
    :meth:`set_omega` rebuilds the matrices and updates P's values in place (the sparsity pattern,
    x-inputs coupled only with x-inputs and y with y, does not depend on omega).

    ``thrust_mass`` (m, kg; None: the paper's form) adds the horizontal thrust inputs f_x, f_y (N) to
    every step (module docstring), weighted by ``thrust_r_diag`` (2,) per N^2 and bounded to the
    octagon inside |f_k| <= ``thrust_max_n``; :meth:`set_thrust_limit` changes that bound.
    """

    def __init__(self, omega: float, horizon: int = 20, dt: float = 0.025,
                 q_diag=DEFAULT_Q, r_diag=DEFAULT_R, gain=DEFAULT_GAIN, x_d=None,
                 u_min=(-0.5, -0.5), u_max=(0.5, 0.5), a_in: np.ndarray | None = None,
                 b_in: np.ndarray | None = None, settings: SolverSettings = SolverSettings(),
                 thrust_mass: float | None = None, thrust_r_diag=(0.01, 0.01),
                 thrust_max_n: float = 0.0) -> None:
        self.horizon = int(horizon)
        self.dt = float(dt)
        if self.horizon < 1:
            raise ValueError(f'horizon must be >= 1, got {horizon}')
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f'dt must be > 0 s, got {dt}')
        self.q_diag = self._vector('q_diag', q_diag, NUM_STATES, minimum=0.0)
        self.r_diag = self._vector('r_diag', r_diag, NUM_INPUTS, minimum=0.0, strict=True)
        self.gain = self._vector('gain', gain, NUM_INPUTS, minimum=0.0, strict=True)
        self.x_d = self._vector('x_d', np.zeros(NUM_STATES) if x_d is None else x_d, NUM_STATES)
        self.u_min = self._vector('u_min', u_min, NUM_INPUTS)
        self.u_max = self._vector('u_max', u_max, NUM_INPUTS)
        if np.any(self.u_min > self.u_max):
            raise ValueError(f'u_min {self.u_min.tolist()} must not exceed u_max {self.u_max.tolist()}')
        self.thrust_mass = None if thrust_mass is None else float(
            self._vector('thrust_mass', thrust_mass, 1, minimum=0.0, strict=True)[0])
        self.inputs_per_step = NUM_INPUTS if self.thrust_mass is None else NUM_INPUTS + NUM_THRUST_INPUTS
        step_r = self.r_diag
        if self.thrust_mass is not None:
            step_r = np.concatenate([self.r_diag, self._vector('thrust_r_diag', thrust_r_diag,
                                                               NUM_THRUST_INPUTS, minimum=0.0, strict=True)])
        n_u = self.inputs_per_step * self.horizon
        if (a_in is None) != (b_in is None):
            raise ValueError('a_in and b_in must be given together')
        self.a_in = np.zeros((0, n_u)) if a_in is None else np.atleast_2d(np.asarray(a_in, dtype=float))
        self.b_in = np.zeros(0) if b_in is None else np.asarray(b_in, dtype=float).reshape(-1)
        if self.a_in.shape[1] != n_u or self.a_in.shape[0] != self.b_in.size:
            raise ValueError(f'a_in must be (m, {n_u}) and b_in (m,), got {self.a_in.shape} and '
                             f'{self.b_in.shape}')
        if not (np.all(np.isfinite(self.a_in)) and not np.any(np.isnan(self.b_in))):
            raise ValueError('a_in must be finite and b_in free of NaN')
        self.settings = settings

        # Stacked weights: x_0 unweighted (see module docstring), then Q for x_1..x_N.
        self._q_bar = np.concatenate([np.zeros(NUM_STATES), np.tile(self.q_diag, self.horizon)])
        self._step_r = step_r
        self._r_bar = np.tile(step_r, self.horizon)
        self._x_d_stacked = np.tile(self.x_d, self.horizon + 1)
        axis = np.arange(n_u) % NUM_INPUTS           # [u_x, u_y(, f_x, f_y)]: x, y(, x, y)
        rows, cols = np.nonzero(np.triu(axis[:, None] == axis[None, :]))
        order = np.lexsort((rows, cols))                    # CSC order: by column, then row
        self._p_rows, self._p_cols = rows[order], cols[order]
        thrust_zeros = np.zeros(self.inputs_per_step - NUM_INPUTS)       # set by _set_thrust_bounds
        self._box_lower = np.tile(np.concatenate([self.u_min, thrust_zeros]), self.horizon)
        self._box_upper = np.tile(np.concatenate([self.u_max, thrust_zeros]), self.horizon)

        self.omega = float('nan')
        self._build(omega)
        blocks = [sparse.identity(n_u, format='csc'), sparse.csc_matrix(self.a_in)]
        self.thrust_max_n = 0.0
        if self.thrust_mass is not None:
            # Diagonal sides of the octagon: rows (f_x + f_y) / sqrt(2) and (f_x - f_y) / sqrt(2) per step.
            diagonal = np.array([[0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 1.0, -1.0]]) / math.sqrt(2.0)
            blocks.append(sparse.kron(sparse.identity(self.horizon), diagonal, format='csc'))
        constraints = sparse.vstack(blocks, format='csc')
        thrust_rows = NUM_THRUST_INPUTS * self.horizon if self.thrust_mass is not None else 0
        self._lower = np.concatenate([self._box_lower, np.full(self.b_in.size, -np.inf), np.zeros(thrust_rows)])
        self._upper = np.concatenate([self._box_upper, self.b_in, np.zeros(thrust_rows)])
        if self.thrust_mass is not None:
            self._set_thrust_bounds(self._vector('thrust_max_n', thrust_max_n, 1, minimum=0.0)[0])
        options = dict(verbose=False, polishing=False, warm_starting=True, eps_abs=settings.eps_abs,
                       eps_rel=settings.eps_rel, max_iter=int(settings.max_iter))
        if settings.time_limit_s > 0.0:     # OSQP refuses 0; its default (1e10 s) means no limit
            options['time_limit'] = settings.time_limit_s
        self._solver = osqp.OSQP()
        self._solver.setup(self._osqp_p(), np.zeros(n_u), constraints, self._lower, self._upper, **options)
        # The extension's solver object under osqp.OSQP (osqp 1.1, pinned): the per-tick q update
        # and solve call it directly, without the wrapper's bookkeeping for derivatives (unused
        # here) and its namespace of every info field, a third of a solve's Python cost.
        self._extension_solver = self._solver._solver
        self._last_good: np.ndarray | None = None
        self._last_good_dual: np.ndarray | None = None
        self._previous_failed = False

    @staticmethod
    def _vector(name: str, value, length: int, minimum: float | None = None,
                strict: bool = False) -> np.ndarray:
        array = np.asarray(value, dtype=float).reshape(-1)
        if array.size != length:
            raise ValueError(f'{name} needs {length} values, got {array.size}')
        if not np.all(np.isfinite(array)):
            raise ValueError(f'{name} must be finite, got {array.tolist()}')
        if minimum is not None and (np.any(array <= minimum) if strict else np.any(array < minimum)):
            raise ValueError(f'{name} must be {">" if strict else ">="} {minimum}, got {array.tolist()}')
        return array

    def _build(self, omega: float) -> None:
        omega = float(omega)
        if not (math.isfinite(omega) and omega > 0.0):
            raise ValueError(f'omega must be > 0 rad/s and finite, got {omega}')
        self.omega = omega
        self.a_c, self.b_c = continuous_state_space(omega, self.gain, self.thrust_mass)
        self.a_d, self.b_d = discretize_zoh(self.a_c, self.b_c, self.dt)
        self.f, self.g = prediction_matrices(self.a_d, self.b_d, self.horizon)
        weighted_g = self.g * self._q_bar[:, None]                       # Qbar G
        self.p = self.g.T @ weighted_g + np.diag(self._r_bar)            # P = G' Qbar G + Rbar
        self._cross = weighted_g.T @ self.f                              # G' Qbar F  (2N, 4)
        self._cross_ref = weighted_g.T @ self._x_d_stacked               # G' Qbar X_d (2N,)
        self._p_factor = None                    # Cholesky of P, for solve_unconstrained when asked

    @property
    def p_factor(self) -> tuple[np.ndarray, bool]:
        """scipy's Cholesky factor of P (cho_factor), computed on first use after each build."""
        if self._p_factor is None:
            self._p_factor = scipy.linalg.cho_factor(self.p)
        return self._p_factor

    def _set_thrust_bounds(self, thrust_max_n: float) -> None:
        """Put the octagon of apothem thrust_max_n cos(pi/8) into the box and the diagonal rows."""
        side = OCTAGON_APOTHEM * float(thrust_max_n)
        self.thrust_max_n = float(thrust_max_n)
        for column in (NUM_INPUTS, NUM_INPUTS + 1):
            self._box_lower[column::self.inputs_per_step] = -side
            self._box_upper[column::self.inputs_per_step] = side
        n_u = self._box_upper.size
        self._lower[:n_u], self._upper[:n_u] = self._box_lower, self._box_upper
        diagonal_start = n_u + self.b_in.size
        self._lower[diagonal_start:], self._upper[diagonal_start:] = -side, side

    def set_thrust_limit(self, thrust_max_n: float) -> None:
        """New bound |f_k| <= thrust_max_n (N, >= 0; the octagon inside that circle) on every step."""
        if self.thrust_mass is None:
            raise ValueError('this QP has no thrust inputs (thrust_mass is None)')
        thrust_max_n = float(self._vector('thrust_max_n', thrust_max_n, 1, minimum=0.0)[0])
        if thrust_max_n == self.thrust_max_n:
            return
        self._set_thrust_bounds(thrust_max_n)
        self._solver.update(l=self._lower, u=self._upper)

    def _osqp_p(self) -> sparse.csc_matrix:
        n_u = self.inputs_per_step * self.horizon
        values = 2.0 * self.p[self._p_rows, self._p_cols]
        return sparse.csc_matrix((values, (self._p_rows, self._p_cols)), shape=(n_u, n_u))

    def set_omega(self, omega: float) -> None:
        """Rebuild A_d, B_d, F, G, P, c's matrices for a new omega and update OSQP's P in place."""
        if omega == self.omega:
            return
        self._build(omega)
        self._solver.update(Px=2.0 * self.p[self._p_rows, self._p_cols])

    def linear_term(self, x0: np.ndarray) -> np.ndarray:
        """c = 2 G' Qbar (F x_0 - X_d) (2N,) of eq. (24) for the current state x0 (4,)."""
        return 2.0 * (self._cross @ x0 - self._cross_ref)

    def cost(self, u: np.ndarray, x0: np.ndarray) -> float:
        """J(u) from the explicit sum over the predicted states (for checks, not the control loop)."""
        states = (self.f @ x0 + self.g @ np.asarray(u).reshape(-1)).reshape(self.horizon + 1, NUM_STATES)
        error = states[1:] - self.x_d
        inputs = np.asarray(u).reshape(self.horizon, self.inputs_per_step)
        return float(np.sum(error ** 2 * self.q_diag) + np.sum(inputs ** 2 * self._step_r))

    def solve_unconstrained(self, x0: np.ndarray) -> np.ndarray:
        """Closed-form minimiser u = -P^-1 c / 2 (N, inputs per step), ignoring every constraint."""
        u = -0.5 * scipy.linalg.cho_solve(self.p_factor, self.linear_term(np.asarray(x0, dtype=float)))
        return u.reshape(self.horizon, self.inputs_per_step)

    def fallback(self) -> np.ndarray:
        """The documented fallback (N, inputs per step): last good solution shifted by one step, else
        zero."""
        if self._last_good is None:
            return np.zeros((self.horizon, self.inputs_per_step))
        return shifted(self._last_good)

    def solve(self, x0: np.ndarray, b_in: np.ndarray | None = None) -> QPResult:
        """Solve for state x0 (4,); never raises. ``b_in`` optionally replaces the right-hand side.

        Warm start: OSQP starts from the previous solution (the planner calls this every control tick,
        much shorter than dt, so the previous, unshifted solution is the closest guess); after a failed
        solve it restarts from the last good solution. On infeasibility, maximum iterations, time limit
        or a non-finite result the fallback of :meth:`fallback` is returned with ``fallback_used``.
        Accepted solutions are clipped onto the box (removes ADMM residuals of order eps_abs).
        OSQP catches a SIGINT (Ctrl-C) that comes during its solve and only stops early: that signal
        is raised again on return, so the process's own handler sees it (with Python's default one,
        KeyboardInterrupt comes out of this call).
        """
        start = time.perf_counter()
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != NUM_STATES or not np.isfinite(x0).all():
            return QPResult(self.fallback(), 'invalid input', 0, time.perf_counter() - start, True)
        if b_in is not None:
            b_in = np.asarray(b_in, dtype=float).reshape(-1)
            if b_in.size != self.b_in.size or np.any(np.isnan(b_in)):
                return QPResult(self.fallback(), 'invalid input', 0, time.perf_counter() - start, True)
            self._upper[self._box_upper.size:self._box_upper.size + b_in.size] = b_in
            self._solver.update(q=self.linear_term(x0), u=self._upper)
        else:
            self._extension_solver.update_data_vec(q=self.linear_term(x0), l=None, u=None)
        if self._previous_failed:
            n_u = self.inputs_per_step * self.horizon
            if self._last_good is None:
                self._solver.warm_start(x=np.zeros(n_u), y=np.zeros(self._lower.size))
            else:
                self._solver.warm_start(x=self._last_good.reshape(-1), y=self._last_good_dual)
        solver = self._extension_solver
        solver.solve()
        info, result = solver.info, solver.solution
        status = str(info.status)
        solution = np.array(result.x, dtype=float)
        good = (info.status_val in ACCEPTED_STATUSES and solution.size == self._box_upper.size
                and bool(np.isfinite(solution).all()))
        if good:
            u = np.clip(solution, self._box_lower, self._box_upper).reshape(self.horizon, self.inputs_per_step)
            self._last_good = u
            self._last_good_dual = np.array(result.y, dtype=float)
            self._previous_failed = False
            return QPResult(u, status, int(info.iter), time.perf_counter() - start, False)
        self._previous_failed = True
        fallback = QPResult(self.fallback(), status, int(info.iter), time.perf_counter() - start, True)
        if info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            signal.raise_signal(signal.SIGINT)
        return fallback
