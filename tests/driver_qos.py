"""Shared by the node tests that stand in for a hardware driver: its QoS, and a node's default
parameter file as command-line arguments (no fixtures, so a plain module)."""

from __future__ import annotations

from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from harpy_msgs_py.model import config_dir


def driver_qos(reliability: str) -> QoSProfile:
    """A driver's sensor QoS: rclpy's sensor-data profile (best effort), or that profile made reliable."""
    if reliability == 'best_effort':
        return qos_profile_sensor_data
    return QoSProfile(history=qos_profile_sensor_data.history, depth=qos_profile_sensor_data.depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=qos_profile_sensor_data.durability)


def default_file_args(params_file: str, *extra: str) -> list[str]:
    """``--ros-args --params-file config/<params_file>`` plus ``extra`` arguments."""
    return ['--ros-args', '--params-file', str(config_dir() / params_file), *extra]
