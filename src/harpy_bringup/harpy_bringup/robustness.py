"""Robustness figures (``harpy robustness``): push limits, command latency and loss, sensor noise.

Every case runs in the direct loop (:mod:`harpy_bringup.direct_loop`: the four cores composed
without ROS, in the order of the lockstep graph, which reproduces its trajectory), so the figures are
deterministic and quick to get. Survival, drift and tilt come from :func:`harpy_bringup.metrics.summarize`
(its fall thresholds: tilt > ``FALL_TILT_DEG`` or the base below ``FALL_HEIGHT_FRACTION`` z0).

- **Push limits.** Stepping in place at each combined thrust u_t, a push of force F for
  ``push_duration_s`` on the torso at one gait phase; the impulse F * duration is found by
  :func:`bisect_limit` (doubling from ``impulse_start_ns`` until a fall, then bisection to
  ``impulse_resolution_ns``). A run survives when it has not fallen ``recovery_s`` after the push.
  Gait phases are fractions of a stride (two steps) from the first touchdown after ``settle_s``,
  taken from an unpushed run (the pushed runs are identical until the push). Sagittal pushes go
  both ways (+x, -x); lateral pushes go +y only, since a stride covers both stance feet and the
  robot is left-right symmetric (+y in right stance mirrors -y in left stance). The limit of an axis
  is the worst over phases and directions. Survival need not be monotonic in the impulse; the
  bisection finds one boundary, bracketed by a recovered and a failed run, both reported.
- **Command latency and loss** are the sim's injected faults (:mod:`harpy_sim_node.command_gate`),
  ``hold_s`` of stepping in place at each thrust. Latency acts in whole control periods, rounded up.
- **Sensor noise**: :data:`MEMS_NOISE`, a consumer MEMS IMU and 14-bit joint encoders (the numbers
  and where they come from are in its docstring), ``hold_s`` at each thrust.

- **Push limits with thrust in the QP** (``thrust_qp_pushes``, beyond the paper): the same push cases
  and bisection with the planner's ``thrust_in_qp`` (the QP also chooses the horizontal thrust), at
  the phases of the paper form's unpushed gait; ``push_limit_ns_thrust_qp`` in the JSON.

A case of the latency, loss or noise sets counts as survived when it survives at every thrust.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from typing import Callable

import numpy as np

from harpy_bringup.direct_loop import DirectLoopConfig, DirectLoopResult, run_direct_loop
from harpy_bringup.pool import connect_cluster, default_workers
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import FOOT_FRAMES
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import SensorNoise

LOOP_NOTE = ('direct loop: the cores composed without ROS in the lockstep order (the lockstep graph '
             'reproduces its trajectory); deterministic, fixed seed')

_DEG = math.pi / 180.0
_CONTROL_RATE_HZ = DirectLoopConfig(duration_s=1.0).control_rate_hz
_ENCODER_STEP_RAD = 2.0 * math.pi / 2 ** 14
_ENCODER_STD_RAD = _ENCODER_STEP_RAD / math.sqrt(12.0)
MEMS_NOISE = SensorNoise(
    gyro_std=0.014 * _DEG * math.sqrt(_CONTROL_RATE_HZ),
    gyro_bias=(1.0 * _DEG, -1.0 * _DEG, 1.0 * _DEG),
    accel_std=120e-6 * GRAVITY * math.sqrt(_CONTROL_RATE_HZ),
    accel_bias=(0.050 * GRAVITY, -0.050 * GRAVITY, 0.050 * GRAVITY),
    encoder_std=_ENCODER_STD_RAD,
    encoder_velocity_std=math.sqrt(2.0) * _ENCODER_STD_RAD * _CONTROL_RATE_HZ)
"""A consumer MEMS IMU and 14-bit absolute joint encoders, sampled at the control rate (500 Hz).

