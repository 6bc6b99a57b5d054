"""The direct loop in real time: HarpyWorld and the four cores (no ROS) paced to the wall clock.

Every control tick k is released at t_0 + k P (P = 2 ms, the 500 Hz control rate; a fixed schedule,
so a late tick does not move the later ones) and runs one lockstep tick of the direct loop
(:class:`harpy_bringup.direct_loop._Loop`: sensors, estimator, planner, leg controller, command
gate, physics step). Its compute time is the wall time of that tick; it is late when its answer
(the end of the tick) comes after the next release, t_0 + (k + 1) P. The process runs under
SCHED_FIFO (``--priority``, 50 as ``harpy run``'s real-time default; where the system refuses it, a
warning and the normal scheduler), and the garbage collector is frozen after start-up (a collection
then, ``gc.freeze()``: the objects of start-up are never scanned again) so that a collection of
the start-up heap does not land in a tick.

Start-up (unpaced, not counted): the first STARTUP_TICKS ticks. The run steps in place for
``--duration`` s (60) in all with bench.py's push (1 N s along x at 10 s) and
reports compute p50 and p99 (ms), the late-tick fraction, the worst tick and whether the robot
stayed up. ``python bench/realtime_direct.py`` prints them and writes bench/results/realtime_direct.json;
bench.py calls :func:`measure`.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from harpy_bringup.direct_loop import DirectLoopConfig, _Loop
from harpy_bringup.metrics import has_fallen
from harpy_msgs_py.blas_threads import limit_blas_threads
from harpy_msgs_py.model import load_model, with_thrust_frame
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import HarpyWorld, SimConfig

RESULTS = Path(__file__).resolve().parent / 'results' / 'realtime_direct.json'
PERIOD_S = 0.002
PUSH = Push(10.0, (10.0, 0.0, 0.0), 0.1)
"""bench.py's real-time push: 1 N s along x at t = 10 s."""
DEFAULT_PRIORITY = 50
STARTUP_TICKS = 10
"""Ticks run unpaced before the clock starts: the cores' first calls load their compiled kernels
from the disk cache (the estimator's Kalman update, first called on the second tick, took 33 ms)."""
TARGETS = {'compute_p99_ms': 1.0, 'late_tick_fraction': 0.001}


def _realtime_scheduler(priority: int) -> bool:
    """This process under SCHED_FIFO at ``priority``; False (with a warning) where refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (AttributeError, OSError) as error:
        warnings.warn(f'SCHED_FIFO {priority} refused ({error}): running on the normal scheduler', stacklevel=2)
        return False


def _paced_ticks(loop: _Loop, ticks: int, height: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Run ``ticks`` ticks released every PERIOD_S; per tick its compute time and its lateness
    (end minus the next release), s, and whether the robot stayed up."""
    compute, lateness = np.empty(ticks), np.empty(ticks)
    clock, sleep = time.perf_counter, time.sleep
    start = clock()
    survived = True
    for k in range(ticks):
        release = start + k * PERIOD_S
        wait = release - clock()
        if wait > 0.0:
            sleep(wait)
        begin = clock()
        tick = loop.tick()
        end = clock()
        compute[k], lateness[k] = end - begin, end - (release + PERIOD_S)
        if has_fallen(math.degrees(tick.tilt_rad), tick.truth.position[2], height):
            survived = False
            return compute[:k + 1], lateness[:k + 1], survived
    return compute, lateness, survived


def measure(duration_s: float = 60.0, priority: int = DEFAULT_PRIORITY) -> dict:
    """The real-time direct loop for ``duration_s`` s of wall (= sim) time (see the module docstring)."""
    config = DirectLoopConfig(duration_s=duration_s, pushes=(PUSH,))
    model = with_thrust_frame(load_model(), config.thrust_frame)
    limit = limit_blas_threads(1)
    world = HarpyWorld(model, SimConfig(physics_rate_hz=config.physics_rate_hz,
                                        control_rate_hz=config.control_rate_hz, gui=False, pushes=config.pushes))
    previous_policy, previous_param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        loop = _Loop(config, model, world)
        for _ in range(STARTUP_TICKS):            # start-up, unpaced: first plans and updates
            loop.tick()
        fifo = _realtime_scheduler(priority) if priority > 0 else False
        gc.collect()
        gc.freeze()
        compute, lateness, survived = _paced_ticks(loop, int(round(duration_s / PERIOD_S)) - STARTUP_TICKS,
                                                   loop.controller.height)
    finally:
        gc.unfreeze()
        os.sched_setscheduler(0, previous_policy, previous_param)
        world.close()
        limit.restore_original_limits()
    return {'survived': survived, 'ticks': int(compute.size), 'sched_fifo': fifo, 'priority': priority if fifo else 0,
            'compute_p50_ms': float(np.percentile(compute, 50) * 1e3),
            'compute_p99_ms': float(np.percentile(compute, 99) * 1e3),
            'compute_max_ms': float(compute.max() * 1e3),
            'late_tick_fraction': float(np.mean(lateness > 0.0)), 'duration_s': duration_s}


def table(result: dict) -> str:
    """The result of :func:`measure` as printed lines, with the targets' verdicts."""
    verdict = {key: 'met' if result[key] <= target else 'MISSED' for key, target in TARGETS.items()}
    return '\n'.join([
        f'real-time direct loop, {result["ticks"]} ticks of {PERIOD_S * 1e3:g} ms '
        f'({"SCHED_FIFO " + str(result["priority"]) if result["sched_fifo"] else "normal scheduler"}), '
        f'survived {result["survived"]}',
        f'  compute p50 / p99 / max: {result["compute_p50_ms"]:.3f} / {result["compute_p99_ms"]:.3f} / '
        f'{result["compute_max_ms"]:.3f} ms (p99 target <= 1.0: {verdict["compute_p99_ms"]})',
        f'  late tick fraction: {result["late_tick_fraction"]:.5f} (target <= 0.001: {verdict["late_tick_fraction"]})'])


def main(argv: list[str] | None = None) -> int:
    """Run, print and write the result; exit status 1 if the robot fell."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=60.0, help='wall seconds (60)')
    parser.add_argument('--priority', type=int, default=DEFAULT_PRIORITY, help='SCHED_FIFO priority (0: none)')
    args = parser.parse_args(argv)
    result = measure(args.duration, args.priority)
    print(table(result))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + '\n')
    print(f'written {RESULTS}')
    return 0 if result['survived'] else 1


if __name__ == '__main__':
    sys.exit(main())
