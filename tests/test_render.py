"""harpy bag render on a recorded walking run (the graph in lockstep, conftest.walking_bag).

Frame count: frames sit every speed / fps sim seconds from the first estimate to the last, so a run
of D sim seconds gives D fps / speed frames (plus the closing one): checked within one frame. Motion:
the robot walks WALK_VELOCITY_M_S forward for WALK_DURATION_S (0.6 m); a side view that holds the
whole run is at most 0.6 m + 2 x 0.35 m margin = 1.3 m wide over more than 250 pixels, so the
robot's pixels must move right by well over 40 pixels from the first frame to the last, and in the
front view (y, the robot walks straight) far less.
"""

from __future__ import annotations

import math

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import WALK_DURATION_S
from harpy_bringup.bag_writer import BagWriter
from harpy_bringup.render import (FIGURE_SIZE_PX, RenderError, read_gif_frames, render_bag,
                                  render_frames)
from harpy_bringup.scene import ESTIMATE_COLORS
from harpy_msgs_py import contract, wire
from harpy_msgs_py.names import ODOM_FRAME
from harpy_msgs_py.samples import BaseState

HARPY = str(Path(sys.executable).parent / 'harpy')
LEG_RGB = np.array(ESTIMATE_COLORS.legs[:3]) * 255.0


@pytest.fixture(scope='module')
def gif(walking_bag, tmp_path_factory):
    """The walking run rendered by the console script at 10 frames per second."""
    path = tmp_path_factory.mktemp('render') / 'run.gif'
    completed = subprocess.run([HARPY, 'bag', 'render', str(walking_bag), '-o', str(path), '--fps', '10'],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip() == str(path)
    # Progress bar: the drawn robot's estimates span tick 0 to the run's last tick, one control period
    # (2 ms) before its end: floor((duration - 0.002 s) x 10 fps) + 1 frames.
    frames = math.floor((WALK_DURATION_S - 0.002) * 10.0) + 1
    assert 'rendering [' in completed.stderr and f'{frames}/{frames} frames' in completed.stderr
    return path


def leg_pixels(frame: np.ndarray) -> np.ndarray:
    """Mask of the pixels in the estimated legs' colour (GIF palettes shift colours a little)."""
    return np.linalg.norm(frame.astype(float) - LEG_RGB, axis=2) < 40.0


def test_frame_count_is_duration_times_fps(gif):
    frames = read_gif_frames(gif)
    assert abs(len(frames) - WALK_DURATION_S * 10.0) <= 1
    assert frames[0].shape == (FIGURE_SIZE_PX[1], FIGURE_SIZE_PX[0], 3)


def test_speed_scales_the_frame_count(walking_bag):
    count, _ = render_frames(walking_bag, speed=2.0, fps=10.0)
    assert abs(count - WALK_DURATION_S * 10.0 / 2.0) <= 1


def test_the_robots_pixels_move_with_the_walk(gif):
    frames = read_gif_frames(gif)
    half = FIGURE_SIZE_PX[0] // 2
    masks = [leg_pixels(frame) for frame in frames]
    assert all(mask[:, :half].sum() > 200 and mask[:, half:].sum() > 200 for mask in masks)

    def centroid_column(mask: np.ndarray) -> float:
        return float(np.nonzero(mask)[1].mean())

    side_shift = centroid_column(masks[-1][:, :half]) - centroid_column(masks[0][:, :half])
    front_shift = centroid_column(masks[-1][:, half:]) - centroid_column(masks[0][:, half:])
    assert side_shift > 40.0
    assert abs(front_shift) < side_shift / 3.0
    # The legs swing from frame to frame, not only at the end.
    changed = [np.any(a != b) for a, b in zip(masks[:-1], masks[1:])]
    assert sum(changed) >= 0.9 * len(changed)


def test_mp4_has_the_same_frames(walking_bag, tmp_path):
    import imageio_ffmpeg
    path = render_bag(walking_bag, tmp_path / 'run.mp4', fps=5.0)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta['size']) == FIGURE_SIZE_PX
    assert abs(sum(1 for _ in reader) - WALK_DURATION_S * 5.0) <= 1


def test_unknown_format_is_one_line_and_exit_2(walking_bag, tmp_path):
    completed = subprocess.run([HARPY, 'bag', 'render', str(walking_bag), '-o', str(tmp_path / 'run.avi')],
                               capture_output=True, text=True, timeout=60)
    assert completed.returncode == 2
    assert completed.stderr.strip().count('\n') == 0 and '.gif or .mp4' in completed.stderr


def test_a_bag_without_joint_states_is_refused_with_a_reason(tmp_path):
    bag = tmp_path / 'truth_only'
    with BagWriter(bag) as writer:
        writer.add_topic(contract.GROUND_TRUTH.name, 'nav_msgs/msg/Odometry', [])
        state = BaseState(0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
        writer.write(contract.GROUND_TRUTH.name, wire.encode_odometry(state, ODOM_FRAME, 'base_link'), 1)
    with pytest.raises(RenderError, match='/joint_states'):
        render_bag(bag, tmp_path / 'run.gif')
