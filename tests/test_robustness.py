"""The robustness study: the bisection against known thresholds, then a reduced study on the real
direct loop whose push limit is bracketed by a recovered and a failed run, its JSON keys, the
independence of the figures from the worker count, and the `harpy robustness` command line."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from harpy_bringup import cli
from harpy_bringup.robustness import (AXES, MEMS_NOISE, StudySettings, bisect_limit, push_run,
                                      run_study)

REDUCED = StudySettings(thrusts_n=(0.0,), phases=(0.25,), sagittal_signs=(1,), settle_s=1.0,
                        recovery_s=1.5, impulse_start_ns=2.0, impulse_max_ns=8.0,
                        impulse_resolution_ns=1.0, hold_s=0.5, latencies_ms=(0.0, 10.0),
                        drop_percent=(10.0,), noise_seeds=(1,))
"""One thrust, one phase, forward and sideways pushes from 2 N s, 1 N s resolution up to 8 N s (the
step timing adaptation takes every push up to 4 N s here), 1.5 s to recover, 0.5 s holds: a few
seconds of simulation in all."""


@pytest.mark.parametrize('threshold', [0.05, 0.7, 1.0, 3.3, 7.99, 100.0])
def test_bisection_brackets_a_known_threshold(threshold):
    # passes(J) = J < threshold: the result must bracket the threshold, passed < threshold <=
    # failed, within the resolution, and every evaluation must agree with the rule. At most
    # log2(max / start) + 1 doublings and log2(max / resolution) halvings.
    start, maximum, resolution = 1.0, 16.0, 0.1
    found = bisect_limit(lambda value: value < threshold, start, maximum, resolution)
    assert all(result == (value < threshold) for value, result in found.evaluations)
    assert len(found.evaluations) <= (math.log2(maximum / start) + 1
                                      + math.ceil(math.log2(maximum / resolution)))
    if threshold > maximum:
        assert found.passed == maximum and found.failed is None
        assert [value for value, _ in found.evaluations] == [1.0, 2.0, 4.0, 8.0, 16.0]
        return
    assert found.passed < threshold <= found.failed
    assert found.failed - found.passed <= resolution


def test_bisection_refuses_bad_arguments():
    for start, maximum, resolution in ((0.0, 1.0, 0.1), (2.0, 1.0, 0.1), (1.0, 2.0, 0.0)):
        with pytest.raises(ValueError):
            bisect_limit(lambda value: True, start, maximum, resolution)
    with pytest.raises(ValueError, match='phases'):
        StudySettings(phases=(1.0,))
    with pytest.raises(ValueError, match='impulse'):
        StudySettings(impulse_start_ns=20.0)


def test_default_settings_are_the_issues_cases():
    # The issue asks for u_t = 0 and 15 N, 0/2/5/10/20 ms of latency and 1/5/10 % drops.
    settings = StudySettings()
    assert settings.thrusts_n == (0.0, 15.0)
    assert settings.latencies_ms == (0.0, 2.0, 5.0, 10.0, 20.0)
    assert settings.drop_percent == (1.0, 5.0, 10.0)
    assert settings.hold_s == 20.0 and settings.push_duration_s == 0.1
    assert len(settings.phases) >= 2


def test_mems_noise_is_the_stated_datasheet_figures():
    # Independent arithmetic of MEMS_NOISE's docstring: density * sqrt(500 Hz), 14-bit quantisation.
    rate = 500.0
    assert MEMS_NOISE.gyro_std == pytest.approx(math.radians(0.014) * math.sqrt(rate))
    assert MEMS_NOISE.accel_std == pytest.approx(120e-6 * 9.80665 * math.sqrt(rate), rel=1e-3)
    step = 2 * math.pi / 16384
    assert MEMS_NOISE.encoder_std == pytest.approx(step / math.sqrt(12))
    assert MEMS_NOISE.encoder_velocity_std == pytest.approx(math.sqrt(2) * step / math.sqrt(12) * rate)
    np.testing.assert_allclose(np.abs(MEMS_NOISE.gyro_bias), math.radians(1.0))
    np.testing.assert_allclose(np.abs(MEMS_NOISE.accel_bias), 0.05 * 9.80665, rtol=1e-3)


@pytest.fixture(scope='module')
def reduced():
    return run_study(REDUCED)


def test_reduced_study_brackets_each_limit_with_real_runs(reduced):
    for case in reduced.push_cases:
        # Phase 0.25 of a stride (two steps) is half-way through the first step.
        assert case.step_fraction == pytest.approx(0.5, abs=0.1)
        recovered = dict(case.evaluations)
        if case.limit_ns > 0.0:
            assert recovered[case.limit_ns] and case.limit_run.survived
        if case.failed_ns is None:
            assert case.limit_ns == REDUCED.impulse_max_ns
            continue
        assert not recovered[case.failed_ns] and not case.failed_run.survived
        assert case.failed_ns - case.limit_ns <= REDUCED.impulse_resolution_ns
        # Deterministic: the failed push, run again on its own, fails again.
        force = (1 if case.direction[0] == '+' else -1) * AXES[case.axis] * case.failed_ns / 0.1
        rerun = push_run(case.thrust_n, force, case.push_start_s, REDUCED, case.thrust_in_qp)
        assert not rerun.run_summary.survived
    assert any(case.failed_ns is not None for case in reduced.push_cases), 'nothing was bracketed'


def test_reduced_study_json_has_the_issues_keys(reduced):
    data = reduced.as_json()
    assert set(data['push_limit_ns']) == {'sagittal_0', 'lateral_0'}
    assert set(data['push_worst_phase']) == {'sagittal_0', 'lateral_0'}
    # The thrust-in-the-QP push limits: the same keys, from the same bisection (start, maximum).
    assert set(data['push_limit_ns_thrust_qp']) == set(data['push_limit_ns'])
    assert all(0.0 <= value <= REDUCED.impulse_max_ns for value in data['push_limit_ns_thrust_qp'].values())
    assert sum(case['thrust_in_qp'] for case in data['push_cases']) == 2
    assert set(data['latency_survived']) == {'0', '10'}
    assert set(data['drop_survived']) == {'10'}
    assert isinstance(data['noise_survived'], bool)
    assert 'direct loop' in data['loop']
    for case in data['hold_cases']:
        assert {'survived', 'max_tilt_deg', 'drift_m'} <= set(case['run'])
    # The unfaulted hold is the plain stepping run: it survives and drops nothing.
    clean = next(case for case in reduced.hold_cases if case.kind == 'latency' and case.value == 0.0)
    assert clean.run.survived and not any(clean.dropped_commands.values())
    dropped = next(case for case in reduced.hold_cases if case.kind == 'drop')
    assert all(count > 0 for count in dropped.dropped_commands.values())
    assert 'push' in reduced.table() and 'latency 10 ms' in reduced.table()
    assert 'thrust QP' in reduced.table()
    without = replace(reduced, settings=replace(REDUCED, thrust_qp_pushes=False),
                      push_cases=[case for case in reduced.push_cases if not case.thrust_in_qp])
    assert without.as_json()['push_limit_ns_thrust_qp'] == {}


SMALL = replace(REDUCED, impulse_max_ns=2.0, recovery_s=0.3, hold_s=0.3, latencies_ms=(0.0,),
                drop_percent=(5.0,))
"""A smaller study still, to compare ways of running it."""


@pytest.fixture(scope='module')
def small_serial():
    return run_study(SMALL)


def test_figures_do_not_depend_on_the_worker_count(small_serial):
    parallel = run_study(SMALL, workers=2)
    first, second = small_serial.as_json(), parallel.as_json()
    for data in (first, second):
        del data['wall_time_s'], data['workers']
    assert first == second


@pytest.mark.parametrize('arguments, problem', [
    (['robustness', '--workers', '0'], 'must be >= 1'),
    (['robustness', '--json', '/no/such/folder/figures.json'], 'not a folder'),
    (['robustness', '--workers', '2', '--cluster', 'tcp://127.0.0.1:9'], 'with --cluster'),
])
def test_robustness_command_errors_are_one_line_and_exit_2(arguments, problem, capsys):
    try:
        code = cli.main(arguments)
    except SystemExit as exit_info:
        code = exit_info.code
    assert code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and problem in error[0], error


def test_robustness_command_has_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(['robustness', '--help'])
    assert exit_info.value.code == 0
    assert '--quick' in capsys.readouterr().out


def test_a_local_two_worker_cluster_gives_the_serial_figures(small_serial):
    # The bisections submit each next run as the previous one comes back, here to a Dask cluster of
    # two worker processes started by the test: the figures are those of a serial run.
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host='127.0.0.1') as cluster:
        clustered = run_study(SMALL, cluster=cluster.scheduler_address)
    first, second = small_serial.as_json(), clustered.as_json()
    assert second['workers'] == 2
    for data in (first, second):
        del data['wall_time_s'], data['workers']
    assert first == second


def test_an_unreachable_cluster_is_one_line_and_exit_2(monkeypatch, capsys):
    from harpy_bringup import pool
    monkeypatch.setattr(pool, 'CLUSTER_CONNECT_TIMEOUT_S', 2.0)
    assert cli.main(['robustness', '--quick', '--cluster', 'tcp://127.0.0.1:9']) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert 'cannot reach the Dask scheduler' in error[-1], error
