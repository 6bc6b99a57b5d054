"""Tests of the swing-leg Smith predictor (harpy_leg_control.latency).

Expected values come from the kinematics of constant and piecewise-constant acceleration, summed as
independent superpositions (each acceleration segment's own contribution), not from the program's
sequential integration."""

import math

import numpy as np
import pytest

from harpy_leg_control.latency import InFlightCommands, predict_double_integrator
from harpy_leg_control.leg_control import MAX_COMMAND_LATENCY_S, LegControlConfig, LegController

MS = 1_000_000
Q = np.array([0.1, -0.4, 0.9])
QD = np.array([1.5, -2.0, 0.25])


def test_without_commands_in_flight_the_joints_coast_at_constant_velocity():
    position, velocity = predict_double_integrator(Q, QD, [], 100 * MS, 10 * MS)
    np.testing.assert_allclose(position, Q + QD * 0.010, rtol=0, atol=1e-15)
    np.testing.assert_allclose(velocity, QD, rtol=0, atol=0)


def test_a_constant_acceleration_over_the_whole_latency_gives_the_parabola():
    acceleration = np.array([40.0, -25.0, 3.0])
    now, tick, latency = 100 * MS, 2 * MS, 10 * MS
    commands = [(now - latency + k * tick, acceleration) for k in range(5)]
    position, velocity = predict_double_integrator(Q, QD, commands, now, latency)
    tau = 0.010
    np.testing.assert_allclose(position, Q + QD * tau + 0.5 * acceleration * tau ** 2, atol=1e-14)
    np.testing.assert_allclose(velocity, QD + acceleration * tau, atol=1e-13)


def test_piecewise_accelerations_add_up_segment_by_segment():
    """Five 2 ms commands sent in the last 10 ms act one after the other over the next 10 ms: each
    segment j, ending at e_j after now, adds a_j dt to the velocity and a_j dt (dt / 2 + tau - e_j)
    to the final position."""
    rng = np.random.default_rng(3)
    accelerations = rng.normal(0.0, 50.0, size=(5, 3))
    now, tick, latency = 200 * MS, 2 * MS, 10 * MS
    commands = [(now - latency + k * tick, accelerations[k]) for k in range(5)]
    position, velocity = predict_double_integrator(Q, QD, commands, now, latency)
    dt, tau = 0.002, 0.010
    expected_position = Q + QD * tau
    for j, acceleration in enumerate(accelerations):
        end = (j + 1) * dt
        expected_position = expected_position + acceleration * dt * (0.5 * dt + tau - end)
    np.testing.assert_allclose(position, expected_position, atol=1e-13)
    np.testing.assert_allclose(velocity, QD + accelerations.sum(axis=0) * dt, atol=1e-13)


def test_commands_already_applied_are_ignored_and_a_gap_coasts():
    """A command whose successor already acts before now has been applied (it is in the measurement);
    a command that starts acting only 4 ms after now leaves a 4 ms coast first."""
    now, latency = 100 * MS, 10 * MS
    applied = (now - 30 * MS, np.full(3, 1e6))
    superseded = (now - 20 * MS, np.full(3, -1e6))
    late = np.array([10.0, 20.0, -30.0])
    commands = [applied, superseded, (now - 6 * MS, late)]
    position, velocity = predict_double_integrator(Q, QD, commands, now, latency)
    # superseded acts on [now - 10 ms, now + 4 ms): its last 4 ms are still to come
    first, second = 0.004, 0.006
    expected_velocity = QD + superseded[1] * first + late * second
    expected_position = (Q + QD * 0.010 + superseded[1] * (0.5 * first ** 2 + first * second)
                         + late * 0.5 * second ** 2)
    np.testing.assert_allclose(velocity, expected_velocity, rtol=1e-12)
    np.testing.assert_allclose(position, expected_position, rtol=1e-12)


def test_negative_latency_is_refused():
    with pytest.raises(ValueError, match='latency'):
        predict_double_integrator(Q, QD, [], 0, -1)


def test_in_flight_commands_keep_only_what_still_acts_and_forget_on_a_leg_change():
    in_flight = InFlightCommands(0.010)
    acceleration = np.array([5.0, 0.0, -5.0])
    for k in range(50):                        # 100 ms of 2 ms ticks
        stamp = k * 2 * MS
        in_flight.predict(Q, QD, stamp)
        in_flight.record(stamp, acceleration)
    now = 100 * MS
    position, velocity = in_flight.predict(Q, QD, now)
    assert len(in_flight) <= 6      # the 5 sent within 10 ms and the one acting at now
    np.testing.assert_allclose(position, Q + QD * 0.01 + 0.5 * acceleration * 1e-4, atol=1e-14)
    in_flight.clear()
    position, velocity = in_flight.predict(Q, QD, now)
    np.testing.assert_allclose(position, Q + QD * 0.01, atol=1e-15)
    np.testing.assert_allclose(velocity, QD)


@pytest.mark.parametrize('latency', [-0.001, math.nan, math.inf, MAX_COMMAND_LATENCY_S + 0.001])
def test_the_controller_refuses_a_bad_command_latency(model, latency):
    controller = LegController(model)
    with pytest.raises(ValueError, match='command_latency_s'):
        controller.configure(LegControlConfig(command_latency_s=latency))
    assert controller.config.command_latency_s == 0.0
