"""The paper's two comparisons, run on the graph, recorded, and analysed from the bags.

- :func:`compare_qp`: the same push with the QP on and off (paper: without the QP the robot is
  stable but drifts; with it, it returns to the reference).
- :func:`sweep_thrust`: one run per combined thrust u_t. omega is measured from the recorded CoM
  motion (a least-squares fit of the horizontal VLIP, eqs. 11-12: c'' = omega^2 (c - f) with f the
  stance foot) and set against the formula omega = sqrt((g - u_t/m)/z0); the capture-point
  statistics are reported as the runs give them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harpy_bringup import bag_tools
from harpy_bringup.graph import GraphOptions, run_graph
from harpy_cp_planner import vlip
from harpy_msgs_py import contract
from harpy_msgs_py.convert import odometry_from_msg, stance_foot_from_msg
from harpy_msgs_py.model import GRAVITY, load_model
from harpy_sim_node.world import Push

SWITCH_GUARD_S = 0.03
"""Samples this close after a stance switch are left out of the omega fit (impact transient)."""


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


def compare_qp(out_dir: Path, duration_s: float, push: Push, realtime: bool = False,
               multiprocess: bool = False, executor: str = 'events') -> str:
    """Run QP on and QP off with the same push; write bags, a plot and return the table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    series = {}
    for label, use_qp in (('qp_on', True), ('qp_off', False)):
        bag_dir = out_dir / label
        result = run_graph(GraphOptions(duration_s=duration_s, use_qp=use_qp, pushes=(push,),
                                        realtime=realtime, record_dir=bag_dir, multiprocess=multiprocess,
                                        executor=executor))
        times, positions = _ground_truth(bag_dir)
        stats = displacement_stats(times, positions, push.start_s)
        series[label] = (times, positions)
        rows.append((label, result.summary.survived, stats))
    plot = _plot_compare(series, push, out_dir / 'compare_qp.png')
    lines = [f'push {push.force_world[0]:g}, {push.force_world[1]:g} N at t = {push.start_s:g} s for {push.duration_s:g} s '
             f'({np.linalg.norm(push.force_world) * push.duration_s:.2f} N s)',
             f'{"run":<8}{"survived":>9}{"peak m":>9}{"final m":>9}{"returned":>10}']
    for label, survived, stats in rows:
        lines.append(f'{label:<8}{str(survived):>9}{stats.peak_m:>9.3f}{stats.final_m:>9.3f}'
                     f'{stats.returned_fraction:>9.0%}')
    lines.append(f'plot: {plot}')
    return '\n'.join(lines)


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
class ThrustStats:
    """One thrust level: omega by formula and measured, capture point statistics."""

    thrust_n: float
    omega_formula: float          # sqrt((g - u_t/m) / z0), rad/s
    omega_formula_height: float   # the same with the measured mean CoM height above the stance foot
    omega_measured: float         # least-squares fit of c'' = omega^2 (c - f)
    fit_samples: int
    capture_point_mean_m: float   # mean |xi| (capture point minus CoM ground projection)
    capture_point_max_m: float
    survived: bool


def fit_omega(times_s: np.ndarray, com_positions: np.ndarray, com_velocities: np.ndarray,
              stance_times_s: np.ndarray, stance_positions: np.ndarray) -> tuple[float, float, int]:
    """Fit the horizontal VLIP c'' = omega^2 (c - f) (eqs. 11-12) to a recorded run.

    ``com_*`` are the CoM estimate (odom, m and m/s) per tick; the stance foot f at each tick is the
    latest /gait/stance_foot position. The acceleration is the central difference of the velocity.
    Returns (omega, mean CoM height above the stance foot, number of samples used).
    """
    if len(times_s) < 3:
        raise ValueError('too few samples to fit omega')
    acceleration = np.gradient(com_velocities[:, :2], times_s, axis=0)
    index = np.searchsorted(stance_times_s, times_s, side='right') - 1
    valid = index >= 0
    since_switch = times_s - stance_times_s[np.clip(index, 0, None)]
    valid &= since_switch > SWITCH_GUARD_S
    valid[[0, -1]] = False
    feet = stance_positions[np.clip(index, 0, None)]
    offset = com_positions[:, :2] - feet[:, :2]
    numerator = float(np.sum(acceleration[valid] * offset[valid]))
    denominator = float(np.sum(offset[valid] * offset[valid]))
    if denominator <= 0.0 or numerator <= 0.0:
        raise ValueError('the recorded CoM motion does not fit an inverted pendulum (no single support?)')
    heights = com_positions[valid, 2] - feet[valid, 2]
    return float(np.sqrt(numerator / denominator)), float(heights.mean()), int(valid.sum())


