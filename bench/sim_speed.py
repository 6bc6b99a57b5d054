"""Benchmark: physics steps per wall second of HarpyWorld alone (no ROS), with torque and thrust
commands every control tick and sensor read-out, for the robot standing on the ground.

The robot is held up as in tests/test_world.py: joint PD to the standing pose plus a fore-aft thrust
that balances the pitch about the foot line (point feet cannot). Prints a table and writes
bench/results/sim_speed.json. Target (issue 2): at least 10,000 physics steps/s in the default
configuration (500 Hz control, 1 kHz physics, the sensors a controller reads); the other rows show
what the optional read-outs and a 1 kHz control loop cost. Each row is the best of ``--repeats``
runs (as timeit does), because other processes on a shared 2-core machine only ever slow a run down.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from harpy_msgs_py.model import GRAVITY, load_model
from harpy_msgs_py.spatial import tilt_angle
from harpy_sim_node.world import HarpyWorld, SimConfig

TARGET_STEPS_PER_S = 10_000
RESULTS = Path(__file__).resolve().parent / 'results' / 'sim_speed.json'

SCENARIOS = (
    # name, control rate Hz, physics rate Hz, read-out; the first row is the target's configuration
    ('default: joints + IMU + truth', 500.0, 1000.0, 'control'),
    ('all sensors (+ truth, contacts, CoM, feet)', 500.0, 1000.0, 'all'),
    ('control sensors, 1 kHz control', 1000.0, 1000.0, 'control'),
)


def run(name: str, control_hz: float, physics_hz: float, readout: str, sim_seconds: float) -> dict:
    model = load_model()
    world = HarpyWorld(model, SimConfig(physics_rate_hz=physics_hz, control_rate_hz=control_hz))
    mass = model.total_mass
    target = model.standing_joint_positions
    com0, _ = world.whole_body_com()
    base0 = world.ground_truth().position.copy()
    offset0 = com0[0] - world.foot_positions()[:, 0].mean()
    height = base0[2] + model.thruster_mount[0, 2]
    ticks = int(round(sim_seconds * control_hz))
    start = time.perf_counter()
    for _ in range(ticks):
        joints = world.joint_states()
        world.imu()
        truth = world.ground_truth()
        if readout == 'all':
            world.contact_forces()
            world.foot_positions()
            world.whole_body_com()
        # Rigid pivot about the foot line: CoM offset = initial offset + base displacement.
        error = offset0 + truth.position[0] - base0[0]
        force_x = -(mass * GRAVITY / height) * (3.0 * error + 0.5 * truth.linear_velocity[0])
        thrust = np.array([[force_x / 2, 0.0, 0.0], [force_x / 2, 0.0, 0.0]])
        torques = 150.0 * (target - joints.position) - 3.0 * joints.velocity
        world.step(torques, thrust)
    wall = time.perf_counter() - start
    upright = tilt_angle(world.ground_truth().orientation) < np.radians(5.0)
    world.close()
    steps = ticks * int(round(physics_hz / control_hz))
    return {'scenario': name, 'control_rate_hz': control_hz, 'physics_rate_hz': physics_hz,
            'sim_seconds': sim_seconds, 'wall_seconds': wall, 'physics_steps': steps,
            'physics_steps_per_s': steps / wall, 'realtime_factor': sim_seconds / wall,
            'stayed_upright': bool(upright)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sim-seconds', type=float, default=5.0, help='sim time per run, s')
    parser.add_argument('--repeats', type=int, default=3, help='runs per scenario (best is kept)')
    args = parser.parse_args()
    rows = []
    for scenario in SCENARIOS:
        runs = [run(*scenario, args.sim_seconds) for _ in range(args.repeats)]
        best = max(runs, key=lambda row: row['physics_steps_per_s'])
        best['all_runs_steps_per_s'] = [row['physics_steps_per_s'] for row in runs]
        best['stayed_upright'] = all(row['stayed_upright'] for row in runs)
        rows.append(best)
    header = f'{"scenario":44s} {"ctrl Hz":>8s} {"phys Hz":>8s} {"steps/s":>9s} {"x real":>7s} upright'
    print(header)
    print('-' * len(header))
    for row in rows:
        print(f'{row["scenario"]:44s} {row["control_rate_hz"]:8.0f} {row["physics_rate_hz"]:8.0f} '
              f'{row["physics_steps_per_s"]:9.0f} {row["realtime_factor"]:7.1f} '
              f'{"yes" if row["stayed_upright"] else "NO"}')
    default = rows[0]['physics_steps_per_s']
    verdict = 'meets' if default >= TARGET_STEPS_PER_S else 'MISSES'
    print(f'default configuration: {default:.0f} steps/s; {verdict} the target of '
          f'{TARGET_STEPS_PER_S} steps/s')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        'benchmark': 'sim_speed', 'target_physics_steps_per_s': TARGET_STEPS_PER_S,
        'meets_target': default >= TARGET_STEPS_PER_S, 'machine': platform.platform(),
        'cpu_count': os.cpu_count(), 'load_average_1min': os.getloadavg()[0],
        'python': platform.python_version(), 'results': rows}, indent=2) + '\n')
    print(f'wrote {RESULTS}')


if __name__ == '__main__':
    main()
