"""The paper's two comparisons, run on the graph, recorded, and analysed from the bags.

- :func:`compare_qp`: the same push with the QP on and off (paper: without the QP the robot is
  stable but drifts; with it, it returns to the reference).
- :func:`sweep_thrust`: one run per combined thrust u_t. omega is measured from the recorded CoM
  motion (a least-squares fit of the horizontal VLIP, eqs. 11-12: c'' = omega^2 (c - f) with f the
  stance foot) and set against the formula omega = sqrt((g - u_t/m)/z0); the capture-point
  statistics are reported as the runs give them.

Each run is a :class:`~harpy_bringup.pool.Case` (plain data) run by :mod:`harpy_bringup.pool`:
``workers`` processes at once (default one per core) or a Dask cluster, with the same results as
one after another. ``backend='graph'`` (the default) runs the ROS graph, records a bag per run and
analyses the bag; ``backend='direct'`` runs the direct loop (the same cores without ROS, no bag)
and analyses its per-tick series. Every row says which it used and where it ran (``ran_on``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from harpy_bringup import bag_tools
from harpy_bringup.errors import StudyError
from harpy_bringup.metrics import summarize
from harpy_bringup.pool import Case, CaseOutcome, ProgressCallback, run_cases
from harpy_cp_planner import vlip
from harpy_msgs_py import contract
from harpy_msgs_py.convert import odometry_from_msg, stance_foot_from_msg
from harpy_msgs_py.model import GRAVITY, load_model
from harpy_sim_node.pushes import Push

SWITCH_GUARD_S = 0.03
"""Samples this close after a stance switch are left out of the omega fit (impact transient)."""

BACKENDS = ('graph', 'direct')
"""'graph': the ROS graph, recorded and analysed from its bag; 'direct': the direct loop (no ROS)."""


@dataclass(frozen=True)
class RunOptions:
    """How each run of a study runs: backend, graph options (graph backend only), pool."""

    backend: str = 'graph'
    realtime: bool = False
    multiprocess: bool = False
    executor: str = 'events'
    workers: int | None = None
    """Local worker processes (None: one per core)."""
    cluster: str | None = None
    """Dask scheduler address: run the cases on that cluster instead."""
    progress: ProgressCallback | None = field(default=None, compare=False)

    def check(self) -> None:
        """StudyError when the options contradict each other."""
        if self.backend not in BACKENDS:
            raise StudyError(f'backend must be one of {BACKENDS}, got {self.backend!r}')
        if self.backend == 'direct' and (self.realtime or self.multiprocess):
            raise StudyError('the direct loop runs neither in real time nor as several processes: '
                             'use the graph backend for --realtime or --multiprocess')

    def graph_params(self) -> dict[str, Any]:
        """The graph options of a case, as plain data."""
        return {'realtime': self.realtime, 'multiprocess': self.multiprocess, 'executor': self.executor}


def push_params(push: Push) -> dict[str, Any]:
    """A push as plain data (exact floats), for a case's parameters."""
    return {'start_s': push.start_s, 'force_world': list(push.force_world), 'duration_s': push.duration_s}


def push_from_params(params: Mapping[str, Any]) -> Push:
    """The push of :func:`push_params`."""
    return Push(float(params['start_s']), tuple(float(f) for f in params['force_world']),
                float(params['duration_s']))


def _run_study(cases: list[Case], options: RunOptions) -> list[CaseOutcome]:
    options.check()
    return run_cases(cases, workers=options.workers, cluster=options.cluster, progress=options.progress)


def _failures(outcomes: tuple[CaseOutcome, ...]) -> list[str]:
    return [f'FAILED {outcome.label}: {outcome.error} ({outcome.ran_on})' for outcome in outcomes
            if not outcome.ok]


def _run_lines(outcomes: tuple[CaseOutcome, ...]) -> list[str]:
    """Where each case ran, and how long it took."""
    return [f'  {outcome.label}: {outcome.ran_on}, {outcome.wall_time_s:.1f} s' for outcome in outcomes]


def _outcome_lines(outcomes: tuple[CaseOutcome, ...], plot) -> list[str]:
    """The end of a study's table: failed cases, where each case ran, the plot."""
    return _failures(outcomes) + ['ran on:'] + _run_lines(outcomes) + [f'plot: {plot}']


