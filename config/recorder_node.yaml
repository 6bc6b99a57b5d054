# Parameters of the MCAP recorder (harpy_bringup/recorder_node.py). Run with
#   harpy-recorder --ros-args --params-file config/recorder_node.yaml -p output:=runs/my_bag
harpy_recorder:
  ros__parameters:
    output: ''                 # bag directory to create; '' = harpy_bag_<UTC date-time>
    topics:                    # the contract's topics (harpy_msgs_py.contract.ALL_TOPICS)
      - /clock
      - /joint_states
      - /imu/data
      - /joint_commands
      - /thrusters/command
      - /cmd_vel
      - /state_estimate/odom
      - /state_estimate/com
      - /planner/capture_point
      - /planner/footstep
      - /planner/control_effort
      - /planner/horizontal_thrust
      - /gait/stance_foot
      - /thrusters/combined_setpoint
      - /diagnostics
      - /sim/ground_truth/odom
      - /sim/contacts/left
      - /sim/contacts/right
      - /sim/push
      - /robot_description
      - /visualization/markers
    compression: zstd          # zstd | lz4 | none (MCAP chunk compression)
    chunk_size: 262144         # bytes, uncompressed, per chunk
    flush_period_s: 1.0        # wall-clock period of writing out the chunk in progress
    queue_depth: 1000          # history depth of every recording subscription (holds one drain period)
    drain_period_s: 0.01       # steady-clock period of taking the delivered messages and writing them
    use_sim_time: true         # stamp messages with /clock time
