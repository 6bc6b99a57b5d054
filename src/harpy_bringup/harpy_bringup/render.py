"""``harpy bag render``: an animation of a recorded run, side and front views (no ROS).

Reads the bag with :func:`harpy_bringup.bag_tools.read_bag` and draws, at frames evenly spaced in the
bag's sim time (``speed`` sim seconds per second of animation, ``fps`` frames per second), the robot
of :func:`harpy_bringup.scene.skeleton` in two orthographic views: side (x-z) and front (y-z).
Drawn: the estimated robot in odom (/state_estimate/odom + /joint_states: torso box, legs, joints,
feet with the stance foot of /gait/stance_foot marked), the planned foothold (/planner/footstep),
the capture point (/planner/capture_point), the whole-body CoM and the thrust of
/thrusters/command as arrows; the ground truth (/sim/ground_truth/odom, world) as a pale ghost; the
sim time. Without an estimate the ground truth is drawn as the robot. Each input is taken as its
latest sample at or before the frame time (by header stamp).

The views span the whole run; a run longer than :data:`FOLLOW_WIDTH_M` in a view is followed
instead (the view moves with the robot). GIF is written with pillow, MP4 with the ffmpeg that the
``imageio-ffmpeg`` wheel ships.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from harpy_bringup.bag_tools import Bag, BagError, decode_messages, read_bag
from harpy_bringup.scene import (CAPTURE_POINT_COLOR, COM_COLOR, ESTIMATE_COLORS, FOOTHOLD_COLOR,
                                 THRUST_COLOR, THRUST_SCALE_M_PER_N, TORSO_EDGES, TRUTH_COLORS,
                                 Palette, Skeleton, skeleton)
from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import MessageValidationError
from harpy_msgs_py.model import HarpyModel, load_model
from harpy_msgs_py.names import FOOT_FRAMES, ODOM_FRAME, WORLD_FRAME
from harpy_msgs_py.spatial import rotation_matrix

FORMATS = ('.gif', '.mp4')
FIGURE_SIZE_PX = (800, 400)
"""Frame size, pixels (both multiples of 16, as H.264 wants)."""
_DPI = 100
FOLLOW_WIDTH_M = 2.5
"""A view whose run is wider than this follows the robot with this width."""
MARGIN_M = 0.35
MIN_WIDTH_M = 0.9
HEIGHT_RANGE_M = (-0.05, 0.75)
VIEWS = (('side view (x forward)', 0, 'x [m]'), ('front view (y left)', 1, 'y [m]'))
"""Title, horizontal world axis index, label; the vertical axis is z."""
_TOPICS = (contract.STATE_ESTIMATE.name, contract.JOINT_STATES.name, contract.GROUND_TRUTH.name,
           contract.FOOTSTEP.name, contract.CAPTURE_POINT.name, contract.STANCE_FOOT.name,
           contract.THRUSTER_COMMAND.name, contract.JOINT_COMMANDS.name)


class RenderError(BagError):
    """The animation cannot be made from this bag, or written to that file."""


@dataclass(frozen=True)
class Track:
    """Samples of one input sorted by stamp: ``stamps`` ns (N,), ``values`` (N, ...)."""

    stamps: np.ndarray
    values: list

    def at(self, stamp_ns: int):
        """The latest value stamped at or before ``stamp_ns`` (None before the first)."""
        index = int(np.searchsorted(self.stamps, stamp_ns, side='right')) - 1
        return self.values[index] if index >= 0 else None


def _track(pairs: list[tuple[int, object]]) -> Track | None:
    if not pairs:
        return None
    pairs.sort(key=lambda pair: pair[0])
    return Track(np.array([stamp for stamp, _ in pairs], dtype=np.int64), [value for _, value in pairs])


def _wire_track(bag: Bag, topic: str, decode: Callable[[bytes], tuple[int, object]]) -> Track | None:
    """Decode every message on ``topic`` with the project's CDR codec; malformed ones are skipped."""
    pairs = []
    for record in bag.messages.get(topic, ()):
        try:
            pairs.append(decode(record.data))
        except MessageValidationError:
            continue
    return _track(pairs)


