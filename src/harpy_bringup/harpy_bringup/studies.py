"""The paper's two comparisons, run on the graph, recorded, and analysed from the bags.

- :func:`compare_qp`: the same push with the QP on and off (paper: without the QP the robot is
  stable but drifts; with it, it returns to the reference), and with the QP that also chooses the
  horizontal thrust (``thrust_in_qp``, beyond the paper).
- :func:`sweep_thrust`: one run per combined thrust u_t. omega is measured from the recorded CoM
  motion (a least-squares fit of the horizontal VLIP, eqs. 11-12: c'' = omega^2 (c - f) with f the
  stance foot) and set against the formula omega = sqrt((g - u_t/m)/z0); the capture-point
  statistics are reported as the runs give them.

Each run is a :class:`~harpy_bringup.pool.Case` (plain data) run by :mod:`harpy_bringup.pool`:
``workers`` processes at once (default one per core) or a Dask cluster, with the same results as
one after another. ``backend='graph'`` (the default) runs the ROS graph, records a bag per run and
analyses the bag; ``backend='direct'`` runs the direct loop (the same cores without ROS, no bag)
and analyses its per-tick series. Every row says which it used and where it ran (``ran_on``).

:func:`new_run_folder` gives each invocation of a study its own output folder (the CLI's default),
so that a second run neither overwrites nor trips over the first one's bags.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from harpy_bringup.errors import StudyError
from harpy_bringup.metrics import summarize
from harpy_bringup.pool import Case, CaseOutcome, ProgressCallback, run_cases
from harpy_bringup.study_bags import analyse_thrust_run, ground_truth_positions
from harpy_bringup.study_fits import DisplacementStats, ThrustStats, displacement_stats, thrust_stats
from harpy_bringup.study_plots import plot_compare, plot_sweep
from harpy_msgs_py.model import THRUST_FRAMES, load_model
from harpy_msgs_py.spatial import tilt_angle
from harpy_sim_node.pushes import Push


RUN_STAMP_FORMAT = '%Y%m%d-%H%M%S'
"""The name of a study's default output folder: the local date and time it started."""
LATEST_LINK = 'latest'
"""The symlink in a study's default output base that points at its newest run folder."""


def new_run_folder(base: Path, now: datetime | None = None) -> Path:
    """Create and return a new, empty folder for one invocation of a study: ``base/<date-time>``
    (RUN_STAMP_FORMAT of ``now``, default the local time; ``-2``, ``-3``, ... after it for further
    runs in the same second), and point the symlink ``base/latest`` at it. Nothing already in
    ``base`` is touched but that link; StudyError when ``base/latest`` is not a symlink."""
    link = base / LATEST_LINK
    if link.exists() and not link.is_symlink():
        raise StudyError(f'{link} is not a symlink; move it away so that it can point at the newest run')
    base.mkdir(parents=True, exist_ok=True)
    stamp = (now or datetime.now()).strftime(RUN_STAMP_FORMAT)
    for attempt in itertools.count(1):
        folder = base / (stamp if attempt == 1 else f'{stamp}-{attempt}')
        try:
            folder.mkdir()              # atomic: of two runs racing for a name, one gets it
        except FileExistsError:
            continue
        break
    # Relative, so that the tree can be moved; a new link renamed over the old one, so that the
    # link always exists and two runs starting together leave one of them, never an error.
    temporary = base / f'.{LATEST_LINK}-{os.getpid()}-{folder.name}'
    temporary.symlink_to(folder.name, target_is_directory=True)
    os.replace(temporary, link)
    return folder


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


def _direct_config(duration_s: float, thrust_n: float | None, use_qp: bool, push: Push,
                   thrust_in_qp: bool = False, thrust_frame: str | None = None):
    """The direct loop's run; thrust None keeps its default (as the graph keeps the leg
    controller's parameter file), thrust frame None the model's."""
    from harpy_bringup.direct_loop import DirectLoopConfig
    thrust = {} if thrust_n is None else {'thrust_n': thrust_n}
    return DirectLoopConfig(duration_s=duration_s, use_qp=use_qp, pushes=(push,), thrust_in_qp=thrust_in_qp,
                            thrust_frame=thrust_frame, **thrust)


# ---------------------------------------------------------------- QP on / off


@dataclass(frozen=True)
class CompareRun:
    """One run of the QP comparison: ground-truth base positions (world, m) at times (s)."""

    label: str
    survived: bool
    stats: DisplacementStats
    times_s: np.ndarray
    positions: np.ndarray


