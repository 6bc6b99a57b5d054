"""The paper's two studies. The omega fit is checked on exact VLIP trajectories (closed form), then
both studies run on the real graph: the QP brings the pushed body back toward its reference while
the plain capture point leaves it displaced (paper, Fig. BodyPosCompare), and the measured walking
frequency falls with thrust as omega = sqrt((g - u_t/m)/z0) says (paper, after eq. 18)."""

from __future__ import annotations

import math
from datetime import datetime

import numpy as np
import pytest

from harpy_bringup import studies, study_fits
from harpy_msgs_py.model import GRAVITY
from harpy_sim_node.pushes import Push


def exact_vlip_run(omega, step_period=0.25, steps=12, half_width=0.1, dt=0.002):
    """CoM of a periodic in-place LIP gait: in each step c - f = A cosh(omega s) + B sinh(omega s)
    (the solution of c'' = omega^2 (c - f)), feet alternating at +/- half_width laterally."""
    times, positions, velocities, switch_times, feet = [], [], [], [], []
    # Periodic orbit: the CoM crosses the centre line at the switch with the orbit's speed.
    tanh = math.tanh(omega * step_period / 2)
    for step in range(steps):
        foot_y = half_width if step % 2 == 0 else -half_width
        start = step * step_period
        switch_times.append(start)
        feet.append([0.0, foot_y, 0.0])
        # Offset from the foot at the step's middle is -foot_y * (1/cosh) ... use the symmetric form
        # c - f = -foot_y * cosh(omega (s - T/2)) / cosh(omega T / 2).
        for s in np.arange(0.0, step_period, dt):
            shape = math.cosh(omega * (s - step_period / 2)) / math.cosh(omega * step_period / 2)
            slope = omega * math.sinh(omega * (s - step_period / 2)) / math.cosh(omega * step_period / 2)
            times.append(start + s)
            positions.append([0.01 * (start + s), foot_y - foot_y * shape, 0.45])
            velocities.append([0.01, -foot_y * slope, 0.0])
    assert tanh > 0
    return (np.array(times), np.array(positions), np.array(velocities), np.array(switch_times),
            np.array(feet))


@pytest.mark.parametrize('omega', [4.43, 3.13])
def test_fit_recovers_omega_of_an_exact_pendulum(omega):
    times, positions, velocities, switches, feet = exact_vlip_run(omega)
    fit = study_fits.fit_omega(times, positions, velocities, switches, feet)
    # Frontal motion follows c'' = omega^2 (c - f) exactly; only the finite differences of the
    # velocity (2 ms) separate the fit from omega.
    assert fit.omega_frontal == pytest.approx(omega, rel=1e-3)
    assert fit.correlation_frontal > 0.99
    assert fit.mean_height_m == pytest.approx(0.45)
    # No sagittal pendulum at all (constant velocity): its acceleration, the finite difference of a
    # constant, is zero up to rounding (~1e-16 m/s^2 over offsets of ~0.01 m), so the fitted
    # stiffness omega^2 is at most ~1e-13 rad^2/s^2, reported as NaN when it comes out <= 0. Either
    # way it must be many orders below the frontal pendulum's omega^2 (10-20 rad^2/s^2).
    assert np.nan_to_num(fit.omega_sagittal, nan=0.0) ** 2 < 1e-12


def test_fit_refuses_empty_data():
    with pytest.raises(ValueError):
        study_fits.fit_omega(np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(0), np.zeros((0, 3)))


def test_displacement_stats():
    times = np.linspace(0.0, 4.0, 401)
    offset = np.where(times < 1.0, 0.0, 0.1 * np.exp(-(times - 1.0)))
    positions = np.column_stack([offset, np.zeros_like(times), np.full_like(times, 0.5)])
    stats = study_fits.displacement_stats(times, positions, push_start_s=1.0)
    assert stats.peak_m == pytest.approx(0.1)
    assert stats.final_m == pytest.approx(np.mean(0.1 * np.exp(-(times[times >= 3.0] - 1.0))))
    assert 0.0 < stats.returned_fraction < 1.0


def test_compare_qp_returns_the_pushed_body_with_the_qp_only(tmp_path):
    push = Push(1.5, (10.0, 0.0, 0.0), 0.1)     # 1 N s, the minimum push
    result = studies.compare_qp(tmp_path, duration_s=5.0, push=push)
    on, off = result.stats('qp_on'), result.stats('qp_off')
    assert all(survived for _, survived, _ in result.rows)
    # With the QP the body ends near the reference; without it, it stays displaced.
    assert on.final_m < 0.5 * off.final_m
    assert on.final_m < 0.03
    # The QP with the horizontal thrust as an input opposes the push with the thrusters at once
    # (budget 40 N, 4 x the push's 10 N): a smaller excursion than foot placement alone, and back.
    with_thrust = result.stats('qp_thrust')
    assert with_thrust.peak_m < on.peak_m and with_thrust.final_m < 0.03
    assert result.plot.is_file() and (tmp_path / 'qp_on' / 'metadata.yaml').is_file()
    assert 'qp_off' in result.table() and 'qp_thrust' in result.table()


