"""Reading a study run's bag into the series :mod:`harpy_bringup.study_fits` analyses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harpy_bringup import bag_tools
from harpy_bringup.study_fits import ThrustStats, thrust_stats
from harpy_msgs_py import contract
from harpy_msgs_py.convert import odometry_from_msg, stance_foot_from_msg
from harpy_sim_node.pushes import Push


def ground_truth_positions(bag_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    bag = bag_tools.read_bag(bag_dir, topics=[contract.GROUND_TRUTH.name])
    states = [odometry_from_msg(message) for _, message in bag_tools.decode_messages(bag, contract.GROUND_TRUTH.name)]
    if len(states) < 2:
        raise bag_tools.BagError(f'{bag_dir}: no ground truth recorded on {contract.GROUND_TRUTH.name}')
    times = np.array([state.stamp_ns for state in states], dtype=float) * 1e-9
    return times, np.array([state.position for state in states])


def com_and_stance(bag_dir: Path):
    topics = [contract.COM_ESTIMATE.name, contract.STANCE_FOOT.name, contract.CAPTURE_POINT.name]
    bag = bag_tools.read_bag(bag_dir, topics=topics)
    com = [odometry_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.COM_ESTIMATE.name)]
    stance = [stance_foot_from_msg(m) for _, m in bag_tools.decode_messages(bag, contract.STANCE_FOOT.name)]
    points = bag_tools.vector_series(bag, contract.CAPTURE_POINT.name)
    if len(com) < 10 or not stance:
        raise bag_tools.BagError(f'{bag_dir}: needs {contract.COM_ESTIMATE.name} and {contract.STANCE_FOOT.name}')
    return com, stance, points


def analyse_thrust_run(bag_dir: Path, thrust_n: float, fell_at_s: float | None, push: Push) -> ThrustStats:
    """:func:`thrust_stats` of one recorded run (CoM estimate, stance foot, capture point topics)."""
    com, stance, points = com_and_stance(bag_dir)
    times = np.array([state.stamp_ns for state in com], dtype=float) * 1e-9
    # The capture point minus the CoM ground projection at the same stamp is xi of eq. 17.
    com_by_stamp = {state.stamp_ns: state.position for state in com}
    rows = [(stamp * 1e-9, np.linalg.norm(point[:2] - com_by_stamp[stamp][:2]))
            for stamp, point in zip(points.stamp_ns.tolist(), points.values) if stamp in com_by_stamp]
    return thrust_stats(thrust_n, fell_at_s, push, times, np.array([state.position for state in com]),
                        np.array([state.linear_velocity for state in com]),
                        np.array([s.step_start_ns for s in stance], dtype=float) * 1e-9,
                        np.array([s.position for s in stance]),
                        np.array([row[0] for row in rows]), np.array([row[1] for row in rows]))
