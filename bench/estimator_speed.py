"""Cost of one StateEstimator.update() on recorded HarpyWorld samples (standing sway, 500 Hz).

Records 5 s of IMU and joint samples from the simulation first (not timed), then times update() per
tick and, separately, the kinematics it calls (foot position + Jacobian of both legs, whole-body
CoM), so the table shows where the time goes. The budget is the 2 ms control tick; the direct
loop's real-time factor suffers from every 100 us. Writes bench/results/estimator_speed.json.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from harpy_msgs_py.model import load_model
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

from harpy_leg_control.estimator import StateEstimator
from harpy_leg_control.kinematics import foot_jacobian, foot_position, whole_body_com

RESULTS = Path(__file__).resolve().parent / 'results' / 'estimator_speed.json'
TICK_BUDGET_US = 2000.0
SECONDS = 5.0


def record(model) -> list:
    """IMU and joint samples of a PD-held standing robot swaying sideways (noisy sensors)."""
    noise = SensorNoise(gyro_std=0.005, accel_std=0.05, encoder_std=5e-4, encoder_velocity_std=0.05)
    world = HarpyWorld(model, SimConfig(noise=noise, seed=0))
    samples = []
    try:
        for _ in range(int(SECONDS * 500)):
            samples.append((world.imu(), world.joint_states()))
            target = np.array(model.standing_joint_positions)
            target[[0, 3]] += 0.03 * np.sin(2 * np.pi * 0.5 * world.time_ns * 1e-9)
            joints = world.joint_states()
            world.step(150.0 * (target - joints.position) - 3.0 * joints.velocity, np.zeros((2, 3)))
    finally:
        world.close()
    return samples


def per_call_us(function, items) -> np.ndarray:
    times = np.empty(len(items))
    for index, item in enumerate(items):
        start = time.perf_counter()
        function(item)
        times[index] = time.perf_counter() - start
    return times * 1e6


def main() -> int:
    model = load_model()
    samples = record(model)
    rows = []
    for stance in ('left_foot', None):
        estimator = StateEstimator(model)
        times = per_call_us(lambda sample: estimator.update(sample[0], sample[1], stance), samples)
        rows.append({'part': f'update (stance {stance or "from kinematics"})',
                     'median_us': float(np.median(times)), 'p99_us': float(np.percentile(times, 99))})
    positions = [joints.position for _, joints in samples]

    def feet(q):
        for leg in range(2):
            foot_position(model, leg, q[3 * leg:3 * leg + 3])
            foot_jacobian(model, leg, q[3 * leg:3 * leg + 3])
    for name, function in (('  of which feet FK + Jacobian', feet),
                           ('  of which whole-body CoM', lambda q: whole_body_com(model, q))):
        times = per_call_us(function, positions)
        rows.append({'part': name, 'median_us': float(np.median(times)),
                     'p99_us': float(np.percentile(times, 99))})
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({'tick_budget_us': TICK_BUDGET_US, 'rows': rows}, indent=2) + '\n')

    print(f'{"part":<40} {"median us":>10} {"p99 us":>9}')
    for row in rows:
        print(f'{row["part"]:<40} {row["median_us"]:>10.1f} {row["p99_us"]:>9.1f}')
    worst = max(row['p99_us'] for row in rows[:2])
    print(f'\nupdate p99 {worst:.1f} us = {100 * worst / TICK_BUDGET_US:.1f} % of the '
          f'{TICK_BUDGET_US:.0f} us tick; results: {RESULTS}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
