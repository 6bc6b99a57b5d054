"""Turning on the spot (issue 12, item 3; beyond the paper), end to end.

A yaw-rate command omega turns the robot with the thrusters' differential fore-aft thrust while it
steps in place (harpy_leg_control.heading). The heading reference advances at exactly omega, so after
T seconds the robot should have turned omega T; the band is the issue's target tolerance, +/- 1 rad on
the 5 rad of 0.5 rad/s over 10 s, i.e. +/- 20 % of the commanded turn. Stepping in place must still
meet issue 4's limits (tilt < 15 deg, |height - z0| < 5 cm, drift < 0.10 m). The lockstep graph, with
the command on /cmd_vel angular.z, must compute the direct loop's ticks exactly, as without turning.
"""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_bringup.graph import GraphOptions, run_graph
from harpy_bringup.metrics import yaw_turned_rad
from harpy_msgs_py.spatial import yaw_angles

DURATION_S = 6.0
YAW_RATES = (0.5, -0.5)
TURN_TOLERANCE = 0.2                     # the 1 rad on 5 rad
TILT_LIMIT_DEG, HEIGHT_LIMIT_M, DRIFT_LIMIT_M = 15.0, 0.05, 0.10


@pytest.fixture(scope='module')
def turns():
    configs = [DirectLoopConfig(duration_s=DURATION_S, yaw_rate_rad_s=rate) for rate in YAW_RATES]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(YAW_RATES, pool.map(run_direct_loop, configs)))


@pytest.mark.parametrize('rate', YAW_RATES)
def test_a_yaw_rate_command_turns_the_robot_while_it_steps_in_place(turns, rate):
    result = turns[rate]
    assert result.survived
    commanded = rate * DURATION_S
    turned = yaw_turned_rad(result.base_orientation)
    assert abs(turned - commanded) < TURN_TOLERANCE * abs(commanded)
    assert result.max_tilt_deg < TILT_LIMIT_DEG
    assert result.height_error_max_m < HEIGHT_LIMIT_M
    assert result.drift_m < DRIFT_LIMIT_M
    assert result.missed_touchdowns == 0 and result.leg_fallbacks == 0
    assert 3.5 < result.step_frequency_hz < 5.0
    # The heading the controller turns on is the estimate's (the IMU orientation): it is the true one.
    gap = np.unwrap(yaw_angles(result.estimate_orientation)) - np.unwrap(yaw_angles(result.base_orientation))
    assert np.abs(gap).max() < 1e-6


def test_the_planner_places_the_feet_in_the_turning_heading_frame(turns):
    # Stepping in place, each foothold lies to its own side of the CoM across the heading: in the
    # heading frame of the robot at that tick the left foot's target has y > 0 and the right one's
    # y < 0, for the whole turn (in odom the sides rotate with the heading through 3 rad).
    result = turns[0.5]
    heading = np.unwrap(yaw_angles(result.estimate_orientation))
    offset = result.footstep[:, :2] - result.estimate_com_position[:, :2]
    lateral = -np.sin(heading) * offset[:, 0] + np.cos(heading) * offset[:, 1]
    swing_is_left = result.stance == 1                      # right stance: the left foot swings
    # From the first planning tick of a step on (every 4 ms), the footstep is the swing foot's.
    stepping = (result.t > 0.5) & (result.t - result.stance_start_s > 0.005)
    assert np.all(lateral[stepping & swing_is_left] > 0.0)
    assert np.all(lateral[stepping & ~swing_is_left] < 0.0)


def test_lockstep_graph_turns_as_the_direct_loop_does(domain_id):
    # /cmd_vel angular.z reaches the leg controller before the first tick; from then on the graph
    # computes the direct loop's ticks (ground truth at the sim's 100 Hz tool rate).
    duration, rate = 2.0, 0.5
    graph = run_graph(GraphOptions(duration_s=duration, yaw_rate_rad_s=rate, markers=False),
                      domain_id=domain_id)
    direct = run_direct_loop(DirectLoopConfig(duration_s=duration, yaw_rate_rad_s=rate))
    assert graph.summary.survived
    ticks = np.round(graph.times_s * 500.0).astype(int)
    ticks = ticks[ticks < len(direct.t)]
    samples = len(ticks)
    assert samples > 150
    np.testing.assert_array_equal(graph.times_s[:samples], direct.t[ticks])
    assert np.abs(graph.positions[:samples] - direct.base_position[ticks]).max() < 1e-9
    assert np.abs(graph.orientations[:samples] - direct.base_orientation[ticks]).max() < 1e-9
    assert yaw_turned_rad(graph.orientations) == pytest.approx(rate * duration, rel=TURN_TOLERANCE)
