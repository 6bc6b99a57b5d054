"""The worker pool: ROS domain leases, outcomes in case order whatever the number of workers,
failures reported without stopping the study, progress over the whole study, and a local Dask
cluster of two workers giving the same results as the serial run.

The case functions below are this module's own (the workers import them by name); their results
are fixed by their parameters, so a serial run is the reference for every parallel one.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS too, before a case limits it)

from harpy_bringup import pool
from harpy_bringup.pool import Case, PoolError, lease_domain, run_cases
from ros_helpers import blas_thread_counts


def seeded_case(params, domain_id):
    """A deterministic result of the case's seed, and what the worker saw of its ROS domain."""
    time.sleep(params.get('sleep_s', 0.0))
    values = np.random.default_rng(params['seed']).normal(size=5)
    return {'values': values, 'domain_id': domain_id, 'env_domain': os.environ.get('ROS_DOMAIN_ID'),
            'discovery': os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'), 'pid': os.getpid()}


def blas_threads_case(params, domain_id):
    """Thread counts of the BLAS libraries loaded in the worker, as the case sees them."""
    return list(blas_thread_counts())


def failing_case(params, domain_id):
    raise ValueError(f'case {params["seed"]} fails on purpose')


def cases(count: int, needs_graph: bool = False, sleep_s: float = 0.0) -> list[Case]:
    return [Case(f'seed_{seed}', 'test_pool:seeded_case', {'seed': seed, 'sleep_s': sleep_s}, needs_graph)
            for seed in range(count)]


def test_a_lease_holds_a_domain_of_its_own_and_restores_the_environment(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    with lease_domain() as first, lease_domain() as second:
        assert first != second and {first, second} <= set(pool.DOMAIN_IDS)
        assert os.environ['ROS_DOMAIN_ID'] == str(second)
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert os.environ['ROS_DOMAIN_ID'] == '7'
    with lease_domain((first,)) as again:      # released: free again
        assert again == first
        with pytest.raises(PoolError, match='no free ROS domain'):
            with lease_domain((first,)):
                pass


@pytest.mark.parametrize('workers', [1, 2, 3])
def test_outcomes_come_in_case_order_with_the_serial_values(workers):
    serial = [seeded_case(case.params, None)['values'] for case in cases(5)]
    reported = []
    outcomes = run_cases(cases(5), workers=workers,
                         progress=lambda done, failed, total, outcome: reported.append((done, failed, total)))
    assert [outcome.label for outcome in outcomes] == [f'seed_{seed}' for seed in range(5)]
    for outcome, values in zip(outcomes, serial):
        assert outcome.ok and outcome.ran_on.startswith('direct loop (no ROS)')
        np.testing.assert_array_equal(outcome.value['values'], values)
        assert outcome.value['domain_id'] is None
    assert reported == [(done, 0, 5) for done in range(1, 6)]
    # never more processes than workers (a fast worker may take several cases)
    assert 1 <= len({outcome.value['pid'] for outcome in outcomes}) <= workers


def test_graph_cases_run_at_once_on_different_domains_with_localhost_discovery():
    outcomes = run_cases(cases(2, needs_graph=True, sleep_s=1.0), workers=2)
    domains = [outcome.value['domain_id'] for outcome in outcomes]
    # The two cases overlap in time (1 s each, two workers), so their leases must differ.
    assert len(set(domains)) == 2 and set(domains) <= set(pool.DOMAIN_IDS)
    for outcome, domain in zip(outcomes, domains):
        assert outcome.value['env_domain'] == str(domain)
        assert outcome.value['discovery'] == 'LOCALHOST'
        assert f'graph, ROS domain {domain} (localhost only)' in outcome.ran_on


def test_a_failing_case_is_reported_and_the_others_finish():
    study = cases(3)
    study.insert(1, Case('broken', 'test_pool:failing_case', {'seed': 9}, False))
    reported = []
    outcomes = run_cases(study, workers=2, progress=lambda *args: reported.append(args[:3]))
    assert [outcome.ok for outcome in outcomes] == [True, False, True, True]
    assert outcomes[1].error == 'ValueError: case 9 fails on purpose'
    assert reported[-1] == (4, 1, 4)


def test_a_case_runs_blas_on_one_thread_and_the_worker_gets_its_threads_back():
    # As the graph's processes do (harpy_msgs_py.blas_threads): the study's other workers have the
    # other CPUs. Here in this process, then in a worker of its own.
    before = blas_threads_case({}, None)
    assert len(before) >= 2                                # numpy's and scipy's OpenBLAS
    outcome = pool.run_case(Case('blas', 'test_pool:blas_threads_case', {}, False))
    assert outcome.ok and outcome.value == [1] * len(before)
    assert blas_threads_case({}, None) == before
    (outcome,) = run_cases([Case('blas', 'test_pool:blas_threads_case', {}, False)], workers=1)
    assert outcome.ok and outcome.value == [1] * len(before), outcome


def test_bad_studies_are_refused():
    with pytest.raises(PoolError, match='workers must be >= 1'):
        run_cases(cases(2), workers=0)
    with pytest.raises(PoolError, match='unique'):
        run_cases(cases(1) + cases(1), workers=1)
    (outcome,) = run_cases([Case('nowhere', 'no_such_module_here', {}, False)], workers=1)
    assert not outcome.ok and 'module:function' in outcome.error
    assert run_cases([], workers=1) == []


def test_an_unreachable_cluster_is_a_pool_error(monkeypatch):
    monkeypatch.setattr(pool, 'CLUSTER_CONNECT_TIMEOUT_S', 2.0)
    with pytest.raises(PoolError, match='cannot reach the Dask scheduler'):
        run_cases(cases(1), cluster='tcp://127.0.0.1:9')


@pytest.fixture(scope='module')
def local_cluster():
    """A Dask cluster of two single-threaded worker processes on this machine."""
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host='127.0.0.1') as cluster:
        yield cluster.scheduler_address


def test_a_local_two_worker_cluster_gives_the_serial_results(local_cluster):
    serial = run_cases(cases(4, needs_graph=True), workers=1)
    clustered = run_cases(cases(4, needs_graph=True, sleep_s=0.5), cluster=local_cluster)
    assert [outcome.label for outcome in clustered] == [outcome.label for outcome in serial]
    for remote, local in zip(clustered, serial):
        assert remote.ok
        np.testing.assert_array_equal(remote.value['values'], local.value['values'])
        assert remote.value['env_domain'] == str(remote.value['domain_id'])
    # both cluster workers took cases
    assert len({outcome.value['pid'] for outcome in clustered}) == 2


def test_a_study_on_the_local_cluster_gives_the_serial_numbers(local_cluster, tmp_path):
    from harpy_bringup.studies import RunOptions, sweep_thrust
    from harpy_sim_node.pushes import Push
    push = Push(1.0, (10.0, 0.0, 0.0), 0.1)
    serial = sweep_thrust(tmp_path / 'serial', [0.0, 10.0], 2.0, push, options=RunOptions(backend='direct', workers=1))
    clustered = sweep_thrust(tmp_path / 'cluster', [0.0, 10.0], 2.0, push,
                             options=RunOptions(backend='direct', cluster=local_cluster))
    assert all(outcome.ok for outcome in clustered.outcomes) and len(clustered.rows) == 2
    # ThrustStats compare field by field; NaN (no sagittal fit) is not equal to itself, so compare reprs
    assert repr(clustered.rows) == repr(serial.rows)