def test_sweep_thrust_omega_falls_as_the_formula_says(tmp_path, model):
    thrusts = [0.0, 10.0, 20.0]
    push = Push(2.0, (10.0, 0.0, 0.0), 0.1)
    result = studies.sweep_thrust(tmp_path, thrusts=thrusts, duration_s=4.0, push=push)
    rows = result.rows
    assert all(row.survived for row in rows)
    measured = np.array([row.fit.omega_frontal for row in rows])
    formula = np.array([math.sqrt((GRAVITY - t / model.total_mass) / model.nominal_height) for t in thrusts])
    np.testing.assert_allclose([row.omega_formula for row in rows], formula)
    assert np.all(np.diff(measured) < 0), measured
    # The formula's prediction of the relative change, omega(u)/omega(0) = sqrt(1 - u / (m g)),
    # holds for the measured frontal pendulum within 0.1.
    np.testing.assert_allclose(measured / measured[0], formula / formula[0], atol=0.1)
    assert all(row.fit.correlation_frontal > 0.7 for row in rows)
    # The push's impulse J gives dv = J / m; eq. 17 maps it to a capture point dv / omega, which grows
    # with thrust as omega falls. The peak after the push must follow that prediction's trend.
    peaks = np.array([row.capture_point_push_peak_m for row in rows])
    predictions = np.array([row.capture_point_push_prediction_m for row in rows])
    np.testing.assert_allclose(predictions, 1.0 / model.total_mass / formula)
    assert np.all(np.diff(peaks) > 0), peaks
    assert result.plot.is_file()


def test_the_graph_sweep_on_two_workers_gives_the_serial_numbers(tmp_path):
    push = Push(1.2, (10.0, 0.0, 0.0), 0.1)
    serial = studies.sweep_thrust(tmp_path / 'serial', [0.0, 15.0], 2.0, push,
                                  options=studies.RunOptions(workers=1))
    parallel = studies.sweep_thrust(tmp_path / 'parallel', [0.0, 15.0], 2.0, push,
                                    options=studies.RunOptions(workers=2))
    assert all(outcome.ok for outcome in serial.outcomes + parallel.outcomes)
    # Lockstep graph runs are deterministic: the same numbers to the last bit (repr of every float,
    # NaN included), whichever process ran which case.
    assert repr(parallel.rows) == repr(serial.rows)
    assert all('graph, ROS domain' in outcome.ran_on for outcome in parallel.outcomes)
    assert (tmp_path / 'parallel' / 'thrust_15N' / 'metadata.yaml').is_file()
    assert 'ran on:' in parallel.table() and 'thrust_15N: graph, ROS domain' in parallel.table()


def test_the_direct_backend_refuses_graph_only_options(tmp_path):
    with pytest.raises(studies.StudyError, match='direct loop'):
        studies.sweep_thrust(tmp_path, [0.0], 1.0, Push(0.5, (1.0, 0.0, 0.0), 0.1),
                             options=studies.RunOptions(backend='direct', realtime=True))


def test_each_run_folder_is_new_even_within_one_second_and_latest_points_at_the_newest(tmp_path):
    base = tmp_path / 'sweep-thrust'
    (base / 'thrust_0N').mkdir(parents=True)        # an older layout's bag: left alone
    now = datetime(2026, 12, 25, 13, 5, 9)
    first, second, third = (studies.new_run_folder(base, now) for _ in range(3))
    assert [first.name, second.name, third.name] == ['20261225-130509', '20261225-130509-2',
                                                     '20261225-130509-3']
    assert all(folder.is_dir() and not any(folder.iterdir()) for folder in (first, second, third))
    latest = base / studies.LATEST_LINK
    assert latest.is_symlink() and str(latest.readlink()) == third.name   # relative: the tree can move
    assert latest.resolve() == third.resolve()
    assert sorted(path.name for path in base.iterdir()) == [
        '20261225-130509', '20261225-130509-2', '20261225-130509-3', 'latest', 'thrust_0N']
    before = datetime.now().replace(microsecond=0)
    later = studies.new_run_folder(base)                # the default stamp: the local time now
    assert before <= datetime.strptime(later.name[:15], studies.RUN_STAMP_FORMAT) <= datetime.now()
    assert latest.resolve() == later.resolve()


def test_a_latest_that_is_not_a_symlink_is_refused_and_left_alone(tmp_path):
    (tmp_path / studies.LATEST_LINK).mkdir()
    with pytest.raises(studies.StudyError, match='not a symlink'):
        studies.new_run_folder(tmp_path)
    assert [path.name for path in tmp_path.iterdir()] == [studies.LATEST_LINK]