def _odometry(data: bytes) -> tuple[int, tuple[np.ndarray, np.ndarray]]:
    state = wire.decode_odometry(data)[0]
    return state.stamp_ns, (state.position, state.orientation)


def _joints(data: bytes) -> tuple[int, np.ndarray]:
    sample = wire.decode_joint_state(data)
    return sample.stamp_ns, sample.position


def _stance(data: bytes) -> tuple[int, str]:
    state, _, foot = wire.decode_odometry(data)
    return state.stamp_ns, foot


def _footstep(data: bytes) -> tuple[int, np.ndarray]:
    footstep = wire.decode_footstep(data)
    return footstep.stamp_ns, footstep.position


@dataclass(frozen=True)
class RunTracks:
    """Everything one animation draws, per input (None: not in the bag)."""

    estimate: Track | None
    joints: Track
    truth: Track | None
    footstep: Track | None
    capture_point: Track | None
    stance: Track | None
    thrust: Track | None

    @property
    def main(self) -> Track:
        """The robot that is drawn: the estimate, else the ground truth."""
        return self.estimate if self.estimate is not None else self.truth


def load_tracks(path: str | Path) -> RunTracks:
    """Read what the animation needs from the bag at ``path``; RenderError when it cannot be drawn."""
    bag = read_bag(path, topics=_TOPICS)
    joints = _wire_track(bag, contract.JOINT_STATES.name, _joints)
    estimate = _wire_track(bag, contract.STATE_ESTIMATE.name, _odometry)
    truth = _wire_track(bag, contract.GROUND_TRUTH.name, _odometry)
    if joints is None or (estimate is None and truth is None):
        raise RenderError(f'{path}: cannot draw the robot: the bag needs {contract.JOINT_STATES.name} and '
                          f'{contract.STATE_ESTIMATE.name} (or {contract.GROUND_TRUTH.name})')
    thrust = _thrust_track(bag)
    capture = None
    if bag.count(contract.CAPTURE_POINT.name) and contract.CAPTURE_POINT.name in bag.schemas:
        capture = _track([(_stamp(message.header.stamp),
                           np.array([message.point.x, message.point.y, message.point.z]))
                          for _, message in decode_messages(bag, contract.CAPTURE_POINT.name)])
    return RunTracks(estimate=estimate, joints=joints, truth=truth,
                     footstep=_wire_track(bag, contract.FOOTSTEP.name, _footstep),
                     capture_point=capture,
                     stance=_wire_track(bag, contract.STANCE_FOOT.name, _stance), thrust=thrust)


def _thrust_track(bag: Bag) -> Track | None:
    """Thruster forces (2, 3) N in base_link, stamped with the tick they answer: thruster commands
    carry no stamp, and the leg controller publishes one with each stamped joint command, so the
    n-th thruster command goes with the n-th /joint_commands stamp."""
    stamps, forces = [], []
    for command, thrust in zip(bag.messages.get(contract.JOINT_COMMANDS.name, ()),
                               bag.messages.get(contract.THRUSTER_COMMAND.name, ())):
        try:
            forces.append(wire.decode_thruster_command(thrust.data).forces)
            stamps.append(wire.stamp_ns_of(command.data))
        except MessageValidationError:
            del forces[len(stamps):]
    return _track(list(zip(stamps, forces)))


