"""Benchmark: the in-process lockstep graph on each executor, and with the recorder.

Prints a table of simulated seconds per wall second and writes bench/results/graph_speed.json.
The graph script uses the faster executor that is correct (same trajectory as the direct loop).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from harpy_bringup.graph import GraphOptions, run_graph

DURATION_S = 5.0
RESULTS = Path(__file__).resolve().parent / 'results' / 'graph_speed.json'


def main() -> None:
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    domain = 150 + os.getpid() % 50
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for executor in ('single', 'events'):
            for record in (False, True):
                bag = Path(scratch) / f'{executor}_{record}' if record else None
                result = run_graph(GraphOptions(duration_s=DURATION_S, executor=executor, record_dir=bag),
                                   domain_id=domain)
                rows.append({'executor': executor, 'record': record,
                             'sim_s_per_wall_s': result.summary.duration_s / result.wall_time_s,
                             'ticks_per_wall_s': result.summary.duration_s * 500.0 / result.wall_time_s,
                             'survived': result.summary.survived,
                             'final_position': result.positions[-1].tolist()})
    print(f'{"executor":<10}{"record":<8}{"sim s / wall s":>16}{"ticks / s":>12}{"survived":>10}')
    for row in rows:
        print(f'{row["executor"]:<10}{str(row["record"]):<8}{row["sim_s_per_wall_s"]:>16.2f}'
              f'{row["ticks_per_wall_s"]:>12.0f}{str(row["survived"]):>10}')
    same = len({tuple(row['final_position']) for row in rows}) == 1
    print(f'identical final base position on every configuration: {same}')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({'duration_s': DURATION_S, 'rows': rows, 'identical': same}, indent=2))


if __name__ == '__main__':
    main()
