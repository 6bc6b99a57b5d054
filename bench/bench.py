"""The stack's speed table (``make bench``): physics, direct loop, node graph in lockstep and real time.

Every graph row is a real ``harpy run`` process (with ``--json``), so it measures what a user gets;
its rtf is the sim's own figure (sim seconds per wall second since tick 0, start-up excluded) and
its peak RSS comes from the kernel (``os.wait4``). Rows:

- physics: HarpyWorld alone, stepping with torque commands and the sensor read-out of every tick;
- direct loop: the four cores without ROS, with the per-stage cost per tick;
- the control loop in lockstep in-process (the control node with the sim inside, observation topics
  on), the same recording every topic (its cost against the mean of a lockstep run before it and one
  after it: the host's speed drifts by up to 2 x within minutes, and a drift between two rows then
  counts half), and multiprocess (the sim node, the control node over topics and the planner node
  over DDS, with each process's CPU per tick), also with ``--realtime-priority 50``;
- real time at rtf 1, in-process and multiprocess: 60 s stepping in place with a 1 N s push at
  t = 10 s; survived, late-tick fraction and command latency as the sim measured them. These runs
  give the control path ``harpy run``'s default real-time priority (SCHED_FIFO 50 where the system
  allows it); the multiprocess run is repeated on the normal scheduler (``--realtime-priority 0``),
  as a machine without an rtprio allowance runs it;
- real time as on the robot: the driver template (``harpy-driver-template``: the fake bus of a robot
  hanging in its harness, no physics) with the control node (``harpy-control``, hardware ``topics``),
  each the console script with its default parameter file (hardware defaults, wall time), both at
  SCHED_FIFO 50; the loop timing as the driver measured it (its /diagnostics), for as long as the
  real-time runs;
- where the time goes: each control node's callback time per tick of its own, split into its stages
  (:mod:`harpy_msgs_py.work_timing`, from the nodes' /diagnostics);
- real-time direct loop (bench/realtime_direct.py): the direct loop paced at 2 ms under SCHED_FIFO,
  compute p50 / p99 and late ticks; the cores before and after issue 30 (bench/cores_speed.py),
  replayed on the recorded calls, with the plan p99 (``plan_p99_ms``).

Prints one table with the targets of the real-time issue and writes ``bench/results/bench.json``.
``--quick`` shortens every run (for a smoke test of the script itself; the figures then mean less).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from harpy_bringup.bag_tools import bag_info
from harpy_bringup.direct_loop import STAGES, DirectLoopConfig, run_direct_loop
from harpy_bringup.graph import cpu_text, stop_processes
from harpy_driver_template.driver_node import DRIVER_NODE
from harpy_msgs_py.blas_threads import limit_blas_threads
from harpy_msgs_py.model import config_dir, load_model
from harpy_msgs_py.names import CONTROL_NODE
from harpy_msgs_py.node_main import DEFAULT_REALTIME_PRIORITY
from harpy_msgs_py.tick_timing import DeadlineLimits
from harpy_sim_node.world import HarpyWorld, SimConfig

import cores_speed
import realtime_direct

RESULTS = Path(__file__).resolve().parent / 'results' / 'bench.json'
HARPY = Path(sys.executable).parent / 'harpy'
CONTROL_RATE_HZ = 500.0
PUSH = '10:10,0:0.1'
"""1 N s along x at t = 10 s (10 N for 0.1 s)."""
HOST_LOOP_ITERATIONS = 300_000
TARGETS = {
    'lockstep_vs_direct': 0.8, 'rtf_multiprocess_lockstep': 1.0,
    'recording_cost': 0.10, 'late_tick_fraction': DeadlineLimits.late_tick_fraction,
    'command_latency_p99_ms': DeadlineLimits.command_latency_p99_ms, 'driver_latency_p99_ms': 1.0,
    'rss_peak_mb': 400.0,
}


def physics_rtf(sim_seconds: float) -> float:
    """Sim seconds per wall second of HarpyWorld stepping the standing robot with joint PD torques
    and reading the control sensors every tick (no ROS)."""
    model = load_model()
    world = HarpyWorld(model, SimConfig())
    try:
        target = np.array(model.standing_joint_positions)
        ticks = int(sim_seconds * CONTROL_RATE_HZ)
        start = time.perf_counter()
        for _ in range(ticks):
            joints = world.joint_states()
            world.imu()
            world.step(100.0 * (target - joints.position) - 2.0 * joints.velocity, np.zeros((2, 3)))
        return sim_seconds / (time.perf_counter() - start)
    finally:
        world.close()


def direct_loop(sim_seconds: float) -> dict:
    """The cores composed without ROS: rtf and the cost of each stage per tick (BLAS on one
    thread, as in the graph's processes)."""
    limit = limit_blas_threads(1)
    try:
        result = run_direct_loop(DirectLoopConfig(duration_s=sim_seconds))
    finally:
        limit.restore_original_limits()
    ticks = len(result.t)
    return {'rtf': result.rtf, 'survived': result.survived,
            'us_per_tick': {stage: result.stage_time_s[stage] * 1e6 / ticks for stage in STAGES}}


def harpy_run(arguments: list[str], scratch: Path, name: str) -> dict:
    """One ``harpy run`` process: its JSON summary plus peak RSS (MB) and wall time (s)."""
    summary = scratch / f'{name}.json'
    start = time.monotonic()
    process = subprocess.Popen([str(HARPY), 'run', *arguments, '--json', str(summary)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f'harpy run {" ".join(arguments)} exited with {process.returncode}')
    result = json.loads(summary.read_text())
    result['rss_peak_mb'] = usage.ru_maxrss / 1024.0
    result['wall_s'] = time.monotonic() - start
    return result


def observation_rate_hz(group: str) -> float:
    """The control node's default publish rate of an observation group (config/control_node.yaml)."""
    parameters = yaml.safe_load((config_dir() / 'control_node.yaml').read_text())['harpy_control']['ros__parameters']
    return min(float(parameters['publish'][f'{group}_hz']), CONTROL_RATE_HZ)


def host_loop_ms() -> float:
    """Wall time of a fixed pure-Python loop (the best of three), ms: a measure of how fast this host
    runs single-threaded Python at the moment. On a shared virtual machine it varies within minutes
    (on the 2-core bench machine, 2026-12-18, with nothing else running: up to 2.1 x between the
    fastest and the slowest of ten runs of a ten times longer loop), and every figure of the table
    scales with it; each graph row records it just before it starts."""
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        total = 0
        for value in range(HOST_LOOP_ITERATIONS):
            total += value * value
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def realtime_row(result: dict) -> dict:
    return {key: result.get(key) for key in ('survived', 'late_tick_fraction', 'command_latency_p50_ms',
                                             'command_latency_p99_ms', 'overruns', 'rtf')}


def driver_realtime(seconds: float) -> dict:
    """The control node in real time against the driver template (see the module docstring): the
    driver's loop timing over ``seconds`` of bus cycles once the controller answers (the cycles
    before the first command are left out, as the sim starts only when its subscribers are there),
    and the control node's fall and fallback counts."""
    bin_dir = Path(sys.executable).parent
    priority = ['-p', f'realtime_priority:={DEFAULT_REALTIME_PRIORITY}']

    def start(script: str, params: str, extra: list[str]) -> subprocess.Popen:
        return subprocess.Popen([str(bin_dir / script), '--ros-args', '--params-file', str(config_dir() / params),
                                 *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    reports: dict[str, list[dict[str, str]]] = {DRIVER_NODE: [], CONTROL_NODE: []}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = status.name.split(':')[0]
            if node in reports:
                reports[node].append({kv.key: kv.value for kv in status.values})

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    listener = Node('bench_driver_listener', context=context)
    listener.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    executor.add_node(listener)
    processes = [start('harpy-control', 'control_node.yaml', priority),
                 start('harpy-driver-template', 'driver_template.yaml', priority)]
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any(r['watchdog_joint'] == 'False' for r in reports[DRIVER_NODE]):
            executor.spin_once(timeout_sec=0.1)
        answered = [r for r in reports[DRIVER_NODE] if r['watchdog_joint'] == 'False']
        if not answered:
            raise RuntimeError('the controllers did not answer the driver template within 30 s')
        first = answered[0]
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        last = reports[DRIVER_NODE][-1]
    finally:
        stop_processes(processes)
        executor.shutdown()
        listener.destroy_node()
        context.try_shutdown()

    def late_ticks(report: dict[str, str]) -> float:
        return float(report['late_tick_fraction']) * int(report['ticks'])

    ticks = int(last['ticks']) - int(first['ticks'])
    leg = reports[CONTROL_NODE][-1] if reports[CONTROL_NODE] else {}

    def number(value: str | None) -> float | None:
        return None if value in (None, 'None') else float(value)
    return {'leg_controller_fallen': leg.get('fallen') == 'True',
            'late_tick_fraction': (late_ticks(last) - late_ticks(first)) / ticks if ticks else None,
            'command_latency_p50_ms': number(last.get('command_latency_p50_ms')),
            'command_latency_p99_ms': number(last.get('command_latency_p99_ms')),
            'overruns': int(last['overruns']) - int(first['overruns']), 'ticks': ticks,
            'leg_fallbacks': int(leg.get('fallbacks', 0))}


def measure(quick: bool) -> dict:
    lockstep_s, realtime_s = (3.0, 12.0) if quick else (20.0, 60.0)
    report: dict = {'machine': {'cpus': os.cpu_count(), 'python': platform.python_version()}}
    report['rtf_physics'] = physics_rtf(lockstep_s / 2)
    direct = direct_loop(lockstep_s)
    report['rtf_direct'] = direct['rtf']
    report['direct_us_per_tick'] = direct['us_per_tick']
    host_ms: dict[str, float] = {}

    def run(arguments: list[str], name: str) -> dict:
        host_ms[name] = host_loop_ms()
        return harpy_run(arguments, scratch, name)

    with tempfile.TemporaryDirectory() as folder:
        scratch = Path(folder)
        duration = ['--duration', f'{lockstep_s:g}']
        # The control loop and its observation topics, without the marker node (a viewer, drawing 30
        # times per sim second: 100-200 drawings per wall second at these speeds), then as harpy run
        # starts it, with the marker node in the process.
        loop_only = duration + ['--no-markers']
        lockstep = run(loop_only, 'lockstep')
        bag = scratch / 'bag'
        recording = run(loop_only + ['--record', str(bag)], 'recording')
        recorded_joint_states = bag_info(bag).topic('/joint_states').count
        lockstep_after = run(loop_only, 'lockstep_after_recording')
        lockstep_markers = run(duration, 'lockstep_with_markers')
        multiprocess = run(duration + ['--multiprocess'], 'multiprocess')
        multiprocess_fifo = run(duration + ['--multiprocess', '--realtime-priority', str(DEFAULT_REALTIME_PRIORITY)],
                                'multiprocess_fifo')
        realtime = ['--duration', f'{realtime_s:g}', '--realtime', '--push', PUSH]
        realtime_inprocess = run(realtime, 'realtime_inprocess')
        realtime_multiprocess = run(realtime + ['--multiprocess'], 'realtime_multiprocess')
        realtime_normal = run(realtime + ['--multiprocess', '--realtime-priority', '0'],
                              'realtime_multiprocess_normal_scheduler')
        host_ms['realtime_driver_template'] = host_loop_ms()
        realtime_driver = driver_realtime(realtime_s)
    host_ms['realtime_direct'] = host_loop_ms()
    report['realtime_direct'] = realtime_direct.measure(realtime_s)
    report['cores_speed'] = cores_speed.report(host_loop_ms, rounds=1 if quick else 3)
    report['plan_p99_ms'] = report['cores_speed']['current']['plan_p99_ms']
    host_ms['end'] = host_loop_ms()
    # /joint_states goes out at the control node's publish.sensors_hz, on the first tick of each period.
    ticks = int(round(lockstep_s * observation_rate_hz('sensors'))) + 1
    report.update({
        'rtf_graph_lockstep': lockstep['rtf'],
        'rtf_graph_recording': recording['rtf'],
        'rtf_graph_lockstep_after_recording': lockstep_after['rtf'],
        'rtf_graph_lockstep_with_markers': lockstep_markers['rtf'],
        'recording_cost': 1.0 - recording['rtf'] / (0.5 * (lockstep['rtf'] + lockstep_after['rtf'])),
        'recorded_joint_states': recorded_joint_states, 'published_joint_states': ticks,
        'rtf_multiprocess_lockstep': multiprocess['rtf'],
        'rtf_multiprocess_lockstep_fifo': multiprocess_fifo['rtf'],
        'realtime_inprocess': realtime_row(realtime_inprocess),
        'realtime_multiprocess': realtime_row(realtime_multiprocess),
        'realtime_multiprocess_normal_scheduler': realtime_row(realtime_normal),
        'realtime_driver_template': realtime_driver,
        'realtime_priority': DEFAULT_REALTIME_PRIORITY,
        'rss_peak_mb': max(lockstep['rss_peak_mb'], lockstep_markers['rss_peak_mb']),
        'graph_us_per_tick': lockstep['cpu_us_per_tick'],
        'multiprocess_us_per_tick': multiprocess['cpu_us_per_tick'],
        'realtime_multiprocess_us_per_tick': realtime_multiprocess['cpu_us_per_tick'],
        'graph_us_per_tick_by_thread': lockstep['cpu_threads_us_per_tick'],
        'multiprocess_us_per_tick_by_thread': multiprocess['cpu_threads_us_per_tick'],
        'realtime_multiprocess_us_per_tick_by_thread': realtime_multiprocess['cpu_threads_us_per_tick'],
        'graph_time_per_tick_us': lockstep.get('time_per_tick_us', {}),
        'realtime_inprocess_time_per_tick_us': realtime_inprocess.get('time_per_tick_us', {}),
        'realtime_multiprocess_time_per_tick_us': realtime_multiprocess.get('time_per_tick_us', {}),
        'lockstep_survived': all(run['survived'] for run in (lockstep, recording, lockstep_after, lockstep_markers,
                                                             multiprocess, multiprocess_fifo)),
        'durations_s': {'lockstep': lockstep_s, 'realtime': realtime_s},
        'host_loop_ms': host_ms,
    })
    return report


def _verdict(value: float | None, target: float, higher_is_better: bool) -> str:
    if value is None:
        return 'n/a'
    return 'met' if (value >= target if higher_is_better else value <= target) else 'MISSED'


def table(report: dict) -> str:
    def number(value, form='.2f'):
        return 'n/a' if value is None else format(value, form)
    lockstep_vs_direct = report['rtf_graph_lockstep'] / report['rtf_direct']
    rows = [
        ('physics alone (HarpyWorld + sensor read-out)', f'{report["rtf_physics"]:.2f} x real time', '', ''),
        ('direct loop (four cores, no ROS)', f'{report["rtf_direct"]:.2f} x real time', '', ''),
        ('control loop lockstep, in-process (sim inside)', f'{report["rtf_graph_lockstep"]:.2f} x real time', '', ''),
        ('  ... against the direct loop', f'{lockstep_vs_direct:.2f}', '>= 0.8',
         _verdict(lockstep_vs_direct, TARGETS['lockstep_vs_direct'], True)),
        ('  ... with the marker node in the process', f'{report["rtf_graph_lockstep_with_markers"]:.2f} x real time',
         '', ''),
        ('control loop lockstep, recording every topic', f'{report["rtf_graph_recording"]:.2f} x real time', '', ''),
        ('  ... lockstep again, after it', f'{report["rtf_graph_lockstep_after_recording"]:.2f} x real time', '', ''),
        ('  ... cost of recording (against both)', f'{100 * report["recording_cost"]:.1f} %', '<= 10 %',
         _verdict(report['recording_cost'], TARGETS['recording_cost'], False)),
        ('  ... /joint_states in the bag', f'{report["recorded_joint_states"]} of '
         f'{report["published_joint_states"]}', 'all',
         'met' if report['recorded_joint_states'] == report['published_joint_states'] else 'MISSED'),
        ('graph lockstep, multiprocess', f'{report["rtf_multiprocess_lockstep"]:.2f} x real time', '>= 1.0',
         _verdict(report['rtf_multiprocess_lockstep'], TARGETS['rtf_multiprocess_lockstep'], True)),
        ('  ... with --realtime-priority', f'{report["rtf_multiprocess_lockstep_fifo"]:.2f} x real time',
         '>= 1.0', _verdict(report['rtf_multiprocess_lockstep_fifo'], TARGETS['rtf_multiprocess_lockstep'], True)),
        ('peak RSS, in-process graph', f'{report["rss_peak_mb"]:.0f} MB', '< 400 MB',
         _verdict(report['rss_peak_mb'], TARGETS['rss_peak_mb'], False)),
    ]
    for key, label in (('realtime_inprocess', 'real time rtf 1, in-process'),
                       ('realtime_multiprocess', 'real time rtf 1, multiprocess'),
                       ('realtime_multiprocess_normal_scheduler', 'the same, normal scheduler'),
                       ('realtime_driver_template', 'real time, controllers + driver template')):
        row = report[key]
        if 'survived' in row:
            rows.append((f'{label}: survived', str(row['survived']), 'True',
                         'met' if row['survived'] else 'MISSED'))
        else:                          # the robot hangs in its harness: no fall to survive
            rows.append((label, f'{row["ticks"]} cycles', '', ''))
        rows.append(('  ... late tick fraction', number(row['late_tick_fraction'], '.4f'), '<= 0.005',
                     _verdict(row['late_tick_fraction'], TARGETS['late_tick_fraction'], False)))
        limit = TARGETS['driver_latency_p99_ms' if key == 'realtime_driver_template' else 'command_latency_p99_ms']
        rows.append(('  ... command latency p50 / p99',
                     f'{number(row["command_latency_p50_ms"], ".3f")} / '
                     f'{number(row["command_latency_p99_ms"], ".3f")} ms', f'p99 <= {limit:g} ms',
                     _verdict(row['command_latency_p99_ms'], limit, False)))
    width = max(len(row[0]) for row in rows) + 2
    lines = [f'{"benchmark":<{width}}{"result":>24}  {"target":>12}  verdict', '-' * (width + 47)]
    lines += [f'{name:<{width}}{value:>24}  {target:>12}  {verdict}' for name, value, target, verdict in rows]
    lines.append('')
    lines.append('CPU per tick, us: direct loop ' + ', '.join(
        f'{stage} {us:.0f}' for stage, us in report['direct_us_per_tick'].items()))
    for key, label in (('graph_us_per_tick', 'in-process graph'),
                       ('multiprocess_us_per_tick', 'multiprocess lockstep'),
                       ('realtime_multiprocess_us_per_tick', 'multiprocess real time')):
        lines.append(f'CPU per tick, us: {label} ' + cpu_text(report[key], report.get(f'{key}_by_thread', {})))
    for key, label in (('graph_time_per_tick_us', 'in-process lockstep'),
                       ('realtime_inprocess_time_per_tick_us', 'in-process real time'),
                       ('realtime_multiprocess_time_per_tick_us', 'multiprocess real time')):
        lines.append(f'callback time per tick, us (stages + = total): {label} ' + '; '.join(
            f'{node} ' + ' + '.join(f'{stage} {us:.0f}' for stage, us in stages.items() if stage != 'total')
            + f' = {stages.get("total", float("nan")):.0f}' for node, stages in sorted(report[key].items())))
    lines += ['', realtime_direct.table(report['realtime_direct']), cores_speed.table(report['cores_speed']), '']
    lines.append('CPU per tick (main, dds, other): of each process\'s main thread (executor and callbacks), '
                 'its Fast DDS threads (reception, events, discovery) and the rest (timer thread, BLAS, ended threads)')
    lines.append('callback time: wall time in each node\'s callbacks per tick of its own (a sim step, an '
                 'estimate, a command, a plan), split into inputs (decode, validate, pair), the core (or '
                 'physics) and the answer (or sensors: encode and publish)')
    lines.append(f'real time: the control loop (and the sim node, multiprocess) at SCHED_FIFO {report["realtime_priority"]} '
                 '(their logs say where the system refused it), except the normal-scheduler row; lockstep on '
                 'the normal scheduler, except the --realtime-priority row (the planner too)')
    lines.append('control node + driver template: the console scripts with their default parameter files '
                 '(wall time, best-effort sensors), the driver and the chain at SCHED_FIFO '
                 f'{report["realtime_priority"]}, the figures the driver measured from its first answered '
                 'cycle on (no physics: the fake bus of a robot hanging in its harness)')
    lines.append(f'host speed: a fixed {HOST_LOOP_ITERATIONS:,}-step Python loop took, ms, before ' + ', '.join(
        f'{name} {ms:.1f}' for name, ms in report['host_loop_ms'].items())
        + ' (the same loop on the same host varies up to 2 x; lower is faster)')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='short runs (smoke test of the script)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    report = measure(args.quick)
    print(table(report))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(report, indent=2))
    print(f'\nwritten {RESULTS}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
