"""Benchmark: lockstep ticks per wall second of the harpy_sim node with one peer answering every
tick (joint PD + thrust command), both in one process, per executor. This is the ceiling that any
lockstep graph built on the sim node works under (real controllers only add to each round trip).

Prints a table and writes bench/results/sim_node_lockstep.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from harpy_msgs_py import contract
from harpy_msgs_py.convert import (joint_command_to_msg, joint_state_from_msg,
                                   thruster_command_to_msg)
from harpy_msgs_py.model import load_model
from harpy_msgs_py.samples import JointCommand, ThrusterCommand
from harpy_sim_node.sim_node import build_sim_node

RESULTS = Path(__file__).resolve().parent / 'results' / 'sim_node_lockstep.json'


def run(executor_type: type, seconds: float, domain_id: int) -> dict:
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = executor_type(context=context)
    sim = build_sim_node(context=context, parameter_overrides={'lockstep_timeout': 60.0})
    peer = Node('lockstep_bench_peer', context=context)
    executor.add_node(sim)
    executor.add_node(peer)
    joints = peer.create_publisher(contract.JOINT_COMMANDS.msg_type, contract.JOINT_COMMANDS.name,
                                   contract.JOINT_COMMANDS.qos)
    thrusters = peer.create_publisher(contract.THRUSTER_COMMAND.msg_type,
                                      contract.THRUSTER_COMMAND.name, contract.THRUSTER_COMMAND.qos)
    while joints.get_subscription_count() < 1 or thrusters.get_subscription_count() < 1:
        executor.spin_once(timeout_sec=0.01)
    target = load_model().standing_joint_positions
    thrust = thruster_command_to_msg(ThrusterCommand(np.zeros((2, 3))))
    ticks = [0]

    def answer(msg) -> None:
        ticks[0] += 1
        sample = joint_state_from_msg(msg)
        effort = 150.0 * (target - sample.position) - 3.0 * sample.velocity
        thrusters.publish(thrust)
        joints.publish(joint_command_to_msg(JointCommand(sample.stamp_ns, effort)))

    peer.create_subscription(contract.JOINT_STATES.msg_type, contract.JOINT_STATES.name, answer,
                             contract.JOINT_STATES.qos)
    while ticks[0] < 1:
        executor.spin_once(timeout_sec=0.01)
    start_ticks, start = ticks[0], time.perf_counter()
    while time.perf_counter() - start < seconds:
        executor.spin_once(timeout_sec=0.01)
    wall = time.perf_counter() - start
    rate = (ticks[0] - start_ticks) / wall
    control_rate = sim.params['control_rate_hz']
    timeouts = sim.lockstep_timeouts
    executor.shutdown()
    sim.destroy_node()
    peer.destroy_node()
    context.try_shutdown()
    return {'executor': executor_type.__name__, 'wall_seconds': wall, 'ticks_per_s': rate,
            'control_rate_hz': control_rate, 'realtime_factor': rate / control_rate,
            'lockstep_timeouts': timeouts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0, help='wall time per executor, s')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    domain_id = 150 + os.getpid() % 50
    rows = [run(executor, args.seconds, domain_id)
            for executor in (EventsExecutor, SingleThreadedExecutor)]
    print(f'{"executor":24s} {"ticks/s":>8s} {"x real (500 Hz)":>16s}')
    for row in rows:
        print(f'{row["executor"]:24s} {row["ticks_per_s"]:8.0f} {row["realtime_factor"]:16.2f}')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        'benchmark': 'sim_node_lockstep', 'machine': platform.platform(),
        'cpu_count': os.cpu_count(), 'load_average_1min': os.getloadavg()[0],
        'results': rows}, indent=2) + '\n')
    print(f'wrote {RESULTS}')


if __name__ == '__main__':
    main()