def _study_dict(study: str, push: Push, outcomes: tuple[CaseOutcome, ...], plot,
                numbers: Callable[[Any], dict[str, Any]]) -> dict[str, Any]:
    """JSON-ready study: the push, one entry per case (``numbers`` of its value, where it ran, its
    error), the plot."""
    runs = []
    for outcome in outcomes:
        entry: dict[str, Any] = {'label': outcome.label, 'ran_on': outcome.ran_on,
                                 'wall_time_s': outcome.wall_time_s, 'error': outcome.error}
        if outcome.ok:
            entry.update(numbers(outcome.value))
        runs.append(entry)
    return {'study': study, 'push': push_params(push), 'runs': runs, 'plot': str(plot) if plot else None}


def _direct_config(duration_s: float, thrust_n: float | None, use_qp: bool, push: Push):
    """The direct loop's run; thrust None keeps its default (as the graph keeps the leg
    controller's parameter file)."""
    from harpy_bringup.direct_loop import DirectLoopConfig
    thrust = {} if thrust_n is None else {'thrust_n': thrust_n}
    return DirectLoopConfig(duration_s=duration_s, use_qp=use_qp, pushes=(push,), **thrust)


# ---------------------------------------------------------------- QP on / off


@dataclass(frozen=True)
class DisplacementStats:
    """Horizontal displacement of the base from its start (the reference, x_d = 0), m."""

    peak_m: float
    final_m: float          # mean over the last second
    returned_fraction: float  # 1 - final / peak


def displacement_stats(times_s: np.ndarray, positions: np.ndarray, push_start_s: float) -> DisplacementStats:
    """Peak displacement after the push and the mean displacement over the last second."""
    offset = np.linalg.norm(positions[:, :2] - positions[0, :2], axis=1)
    after = times_s >= push_start_s
    peak = float(offset[after].max()) if after.any() else float(offset.max())
    final = float(offset[times_s >= times_s[-1] - 1.0].mean())
    return DisplacementStats(peak, final, 1.0 - final / peak if peak > 0 else 0.0)


