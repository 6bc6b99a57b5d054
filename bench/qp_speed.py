"""Solve time of the condensed capture-point QP: warm-started OSQP vs the unconstrained closed form.

For horizons N = 10, 20, 50 the QP is solved along a 2 ms-tick state trajectory like stepping in
place (the lateral capture point swinging at the step frequency, a slow sagittal drift, seeded
noise), as the planner does every control tick. Each call is timed with perf_counter around the
whole per-tick work (linear term, OSQP update and solve, result). Prints a table, writes
bench/results/qp_speed.json as rows {"horizon", "solver", "median_ms", "p99_ms"}.
Target: OSQP p99 under 0.5 ms at N = 20.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from harpy_cp_planner import vlip
from harpy_cp_planner.condensed_qp import CondensedQP
from harpy_msgs_py.model import load_model

HORIZONS = (10, 20, 50)
TICKS = 5000
WARM_UP = 200
TICK_S = 0.002
TARGET_HORIZON, TARGET_P99_MS = 20, 0.5
RESULTS = Path(__file__).resolve().parent / 'results' / 'qp_speed.json'


def trajectory(omega: float, ticks: int) -> np.ndarray:
    """States x_0 (ticks, 4) of a stepping-in-place-like motion, m."""
    rng = np.random.default_rng(0)
    time_s = np.arange(ticks) * TICK_S
    stride = 2.0 * math.pi / 0.5                          # one left-right cycle = two 0.25 s steps
    states = np.column_stack([0.02 * np.sin(0.3 * time_s), 0.01 * np.sin(stride * time_s),
                              0.01 * np.cos(0.3 * time_s), 0.05 * np.cos(stride * time_s)])
    return states + rng.normal(scale=0.002 / omega, size=states.shape)


def timed(function, states: np.ndarray) -> np.ndarray:
    times = np.empty(len(states))
    for index, state in enumerate(states):
        start = time.perf_counter()
        function(state)
        times[index] = time.perf_counter() - start
    return times[WARM_UP:] * 1e3


def main() -> int:
    model = load_model()
    omega = vlip.omega(15.0, model.total_mass, model.nominal_height)
    states = trajectory(omega, TICKS)
    rows, failures = [], 0
    for horizon in HORIZONS:
        qp = CondensedQP(omega, horizon=horizon)
        statuses = []

        def osqp_solve(state, qp=qp, statuses=statuses):
            statuses.append(qp.solve(state).status)

        for solver, function in (('osqp', osqp_solve), ('closed_form', qp.solve_unconstrained)):
            times = timed(function, states)
            rows.append({'horizon': horizon, 'solver': solver, 'median_ms': float(np.median(times)),
                         'p99_ms': float(np.percentile(times, 99))})
        failures += sum(status != 'solved' for status in statuses)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(rows, indent=2) + '\n')

    by_key = {(row['horizon'], row['solver']): row for row in rows}
    print(f'{"N":>4} {"solver":>12} {"median ms":>10} {"p99 ms":>9}')
    for row in rows:
        print(f'{row["horizon"]:>4} {row["solver"]:>12} {row["median_ms"]:>10.4f} {row["p99_ms"]:>9.4f}')
    print()
    for horizon in HORIZONS:
        osqp_row, closed = by_key[(horizon, 'osqp')], by_key[(horizon, 'closed_form')]
        median_ratio = osqp_row['median_ms'] / closed['median_ms']
        p99_ratio = osqp_row['p99_ms'] / closed['p99_ms']
        print(f'N = {horizon}: OSQP / closed form = {median_ratio:.1f}x (median), {p99_ratio:.1f}x (p99)')
    target = by_key[(TARGET_HORIZON, 'osqp')]['p99_ms']
    verdict = 'met' if target < TARGET_P99_MS else 'MISSED'
    print(f'target OSQP p99 < {TARGET_P99_MS} ms at N = {TARGET_HORIZON}: {target:.4f} ms, {verdict}; '
          f'non-solved OSQP statuses: {failures}; results: {RESULTS}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
