"""The paper's figures of a bag as PNG files (``harpy bag plot``)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from harpy_bringup.bag.bounds import control_effort_bounds
from harpy_bringup.bag.decoding import (OdometrySeries, decode_first, joint_effort_series, odometry_series,
                                        stamp_ns, vector_series)
from harpy_bringup.bag.reading import Bag, read_bag
from harpy_bringup.bag.topics import (CAPTURE_POINT, COM, CONTROL_EFFORT, ESTIMATE, FOOTSTEP, GROUND_TRUTH,
                                      JOINT_COMMANDS, PLOTTED_TYPES)
from harpy_bringup.bag_writer import BagError
from harpy_msgs_py.names import JOINT_NAMES

LOG = logging.getLogger(__name__)

_PLOTTED = (ESTIMATE, GROUND_TRUTH, COM, CONTROL_EFFORT, JOINT_COMMANDS, CAPTURE_POINT, FOOTSTEP)
_WALL_CLOCK_NS = 10 ** 17
"""Stamps below this (about 3 years after the epoch) are sim time and are plotted as they are;
wall-clock stamps are plotted from the first sample."""
_AXES = ('x', 'y', 'z')
_COLORS = ('tab:blue', 'tab:orange', 'tab:green')


class _Figures:
    """Shared state of one plot_bag call: bag, time origin, output folder, skip notes."""

    def __init__(self, bag: Bag, out_dir: Path, skipped: list[str]) -> None:
        self.bag = bag
        self.out_dir = out_dir
        self.skipped = skipped
        self._odometry: dict[str, OdometrySeries] = {}
        starts = [stamp_ns(*decode_first(bag, topic)) for topic in _PLOTTED if self.has(topic)]
        first = min(starts) if starts else 0
        self.sim_time = first < _WALL_CLOCK_NS
        self.origin_ns = 0 if self.sim_time else first
        self.time_label = 'time [s]' if self.sim_time else 'time since the first sample [s]'

    def odometry(self, topic: str) -> OdometrySeries:
        """Odometry series of ``topic``, decoded once per plot_bag call."""
        if topic not in self._odometry:
            self._odometry[topic] = odometry_series(self.bag, topic)
        return self._odometry[topic]

    def has(self, topic: str) -> bool:
        return self.why_not(topic) is None

    def why_not(self, *topics: str) -> str | None:
        """Why none of ``topics`` can be plotted (None when the first can): no messages, another
        type than harpy plots it as, or a type that cannot be decoded."""
        reasons = []
        for topic in topics:
            type_name = self.bag.type_of(topic)
            if self.bag.count(topic) == 0:
                reasons.append(f'the bag has no messages on {topic}')
            elif type_name != PLOTTED_TYPES[topic]:
                reasons.append(f'{topic} has type {type_name}, harpy plots it as {PLOTTED_TYPES[topic]}')
            elif not self.bag.can_decode(topic):
                reasons.append(f'{topic}: type {type_name} cannot be decoded (no definition in the bag)')
            else:
                return None
        return '; '.join(reasons)

    def seconds(self, stamps: np.ndarray) -> np.ndarray:
        return (stamps - self.origin_ns) * 1e-9

    def skip(self, figure: str, reason: str) -> None:
        note = f'{figure}: skipped, {reason}'
        self.skipped.append(note)
        LOG.info(note)

    def save(self, fig: Any, name: str) -> Path:
        path = self.out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        import matplotlib.pyplot as plt
        plt.close(fig)
        return path


def _plot_states(f: _Figures) -> Path | None:
    series = {label: f.odometry(topic)
              for label, topic in (('estimate', ESTIMATE), ('ground truth', GROUND_TRUTH))
              if f.has(topic)}
    if not series:
        f.skip('states', f.why_not(ESTIMATE, GROUND_TRUTH))
        return None
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    styles = {'estimate': '-', 'ground truth': '--'}
    for label, data in series.items():
        t = f.seconds(data.stamp_ns)
        for i, axis in enumerate(_AXES):
            axes[0].plot(t, data.position[:, i], styles[label], color=_COLORS[i], label=f'{axis} {label}')
            axes[1].plot(t, data.velocity[:, i], styles[label], color=_COLORS[i], label=f'{axis} {label}')
        for i, angle in enumerate(('roll', 'pitch', 'yaw')):
            axes[2].plot(t, np.degrees(data.rpy[:, i]), styles[label], color=_COLORS[i],
                         label=f'{angle} {label}')
    axes[0].set_ylabel('base position [m]')
    axes[1].set_ylabel('base velocity (twist) [m/s]')
    axes[2].set_ylabel('orientation [deg]')
    axes[2].set_xlabel(f.time_label)
    axes[0].set_title('Base states: ' + ', '.join(
        f'{label} ({"solid" if label == "estimate" else "dashed"})' for label in series))
    for axis in axes:
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=7, ncol=2, loc='upper right')
    return f.save(fig, 'states.png')


def _plot_control_effort(f: _Figures) -> Path | None:
    if not f.has(CONTROL_EFFORT):
        f.skip('control effort', f.why_not(CONTROL_EFFORT))
        return None
    data = vector_series(f.bag, CONTROL_EFFORT)
    bounds, source = control_effort_bounds(f.bag)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = f.seconds(data.stamp_ns)
    for i, axis in enumerate(('x', 'y')):
        axes[i].plot(t, data.values[:, i], color=_COLORS[i], label=f'u_{axis} (QP u_0)')
        if bounds is not None:
            for sign in (1.0, -1.0):
                axes[i].axhline(sign * bounds[i], linestyle='--', color='k', linewidth=1.0,
                                label=f'bound ±{bounds[i]:g}' if sign > 0 else None)
        axes[i].set_ylabel(f'u_{axis} [m/s]')
        axes[i].grid(True, alpha=0.3)
        axes[i].legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel(f.time_label)
    axes[0].set_title('QP control effort' + (f' (bounds from {source})' if bounds
                                             else ' (no bounds found)'))
    if bounds is None:
        f.skipped.append(f'control effort: {source}')
        LOG.info('control effort: %s', source)
    return f.save(fig, 'control_effort.png')


def _plot_joint_torques(f: _Figures) -> Path | None:
    if not f.has(JOINT_COMMANDS):
        f.skip('joint torques', f.why_not(JOINT_COMMANDS))
        return None
    from harpy_msgs_py.model import load_model
    limits = load_model().torque_limits
    data = joint_effort_series(f.bag, JOINT_COMMANDS)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t = f.seconds(data.stamp_ns)
    for axis, leg in zip(axes, ('right', 'left')):
        for k, joint in enumerate(JOINT_NAMES):
            if not joint.startswith(leg):
                continue
            color = _COLORS[k % 3]
            axis.plot(t, data.effort[:, k], color=color, label=joint.removeprefix(f'{leg}_'))
            for sign in (1.0, -1.0):
                axis.axhline(sign * limits[k], linestyle='--', color=color, linewidth=1.0)
        axis.set_ylabel(f'{leg} leg torque [N m]')
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc='upper right', title='dashed: limits', title_fontsize=7)
    axes[-1].set_xlabel(f.time_label)
    axes[0].set_title('Joint torque commands (/joint_commands effort)')
    return f.save(fig, 'joint_torques.png')


def _plot_capture_point(f: _Figures) -> Path | None:
    if not f.has(CAPTURE_POINT):
        f.skip('capture point', f.why_not(CAPTURE_POINT))
        return None
    xi = vector_series(f.bag, CAPTURE_POINT)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t = f.seconds(xi.stamp_ns)
    body = [(label, f.odometry(topic)) for label, topic in
            (('body (estimate)', ESTIMATE), ('CoM (estimate)', COM)) if f.has(topic)]
    steps = vector_series(f.bag, FOOTSTEP) if f.has(FOOTSTEP) else None
    for i, (axis, name) in enumerate(zip(axes, ('sagittal x', 'frontal y'))):
        axis.plot(t, xi.values[:, i], color='tab:red', label='capture point ξ')
        for (label, series), style in zip(body, ('-', ':')):
            axis.plot(f.seconds(series.stamp_ns), series.position[:, i], style, color='tab:blue',
                      label=label)
        if steps is not None:
            axis.plot(f.seconds(steps.stamp_ns), steps.values[:, i], color='0.35', linewidth=1.0,
                      drawstyle='steps-post', label='planned foothold')
        axis.set_ylabel(f'{name} [m]')
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel(f.time_label)
    axes[0].set_title('Capture point and body position (frame odom)')
    return f.save(fig, 'capture_point.png')


_PLOTS: Sequence[Callable[[_Figures], Path | None]] = (
    _plot_states, _plot_control_effort, _plot_joint_torques, _plot_capture_point)


def plot_bag(path: str | Path, out_dir: str | Path | None = None,
             skipped: list[str] | None = None) -> list[Path]:
    """Write the paper's figures for the bag at ``path`` as PNGs into ``out_dir`` (default
    ``<bag>/plots``): states.png, control_effort.png, joint_torques.png, capture_point.png.

    A figure whose topics are missing is skipped; the reason is appended to ``skipped`` (and
    logged at INFO), as is a control-effort figure drawn without bounds. Returns the paths written.
    """
    import matplotlib
    matplotlib.use('Agg')
    bag = read_bag(path)
    target = Path(out_dir) if out_dir is not None else Path(path) / 'plots'
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BagError(f'cannot create plot folder {target}: {error}') from error
    figures = _Figures(bag, target, skipped if skipped is not None else [])
    written = []
    for plot in _PLOTS:
        result = plot(figures)
        if result is not None:
            written.append(result)
    return written