def compare_case(params: Mapping[str, Any], domain_id: int | None) -> CompareRun:
    """One run of :func:`compare_qp` (a pool case): QP on or off (or with thrust), the study's push."""
    push = push_from_params(params['push'])
    thrust_in_qp = bool(params.get('thrust_in_qp', False))
    if params['backend'] == 'direct':
        from harpy_bringup.direct_loop import run_direct_loop
        run = run_direct_loop(_direct_config(params['duration_s'], None, params['use_qp'], push, thrust_in_qp))
        times, positions, survived = run.t, run.base_position, run.survived
    else:
        from harpy_bringup.graph import GraphOptions, run_graph
        bag_dir = Path(params['bag_dir'])
        graph = params['graph']
        result = run_graph(GraphOptions(duration_s=params['duration_s'], use_qp=params['use_qp'],
                                        thrust_in_qp=thrust_in_qp, pushes=(push,),
                                        realtime=graph['realtime'], record_dir=bag_dir,
                                        multiprocess=graph['multiprocess'], executor=graph['executor']),
                           domain_id=domain_id)
        times, positions = ground_truth_positions(bag_dir)
        survived = result.summary.survived
    return CompareRun(params['label'], survived, displacement_stats(times, positions, push.start_s),
                      times, positions)


@dataclass(frozen=True)
class CompareResult:
    """QP on, off and with thrust after the same push: per run (label, survived, displacement), the
    plot, and each case's outcome (where it ran, or why it failed)."""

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
                 f'{"run":<12}{"survived":>9}{"peak m":>9}{"final m":>9}{"returned":>10}']
        for label, survived, stats in self.rows:
            lines.append(f'{label:<12}{str(survived):>9}{stats.peak_m:>9.3f}{stats.final_m:>9.3f}'
                         f'{stats.returned_fraction:>9.0%}')
        lines.append('displacement: horizontal distance of the base from its start (the reference);'
                     ' final = mean over the last second')
        return '\n'.join(lines + _outcome_lines(self.outcomes, self.plot))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the push, one entry per run (numbers, where it ran, error), the plot."""
        return _study_dict('compare-qp', self.push, self.outcomes, self.plot,
                           lambda value: dict(survived=value.survived, **asdict(value.stats)))


COMPARE_LABELS = (('qp_on', True, False), ('qp_off', False, False), ('qp_thrust', True, True))
"""label, use_qp, thrust_in_qp of each compare-qp run."""


def compare_qp(out_dir: Path, duration_s: float, push: Push, realtime: bool = False,
               multiprocess: bool = False, executor: str = 'events',
               options: RunOptions | None = None) -> CompareResult:
    """Run QP on, QP off and the QP with thrust with the same push (three pool cases); write bags
    (graph backend) and a plot. ``options`` (backend, workers, cluster, progress) overrides realtime/multiprocess/executor."""
    options = options or RunOptions(realtime=realtime, multiprocess=multiprocess, executor=executor)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = [Case(label, 'harpy_bringup.studies:compare_case',
                  {'label': label, 'use_qp': use_qp, 'thrust_in_qp': thrust_in_qp,
                   'duration_s': float(duration_s), 'push': push_params(push),
                   'backend': options.backend, 'graph': options.graph_params(),
                   'bag_dir': str((out_dir / label).resolve())},
                  needs_graph=options.backend == 'graph')
             for label, use_qp, thrust_in_qp in COMPARE_LABELS]
    outcomes = tuple(_run_study(cases, options))
    runs = [outcome.value for outcome in outcomes if outcome.ok]
    plot = (plot_compare({run.label: (run.times_s, run.positions) for run in runs}, push,
                          out_dir / 'compare_qp.png') if runs else None)
    return CompareResult(push, tuple((run.label, run.survived, run.stats) for run in runs), plot, outcomes)


# ---------------------------------------------------------------- thrust sweep


def thrust_case(params: Mapping[str, Any], domain_id: int | None) -> ThrustStats:
    """One run of :func:`sweep_thrust` (a pool case) at combined thrust ``params['thrust_n']``, with
    the thrusters mounted per ``params['thrust_frame']`` (default 'world')."""
    push = push_from_params(params['push'])
    thrust = float(params['thrust_n'])
    frame = str(params.get('thrust_frame', THRUST_FRAMES[0]))
    if params['backend'] == 'direct':
        from harpy_bringup.direct_loop import run_direct_loop
        model = load_model()
        run = run_direct_loop(_direct_config(params['duration_s'], thrust, True, push, thrust_frame=frame), model)
        switches = run.t[np.flatnonzero(np.diff(run.stance)) + 1]
        fell_at = summarize(run.t, run.base_position, run.base_orientation, model.nominal_height,
                            switches).fell_at_s
        xi = np.linalg.norm(run.capture_point[:, :2] - run.estimate_com_position[:, :2], axis=1)
        stats = thrust_stats(thrust, fell_at, push, run.t, run.estimate_com_position, run.estimate_com_velocity,
                             run.stance_start_s, run.stance_position, run.t, xi)
        times, orientations = run.t, run.base_orientation
    else:
        from harpy_bringup.graph import GraphOptions, run_graph
        bag_dir = Path(params['bag_dir'])
        graph = params['graph']
        result = run_graph(GraphOptions(duration_s=params['duration_s'], thrust_n=thrust, thrust_frame=frame,
                                        pushes=(push,), realtime=graph['realtime'], record_dir=bag_dir,
                                        multiprocess=graph['multiprocess'], executor=graph['executor']),
                           domain_id=domain_id)
        stats = analyse_thrust_run(bag_dir, thrust, result.summary.fell_at_s, push)
        times, orientations = result.times_s, result.orientations
    before_push = (times > 1.0) & (times < push.start_s)
    tilt = float(np.degrees(tilt_angle(orientations[before_push])).mean()) if before_push.any() else math.nan
    return replace(stats, thrust_frame=frame, torso_tilt_mean_deg=tilt)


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
        lines = [f'{"frame":<6}{"u_t N":>6}{"omega z0":>10}{"omega h":>9}{"meas. y":>9}{"(r)":>6}{"meas. x":>9}{"(r)":>6}'
                 f'{"|xi| mean":>11}{"|xi| push":>11}{"predicted":>11}{"tilt":>7}{"survived":>10}',
                 f'{"":<6}{"":>6}{"formula":>10}{"formula":>9}{"frontal":>9}{"":>6}{"sagittal":>9}{"":>6}'
                 f'{"(stepping)":>11}{"(peak)":>11}{"dv/omega":>11}{"deg":>7}']
        for row in self.rows:
            lines.append(f'{row.thrust_frame:<6}{row.thrust_n:>6.1f}{row.omega_formula:>10.3f}{row.omega_formula_height:>9.3f}'
                         f'{row.fit.omega_frontal:>9.3f}{row.fit.correlation_frontal:>6.2f}'
                         f'{row.fit.omega_sagittal:>9.3f}{row.fit.correlation_sagittal:>6.2f}'
                         f'{row.capture_point_mean_m:>11.4f}{row.capture_point_push_peak_m:>11.4f}'
                         f'{row.capture_point_push_prediction_m:>11.4f}{row.torso_tilt_mean_deg:>7.2f}'
                         f'{str(row.survived):>10}')
        lines.append('omega in rad/s (formula with z0, and with the measured CoM height h above the foot);'
                     ' r: correlation of the fit')
        lines.append('frame: world = combined thrust kept vertical (theta_T = 0), body = thrusters fixed to the '
                     'torso (theta_T = torso tilt); tilt: mean torso tilt while stepping before the push')
        lines.append(f'|xi| in m: mean while stepping before the push; peak in the second after the push '
                     f'{self.push.as_text()} (T:FX,FY,FZ:DUR); predicted: eq. 17 with dv = impulse / m')
        return '\n'.join(lines + _outcome_lines(self.outcomes, self.plot))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the push, one entry per thrust (its numbers, where it ran, error), the plot."""
        return _study_dict('sweep-thrust', self.push, self.outcomes, self.plot, asdict)


