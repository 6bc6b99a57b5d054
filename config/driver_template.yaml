# Parameters of the driver template (src/harpy_driver_template/harpy_driver_template/driver_node.py).
# Run: harpy-driver-template --ros-args --params-file config/driver_template.yaml
# control_rate_hz (read only) and command_timeout default to the reference driver's, config/sim_node.yaml
# (the rate and watchdog `harpy check-driver` expects); set them here only for a different contract.
harpy_driver:
  ros__parameters:
    safe_damping: 0.5               # N m s/rad, joint damping of the safe state
    joint_command_input: joint_state  # joint_state: /joint_commands; effort_array: ros2_control Float64MultiArray (read only)
    effort_command_topic: /effort_controller/commands  # topic of the effort array commands (read only)
    diagnostics_period_s: 1.0       # s of steady time between /diagnostics reports (read only)
    late_tick_limit: 0.005          # /diagnostics warns above this fraction of late cycles in a report
    latency_p99_limit_ms: 0.0       # ... or above this command latency p99, wall ms (0 = one bus cycle)
