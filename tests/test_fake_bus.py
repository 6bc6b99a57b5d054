"""The driver template's fake bus against closed forms: the joint rotor's discrete response, the
joint stops, the IMU's rate as the derivative of its orientation, gravity, the receive queue."""

import math

import numpy as np
import pytest

from harpy_driver_template.fake_bus import FakeBus, FakeBusConfig
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.spatial import rotation_matrix


def _read_all(bus, time_s):
    frames = []
    while (frame := bus.read(time_s)) is not None:
        frames.append(frame)
    return frames


def test_a_constant_torque_gives_the_rotors_discrete_step_response(model):
    # Semi-implicit Euler v_k+1 = v_k + dt (tau - b v_k) / I from rest: v_n = tau / b (1 - (1 - b dt / I)^n).
    config = FakeBusConfig()
    bus = FakeBus(model, config)
    torques = np.array([0.2, -0.2, 0.1, -0.1, 0.2, -0.1])
    assert bus.read(0.0).cycle == 0 and bus.read(0.0) is None
    bus.write(torques, np.zeros((2, 3)))
    frames = _read_all(bus, 20 * bus.period_s)
    assert [frame.cycle for frame in frames] == list(range(1, 21))
    decay = 1.0 - config.joint_friction * bus.period_s / config.joint_inertia
    expected = torques / config.joint_friction * (1.0 - decay ** 20)
    np.testing.assert_allclose(frames[-1].velocity, expected, rtol=1e-12)
    np.testing.assert_array_equal(frames[-1].effort, torques)


def test_joints_stop_at_their_limits_and_torques_are_clamped(model):
    bus = FakeBus(model, FakeBusConfig())
    bus.write(np.full(6, 1e3), np.zeros((2, 3)))
    frame = _read_all(bus, 2.0)[-1]
    np.testing.assert_array_equal(frame.position, model.position_upper)
    np.testing.assert_array_equal(frame.velocity, np.zeros(6))
    np.testing.assert_array_equal(frame.effort, model.torque_limits)


def test_the_gyro_is_the_derivative_of_the_orientation_and_gravity_points_up(model):
    bus = FakeBus(model, FakeBusConfig(queue_frames=10_000))
    frames = _read_all(bus, 2.0)
    dt = bus.period_s
    for previous, frame, following in zip(frames, frames[1:], frames[2:]):
        assert np.linalg.norm(frame.orientation) == pytest.approx(1.0, abs=1e-12)
        rotation = rotation_matrix(frame.orientation)
        # Central difference of R: R^T dR/dt = [omega]x in the body frame.
        skew = rotation.T @ (rotation_matrix(following.orientation) - rotation_matrix(previous.orientation)) / (2 * dt)
        rate = 0.5 * np.array([skew[2, 1] - skew[1, 2], skew[0, 2] - skew[2, 0], skew[1, 0] - skew[0, 1]])
        np.testing.assert_allclose(frame.angular_velocity, rate, atol=1e-4)
        np.testing.assert_allclose(frame.linear_acceleration, rotation.T @ [0.0, 0.0, GRAVITY], atol=1e-12)
    # At t = 0 both sway rates peak (cosines at 1): roll A 2 pi / T, pitch (A / 2) 2 pi / (1.3 T).
    config = bus.config
    roll_rate = config.sway_amplitude_rad * 2 * math.pi / config.sway_period_s
    np.testing.assert_allclose(frames[0].angular_velocity, [roll_rate, roll_rate / 2.6, 0.0], rtol=1e-12)


def test_the_receive_queue_keeps_the_newest_frames(model):
    bus = FakeBus(model, FakeBusConfig(queue_frames=50))
    frames = _read_all(bus, 200 * bus.period_s)      # cycles 0 .. 200
    assert [frame.cycle for frame in frames] == list(range(151, 201))
    assert bus.dropped_frames == 151
    assert bus.read(200 * bus.period_s) is None


def test_a_late_reader_answers_each_missed_cycle(model):
    # The driver reads 10 cycles late and writes a torque after the first of them: the next nine
    # cycles run with it (the rotor's discrete response from the cycle after the write).
    config = FakeBusConfig()
    bus = FakeBus(model, config)
    torques = np.full(6, 0.1)
    first = bus.read(9 * bus.period_s)
    bus.write(torques, np.zeros((2, 3)))
    rest = _read_all(bus, 9 * bus.period_s)
    assert first.cycle == 0 and [frame.cycle for frame in rest] == list(range(1, 10))
    decay = 1.0 - config.joint_friction * bus.period_s / config.joint_inertia
    np.testing.assert_allclose(rest[-1].velocity, torques / config.joint_friction * (1.0 - decay ** 9), rtol=1e-12)