def sweep_thrust(out_dir: Path, thrusts: list[float], duration_s: float, push: Push,
                 realtime: bool = False, multiprocess: bool = False, executor: str = 'events',
                 options: RunOptions | None = None,
                 thrust_frames: tuple[str, ...] = (THRUST_FRAMES[0],)) -> SweepResult:
    """One run per thrust and thrust frame (one pool case each; ``thrust_frames`` from
    THRUST_FRAMES, 'world' rows first), each with the same push; write bags (graph backend) and a
    plot. ``options`` (backend, workers, cluster, progress) overrides realtime/multiprocess/executor."""
    unknown = [frame for frame in thrust_frames if frame not in THRUST_FRAMES]
    if unknown or not thrust_frames:
        raise StudyError(f'thrust frames must be some of {list(THRUST_FRAMES)}, got {list(thrust_frames)}')
    options = options or RunOptions(realtime=realtime, multiprocess=multiprocess, executor=executor)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = []
    for frame in thrust_frames:
        for thrust in thrusts:
            label = f'thrust_{thrust:g}N' + ('' if frame == THRUST_FRAMES[0] else f'_{frame}')
            cases.append(Case(label, 'harpy_bringup.studies:thrust_case',
                              {'thrust_n': float(thrust), 'thrust_frame': frame, 'duration_s': float(duration_s),
                               'push': push_params(push), 'backend': options.backend,
                               'graph': options.graph_params(), 'bag_dir': str((out_dir / label).resolve())},
                              needs_graph=options.backend == 'graph'))
    outcomes = tuple(_run_study(cases, options))
    stats = [outcome.value for outcome in outcomes if outcome.ok]
    plot = plot_sweep(stats, out_dir / 'sweep_thrust.png') if stats else None
    return SweepResult(tuple(stats), push, plot, outcomes)
