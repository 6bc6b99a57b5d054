"""Faster walking (issue 12, item 4) in the direct loop: 0.5 m/s forward, 0.25 m/s sideways and speed
changes on /cmd_vel while walking, with the state estimator in the loop (not ground truth).

Thresholds: the issue's target for 0.5 m/s (mean forward speed over the last 6 s of a 10 s run
>= 0.45 m/s, no fall), the same 90 % of the command sideways, the stepping limits of
tests/test_direct_loop.py (tilt < 15 deg, |height - z0| < 5 cm, no missed touchdown), and for the
speed changes the walking tolerance of issue 4 (mean within 0.05 m/s of each command once the
acceleration limit has reached it). Speeds are from the ground-truth base position.
"""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_bringup.metrics import ESTIMATION_LIMITS, estimation_errors_from_arrays
from harpy_leg_control.estimator import EstimatorConfig

TILT_LIMIT_DEG = 15.0
HEIGHT_LIMIT_M = 0.05
VELOCITY_TOLERANCE = 0.05
TARGET_FRACTION = 0.9                     # issue 12: >= 0.45 m/s at 0.5 m/s
LAST_S = 6.0
SPEED_CHANGES = ((0.5, 0.3, 0.0), (3.0, 0.5, 0.0), (5.5, 0.0, 0.0))   # (time s, vx, vy): start, faster, stop
RUNS = {'forward': DirectLoopConfig(duration_s=10.0, cmd_vel=(0.5, 0.0)),
        'sideways': DirectLoopConfig(duration_s=10.0, cmd_vel=(0.0, 0.25)),
        'changes': DirectLoopConfig(duration_s=7.5, cmd_vel_changes=SPEED_CHANGES),
        'forward, slip gate': DirectLoopConfig(duration_s=10.0, cmd_vel=(0.5, 0.0),
                                               estimator=EstimatorConfig(slip_gate=True))}


@pytest.fixture(scope='module')
def runs():
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(RUNS, pool.map(run_direct_loop, RUNS.values())))


def mean_velocity(result, start_s: float, end_s: float) -> np.ndarray:
    """Mean horizontal base velocity (world x, y), m/s, from the ground-truth displacement over the window."""
    first, last = np.searchsorted(result.t, [start_s, end_s])
    last = min(last, len(result.t) - 1)
    return (result.base_position[last, :2] - result.base_position[first, :2]) / (result.t[last] - result.t[first])


def check_stepping(result, duration_s: float):
    assert result.survived and result.t[-1] == pytest.approx(duration_s, abs=0.01)
    assert result.max_tilt_deg < TILT_LIMIT_DEG
    assert result.height_error_max_m < HEIGHT_LIMIT_M
    assert result.missed_touchdowns == 0 and result.leg_fallbacks == 0


@pytest.mark.parametrize('name, axis', [('forward', 0), ('sideways', 1)])
def test_walking_at_speed_reaches_the_target(runs, name, axis):
    result, config = runs[name], RUNS[name]
    check_stepping(result, config.duration_s)
    commanded = config.cmd_vel[axis]
    mean = mean_velocity(result, config.duration_s - LAST_S, config.duration_s)
    print(f'\n{name} {commanded} m/s: mean over the last {LAST_S} s {np.round(mean, 3)} m/s')
    assert mean[axis] >= TARGET_FRACTION * commanded
    assert abs(mean[1 - axis]) < VELOCITY_TOLERANCE


def test_the_slip_gate_keeps_the_estimate_at_speed(runs):
    # At 0.5 m/s the landing foot meets the ground still moving (about 1.6 m/s forward, the swing's
    # tracking lag) and slides before it holds; trusting it, the estimate is 10 % slow (0.49 against
    # 0.55 m/s). With the estimator's slip gate the foot is released while it moves: the estimate
    # meets issue 4's velocity limit (RMS < 0.1 m/s), its mean over the last 6 s is within the
    # walking tolerance (0.05 m/s) of the true mean, and so the robot walks within that of the
    # command. Trusting the foot, the velocity limit is missed.
    def estimate_errors(result):
        errors = estimation_errors_from_arrays(
            np.round(result.t * 1e9).astype(np.int64), result.estimate_position, result.estimate_velocity,
            result.estimate_orientation, result.base_position, result.base_velocity, result.base_orientation)
        last = result.t >= result.t[-1] - LAST_S
        bias = result.estimate_velocity[last, 0].mean() - result.base_velocity[last, 0].mean()
        return errors['velocity_rms_m_s'], abs(bias)
    gated, trusting = runs['forward, slip gate'], runs['forward']
    check_stepping(gated, RUNS['forward, slip gate'].duration_s)
    rms, bias = estimate_errors(gated)
    assert rms < ESTIMATION_LIMITS['velocity_rms_m_s'] and bias < VELOCITY_TOLERANCE
    assert abs(mean_velocity(gated, 4.0, 10.0)[0] - 0.5) < VELOCITY_TOLERANCE
    assert gated.slipping_foot_updates > 0
    assert estimate_errors(trusting)[0] > ESTIMATION_LIMITS['velocity_rms_m_s']


def test_speed_changes_on_cmd_vel_are_followed(runs):
    # Each window starts once the ramp (max_cmd_acceleration, 1 m/s^2: 0.5 s at most) and about two
    # steps of settling are past, and ends at the next change.
    result = runs['changes']
    check_stepping(result, RUNS['changes'].duration_s)
    windows = [(0.0, 0.5, 0.0), (1.5, 3.0, 0.3), (4.0, 5.5, 0.5), (6.5, 7.5, 0.0)]
    for start, end, commanded in windows:
        mean = mean_velocity(result, start, end)
        print(f'\ncmd {commanded} m/s, {start}-{end} s: mean {np.round(mean, 3)} m/s')
        assert abs(mean[0] - commanded) < VELOCITY_TOLERANCE
        assert abs(mean[1]) < VELOCITY_TOLERANCE


def test_cmd_vel_changes_out_of_order_are_refused():
    with pytest.raises(ValueError, match='time order'):
        run_direct_loop(DirectLoopConfig(duration_s=0.01, cmd_vel_changes=((1.0, 0.1, 0.0), (0.5, 0.0, 0.0))))
    with pytest.raises(ValueError, match='finite'):
        run_direct_loop(DirectLoopConfig(duration_s=0.01, cmd_vel_changes=((0.5, float('nan'), 0.0),)))
