"""Solve time of the stance QP (harpy_leg_control.stance_qp) per call, both thrust frames.

Two problem streams of TICKS calls each, 2 ms apart (the slew limit's dt):
- ``random``: every call an independent random feasible problem (slope 0-45 deg at a random heading,
  desired CoM acceleration ~ N(0, 1 m/s^2) per axis, desired moment ~ N(0, 0.5 N m), the stance
  leg's Jacobian at the standing pose +- 0.2 rad, the CoM within a few cm of its nominal place above
  the foot, the torso tilted up to 10 deg): the warm start helps little, the worst case;
- ``ticks``: the same quantities as slow random walks, as consecutive control ticks see them.
Each call is timed around the whole solve (checks, matrices, OSQP update and solve, result), in wall
time (perf_counter) and in the thread's CPU time (thread_time: without the time other processes
on a shared machine take the core away). The accuracy column is the largest force or thrust
difference (N) from the same problem solved at tolerance 1e-9. Prints a table and writes
bench/results/stance_qp_speed.json as rows {"frame", "stream", "median_ms", "p99_ms",
"cpu_median_ms", "cpu_p99_ms", "iterations_p99", "force_error_p99_n", "not_solved"}.
Target: p99 0.3 ms. On a shared machine run it as `chrt -f 50 .venv/bin/python bench/stance_qp_speed.py`
(as the control loop runs): on the normal scheduler other processes' time slices (about 4 ms) land
in the wall p99.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from harpy_leg_control.kinematics import foot_position_and_jacobian
from harpy_cp_planner.condensed_qp import SolverSettings
from harpy_leg_control.stance_qp import StanceQP
from harpy_msgs_py.model import load_model
from harpy_msgs_py.spatial import rot_x, rot_y
from harpy_msgs_py.terrain import SlopeTerrain

TICKS = 5000
WARM_UP = 100
TICK_S = 0.002
TARGET_P99_MS = 0.3
RESULTS = Path(__file__).resolve().parent / 'results' / 'stance_qp_speed.json'


def problem(model, draws: np.ndarray) -> dict:
    """One stance problem from 16 standard-normal draws (the QP's solve arguments)."""
    slope = 22.5 + 22.5 * math.tanh(draws[0])                      # 0..45 deg
    terrain = SlopeTerrain(slope, 180.0 * math.tanh(draws[1]))
    q = model.standing_joint_positions[:3] + 0.2 * np.tanh(draws[2:5])
    foot_base, jacobian_q = foot_position_and_jacobian(model, 0, q)
    rotation = rot_x(math.radians(10.0) * math.tanh(draws[5])) @ rot_y(math.radians(10.0) * math.tanh(draws[6]))
    com_base = np.array([0.0, 0.0, -0.03]) + 0.03 * np.tanh(draws[7:10])
    return dict(accel=draws[10:13], moment=0.5 * draws[13:16],
                foot_lever=rotation @ (foot_base - com_base),
                thruster_levers=(rotation @ (model.thruster_mount - com_base).T).T,
                normal=terrain.slope_normal(), jacobian=-(rotation @ jacobian_q), dt=TICK_S,
                torso_z=rotation[:, 2])


def draws(stream: str, rng: np.random.Generator) -> np.ndarray:
    """(TICKS, 16) draws: independent (``random``) or a random walk (``ticks``)."""
    if stream == 'random':
        return rng.standard_normal((TICKS, 16))
    return np.cumsum(0.01 * rng.standard_normal((TICKS, 16)), axis=0) + rng.standard_normal(16)


def run(model, stream: str) -> dict:
    """Time TICKS solves of one stream (wall and thread CPU time); every 10th is also solved at
    tolerance 1e-9 from the same previous thrust, for the accuracy column. The results table row."""
    qp = StanceQP(model)
    reference = StanceQP(model, settings=SolverSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000))
    problems = [problem(model, row) for row in draws(stream, np.random.default_rng(7))]
    wall, cpu, iterations = np.empty(TICKS), np.empty(TICKS), np.empty(TICKS)
    errors, not_solved, previous = [], 0, np.zeros((2, 3))
    for index, arguments in enumerate(problems):
        start, start_cpu = time.perf_counter(), time.thread_time()
        result = qp.solve(**arguments)
        wall[index], cpu[index] = time.perf_counter() - start, time.thread_time() - start_cpu
        iterations[index] = result.iterations
        not_solved += result.status != 'solved'
        if index % 10 == 0:
            reference.reset(previous)
            exact = reference.solve(**arguments)
            errors.append(max(np.abs(result.force - exact.force).max(), np.abs(result.thrust - exact.thrust).max()))
        previous = result.thrust
    wall, cpu = wall[WARM_UP:] * 1e3, cpu[WARM_UP:] * 1e3
    return {'frame': model.thrust_frame, 'stream': stream, 'median_ms': float(np.median(wall)),
            'p99_ms': float(np.percentile(wall, 99)), 'cpu_median_ms': float(np.median(cpu)),
            'cpu_p99_ms': float(np.percentile(cpu, 99)),
            'iterations_p99': float(np.percentile(iterations[WARM_UP:], 99)),
            'force_error_p99_n': float(np.percentile(errors, 99)), 'not_solved': not_solved}


def main() -> int:
    model = load_model()
    rows = [run(dataclasses.replace(model, thrust_frame=frame), stream)
            for frame in ('world', 'body') for stream in ('random', 'ticks')]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(rows, indent=2) + '\n')
    print(f'{"frame":>6} {"stream":>7} {"wall p50":>9} {"wall p99":>9} {"cpu p50":>8} {"cpu p99":>8} '
          f'{"iter p99":>9} {"error p99 N":>12} {"not solved":>11}')
    for row in rows:
        print(f'{row["frame"]:>6} {row["stream"]:>7} {row["median_ms"]:>9.4f} {row["p99_ms"]:>9.4f} '
              f'{row["cpu_median_ms"]:>8.4f} {row["cpu_p99_ms"]:>8.4f} {row["iterations_p99"]:>9.0f} '
              f'{row["force_error_p99_n"]:>12.2e} {row["not_solved"]:>11d}')
    for clock, key in (('wall', 'p99_ms'), ('cpu', 'cpu_p99_ms')):
        missed = [row for row in rows if row[key] > TARGET_P99_MS]
        print(f'target p99 {TARGET_P99_MS} ms ({clock}): ' + ('met' if not missed else
              'missed by ' + ', '.join(f'{r["frame"]}/{r["stream"]}' for r in missed)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
