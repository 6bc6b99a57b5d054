"""Studies at scale and bags from any recorder (the targets of the studies-at-scale issue).

1. A thrust sweep of 8 cases (graph backend: real graph runs, each recorded and analysed from its
   bag; then the direct backend) at --workers 1 and --workers 2: wall time, speed-up, and whether
   the two runs give the same numbers (repr of every float). Target: >= 1.7 x at 2 workers.
2. A recorded 20 s `harpy run`, copied into sqlite3 storage by rosbags' Reader and Writer (not the
   project's code): `harpy bag info` must list the same topics and counts for both.

Prints tables and writes bench/results/studies_speed.json. Takes a few minutes on 2 cores; run it
on a quiet machine (it prints the load average first: parallel speed-up needs free cores).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harpy_bringup.bag_tools import bag_info
from harpy_bringup.pool import lease_domain
from harpy_bringup.studies import RunOptions, sweep_thrust
from harpy_sim_node.pushes import Push

RESULTS = Path(__file__).resolve().parent / 'results' / 'studies_speed.json'
THRUSTS = [0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5]
DURATION_S = 4.0
PUSH = Push(2.0, (10.0, 0.0, 0.0), 0.1)
TARGET_SPEED_UP = 1.7
RECORDED_RUN_S = 20.0


def timed_sweep(out_dir: Path, backend: str, workers: int):
    start = time.monotonic()
    result = sweep_thrust(out_dir, THRUSTS, DURATION_S, PUSH, options=RunOptions(backend=backend, workers=workers))
    return result, time.monotonic() - start


def study_rows(work: Path) -> list[dict]:
    rows = []
    for backend in ('graph', 'direct'):
        serial, serial_s = timed_sweep(work / f'{backend}_1', backend, 1)
        parallel, parallel_s = timed_sweep(work / f'{backend}_2', backend, 2)
        failed = [o.label for o in serial.outcomes + parallel.outcomes if not o.ok]
        rows.append({'backend': backend, 'cases': len(THRUSTS), 'workers_1_s': serial_s, 'workers_2_s': parallel_s,
                     'speed_up': serial_s / parallel_s, 'identical': repr(serial.rows) == repr(parallel.rows),
                     'failed': failed})
    return rows


def rosbags_copy(source: Path, target: Path) -> None:
    """Copy a bag into sqlite3 storage with rosbags' Reader and Writer."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    with Reader(source) as reader, Writer(target, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        copies = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                              offered_qos_profiles=c.ext.offered_qos_profiles)
                  for c in reader.connections}
        for connection, timestamp, data in reader.messages():
            writer.write(copies[connection.id], timestamp, data)


def bag_rows(work: Path) -> tuple[list[dict], dict]:
    mcap_bag, sqlite_bag = work / 'run_mcap', work / 'run_sqlite3'
    harpy = str(Path(sys.executable).parent / 'harpy')
    with lease_domain():        # a ROS domain of its own, localhost only (exported to the run)
        subprocess.run([harpy, 'run', '--duration', f'{RECORDED_RUN_S:g}', '--record', str(mcap_bag)], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rosbags_copy(mcap_bag, sqlite_bag)
    timings = {}
    infos = {}
    for name, path in (('mcap', mcap_bag), ('sqlite3', sqlite_bag)):
        start = time.monotonic()
        done = subprocess.run([harpy, 'bag', 'info', str(path)], capture_output=True, text=True, check=True)
        timings[name] = time.monotonic() - start
        infos[name] = bag_info(path)
        assert str(path) in done.stdout
    rows = []
    names = sorted({t.name for info in infos.values() for t in info.topics})
    for name in names:
        mcap_topic, sqlite_topic = infos['mcap'].topic(name), infos['sqlite3'].topic(name)
        rows.append({'topic': name, 'mcap': mcap_topic.count if mcap_topic else None,
                     'sqlite3': sqlite_topic.count if sqlite_topic else None,
                     'same': (mcap_topic and sqlite_topic and mcap_topic.count == sqlite_topic.count
                              and mcap_topic.type == sqlite_topic.type) or False})
    return rows, {'bag_info_s': timings, 'sim_duration_s': infos['mcap'].duration_s}


def main() -> int:
    load = os.getloadavg()[0]
    print(f'load average (1 min) {load:.2f} on {os.cpu_count()} cores'
          + ('  -- busy machine: the speed-up will be low' if load > 1.5 else ''))
    with tempfile.TemporaryDirectory(prefix='harpy_studies_bench_') as folder:
        work = Path(folder)
        studies = study_rows(work)
        print(f'\nthrust sweep, {len(THRUSTS)} cases of {DURATION_S:g} s each')
        print(f'{"backend":<8}{"workers 1 s":>12}{"workers 2 s":>12}{"speed-up":>10}{"target":>8}{"identical":>11}')
        for row in studies:
            print(f'{row["backend"]:<8}{row["workers_1_s"]:>12.1f}{row["workers_2_s"]:>12.1f}'
                  f'{row["speed_up"]:>9.2f}x{TARGET_SPEED_UP:>7.1f}x{str(row["identical"]):>11}'
                  + (f'  failed: {row["failed"]}' if row['failed'] else ''))
        topics, extra = bag_rows(work)
        print(f'\nharpy bag info, a {extra["sim_duration_s"]:.1f} s recorded run: MCAP (the recorder) and '
              'sqlite3 (copied by rosbags)')
        width = max(len(row['topic']) for row in topics)
        print(f'{"topic":<{width}}{"mcap":>8}{"sqlite3":>9}{"same":>6}')
        for row in topics:
            print(f'{row["topic"]:<{width}}{row["mcap"]:>8}{row["sqlite3"]:>9}{str(row["same"]):>6}')
        print(f'all topics and counts the same: {all(row["same"] for row in topics)}; bag info took '
              + ', '.join(f'{name} {seconds:.1f} s' for name, seconds in extra['bag_info_s'].items()))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({'load_average': load, 'studies': studies, 'bag_topics': topics, **extra},
                                  indent=2))
    print(f'\nwritten: {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
