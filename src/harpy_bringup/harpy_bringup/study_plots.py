"""Drawing the studies' figures (QP on/off displacement, omega and capture point against thrust)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harpy_bringup.study_fits import ThrustStats
from harpy_cp_planner import vlip
from harpy_msgs_py.model import load_model
from harpy_sim_node.pushes import Push


def plot_compare(series: dict, push: Push, path: Path) -> Path:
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


def plot_sweep(stats: list[ThrustStats], path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    thrusts = np.array([row.thrust_n for row in stats])
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    model = load_model()
    dense = np.linspace(0.0, max(thrusts.max(), 1.0), 100)
    top.plot(dense, [vlip.omega(t, model.total_mass, model.nominal_height) for t in dense],
             label=f'formula, z0 = {model.nominal_height:.2f} m')
    frames = list(dict.fromkeys(row.thrust_frame for row in stats))
    for frame in frames:
        rows = [row for row in stats if row.thrust_frame == frame]
        at = [row.thrust_n for row in rows]
        suffix = '' if frames == ['world'] else f', {frame} frame'
        top.plot(at, [row.fit.omega_frontal for row in rows], 'o', label=f'measured, frontal (y){suffix}')
        top.plot(at, [row.fit.omega_sagittal for row in rows], 'x', label=f'measured, sagittal (x){suffix}')
        bottom.plot(at, [row.capture_point_mean_m for row in rows], 'o-', label=f'mean |xi| while stepping{suffix}')
        bottom.plot(at, [row.capture_point_push_peak_m for row in rows], 's-',
                    label=f'peak |xi| after the push{suffix}')
    top.set_ylabel('omega [rad/s]')
    top.legend()
    top.grid(True)
    world_rows = [row for row in stats if row.thrust_frame == frames[0]]
    bottom.plot([row.thrust_n for row in world_rows], [row.capture_point_push_prediction_m for row in world_rows],
                'k:', label='dv / omega (eq. 17)')
    bottom.set_xlabel('combined thrust u_t [N]')
    bottom.set_ylabel('capture point [m]')
    bottom.legend()
    bottom.grid(True)
    top.set_title('Effect of thrust: walking frequency and capture point')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