- Gyro: noise density 0.014 deg/s/sqrt(Hz) and zero-rate offset 1 deg/s (typical values of Bosch's
  BMG160 gyro, the one in the BMI055/BMI088, as Bosch lists them for its CISS sensor); per sample
  std = density * sqrt(rate) (the discrete-time equivalent of white noise, sigma_d = sigma_c /
  sqrt(dt)): 0.31 deg/s = 5.5e-3 rad/s. Bias +1, -1, +1 deg/s on x, y, z.
- Accelerometer: noise density 120 ug/sqrt(Hz) and zero-g offset 50 mg (typical values of Bosch's
  BMA280, same source): 0.026 m/s^2 per sample; bias +50, -50, +50 mg (0.49 m/s^2) on x, y, z.
- Encoders: 14 bits per turn, step 2 pi / 2^14 = 3.8e-4 rad; quantisation as noise of std
  step / sqrt(12) = 1.1e-4 rad (the sim's noise is Gaussian); velocity from the difference of two
  readings one period apart: std sqrt(2) * 1.1e-4 rad * 500 Hz = 0.078 rad/s. No encoder offset.
"""

MEMS_NOISE_SOURCE = ('gyro 0.014 deg/s/sqrt(Hz), bias 1 deg/s (Bosch BMG160 typical); accel 120 '
                     'ug/sqrt(Hz), bias 50 mg (Bosch BMA280 typical); per-sample std = density * '
                     'sqrt(500 Hz); 14-bit encoders: std = (2 pi / 2^14) / sqrt(12), velocity std = '
                     'sqrt(2) * that * 500 Hz')
MEMS_NOISE_SUMMARY = (f'gyro {MEMS_NOISE.gyro_std:.2e} rad/s + bias 1 deg/s, accel '
                      f'{MEMS_NOISE.accel_std:.3f} m/s^2 + bias 50 mg, encoders '
                      f'{MEMS_NOISE.encoder_std:.2e} rad / {MEMS_NOISE.encoder_velocity_std:.3f} rad/s')


TARGET_PUSH_NS = 3.0
TARGET_LATENCY_MS = 10.0
TARGET_DROP_PERCENT = 5.0
TARGET_NOISE_TILT_DEG = 5.0
TARGET_NOISE_DRIFT_M = 0.10
"""The issue's targets: push limits >= 3 N s; 10 ms latency and 5 % drops survived; with MEMS noise
20 s survived with tilt < 5 deg and drift < 0.10 m."""

AXES = {'sagittal': np.array([1.0, 0.0, 0.0]), 'lateral': np.array([0.0, 1.0, 0.0])}


@dataclass(frozen=True)
class StudySettings:
    """What the study runs. Times s of sim time, impulses N s, thrust N."""

    thrusts_n: tuple[float, ...] = (0.0, 15.0)
    phases: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75)
    """Push starts, as fractions of a stride (two steps)."""
    sagittal_signs: tuple[int, ...] = (1, -1)
    push_duration_s: float = 0.1
    settle_s: float = 2.0
    """Pushes come in the first stride after this much stepping."""
    recovery_s: float = 3.0
    impulse_start_ns: float = 2.0
    impulse_max_ns: float = 16.0
    impulse_resolution_ns: float = 0.2
    hold_s: float = 20.0
    """Duration of the latency, loss and noise runs."""
    latencies_ms: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 20.0)
    drop_percent: tuple[float, ...] = (1.0, 5.0, 10.0)
    seed: int = 1
    """Seed of the command drops (and of everything else but the noise runs)."""
    noise_seeds: tuple[int, ...] = (1, 2, 3)
    """One noise run per seed and thrust: the noise figures vary with the draw."""
    thrust_qp_pushes: bool = True
    """Also bisect every push case with the horizontal thrust in the QP (``thrust_in_qp``)."""

    def __post_init__(self) -> None:
        if not self.thrusts_n or not self.phases:
            raise ValueError('the study needs at least one thrust and one phase')
        if not all(0.0 <= phase < 1.0 for phase in self.phases):
            raise ValueError(f'phases are fractions of a stride in [0, 1), got {self.phases}')
        if not (self.impulse_resolution_ns > 0.0 and 0.0 < self.impulse_start_ns <= self.impulse_max_ns):
            raise ValueError('need impulse_resolution_ns > 0 and 0 < impulse_start_ns <= impulse_max_ns')
        if not self.noise_seeds:
            raise ValueError('the noise case needs at least one seed')
        if any(sign not in (1, -1) for sign in self.sagittal_signs):
            raise ValueError(f'sagittal_signs are +1 and/or -1, got {self.sagittal_signs}')


QUICK = StudySettings(phases=(0.0, 0.25), sagittal_signs=(1,), impulse_resolution_ns=0.5, hold_s=10.0,
                      noise_seeds=(1,))
"""``--quick``: two phases (a touchdown, where pushes hurt most, and the mid-stance after it),
forward sagittal pushes only, 0.5 N s resolution, 10 s holds, one noise seed."""


# ---------------------------------------------------------------- bisection


@dataclass(frozen=True)
class Bisection:
    """Largest value known to pass (``passed``, 0 when none was tried or passed) and smallest known
    to fail above it (``failed``, None when everything up to the maximum passed); ``evaluations``
    in the order they ran, (value, passed)."""

    passed: float
    failed: float | None
    evaluations: tuple[tuple[float, bool], ...]


def bisect_limit(passes: Callable[[float], bool], start: float, maximum: float,
                 resolution: float) -> Bisection:
    """Find where ``passes`` turns False: double from ``start`` until it fails (at most up to
    ``maximum``), then bisect between the last pass (0 if none: 0 is taken to pass) and the
    first failure until they are at most ``resolution`` apart."""
    if not (0.0 < resolution and 0.0 < start <= maximum):
        raise ValueError('need resolution > 0 and 0 < start <= maximum')
    evaluations: list[tuple[float, bool]] = []

    def evaluate(value: float) -> bool:
        result = bool(passes(value))
        evaluations.append((value, result))
        return result
    passed, failed, value = 0.0, None, start
    while True:
        if not evaluate(value):
            failed = value
            break
        passed = value
        if value >= maximum:
            return Bisection(passed, None, tuple(evaluations))
        value = min(2.0 * value, maximum)
    while failed - passed > resolution:
        middle = 0.5 * (passed + failed)
        if evaluate(middle):
            passed = middle
        else:
            failed = middle
    return Bisection(passed, failed, tuple(evaluations))


# ---------------------------------------------------------------- cases


@dataclass(frozen=True)
class RunFigures:
    """What one run did (metrics.summarize of the ground truth)."""

    survived: bool
    fell_at_s: float | None
    max_tilt_deg: float
    drift_m: float
    final_offset_m: float
    height_error_max_m: float

    @classmethod
    def of(cls, result: DirectLoopResult) -> 'RunFigures':
        summary = result.run_summary
        return cls(summary.survived, summary.fell_at_s, summary.max_tilt_deg, summary.drift_m,
                   summary.final_offset_m, summary.height_error_max_m)


@dataclass(frozen=True)
class GaitReference:
    """The unpushed gait at one thrust: stance switch times (s) and the stance foot after each."""

    thrust_n: float
    switch_times_s: tuple[float, ...]
    stance_after: tuple[str, ...]
    reference_s: float
    """The first touchdown at or after settle_s: phase 0."""
    stride_s: float
    """Two steps from the reference."""
    unpushed: RunFigures

    def push_start(self, phase: float) -> float:
        """Push start for a stride phase, on the control tick, s."""
        return round((self.reference_s + phase * self.stride_s) * _CONTROL_RATE_HZ) / _CONTROL_RATE_HZ

    def stance_at(self, time_s: float) -> tuple[str, float]:
        """Stance foot at ``time_s`` and the fraction of its step done by then (compared on whole
        control ticks: a push at a touchdown's tick is at the start of the new step)."""
        ticks = np.round(np.array(self.switch_times_s) * _CONTROL_RATE_HZ)
        tick = round(time_s * _CONTROL_RATE_HZ)
        index = int(np.searchsorted(ticks, tick, side='right')) - 1
        return self.stance_after[index], float((tick - ticks[index]) / (ticks[index + 1] - ticks[index]))


def gait_reference(thrust_n: float, settings: StudySettings) -> GaitReference:
    """Run the unpushed gait past the first stride after ``settle_s`` and take its switches."""
    result = run_direct_loop(DirectLoopConfig(duration_s=settings.settle_s + 1.5, thrust_n=thrust_n,
                                              seed=settings.seed))
    if not result.run_summary.survived:
        raise RuntimeError(f'stepping in place at {thrust_n:g} N falls without a push')
    switch = np.flatnonzero(np.diff(result.stance)) + 1
    times = result.t[switch]
    stances = tuple(FOOT_FRAMES[int(result.stance[index])] for index in switch)
    after = np.flatnonzero(times >= settings.settle_s)
    if len(after) < 4:
        raise RuntimeError(f'too few steps after {settings.settle_s:g} s at {thrust_n:g} N')
    first = int(after[0])
    return GaitReference(thrust_n, tuple(float(t) for t in times), stances, float(times[first]),
                         float(times[first + 2] - times[first]), RunFigures.of(result))


@dataclass(frozen=True)
class PushCase:
    """The push limit at one thrust, axis, direction and phase, with the runs that bracket it."""

    thrust_n: float
    axis: str
    direction: str
    phase: float
    push_start_s: float
    stance_foot: str
    step_fraction: float
    limit_ns: float
    failed_ns: float | None
    limit_run: RunFigures
    """Figures of the run at the limit (of the unpushed run when no push was recovered)."""
    failed_run: RunFigures | None
    evaluations: tuple[tuple[float, bool], ...]
    thrust_in_qp: bool = False


def push_run(thrust_n: float, force_n: np.ndarray, start_s: float, settings: StudySettings,
             thrust_in_qp: bool = False) -> DirectLoopResult:
    """One pushed run: ``force_n`` (world, N) for push_duration_s from ``start_s``, then recovery_s;
    ``thrust_in_qp``: the planner's QP also chooses the horizontal thrust."""
    push = Push(start_s, tuple(float(f) for f in force_n), settings.push_duration_s)
    return run_direct_loop(DirectLoopConfig(
        duration_s=start_s + settings.push_duration_s + settings.recovery_s, thrust_n=thrust_n,
        pushes=(push,), seed=settings.seed, thrust_in_qp=thrust_in_qp))


def push_case(reference: GaitReference, axis: str, sign: int, phase: float,
              settings: StudySettings, thrust_in_qp: bool = False) -> PushCase:
    """Bisect the recovered impulse for one push direction and phase (``thrust_in_qp``: with the
    horizontal thrust in the QP; the phases still come from the paper form's unpushed gait)."""
    start = reference.push_start(phase)
    direction = sign * AXES[axis]
    figures: dict[float, RunFigures] = {}

    def recovers(impulse_ns: float) -> bool:
        force = direction * impulse_ns / settings.push_duration_s
        figures[impulse_ns] = RunFigures.of(push_run(reference.thrust_n, force, start, settings,
                                                     thrust_in_qp))
        return figures[impulse_ns].survived
    found = bisect_limit(recovers, settings.impulse_start_ns, settings.impulse_max_ns,
                         settings.impulse_resolution_ns)
    stance, fraction = reference.stance_at(start)
    return PushCase(reference.thrust_n, axis, f'{"+" if sign > 0 else "-"}{"xy"[axis == "lateral"]}',
                    phase, start, stance, fraction, found.passed, found.failed,
                    figures.get(found.passed, reference.unpushed),
                    figures[found.failed] if found.failed is not None else None, found.evaluations,
                    thrust_in_qp)


@dataclass(frozen=True)
class HoldCase:
    """Stepping in place for hold_s under one fault: ``kind`` latency (value ms), drop (value %) or
    noise (value 0); ``effective`` is the latency as applied (whole ticks), ms."""

    kind: str
    value: float
    thrust_n: float
    seed: int
    effective: float
    run: RunFigures
    dropped_commands: dict[str, int]
    watchdog_ticks: int
    gyro_bias_error_rad_s: float | None
    """Noise: largest error of the estimator's gyro bias over the second half of the run."""


def hold_config(kind: str, value: float, thrust_n: float, seed: int, settings: StudySettings
                ) -> DirectLoopConfig:
    """The direct loop configuration of one hold case."""
    config = DirectLoopConfig(duration_s=settings.hold_s, thrust_n=thrust_n, seed=seed)
    if kind == 'latency':        # the leg controller is told the latency, as a hardware user sets it
        return replace(config, command_latency_s=value * 1e-3,
                       leg_control=replace(config.leg_control, command_latency_s=value * 1e-3))
    if kind == 'drop':
        return replace(config, command_drop_fraction=value / 100.0)
    if kind == 'noise':
        return replace(config, noise=MEMS_NOISE)
    raise ValueError(f'unknown hold case kind {kind!r}')


def hold_case(kind: str, value: float, thrust_n: float, seed: int, settings: StudySettings) -> HoldCase:
    """Run one hold case."""
    result = run_direct_loop(hold_config(kind, value, thrust_n, seed, settings))
    period_ms = 1e3 / _CONTROL_RATE_HZ
    effective = math.ceil(value / period_ms - 1e-9) * period_ms if kind == 'latency' else value
    bias_error = None
    if kind == 'noise':
        second_half = result.t >= 0.5 * result.t[-1]
        bias_error = float(np.abs(result.estimate_gyro_bias[second_half]
                                  - np.array(MEMS_NOISE.gyro_bias)).max())
    return HoldCase(kind, value, thrust_n, seed, effective, RunFigures.of(result),
                    dict(result.dropped_commands), result.watchdog_ticks, bias_error)


# ---------------------------------------------------------------- the study


@dataclass
class RobustnessResult:
    """All cases of one study and its wall time."""

    settings: StudySettings
    references: dict[float, GaitReference]
    push_cases: list[PushCase]
    hold_cases: list[HoldCase]
    wall_time_s: float
    workers: int

    def push_limit(self, axis: str, thrust_n: float, thrust_in_qp: bool = False) -> PushCase:
        """The worst case (smallest limit) over phases and directions (``thrust_in_qp``: of the runs
        with the horizontal thrust in the QP)."""
        cases = [case for case in self.push_cases if case.axis == axis and case.thrust_n == thrust_n
                 and case.thrust_in_qp == thrust_in_qp]
        return min(cases, key=lambda case: (case.limit_ns, case.phase, case.direction))

    def _holds(self, kind: str) -> dict[float, list[HoldCase]]:
        grouped: dict[float, list[HoldCase]] = {}
        for case in self.hold_cases:
            if case.kind == kind:
                grouped.setdefault(case.value, []).append(case)
        return grouped

    def survived(self, kind: str) -> dict[str, bool]:
        """Per value (as text: '10' for 10 ms, '5' for 5 %): survived at every thrust."""
        return {f'{value:g}': all(case.run.survived for case in cases)
                for value, cases in sorted(self._holds(kind).items())}

    def noise_targets_met(self) -> bool:
        """Survived, tilt < 5 deg and drift < 0.10 m at every thrust (the issue's noise target)."""
        cases = [case for cases in self._holds('noise').values() for case in cases]
        return bool(cases) and all(case.run.survived and case.run.max_tilt_deg < TARGET_NOISE_TILT_DEG
                                   and case.run.drift_m < TARGET_NOISE_DRIFT_M for case in cases)

    def targets(self) -> dict[str, dict[str, object]]:
        """Each issue target: met or not, with the figure."""
        rows: dict[str, dict[str, object]] = {}
        for thrust in self.settings.thrusts_n:
            for axis in AXES:
                limit = self.push_limit(axis, thrust).limit_ns
                rows[f'push {axis} {thrust:g} N >= {TARGET_PUSH_NS:g} N s'] = {
                    'met': limit >= TARGET_PUSH_NS, 'value': limit}
        for kind, target, unit in (('latency', TARGET_LATENCY_MS, 'ms'), ('drop', TARGET_DROP_PERCENT, '%')):
            survived = self.survived(kind)
            if f'{target:g}' in survived:
                rows[f'{kind} {target:g} {unit} survived'] = {
                    'met': survived[f'{target:g}'], 'value': _survived_up_to(survived)}
        if self._holds('noise'):
            worst = max((case for cases in self._holds('noise').values() for case in cases),
                        key=lambda case: case.run.drift_m)
            rows[f'MEMS noise: survives, tilt < {TARGET_NOISE_TILT_DEG:g} deg, drift < '
                 f'{TARGET_NOISE_DRIFT_M:g} m'] = {'met': self.noise_targets_met(),
                                                    'value': worst.run.drift_m}
        return rows

    def push_limits(self, thrust_in_qp: bool) -> dict[str, float]:
        """Worst push limit per ``<axis>_<thrust>`` key, N s (empty when those cases were not run)."""
        if thrust_in_qp and not self.settings.thrust_qp_pushes:
            return {}
        return {f'{axis}_{thrust:g}': self.push_limit(axis, thrust, thrust_in_qp).limit_ns
                for thrust in self.settings.thrusts_n for axis in AXES}

    def as_json(self) -> dict[str, object]:
        """The study as JSON-ready data (see the module docstring for the keys' meaning)."""
        limits, worst = self.push_limits(False), {}
        for thrust in self.settings.thrusts_n:
            for axis in AXES:
                case = self.push_limit(axis, thrust)
                key = f'{axis}_{thrust:g}'
                worst[key] = {'direction': case.direction, 'phase': case.phase,
                              'push_start_s': case.push_start_s, 'stance_foot': case.stance_foot,
                              'step_fraction': case.step_fraction, 'failed_ns': case.failed_ns}
        noise = [case for cases in self._holds('noise').values() for case in cases]
        return {
            'loop': LOOP_NOTE,
            'settings': asdict(self.settings),
            'push_limit_ns': limits,
            'push_limit_ns_thrust_qp': self.push_limits(True),
            'push_worst_phase': worst,
            'latency_survived': self.survived('latency'),
            'drop_survived': self.survived('drop'),
            'noise_survived': bool(noise) and all(case.run.survived for case in noise),
            'noise_targets_met': self.noise_targets_met(),
            'noise_model': {**asdict(MEMS_NOISE), 'source': MEMS_NOISE_SOURCE},
            'targets': self.targets(),
            'push_cases': [asdict(case) for case in self.push_cases],
            'hold_cases': [asdict(case) for case in self.hold_cases],
            'gait_references': {f'{thrust:g}': asdict(reference)
                                for thrust, reference in self.references.items()},
            'wall_time_s': self.wall_time_s,
            'workers': self.workers,
        }

    def table(self) -> str:
        """The figures as text tables."""
        s = self.settings
        lines = [f'Robustness figures ({LOOP_NOTE}; seed {s.seed})', '',
                 f'Push limits: largest impulse recovered (force for {s.push_duration_s:g} s, bisection '
                 f'to {s.impulse_resolution_ns:g} N s, fall = metrics thresholds within '
                 f'{s.recovery_s:g} s), stepping in place',
                 f'{"u_t N":>6} {"dir":>4} {"phase":>6} {"stance":>11} {"step":>5} {"limit N s":>10}'
                 f' {"fails at":>9} {"tilt deg":>9} {"drift m":>8} {"runs":>5}']
        if s.thrust_qp_pushes:
            lines.insert(-1, 'Q after u_t: the same push with the horizontal thrust in the QP (thrust_in_qp)')
        for case in sorted(self.push_cases, key=lambda c: (c.thrust_in_qp, c.thrust_n, c.axis != 'sagittal',
                                                           c.direction, c.phase)):
            failed = f'{case.failed_ns:.2f}' if case.failed_ns is not None else f'>{s.impulse_max_ns:g}'
            lines.append(f'{case.thrust_n:>6g}{"Q" if case.thrust_in_qp else " "}{case.direction:>4} {case.phase:>6.2f} '
                         f'{case.stance_foot:>11} {case.step_fraction:>4.0%} {case.limit_ns:>10.2f}'
                         f' {failed:>9} {case.limit_run.max_tilt_deg:>9.2f} {case.limit_run.drift_m:>8.3f}'
                         f' {len(case.evaluations):>5}')
        lines += ['', f'{"worst":<10}' + ''.join(f'{axis + " " + format(t, "g") + " N":>16}'
                                                 for t in s.thrusts_n for axis in AXES)]
        lines.append(f'{"N s":<10}' + ''.join(
            f'{self.push_limit(axis, t).limit_ns:>16.2f}' for t in s.thrusts_n for axis in AXES))
        worst = [self.push_limit(axis, t) for t in s.thrusts_n for axis in AXES]
        lines.append(f'{"at":<10}' + ''.join(f'{case.direction + " @ " + format(case.phase, ".2f"):>16}'
                                             for case in worst))
        if s.thrust_qp_pushes:
            lines.append(f'{"thrust QP":<10}' + ''.join(
                f'{self.push_limit(axis, t, True).limit_ns:>16.2f}' for t in s.thrusts_n for axis in AXES))
        lines += ['', f'Faults and noise: {s.hold_s:g} s stepping in place each',
                  f'{"case":<22} {"u_t N":>6} {"seed":>4} {"survived":>9} {"fell at s":>10} {"tilt deg":>9}'
                  f' {"drift m":>8} {"height err m":>13} {"dropped":>8} {"watchdog":>9}']
        for case in self.hold_cases:
            if case.kind == 'latency':
                name = f'latency {case.value:g} ms' + (f' (acts {case.effective:g})'
                                                      if case.effective != case.value else '')
            elif case.kind == 'drop':
                name = f'drop {case.value:g} %'
            else:
                name = 'MEMS IMU + 14-bit enc.'
            fell = f'{case.run.fell_at_s:.2f}' if case.run.fell_at_s is not None else '-'
            lines.append(f'{name:<22} {case.thrust_n:>6g} {case.seed:>4} {str(case.run.survived):>9}'
                         f' {fell:>10}'
                         f' {case.run.max_tilt_deg:>9.2f} {case.run.drift_m:>8.3f}'
                         f' {case.run.height_error_max_m:>13.3f} {sum(case.dropped_commands.values()):>8}'
                         f' {case.watchdog_ticks:>9}')
        noise = [case for case in self.hold_cases if case.kind == 'noise']
        if noise:
            lines.append('MEMS noise: ' + MEMS_NOISE_SUMMARY + '; gyro bias estimate error (2nd half): '
                         + ', '.join(f'{case.gyro_bias_error_rad_s:.1e} rad/s' for case in noise))
        lines += ['', 'Targets of the issue']
        for name, row in self.targets().items():
            value = row['value']
            shown = '' if value is None else f'  ({value:.3g})'
            lines.append(f'  {"met   " if row["met"] else "MISSED"}  {name}{shown}')
        lines += [f'wall time {self.wall_time_s:.0f} s with {self.workers} worker(s)']
        return '\n'.join(lines)


def _survived_up_to(survived: dict[str, bool]) -> float | None:
    """The largest value up to which every value survived (None when the smallest fell)."""
    best = None
    for value in sorted(survived, key=float):
        if not survived[value]:
            break
        best = float(value)
    return best


def _hold_tasks(settings: StudySettings) -> list[tuple[str, float, float, int]]:
    kinds = ([('latency', value, settings.seed) for value in settings.latencies_ms]
             + [('drop', value, settings.seed) for value in settings.drop_percent]
             + [('noise', 0.0, seed) for seed in settings.noise_seeds])
    return [(kind, value, thrust, seed) for kind, value, seed in kinds for thrust in settings.thrusts_n]


def _push_tasks(settings: StudySettings) -> list[tuple[str, int, float]]:
    directions = [('sagittal', sign) for sign in settings.sagittal_signs] + [('lateral', 1)]
    return [(axis, sign, phase) for axis, sign in directions for phase in settings.phases]


Progress = Callable[[int, int, str], None]
"""progress(done, total, what just finished)"""


def run_study(settings: StudySettings = StudySettings(), workers: int | None = 1,
              progress: Progress | None = None, cluster: str | None = None) -> RobustnessResult:
    """Run every case; ``workers`` > 1 runs cases in that many processes (None: one per core), or
    ``cluster`` on the Dask cluster whose scheduler is at that address (the figures depend on
    neither). A push case's bisection submits its next run when the previous one is back."""
    if cluster is None:
        workers = default_workers() if workers is None else workers
        if workers < 1:
            raise ValueError(f'workers must be >= 1, got {workers}')
    start = time.monotonic()
    holds = _hold_tasks(settings)
    thrust_modes = (False, True) if settings.thrust_qp_pushes else (False,)
    total = len(settings.thrusts_n) * (1 + len(thrust_modes) * len(_push_tasks(settings))) + len(holds)
    done = 0
    references: dict[float, GaitReference] = {}
    push_cases: list[PushCase] = []
    hold_cases: list[HoldCase] = []

    def report(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, what)

    def collect(result) -> list[tuple]:
        """Store one finished task; returns the tasks it makes possible."""
        if isinstance(result, GaitReference):
            references[result.thrust_n] = result
            report(f'gait at {result.thrust_n:g} N: stride {result.stride_s:.3f} s')
            return [(push_case, result, axis, sign, phase, settings, thrust_in_qp)
                    for thrust_in_qp in thrust_modes for axis, sign, phase in _push_tasks(settings)]
        if isinstance(result, PushCase):
            push_cases.append(result)
            report(f'push {result.direction} at {result.thrust_n:g} N, phase {result.phase:.2f}'
                   f'{" (thrust in QP)" if result.thrust_in_qp else ""}: {result.limit_ns:.2f} N s')
        else:
            hold_cases.append(result)
            report(f'{result.kind} {result.value:g} at {result.thrust_n:g} N (seed {result.seed}): '
                   f'{"survived" if result.run.survived else "fell"}, tilt {result.run.max_tilt_deg:.1f} deg,'
                   f' drift {result.run.drift_m:.3f} m')
        return []

    tasks = [(gait_reference, thrust, settings) for thrust in settings.thrusts_n]
    tasks += [(hold_case, kind, value, thrust, seed, settings) for kind, value, thrust, seed in holds]
    if cluster is not None:
        from distributed import as_completed as cluster_completed
        with connect_cluster(cluster) as client:
            workers = len(client.scheduler_info()['workers'])
            pending = cluster_completed([client.submit(*task, pure=False) for task in tasks])
            for finished in pending:
                for task in collect(finished.result()):
                    pending.add(client.submit(*task, pure=False))
    elif workers == 1:
        while tasks:
            function, *arguments = tasks.pop(0)
            tasks += collect(function(*arguments))
    else:
        with ProcessPoolExecutor(max_workers=workers,
                                 mp_context=multiprocessing.get_context('spawn')) as pool:
            pending = {pool.submit(*task) for task in tasks}
            while pending:
                finished = next(as_completed(pending))
                pending.remove(finished)
                pending |= {pool.submit(*task) for task in collect(finished.result())}
    order = {key: index for index, key in enumerate(holds)}
    hold_cases.sort(key=lambda case: order[(case.kind, case.value, case.thrust_n, case.seed)])
    push_cases.sort(key=lambda case: (case.thrust_in_qp, case.thrust_n, case.axis, case.direction, case.phase))
    return RobustnessResult(settings, references, push_cases, hold_cases, time.monotonic() - start,
                            workers)
