"""Speed of the cores, before and after issue 30, on the same machine in the same run.

Each core (StateEstimator.update, FootstepPlanner.plan, LegController.update) is replayed on the
recorded direct-loop calls of tests/data/core_recordings.npz (tests/core_recording.py: walking with a
push, thrust in the QP, thrusters on the torso with the slip gate and latency, a planner outage),
the arguments built beforehand so that only the core's own call is timed, after one untimed replay
(start-up: loading the compiled kernels from their cache, first-call allocations). The reference is the code
the recordings were made from (the commit that last wrote them, ``--reference`` to choose another):
its src/ tree is taken from git into a temporary folder and run by a child process with it first on
the path; the current tree by another. The two alternate ``--rounds`` times (the host's speed drifts
by up to 2 x within minutes), each round preceded by the host-speed loop of bench.py, and each core's
figure is the median over the rounds of the round's median per call.

Reports, per core and code: us per call and per control tick (the planner runs on every second tick:
its calls times their cost over the ticks), and the planner's p99 per plan in ms (the whole plan,
footstep and QP, over every recorded plan). Prints a table and writes bench/results/cores_speed.json.
``report(...)`` returns the figures for bench.py.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / 'bench' / 'results' / 'cores_speed.json'
PACKAGES = ('harpy_msgs_py', 'harpy_sim_node', 'harpy_cp_planner', 'harpy_leg_control', 'harpy_bringup')
CORES = ('estimator', 'planner', 'leg_controller')
REPETITIONS = 5
"""Replays of every scenario per round and core (the round's figure: the median call time over them)."""


def _recorded_commit() -> str:
    """The commit that last wrote the recordings: the code they were made from."""
    return subprocess.run(['git', 'log', '-1', '--format=%H', '--', 'tests/data/core_recordings.npz'], cwd=ROOT,
                          check=True, capture_output=True, text=True).stdout.strip()


def _export_tree(commit: str, folder: Path) -> Path:
    """src/ and config/ of ``commit`` under ``folder`` (git archive); the src/ folder."""
    archive = subprocess.run(['git', 'archive', commit, 'src', 'config'], cwd=ROOT, check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(folder, filter='data')
    return folder / 'src'


def time_cores(repetitions: int) -> dict:
    """In this process (whatever harpy code is first on the path): per core, the call times (s) of
    ``repetitions`` replays of every scenario, and the number of control ticks replayed."""
    sys.path.insert(0, str(ROOT / 'tests'))
    from core_recording import _CALLS, RECORDINGS, SCENARIOS, build_cores, scenario_arrays
    from harpy_msgs_py.blas_threads import limit_blas_threads
    from harpy_msgs_py.model import load_model, with_thrust_frame
    limit_blas_threads(1)
    with np.load(RECORDINGS) as data:
        recordings = {key: data[key] for key in data.files}
    times = {core: [] for core in CORES}
    plan_times: dict[str, list[float]] = {}
    ticks = 0
    for name, (config, _) in SCENARIOS.items():
        arrays = scenario_arrays(recordings, name)
        model = with_thrust_frame(load_model(), config.thrust_frame)
        ticks += len(arrays['estimator/in/imu.stamp_ns']) * repetitions
        for core in CORES:
            _, _, call, _ = _CALLS[core]
            prefix = f'{core}/in/'
            inputs = {key[len(prefix):]: value for key, value in arrays.items() if key.startswith(prefix)}
            rows = [{key: value[index] for key, value in inputs.items()}
                    for index in range(len(next(iter(inputs.values()))))]
            _replay_times(build_cores(config, model)[core], call, rows)     # warm-up: caches, compiled kernels
            for _ in range(repetitions):
                elapsed = _replay_times(build_cores(config, model)[core], call, rows)
                times[core].extend(elapsed)
                if core == 'planner':
                    plan_times.setdefault(name, []).extend(elapsed)
    return {'times_s': times, 'ticks': ticks, 'plan_times_s': plan_times}


def _replay_times(instance, call, rows: list[dict]) -> list[float]:
    """Wall time (s) of each recorded call on ``instance``, its arguments built before the clock
    starts: ``call`` builds them from a row and calls, so the row's core method is swapped for a
    timer around the real one."""
    method_name = 'plan' if hasattr(instance, 'plan') else 'update'
    method = getattr(instance, method_name)
    clock = time.perf_counter
    elapsed: list[float] = []

    def timed(*args, **kwargs):
        start = clock()
        result = method(*args, **kwargs)
        elapsed.append(clock() - start)
        return result
    setattr(instance, method_name, timed)
    for row in rows:
        call(instance, row)
    return elapsed


def _child(source: Path | None, repetitions: int) -> dict:
    """:func:`time_cores` in a fresh process on the tree ``source`` (None: the installed one)."""
    env = dict(os.environ)
    if source is not None:
        env['PYTHONPATH'] = os.pathsep.join([*(str(source / package) for package in PACKAGES),
                                             env.get('PYTHONPATH', '')])
    output = subprocess.run([sys.executable, __file__, '--child', str(repetitions)], env=env, check=True,
                            capture_output=True, text=True).stdout
    return json.loads(output.splitlines()[-1])


def _summary(result: dict) -> dict:
    times, ticks = result['times_s'], result['ticks']
    calls = {core: np.array(values) for core, values in times.items()}
    return {'us_per_call': {core: float(np.median(values) * 1e6) for core, values in calls.items()},
            'us_per_tick': {core: float(values.sum() / ticks * 1e6) for core, values in calls.items()},
            'plan_p99_ms': float(np.percentile(calls['planner'], 99) * 1e3),
            'plan_p99_ms_by_scenario': {name: float(np.percentile(values, 99) * 1e3)
                                        for name, values in result['plan_times_s'].items()}}


def report(host_loop_ms: Callable[[], float], rounds: int = 3, reference: str | None = None) -> dict:
    """Reference and current code, alternating ``rounds`` times: per code the medians over the rounds
    of us per call, us per tick and the plan p99 (ms), and ``host_loop_ms()`` (bench.py's host
    speed, ms) before each run."""
    reference = reference or _recorded_commit()
    runs: dict[str, list[dict]] = {'reference': [], 'current': []}
    host: list[float] = []
    with tempfile.TemporaryDirectory() as folder:
        tree = _export_tree(reference, Path(folder))
        for _ in range(rounds):
            for code, source in (('reference', tree), ('current', None)):
                host.append(host_loop_ms())
                runs[code].append(_summary(_child(source, REPETITIONS)))
    result: dict = {'reference_commit': reference, 'rounds': rounds, 'host_loop_ms': host}
    for code, summaries in runs.items():
        result[code] = {
            'us_per_call': {core: float(np.median([s['us_per_call'][core] for s in summaries])) for core in CORES},
            'us_per_tick': {core: float(np.median([s['us_per_tick'][core] for s in summaries])) for core in CORES},
            'plan_p99_ms': float(np.median([s['plan_p99_ms'] for s in summaries])),
            'plan_p99_ms_by_scenario': {name: float(np.median([s['plan_p99_ms_by_scenario'][name] for s in summaries]))
                                        for name in summaries[0]['plan_p99_ms_by_scenario']}}
    return result


def table(result: dict) -> str:
    """The report of :func:`report` as printed lines."""
    lines = [f'cores replayed on the recordings, reference {result["reference_commit"][:10]} against the current '
             f'tree, {result["rounds"]} alternating rounds (medians)',
             f'{"core":<16}' + ''.join(f'{title:>12}' for title in ('ref us/call', 'now us/call', 'ref us/tick',
                                                                    'now us/tick')) + f'{"speed-up":>10}']
    reference, current = result['reference'], result['current']
    for core in CORES:
        before, after = reference['us_per_tick'][core], current['us_per_tick'][core]
        lines.append(f'{core:<16}{reference["us_per_call"][core]:>12.1f}{current["us_per_call"][core]:>12.1f}'
                     f'{before:>12.1f}{after:>12.1f}{before / after:>9.2f}x')
    lines.append(f'plan p99 (whole plan), ms: reference {reference["plan_p99_ms"]:.3f}, '
                 f'current {current["plan_p99_ms"]:.3f} (target <= 0.3); per scenario, reference / current: '
                 + ', '.join(f'{name} {value:.3f} / {current["plan_p99_ms_by_scenario"][name]:.3f}'
                             for name, value in reference['plan_p99_ms_by_scenario'].items()))
    lines.append('host speed: bench.py\'s fixed Python loop before each run, ms: '
                 + ', '.join(f'{value:.1f}' for value in result['host_loop_ms']))
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print and write the report (or, with --child, time this process's cores for the parent)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--child', type=int, metavar='REPETITIONS', help=argparse.SUPPRESS)
    parser.add_argument('--rounds', type=int, default=3, help='alternating rounds of reference and current')
    parser.add_argument('--reference', help='git revision of the reference code (default: the recordings\')')
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(time_cores(args.child)))
        return 0
    from bench import host_loop_ms
    result = report(host_loop_ms, args.rounds, args.reference)
    print(table(result))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + '\n')
    print(f'\nwritten {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    raise SystemExit(main())