def _com_and_stance(bag_dir: Path):
    topics = [contract.COM_ESTIMATE.name, contract.STANCE_FOOT.name, contract.CAPTURE_POINT.name]
    bag = bag_tools.read_bag(bag_dir, topics=topics)
    com = [odometry_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.COM_ESTIMATE.name)]
    stance = [stance_foot_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.STANCE_FOOT.name)]
    points = bag_tools.vector_series(bag, contract.CAPTURE_POINT.name)
    if len(com) < 10 or not stance:
        raise bag_tools.BagError(f'{bag_dir}: needs {contract.COM_ESTIMATE.name} and {contract.STANCE_FOOT.name}')
    return com, stance, points


def analyse_thrust_run(bag_dir: Path, thrust_n: float, fell_at_s: float | None) -> ThrustStats:
    """omega and capture-point statistics of one recorded run; a run that fell is analysed up to
    one second before the fall (omega is NaN when too little is left to fit)."""
    model = load_model()
    com, stance, points = _com_and_stance(bag_dir)
    times = np.array([state.stamp_ns for state in com], dtype=float) * 1e-9
    keep = times < fell_at_s - 1.0 if fell_at_s is not None else np.ones(len(times), dtype=bool)
    times = times[keep]
    positions = np.array([state.position for state in com])[keep]
    velocities = np.array([state.linear_velocity for state in com])[keep]
    stance_times = np.array([s.step_start_ns for s in stance], dtype=float) * 1e-9
    stance_positions = np.array([s.position for s in stance])
    try:
        omega_measured, height, samples = fit_omega(times, positions, velocities, stance_times,
                                                    stance_positions)
    except ValueError:
        omega_measured, height, samples = math.nan, math.nan, 0
    # The capture point minus the CoM ground projection at the same stamp is xi of eq. 17.
    com_by_stamp = {state.stamp_ns: state.position for state, kept in zip(com, keep) if kept}
    xi = np.array([point[:2] - com_by_stamp[stamp][:2]
                   for stamp, point in zip(points.stamp_ns.tolist(), points.values) if stamp in com_by_stamp])
    magnitude = np.linalg.norm(xi, axis=1) if len(xi) else np.array([np.nan])
    return ThrustStats(
        thrust_n=thrust_n,
        omega_formula=vlip.omega(thrust_n, model.total_mass, model.nominal_height),
        omega_formula_height=float(np.sqrt((GRAVITY - thrust_n / model.total_mass) / height)),
        omega_measured=omega_measured,
        fit_samples=samples,
        capture_point_mean_m=float(magnitude.mean()),
        capture_point_max_m=float(magnitude.max()),
        survived=fell_at_s is None,
    )


def sweep_thrust(out_dir: Path, thrusts: list[float], duration_s: float, realtime: bool = False,
                 multiprocess: bool = False, executor: str = 'events') -> str:
    """One recorded run per thrust; write bags and a plot; return the table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stats = []
    for thrust in thrusts:
        bag_dir = out_dir / f'thrust_{thrust:g}N'
        result = run_graph(GraphOptions(duration_s=duration_s, thrust_n=thrust, realtime=realtime,
                                        record_dir=bag_dir, multiprocess=multiprocess, executor=executor))
        stats.append(analyse_thrust_run(bag_dir, thrust, result.summary.fell_at_s))
    plot = _plot_sweep(stats, out_dir / 'sweep_thrust.png')
    lines = [f'{"u_t N":>7}{"omega formula":>15}{"(meas. height)":>16}{"omega measured":>16}'
             f'{"|xi| mean m":>13}{"|xi| max m":>12}{"survived":>10}']
    for row in stats:
        lines.append(f'{row.thrust_n:>7.1f}{row.omega_formula:>15.3f}{row.omega_formula_height:>16.3f}'
                     f'{row.omega_measured:>16.3f}{row.capture_point_mean_m:>13.4f}'
                     f'{row.capture_point_max_m:>12.4f}{str(row.survived):>10}')
    lines.append(f'plot: {plot}')
    return '\n'.join(lines)


def _plot_sweep(stats: list[ThrustStats], path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    thrusts = np.array([row.thrust_n for row in stats])
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    model = load_model()
    dense = np.linspace(0.0, max(thrusts.max(), 1.0), 100)
    top.plot(dense, [vlip.omega(t, model.total_mass, model.nominal_height) for t in dense],
             label='formula, z0 = %.2f m' % model.nominal_height)
    top.plot(thrusts, [row.omega_measured for row in stats], 'o', label='measured (VLIP fit of the run)')
    top.set_ylabel('omega [rad/s]')
    top.legend()
    top.grid(True)
    bottom.plot(thrusts, [row.capture_point_mean_m for row in stats], 'o-', label='mean |xi|')
    bottom.plot(thrusts, [row.capture_point_max_m for row in stats], 's--', label='max |xi|')
    bottom.set_xlabel('combined thrust u_t [N]')
    bottom.set_ylabel('capture point [m]')
    bottom.legend()
    bottom.grid(True)
    top.set_title('Effect of thrust: walking frequency and capture point')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