def _ground_truth(bag_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    bag = bag_tools.read_bag(bag_dir, topics=[contract.GROUND_TRUTH.name])
    states = [odometry_from_msg(message) for _, message in bag_tools.decode_messages(bag, contract.GROUND_TRUTH.name)]
    if len(states) < 2:
        raise bag_tools.BagError(f'{bag_dir}: no ground truth recorded on {contract.GROUND_TRUTH.name}')
    times = np.array([state.stamp_ns for state in states], dtype=float) * 1e-9
    return times, np.array([state.position for state in states])


@dataclass(frozen=True)
class CompareRun:
    """One run of the QP comparison: ground-truth base positions (world, m) at times (s)."""

    label: str
    survived: bool
    stats: DisplacementStats
    times_s: np.ndarray
    positions: np.ndarray


def compare_case(params: Mapping[str, Any], domain_id: int | None) -> CompareRun:
    """One run of :func:`compare_qp` (a pool case): QP on or off, the study's push."""
    push = push_from_params(params['push'])
    if params['backend'] == 'direct':
        from harpy_bringup.direct_loop import run_direct_loop
        run = run_direct_loop(_direct_config(params['duration_s'], None, params['use_qp'], push))
        times, positions, survived = run.t, run.base_position, run.survived
    else:
        from harpy_bringup.graph import GraphOptions, run_graph
        bag_dir = Path(params['bag_dir'])
        graph = params['graph']
        result = run_graph(GraphOptions(duration_s=params['duration_s'], use_qp=params['use_qp'], pushes=(push,),
                                        realtime=graph['realtime'], record_dir=bag_dir,
                                        multiprocess=graph['multiprocess'], executor=graph['executor']),
                           domain_id=domain_id)
        times, positions = _ground_truth(bag_dir)
        survived = result.summary.survived
    return CompareRun(params['label'], survived, displacement_stats(times, positions, push.start_s),
                      times, positions)


@dataclass(frozen=True)
class CompareResult:
    """QP on and off after the same push: per run (label, survived, displacement), the plot, and
    each case's outcome (where it ran, or why it failed)."""

    push: Push
    rows: tuple[tuple[str, bool, DisplacementStats], ...]
    plot: Path | None
    outcomes: tuple[CaseOutcome, ...] = ()

    def stats(self, label: str) -> DisplacementStats:
        return next(stats for name, _, stats in self.rows if name == label)

    def table(self) -> str:
        """The numbers behind the plot."""
        push = self.push
        lines = [f'push {push.force_world[0]:g}, {push.force_world[1]:g} N at t = {push.start_s:g} s '
                 f'for {push.duration_s:g} s ({np.linalg.norm(push.force_world) * push.duration_s:.2f} N s)',
                 f'{"run":<8}{"survived":>9}{"peak m":>9}{"final m":>9}{"returned":>10}']
        for label, survived, stats in self.rows:
            lines.append(f'{label:<8}{str(survived):>9}{stats.peak_m:>9.3f}{stats.final_m:>9.3f}'
                         f'{stats.returned_fraction:>9.0%}')
        lines.append('displacement: horizontal distance of the base from its start (the reference);'
                     ' final = mean over the last second')
        return '\n'.join(lines + _outcome_lines(self.outcomes, self.plot))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the push, one entry per run (numbers, where it ran, error), the plot."""
        return _study_dict('compare-qp', self.push, self.outcomes, self.plot,
                           lambda value: dict(survived=value.survived, **asdict(value.stats)))


COMPARE_LABELS = (('qp_on', True), ('qp_off', False))


def compare_qp(out_dir: Path, duration_s: float, push: Push, realtime: bool = False,
               multiprocess: bool = False, executor: str = 'events',
               options: RunOptions | None = None) -> CompareResult:
    """Run QP on and QP off with the same push (two pool cases); write bags (graph backend) and a
    plot. ``options`` (backend, workers, cluster, progress) overrides realtime/multiprocess/executor."""
    options = options or RunOptions(realtime=realtime, multiprocess=multiprocess, executor=executor)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = [Case(label, 'harpy_bringup.studies:compare_case',
                  {'label': label, 'use_qp': use_qp, 'duration_s': float(duration_s), 'push': push_params(push),
                   'backend': options.backend, 'graph': options.graph_params(),
                   'bag_dir': str((out_dir / label).resolve())},
                  needs_graph=options.backend == 'graph')
             for label, use_qp in COMPARE_LABELS]
    outcomes = tuple(_run_study(cases, options))
    runs = [outcome.value for outcome in outcomes if outcome.ok]
    plot = (_plot_compare({run.label: (run.times_s, run.positions) for run in runs}, push,
                          out_dir / 'compare_qp.png') if runs else None)
    return CompareResult(push, tuple((run.label, run.survived, run.stats) for run in runs), plot, outcomes)


def _plot_compare(series: dict, push: Push, path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for label, (times, positions) in series.items():
        for axis, name in zip(axes, ('x', 'y')):
            index = 'xy'.index(name)
            axis.plot(times, positions[:, index] - positions[0, index], label=label.replace('_', ' '))
    for axis, name in zip(axes, ('x', 'y')):
        axis.axhline(0.0, linestyle=':', color='k', label='reference')
        axis.axvspan(push.start_s, push.start_s + push.duration_s, color='r', alpha=0.2)
        axis.set_ylabel(f'base {name} - start [m]')
        axis.grid(True)
    axes[0].legend()
    axes[1].set_xlabel('time [s]')
    axes[0].set_title('Body position with and without the QP (same push)')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


# ---------------------------------------------------------------- thrust sweep


@dataclass(frozen=True)
class OmegaFit:
    """Per-axis least-squares fit of c'' = omega^2 (c - f) + b (eqs. 11-12, b a constant force)."""

    omega_sagittal: float   # x, rad/s (NaN when the data do not fit a pendulum)
    omega_frontal: float    # y, rad/s
    correlation_sagittal: float
    correlation_frontal: float
    mean_height_m: float    # CoM height above the stance foot centre
    samples: int


@dataclass(frozen=True)
class ThrustStats:
    """One thrust level: omega by formula and measured, capture point statistics."""

    thrust_n: float
    omega_formula: float          # sqrt((g - u_t/m) / z0), rad/s
    omega_formula_height: float   # the same with the measured mean CoM height above the stance foot
    fit: OmegaFit
    capture_point_mean_m: float   # mean |xi| (capture point minus CoM ground projection), before the push
    capture_point_push_peak_m: float  # largest |xi| in the second after the push
    capture_point_push_prediction_m: float  # K dv / omega (eq. 17) with dv = push impulse / m
    survived: bool


def fit_omega(times_s: np.ndarray, com_positions: np.ndarray, com_velocities: np.ndarray,
              stance_times_s: np.ndarray, stance_positions: np.ndarray) -> OmegaFit:
    """Fit the horizontal VLIP c'' = omega^2 (c - f) + b (eqs. 11-12) per axis to a recorded run.

    ``com_*`` are the CoM estimate (odom, m and m/s) per tick; the stance foot f at each tick is the
    latest /gait/stance_foot position; samples within SWITCH_GUARD_S of a switch are left out. The
    acceleration is the central difference of the velocity. The constant b absorbs a steady
    horizontal force (e.g. a thrust bias). Raises ValueError when there is nothing to fit.
    """
    if len(times_s) < 3 or len(stance_times_s) == 0:
        raise ValueError('too few samples to fit omega')
    acceleration = np.gradient(com_velocities[:, :2], times_s, axis=0)
    index = np.searchsorted(stance_times_s, times_s, side='right') - 1
    valid = index >= 0
    since_switch = times_s - stance_times_s[np.clip(index, 0, None)]
    valid &= since_switch > SWITCH_GUARD_S
    valid[[0, -1]] = False
    if valid.sum() < 10:
        raise ValueError('too few single-support samples to fit omega')
    feet = stance_positions[np.clip(index, 0, None)]
    offset = com_positions[valid, :2] - feet[valid, :2]
    omegas, correlations = [], []
    for axis in range(2):
        design = np.column_stack([offset[:, axis], np.ones(len(offset))])
        (stiffness, _), *_ = np.linalg.lstsq(design, acceleration[valid, axis], rcond=None)
        omegas.append(float(np.sqrt(stiffness)) if stiffness > 0.0 else math.nan)
        correlations.append(float(np.corrcoef(offset[:, axis], acceleration[valid, axis])[0, 1]))
    heights = com_positions[valid, 2] - feet[valid, 2]
    return OmegaFit(omegas[0], omegas[1], correlations[0], correlations[1], float(heights.mean()),
                    int(valid.sum()))


def _com_and_stance(bag_dir: Path):
    topics = [contract.COM_ESTIMATE.name, contract.STANCE_FOOT.name, contract.CAPTURE_POINT.name]
    bag = bag_tools.read_bag(bag_dir, topics=topics)
    com = [odometry_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.COM_ESTIMATE.name)]
    stance = [stance_foot_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.STANCE_FOOT.name)]
    points = bag_tools.vector_series(bag, contract.CAPTURE_POINT.name)
    if len(com) < 10 or not stance:
        raise bag_tools.BagError(f'{bag_dir}: needs {contract.COM_ESTIMATE.name} and {contract.STANCE_FOOT.name}')
    return com, stance, points


NO_FIT = OmegaFit(math.nan, math.nan, math.nan, math.nan, math.nan, 0)


def thrust_stats(thrust_n: float, fell_at_s: float | None, push: Push, times_s: np.ndarray,
                 com_positions: np.ndarray, com_velocities: np.ndarray, stance_times_s: np.ndarray,
                 stance_positions: np.ndarray, xi_times_s: np.ndarray, xi_magnitude_m: np.ndarray) -> ThrustStats:
    """omega and capture-point statistics of one run from its series: CoM estimate (odom, m, m/s)
    at ``times_s``, stance foot from ``stance_times_s`` on, and |xi| (capture point minus the CoM
    ground projection, m) at ``xi_times_s``. A run that fell is analysed up to one second before
    the fall (the fit is NaN when too little is left)."""
    model = load_model()
    before_fall = (lambda t: t < fell_at_s - 1.0) if fell_at_s is not None else (lambda t: np.ones(len(t), bool))
    keep = before_fall(times_s)
    try:
        fit = fit_omega(times_s[keep], com_positions[keep], com_velocities[keep], stance_times_s, stance_positions)
    except ValueError:
        fit = NO_FIT
    kept_xi = before_fall(xi_times_s)
    xi_times, magnitude = xi_times_s[kept_xi], xi_magnitude_m[kept_xi]
    settled = (xi_times > 1.0) & (xi_times < push.start_s)
    after = (xi_times >= push.start_s) & (xi_times < push.start_s + 1.0)
    omega = vlip.omega(thrust_n, model.total_mass, model.nominal_height)
    impulse = float(np.linalg.norm(push.force_world[:2])) * push.duration_s
    return ThrustStats(
        thrust_n=thrust_n,
        omega_formula=omega,
        omega_formula_height=float(np.sqrt((GRAVITY - thrust_n / model.total_mass) / fit.mean_height_m)),
        fit=fit,
        capture_point_mean_m=float(magnitude[settled].mean()) if settled.any() else math.nan,
        capture_point_push_peak_m=float(magnitude[after].max()) if after.any() else math.nan,
        capture_point_push_prediction_m=impulse / model.total_mass / omega,
        survived=fell_at_s is None,
    )


def analyse_thrust_run(bag_dir: Path, thrust_n: float, fell_at_s: float | None, push: Push) -> ThrustStats:
    """:func:`thrust_stats` of one recorded run (CoM estimate, stance foot, capture point topics)."""
    com, stance, points = _com_and_stance(bag_dir)
    times = np.array([state.stamp_ns for state in com], dtype=float) * 1e-9
    # The capture point minus the CoM ground projection at the same stamp is xi of eq. 17.
    com_by_stamp = {state.stamp_ns: state.position for state in com}
    rows = [(stamp * 1e-9, np.linalg.norm(point[:2] - com_by_stamp[stamp][:2]))
            for stamp, point in zip(points.stamp_ns.tolist(), points.values) if stamp in com_by_stamp]
    return thrust_stats(thrust_n, fell_at_s, push, times, np.array([state.position for state in com]),
                        np.array([state.linear_velocity for state in com]),
                        np.array([s.step_start_ns for s in stance], dtype=float) * 1e-9,
                        np.array([s.position for s in stance]),
                        np.array([row[0] for row in rows]), np.array([row[1] for row in rows]))


def thrust_case(params: Mapping[str, Any], domain_id: int | None) -> ThrustStats:
    """One run of :func:`sweep_thrust` (a pool case) at combined thrust ``params['thrust_n']``."""
    push = push_from_params(params['push'])
    thrust = float(params['thrust_n'])
    if params['backend'] == 'direct':
        from harpy_bringup.direct_loop import run_direct_loop
        model = load_model()
        run = run_direct_loop(_direct_config(params['duration_s'], thrust, True, push), model)
        switches = run.t[np.flatnonzero(np.diff(run.stance)) + 1]
        fell_at = summarize(run.t, run.base_position, run.base_orientation, model.nominal_height,
                            switches).fell_at_s
        xi = np.linalg.norm(run.capture_point[:, :2] - run.estimate_com_position[:, :2], axis=1)
        return thrust_stats(thrust, fell_at, push, run.t, run.estimate_com_position, run.estimate_com_velocity,
                            run.stance_start_s, run.stance_position, run.t, xi)
    from harpy_bringup.graph import GraphOptions, run_graph
    bag_dir = Path(params['bag_dir'])
    graph = params['graph']
    result = run_graph(GraphOptions(duration_s=params['duration_s'], thrust_n=thrust, pushes=(push,),
                                    realtime=graph['realtime'], record_dir=bag_dir,
                                    multiprocess=graph['multiprocess'], executor=graph['executor']),
                       domain_id=domain_id)
    return analyse_thrust_run(bag_dir, thrust, result.summary.fell_at_s, push)


@dataclass(frozen=True)
class SweepResult:
    """A thrust sweep: one row per thrust, and the plot."""

    rows: tuple[ThrustStats, ...]
    push: Push
    plot: Path | None
    outcomes: tuple[CaseOutcome, ...] = ()
    """Each case's outcome (where it ran, or why it failed), in thrust order."""

    def table(self) -> str:
        """The numbers behind the plot."""
        lines = [f'{"u_t N":>6}{"omega z0":>10}{"omega h":>9}{"meas. y":>9}{"(r)":>6}{"meas. x":>9}{"(r)":>6}'
                 f'{"|xi| mean":>11}{"|xi| push":>11}{"predicted":>11}{"survived":>10}',
                 f'{"":>6}{"formula":>10}{"formula":>9}{"frontal":>9}{"":>6}{"sagittal":>9}{"":>6}'
                 f'{"(stepping)":>11}{"(peak)":>11}{"dv/omega":>11}']
        for row in self.rows:
            lines.append(f'{row.thrust_n:>6.1f}{row.omega_formula:>10.3f}{row.omega_formula_height:>9.3f}'
                         f'{row.fit.omega_frontal:>9.3f}{row.fit.correlation_frontal:>6.2f}'
                         f'{row.fit.omega_sagittal:>9.3f}{row.fit.correlation_sagittal:>6.2f}'
                         f'{row.capture_point_mean_m:>11.4f}{row.capture_point_push_peak_m:>11.4f}'
                         f'{row.capture_point_push_prediction_m:>11.4f}'
                         f'{str(row.survived):>10}')
        lines.append('omega in rad/s (formula with z0, and with the measured CoM height h above the foot);'
                     ' r: correlation of the fit')
        lines.append(f'|xi| in m: mean while stepping before the push; peak in the second after the push '
                     f'{self.push.as_text()} (T:FX,FY,FZ:DUR); predicted: eq. 17 with dv = impulse / m')
        return '\n'.join(lines + _outcome_lines(self.outcomes, self.plot))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the push, one entry per thrust (its numbers, where it ran, error), the plot."""
        return _study_dict('sweep-thrust', self.push, self.outcomes, self.plot, asdict)


def sweep_thrust(out_dir: Path, thrusts: list[float], duration_s: float, push: Push,
                 realtime: bool = False, multiprocess: bool = False, executor: str = 'events',
                 options: RunOptions | None = None) -> SweepResult:
    """One run per thrust (one pool case each), each with the same push; write bags (graph
    backend) and a plot. ``options`` (backend, workers, cluster, progress) overrides
    realtime/multiprocess/executor."""
    options = options or RunOptions(realtime=realtime, multiprocess=multiprocess, executor=executor)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = []
    for thrust in thrusts:
        label = f'thrust_{thrust:g}N'
        cases.append(Case(label, 'harpy_bringup.studies:thrust_case',
                          {'thrust_n': float(thrust), 'duration_s': float(duration_s), 'push': push_params(push),
                           'backend': options.backend, 'graph': options.graph_params(),
                           'bag_dir': str((out_dir / label).resolve())},
                          needs_graph=options.backend == 'graph'))
    outcomes = tuple(_run_study(cases, options))
    stats = [outcome.value for outcome in outcomes if outcome.ok]
    plot = _plot_sweep(stats, out_dir / 'sweep_thrust.png') if stats else None
    return SweepResult(tuple(stats), push, plot, outcomes)


def _plot_sweep(stats: list[ThrustStats], path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    thrusts = np.array([row.thrust_n for row in stats])
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    model = load_model()
    dense = np.linspace(0.0, max(thrusts.max(), 1.0), 100)
    top.plot(dense, [vlip.omega(t, model.total_mass, model.nominal_height) for t in dense],
             label=f'formula, z0 = {model.nominal_height:.2f} m')
    top.plot(thrusts, [row.fit.omega_frontal for row in stats], 'o', label='measured, frontal (y)')
    top.plot(thrusts, [row.fit.omega_sagittal for row in stats], 'x', label='measured, sagittal (x)')
    top.set_ylabel('omega [rad/s]')
    top.legend()
    top.grid(True)
    bottom.plot(thrusts, [row.capture_point_mean_m for row in stats], 'o-', label='mean |xi| while stepping')
    bottom.plot(thrusts, [row.capture_point_push_peak_m for row in stats], 's-', label='peak |xi| after the push')
    bottom.plot(thrusts, [row.capture_point_push_prediction_m for row in stats], 'k:',
                label='dv / omega (eq. 17)')
    bottom.set_xlabel('combined thrust u_t [N]')
    bottom.set_ylabel('capture point [m]')
    bottom.legend()
    bottom.grid(True)
    top.set_title('Effect of thrust: walking frequency and capture point')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
