"""Harpy topic contract, robot model and message converters.

Pure modules (no ROS): :mod:`names`, :mod:`model`, :mod:`samples`, :mod:`spatial`, :mod:`rates` (rate
gates on stamps), :mod:`synchronizer` (input pairing), :mod:`tick_timing` (loop timing figures).
Message modules without rclpy: :mod:`convert` (message objects), :mod:`wire` (their CDR bytes).
ROS modules: :mod:`contract` (topics, QoS), :mod:`params`, :mod:`node_main`.
"""