def _stamp(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def frame_times_ns(tracks: RunTracks, speed: float, fps: float) -> np.ndarray:
    """Sim times of the frames: from the first to the last sample of the drawn robot, one frame every
    ``speed / fps`` sim seconds (the first frame at the first sample)."""
    if not (speed > 0.0 and fps > 0.0 and math.isfinite(speed) and math.isfinite(fps)):
        raise RenderError(f'speed and fps must be positive numbers, got {speed} and {fps}')
    start, end = int(tracks.main.stamps[0]), int(tracks.main.stamps[-1])
    step_ns = speed / fps * 1e9
    count = int(math.floor((end - start) / step_ns + 1e-9)) + 1
    return start + np.round(np.arange(count) * step_ns).astype(np.int64)


@dataclass
class _SkeletonArtists:
    legs: list
    torso: object
    feet: object
    stance: object


class _Renderer:
    """A matplotlib figure of the two views whose artists are moved frame by frame."""

    def __init__(self, model: HarpyModel, tracks: RunTracks) -> None:
        import matplotlib
        matplotlib.use('Agg')
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        self.model, self.tracks = model, tracks
        width, height = FIGURE_SIZE_PX
        self.figure = Figure(figsize=(width / _DPI, height / _DPI), dpi=_DPI)
        FigureCanvasAgg(self.figure)
        self.axes = self.figure.subplots(1, 2)
        self.figure.subplots_adjust(left=0.07, right=0.98, bottom=0.2, top=0.88, wspace=0.18)
        self.title = self.figure.suptitle('', fontsize=11)
        self.ranges = [self._range(tracks, axis) for _, axis, _ in VIEWS]
        self.views = []
        for ax, (title, axis, label) in zip(self.axes, VIEWS):
            ax.set_title(title, fontsize=9)
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel('z [m]', fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_ylim(*HEIGHT_RANGE_M)
            ax.set_aspect('equal', adjustable='box')
            ax.axhline(0.0, color='0.4', linewidth=1.0)
            ax.grid(True, alpha=0.25)
            artists = {
                'truth': self._skeleton_artists(ax, LineCollection, TRUTH_COLORS, 1.5),
                'estimate': self._skeleton_artists(ax, LineCollection, ESTIMATE_COLORS, 2.5),
                'foothold': ax.plot([], [], 'D', color=FOOTHOLD_COLOR, markersize=8,
                                    markeredgecolor='0.3', label='planned foothold')[0],
                'capture': ax.plot([], [], 'X', color=CAPTURE_POINT_COLOR, markersize=9,
                                   label='capture point')[0],
                'com': ax.plot([], [], 'o', color=COM_COLOR, markersize=6, label='CoM')[0],
                'thrust': ax.quiver(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
                                    color=THRUST_COLOR, angles='xy', scale_units='xy', scale=1.0,
                                    width=0.006, label='thrust'),
            }
            self.views.append((ax, axis, artists))
        first = self.views[0][2]
        handles = [first['estimate'].legs[0], first['truth'].legs[0], first['estimate'].stance,
                   first['foothold'], first['capture'], first['com'], first['thrust']]
        labels = ['estimate (odom)', 'ground truth (world)', 'stance foot', 'planned foothold',
                  'capture point', 'CoM', 'thrust']
        self.figure.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=7,
                           frameon=False)
        # Fixed views: the axes are drawn once and only the moving artists every frame (blitting);
        # a followed view moves its axis and is drawn whole.
        self.fixed = all(high - low + 2 * MARGIN_M <= FOLLOW_WIDTH_M for low, high in self.ranges)
        self.moving = [self.title] + [artist for _, _, artists in self.views
                                      for artist in _flatten(artists.values())]
        for artist in self.moving:
            artist.set_animated(self.fixed)
        self.background = None

    @staticmethod
    def _skeleton_artists(ax, line_collection, palette: Palette, width: float) -> _SkeletonArtists:
        legs = [ax.plot([], [], '-o', color=palette.legs[:3], alpha=palette.legs[3], linewidth=width,
                        markersize=3 + width, markerfacecolor=palette.joints[:3])[0] for _ in range(2)]
        torso = line_collection([], colors=[palette.torso[:3]], linewidths=width * 0.6,
                                alpha=max(palette.torso[3], 0.5))
        ax.add_collection(torso)
        feet = ax.plot([], [], 'o', color=palette.foot[:3], alpha=palette.foot[3], markersize=7)[0]
        stance = ax.plot([], [], 'o', color=palette.stance_foot[:3], alpha=palette.stance_foot[3],
                         markersize=10)[0]
        return _SkeletonArtists(legs, torso, feet, stance)

    @staticmethod
    def _range(tracks: RunTracks, axis: int) -> tuple[float, float]:
        values = [position[axis] for position, _ in tracks.main.values]
        if tracks.footstep is not None:
            values += [position[axis] for position in tracks.footstep.values]
        return float(min(values)), float(max(values))

    def _window(self, view: int, centre: float) -> tuple[float, float]:
        low, high = self.ranges[view]
        if high - low + 2 * MARGIN_M > FOLLOW_WIDTH_M:
            return centre - FOLLOW_WIDTH_M / 2, centre + FOLLOW_WIDTH_M / 2
        middle, half = 0.5 * (low + high), max(0.5 * (high - low) + MARGIN_M, MIN_WIDTH_M / 2)
        return middle - half, middle + half

    def _body(self, track: Track | None, frame_id: str, stamp_ns: int) -> Skeleton | None:
        pose = track.at(stamp_ns) if track is not None else None
        joints = self.tracks.joints.at(stamp_ns)
        if pose is None or joints is None:
            return None
        return skeleton(self.model, frame_id, pose[0], pose[1], joints)

    def draw(self, stamp_ns: int) -> np.ndarray:
        """The frame at sim time ``stamp_ns`` as an RGB array (height, width, 3)."""
        tracks = self.tracks
        truth = self._body(tracks.truth, WORLD_FRAME, stamp_ns)
        estimate = (self._body(tracks.estimate, ODOM_FRAME, stamp_ns)
                    if tracks.estimate is not None else truth)
        ghost = truth if tracks.estimate is not None else None
        stance = tracks.stance.at(stamp_ns) if tracks.stance is not None else None
        foothold = tracks.footstep.at(stamp_ns) if tracks.footstep is not None else None
        capture = tracks.capture_point.at(stamp_ns) if tracks.capture_point is not None else None
        thrust = tracks.thrust.at(stamp_ns) if tracks.thrust is not None else None
        for view, (ax, axis, artists) in enumerate(self.views):
            _place(artists['truth'], ghost, axis, None)
            _place(artists['estimate'], estimate, axis, stance)
            _points(artists['foothold'], foothold, axis)
            _points(artists['capture'], capture, axis)
            _points(artists['com'], estimate.com if estimate is not None else None, axis)
            quiver = artists['thrust']
            if estimate is not None and thrust is not None:
                forces = np.asarray(thrust) @ rotation_matrix(estimate.base_orientation).T
                quiver.set_offsets(estimate.thrusters[:, [axis, 2]])
                quiver.set_UVC(THRUST_SCALE_M_PER_N * forces[:, axis], THRUST_SCALE_M_PER_N * forces[:, 2])
            else:
                quiver.set_UVC(np.zeros(2), np.zeros(2))
            centre = estimate.base_position[axis] if estimate is not None else 0.0
            ax.set_xlim(*self._window(view, centre))
        self.title.set_text(f'Harpy   sim time {stamp_ns * 1e-9:6.2f} s')
        canvas = self.figure.canvas
        if not self.fixed:
            canvas.draw()
        else:
            if self.background is None:
                canvas.draw()
                self.background = canvas.copy_from_bbox(self.figure.bbox)
            canvas.restore_region(self.background)
            for artist in self.moving:
                self.figure.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def _flatten(items) -> list:
    artists = []
    for item in items:
        if isinstance(item, _SkeletonArtists):
            artists += [*item.legs, item.torso, item.feet, item.stance]
        else:
            artists.append(item)
    return artists


def _place(artists: _SkeletonArtists, body: Skeleton | None, axis: int, stance: str | None) -> None:
    columns = [axis, 2]
    if body is None:
        for line in artists.legs:
            line.set_data([], [])
        artists.torso.set_segments([])
        artists.feet.set_data([], [])
        artists.stance.set_data([], [])
        return
    for line, leg in zip(artists.legs, body.legs):
        line.set_data(leg[:, axis], leg[:, 2])
    corners = body.torso_corners[:, columns]
    artists.torso.set_segments([corners[[a, b]] for a, b in TORSO_EDGES])
    artists.feet.set_data(body.feet[:, axis], body.feet[:, 2])
    if stance in FOOT_FRAMES:
        foot = body.feet[FOOT_FRAMES.index(stance)]
        artists.stance.set_data([foot[axis]], [foot[2]])
    else:
        artists.stance.set_data([], [])


def _points(line, point: np.ndarray | None, axis: int) -> None:
    if point is None:
        line.set_data([], [])
    else:
        line.set_data([point[axis]], [point[2]])


def render_frames(path: str | Path, speed: float = 1.0, fps: float = 20.0,
                  model: HarpyModel | None = None):
    """(frame count, generator of RGB frames) of the animation of the bag at ``path``."""
    tracks = load_tracks(path)
    times = frame_times_ns(tracks, speed, fps)
    renderer = _Renderer(model if model is not None else load_model(), tracks)
    return len(times), (renderer.draw(int(stamp)) for stamp in times)


def render_bag(path: str | Path, output: str | Path, speed: float = 1.0, fps: float = 20.0,
               progress: Callable[[int, int], None] | None = None) -> Path:
    """Write the animation of the bag at ``path`` to ``output`` (.gif or .mp4); return ``output``.

    ``progress(done, total)`` is called after every frame. RenderError (a BagError) for a bag that
    cannot be drawn, an unknown format or a missing MP4 encoder."""
    target = Path(output)
    suffix = target.suffix.lower()
    if suffix not in FORMATS:
        raise RenderError(f'{target}: the animation must be a {" or ".join(FORMATS)} file')
    writer = _mp4_writer(target, fps) if suffix == '.mp4' else None
    total, frames = render_frames(path, speed, fps)
    if writer is None:
        _write_gif(target, frames, total, fps, progress)
    else:
        _write_mp4(writer, frames, total, progress)
    return target


def _write_gif(target: Path, frames, total: int, fps: float,
               progress: Callable[[int, int], None] | None) -> None:
    from PIL import Image

    def paletted():
        for done, frame in enumerate(frames, start=1):
            yield Image.fromarray(frame).quantize(colors=96, method=Image.Quantize.FASTOCTREE,
                                                  dither=Image.Dither.NONE)
            if progress is not None:
                progress(done, total)

    images = paletted()
    first = next(images)
    first.save(target, save_all=True, append_images=images, duration=1000.0 / fps, loop=0,
               optimize=False)


def _mp4_writer(target: Path, fps: float):
    try:
        import imageio_ffmpeg
    except ImportError as error:
        raise RenderError('writing MP4 needs imageio-ffmpeg (pinned in requirements.txt; run make venv), '
                          'or write a .gif instead') from error
    writer = imageio_ffmpeg.write_frames(str(target), FIGURE_SIZE_PX, fps=fps, codec='libx264',
                                         pix_fmt_in='rgb24', pix_fmt_out='yuv420p', macro_block_size=16)
    return writer


def _write_mp4(writer, frames, total: int, progress: Callable[[int, int], None] | None) -> None:
    writer.send(None)
    try:
        for done, frame in enumerate(frames, start=1):
            writer.send(np.ascontiguousarray(frame).tobytes())
            if progress is not None:
                progress(done, total)
    finally:
        writer.close()


def read_gif_frames(path: str | Path) -> Sequence[np.ndarray]:
    """RGB frames of a GIF, (height, width, 3) each (for checking an animation)."""
    from PIL import Image, ImageSequence
    with Image.open(path) as image:
        return [np.asarray(frame.convert('RGB')) for frame in ImageSequence.Iterator(image)]
