"""Harpy topic contract, robot model and message converters.

Pure modules (no ROS): :mod:`names`, :mod:`model`, :mod:`samples`, :mod:`spatial`.
ROS modules: :mod:`contract` (topics, QoS), :mod:`convert` (messages), :mod:`params`, :mod:`node_main`.
"""
