# Parameters of the harpy_sim node (src/harpy_sim_node/harpy_sim_node/sim_node.py).
# Run: harpy-sim-node --ros-args --params-file config/sim_node.yaml
harpy_sim:
  ros__parameters:
    mode: lockstep            # lockstep | realtime
    control_rate_hz: 500.0    # sensor/command ticks, Hz
    physics_rate_hz: 1000.0   # physics steps, Hz (integer multiple of the control rate)
    command_timeout: 0.05     # s of sim time without a valid command -> zero thrust, joint damping
    lockstep_timeout: 1.0     # s of wall time waiting for a tick's commands -> safe command
    min_subscribers: 1        # /joint_states subscribers before lockstep tick 0 (and, unless 0,
                              # a publisher on /joint_commands and on /thrusters/command)
    min_tool_subscribers: 0   # /sim/ground_truth/odom subscribers (tools) before lockstep tick 0
    start_delay_s: 0.0        # wall s between the peers matching and tick 0 (read only)
    safe_damping: 0.5         # N m s/rad, joint damping of the safe command
    push_duration: 0.1        # s of sim time a /sim/push force is applied
    realtime_factor: 1.0      # realtime mode: sim seconds per wall second
    clock_rate_hz: 100.0      # Hz, /clock (node clocks step in 10 ms; message stamps are exact)
    tool_rate_hz: 100.0       # Hz, ground truth and contacts (tools only)
    diagnostics_period_s: 1.0 # s of steady time between /diagnostics reports
    late_tick_limit: 0.005    # realtime: /diagnostics warns above this fraction of late ticks in a report
    latency_p99_limit_ms: 0.0 # realtime: ... or above this command latency p99, wall ms (0 = one tick:
                              # the control period over realtime_factor)
    end_time_s: 0.0           # s of sim time at which the sim stops (0 = never)
    scripted_pushes: ''       # 'T:FX,FY[,FZ][:DUR];...' pushes on the torso (s, N world, s)
    slope_deg: 0.0            # deg, ground inclination (|.| < 60; 0 = the flat plane; < 0 downhill)
    slope_heading_deg: 0.0    # deg, uphill direction from world +x about +z (0 = the robot's heading)
    slope_start_m: -1.0       # m of flat run-up before the slope along that direction (< 0: none,
                              # the robot starts standing on the slope)
    gui: false                # PyBullet GUI
    seed: 0                   # seed of the sensor noise and of the command drops
    command_latency_s: 0.0    # s of sim time, injected command latency (robustness studies)
    command_drop_fraction: 0.0  # injected loss: fraction of commands dropped (seeded)
    gyro_std: 0.0             # rad/s
    gyro_bias: [0.0, 0.0, 0.0]      # rad/s, base_link
    accel_std: 0.0            # m/s^2
    accel_bias: [0.0, 0.0, 0.0]     # m/s^2, base_link
    encoder_std: 0.0          # rad
    encoder_velocity_std: 0.0 # rad/s
    robot_model: ''           # '' = config/harpy.yaml of the installation
    joint_command_input: joint_state          # joint_state: /joint_commands; effort_array: Float64MultiArray
                                              # of six efforts in contract order (the ros2_control form)
    effort_command_topic: /effort_controller/commands   # topic of the effort array commands
