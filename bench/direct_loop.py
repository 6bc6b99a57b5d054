"""Speed of the direct loop (HarpyWorld -> StateEstimator -> FootstepPlanner -> LegController, no ROS).

Runs 20 s of sim time of stepping in place at u_t = 0 N with the QP on and the estimator in the loop
(the test suite's main case), and reports simulated seconds per wall second (rtf), the outcome from
ground truth (survived, max tilt, max |height - z0|, max horizontal drift) and the share of the loop's
time spent in physics (stepping and sensor reads), estimator, planner and leg controller, plus the
mean cost per tick of each ("other": the loop's own recording of ground truth and results).
Prints a table and writes bench/results/direct_loop.json.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

from harpy_bringup.direct_loop import STAGES, DirectLoopConfig, run_direct_loop

DURATION_S = 20.0
RESULTS = Path(__file__).resolve().parent / 'results' / 'direct_loop.json'


def main() -> int:
    result = run_direct_loop(DirectLoopConfig(duration_s=DURATION_S, thrust_n=0.0, use_qp=True))
    summary = result.summary()
    ticks = len(result.t)
    report = {
        'rtf': summary['rtf'], 'survived': summary['survived'], 'max_tilt_deg': summary['max_tilt_deg'],
        'height_error_max_m': summary['height_error_max_m'], 'drift_m': summary['drift_m'],
        'sim_time_s': ticks / 500.0, 'wall_time_s': result.wall_time_s, 'ticks': ticks,
        'time_share': summary['time_share'],
        'per_tick_us': {**{stage: result.stage_time_s[stage] / ticks * 1e6 for stage in STAGES},
                        'other': (result.wall_time_s - sum(result.stage_time_s.values())) / ticks * 1e6},
        'machine': platform.processor() or platform.machine(),
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(report, indent=2) + '\n')

    print(f'direct loop, stepping in place {DURATION_S:.0f} s at 0 N, QP on, estimator in the loop')
    print(f'{"rtf":>22}: {report["rtf"]:.2f} (sim s per wall s)')
    for key in ('survived', 'max_tilt_deg', 'height_error_max_m', 'drift_m'):
        value = report[key]
        print(f'{key:>22}: {value:.4f}' if isinstance(value, float) else f'{key:>22}: {value}')
    print(f'\n{"stage":>16} {"share":>7} {"us/tick":>9}')
    for stage in STAGES + ('other',):
        print(f'{stage:>16} {report["time_share"][stage]:>6.1%} {report["per_tick_us"][stage]:>9.1f}')
    return 0 if report['survived'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
