# Parameters of the control node (harpy_control/control_node.py): one loop per tick over the
# estimator, planner and leg controller, on the hardware chosen below.
# Run: harpy-control --ros-args --params-file config/control_node.yaml
# Each stage keeps its parameters under a prefix (estimator., planner., leg., and sim. for the
# simulator inside), with the checks its own node had: ros2 param set refuses a bad value with
# the reason; read-only ones are fixed at start. With the sim node as its own process add
# use_sim_time:=true.
harpy_control:
  ros__parameters:
    thrust_frame: ''                         # how the thrusters are mounted: '' = the robot model's thrusters.frame; 'world': force in any direction, combined thrust vertical in the world (the paper); 'body': fixed to the torso, along its z axis only (theta_T = the torso tilt)
    hardware: topics                         # sim: the PyBullet world in this process; topics: the topic contract (drivers, or the sim node as a process); fake_bus: the driver template's bus
    mode: realtime                           # lockstep: tick as fast as the loop runs (sim, fake_bus), or pair the sensors of one stamp (topics); realtime: wall-clock deadlines
    estimator_source: loop                   # loop: the estimator runs in the loop; topic: the newest /state_estimate/odom from outside
    planner_source: loop                     # loop: the planner runs in the loop; topic: the newest /planner/footstep from a harpy-cp-planner node
    control_rate_hz: 500.0                   # tick rate, Hz
    realtime_factor: 1.0                     # realtime (sim, fake_bus): sim seconds per wall second
    end_time_s: 0.0                          # sim: the loop stops at this sim time, s (0 = never)
    wait_for_cmd_vel: false                  # sim, fake_bus: tick 0 waits for the first /cmd_vel (a graph script sets the velocity command before the run starts, so lockstep stays deterministic)
    min_tool_subscribers: 0                  # sim: /sim/ground_truth/odom subscribers (recorders, monitors) awaited before tick 0
    sensor_qos: best_effort                  # topics: reliability of the sensor subscriptions
    max_imu_age_s: 0.02                      # topics, realtime: an IMU sample older than this (against the joint state) is stale, s
    max_estimate_age_s: 0.04                 # estimator_source topic: an outside estimate older than this (against the joint state) gives the safe command, s
    plan_after_command: auto                 # when the planner in the loop plans: after the tick's command is written (true: off the command's path, the leg controller takes the newest plan), before the leg controller (false: the direct loop's order, tick for tick); auto: after in real time, before in lockstep
    footstep_wait_s: 0.5                     # lockstep, planner_source topic: wall seconds a planning tick waits for its footstep before the planner counts as gone (the leg controller then places the feet itself once the last footstep is stale)
    joint_command_output: joint_state        # topics: /joint_commands, the ros2_control effort array on effort_command_topic, or both
    effort_command_topic: /effort_controller/commands # topic of the effort array
    diagnostics_period_s: 1.0                # period of /diagnostics, steady (wall) time, s
    late_tick_limit: 0.005                   # real time: /diagnostics warns when more than this fraction of the ticks since the previous report were late
    latency_p99_limit_ms: 0.0                # real time: /diagnostics warns when the command latency p99 since the previous report is above this, wall ms (0 = one tick of wall time)
    publish:                                 # observation rates, Hz (0 = not published)
      clock_hz: 100.0                        # /clock (sim inside only); node clocks on sim time step at this rate, Hz (0 = not published; at or above the control rate: every tick)
      sensors_hz: 100.0                      # /joint_states and /imu/data (sim inside only), Hz (0 = not published; at or above the control rate: every tick)
      estimate_hz: 100.0                     # /state_estimate/odom and /state_estimate/com, Hz (0 = not published; at or above the control rate: every tick)
      footstep_hz: 250.0                     # /planner/footstep (at most once per plan), Hz (0 = not published; at or above the control rate: every tick)
      planner_tools_hz: 100.0                # /planner/capture_point and /planner/control_effort, Hz (0 = not published; at or above the control rate: every tick)
      commands_hz: 100.0                     # /joint_commands and /thrusters/command as observation (sim or fake bus inside), Hz (0 = not published; at or above the control rate: every tick)
      ground_truth_hz: 100.0                 # /sim/ground_truth/odom and /sim/contacts/* (sim inside only), Hz (0 = not published; at or above the control rate: every tick)
    estimator:
      accel_noise_density: 0.2               # IMU acceleration noise density, m/s^2/sqrt(Hz)
      base_position_noise_density: 0.001     # base position process noise density, m/sqrt(s)
      stance_foot_noise_density: 0.002       # contact foot process noise density (slip), m/sqrt(s)
      swing_foot_noise_density: 2.0          # swing foot process noise density, m/sqrt(s)
      foot_position_noise: 0.003             # leg odometry relative foot position noise (std), m
      foot_velocity_noise: 0.1               # leg odometry base velocity noise (std), m/s
      foot_height_noise: 0.003               # contact foot height above ground noise (std), m
      contact_height_tolerance_m: 0.01       # without a gait stance foot: feet within this of the lowest are in contact, m
      initial_position_std: 0.001            # initial base position uncertainty (std), m
      initial_velocity_std: 0.1              # initial base velocity uncertainty (std), m/s
      rolling_feet: true                     # contact feet roll without slipping (false: foot centres held fixed)
      gyro_bias_time_constant_s: 2.0         # averaging time of the gyro bias estimate (from the IMU orientation), s
      slip_gate: false                       # slip-aware leg odometry: a contact foot failing the no-slip test is released like a swing foot for that update (false: every contact foot is trusted)
      slip_gate_threshold: 16.27             # no-slip test: d^2 = y^T S^-1 y of a contact foot's three velocity rows above this is a slide (dimensionless; 16.27 = chi-square 3 dof, 99.9 %)
    planner:
      q_diag: [100.0, 100.0, 0.1, 0.1]       # diagonal of Q for [p_x, p_y, xi_x, xi_y] (paper: 100, 100, 0.1, 0.1)
      r_diag: [50.0, 55.0]                   # diagonal of R for [u_x, u_y] (paper: 50, 55), > 0
      k_gain: [1.0, 1.0]                     # capture point gains K_x, K_y of eq. 17, > 0
      horizon: 20                            # QP horizon N, steps
      dt: 0.025                              # QP step, s (default: a tenth of the step period)
      u_max: [0.1, 0.1]                      # box bound |u_k| per axis (x, y), m/s
      x_d: [0.0, 0.0, 0.0, 0.0]              # state reference [p_x, p_y, xi_x, xi_y], m
      z0: 0.5                                # VLIP height z0, m (default: gait.nominal_height_m)
      mass_kg: 4.5                           # robot mass m, kg (default: the model total)
      use_qp: true                           # false: u = 0, the plain velocity capture point (paper: without QP)
      thrust_in_qp: false                    # the QP also chooses the horizontal thrust f (x, y, N), published on /planner/horizontal_thrust (beyond the paper; false: its form)
      thrust_r_diag: [0.01, 0.01]            # R of the horizontal thrust [f_x, f_y] with thrust_in_qp, per N^2, > 0
      thrust_reserve_n: 5.0                  # with thrust_in_qp: magnitude each thruster keeps free for roll/yaw differential thrust, N
      predict_touchdown: false               # plan from the CoM state the LIP predicts at touchdown (false: from the current state, the plain instantaneous capture point)
      track_gait_orbit: true                 # QP regulates the deviation from the periodic in-place gait (false: the raw state against x_d, as printed in the paper)
      stance_half_width: 0.1                 # lateral distance of each foot from the centre line, m
      step_period: 0.25                      # gait step period T, s
      reach_limit: 0.24541558630209293       # max horizontal hip (H) -> foot distance, m
      friction_reach: 0.2                    # max horizontal foothold -> CoM distance, m (the leg force along that line stays inside the friction cone; default from the model friction and z0)
      min_foot_separation: 0.05              # min lateral distance of the swing foot from the stance foot, m
      thrust_tolerance_n: 0.05               # rebuild the QP matrices when the thrust moves more than this, N
      eps_abs: 1.0e-07                       # OSQP absolute tolerance
      eps_rel: 1.0e-07                       # OSQP relative tolerance
      max_iter: 4000                         # OSQP iteration limit
      time_limit_s: 0.0                      # OSQP time limit, s (0 = none; a limit makes lockstep runs load dependent)
      max_cmd_vel: [0.7, 0.25]               # |cmd_vel| limit per axis (x, y), m/s: a larger command is clamped (measured in the direct loop, 10 s from rest: 0.7 forward and 0.25 sideways walk; 0.3 sideways tilts 16 deg)
      max_cmd_acceleration: 1.0              # acceleration limit on the commanded velocity the planner follows, m/s^2 (a step on /cmd_vel becomes a ramp)
      walking_orbit: true                    # footholds and QP orbit of the periodic gait at the commanded velocity (false: the plain capture point of eq. 17 at speed)
    leg:
      thrust_n: 0.0                          # combined thrust u_t, N, kept vertical in the world (must stay below m g)
      swing_apex_m: 0.05                     # apex height of the swing foot above the lift-off/landing line, m
      swing_freeze_phase: 0.9                # swing phase after which the foothold stops following the planner
      touchdown_depth_m: 0.01                # the swing trajectory ends this far below the stance foot height, m
      stance_friction_fraction: 1.0          # the stance foot force stays within this fraction of the friction cone: |f_h| <= fraction * mu * f_z (mu: the model's foot-ground friction)
      height_kp: 800.0                       # stance height stiffness, N/m
      height_kd: 60.0                        # stance height damping, N s/m
      stance_roll_kp: 30.0                   # torso roll stiffness of the stance hip frontal joint, N m/rad
      stance_roll_kd: 1.0                    # torso roll damping of the stance hip frontal joint, N m s/rad
      stance_pitch_kp: 40.0                  # torso pitch stiffness of the stance hip sagittal joint, N m/rad
      stance_pitch_kd: 1.5                   # torso pitch damping of the stance hip sagittal joint, N m s/rad
      pitch_ref_rad: 0.0                     # torso pitch reference, rad
      thruster_roll_kp: 20.0                 # differential-thrust roll stiffness, N m/rad
      thruster_roll_kd: 1.5                  # differential-thrust roll damping, N m s/rad
      thruster_yaw_kp: 5.0                   # differential-thrust yaw stiffness on the heading error (the reference advances at the /cmd_vel angular.z yaw-rate command), N m/rad
      thruster_yaw_kd: 1.0                   # differential-thrust damping of the yaw-rate error to the /cmd_vel angular.z command, N m s/rad
      yaw_ref_rad: 0.0                       # heading reference, rad (odom)
      max_yaw_rate_rad_s: 1.0                # |cmd_vel angular.z| limit, rad/s: a larger yaw-rate command is clamped, logged and counted
      yaw_error_limit_rad: 0.3               # while turning, the heading reference stays within this of the heading, rad (no wind-up when the thrusters saturate; must be > 0)
      damping_kd: 0.05                       # joint damping of the fallback command, N m s/rad
      swing_frequency_rad_s: 50.0            # natural frequency of the swing joint error dynamics, rad/s
      swing_damping_ratio: 1.0               # damping ratio of the swing joint error dynamics
      footstep_timeout_s: 0.1                # a footstep older than this (sim s, against the CoM stamp) is stale: the controller places the swing foot itself
      step_timing_margin_m: 0.1              # step timing adaptation: the capture point lies this far (m) laterally outside the span between the stance foot and the foothold before the step is hastened
      min_step_duration_s: 0.15              # step timing adaptation: a hastened step runs at the pace of a step of this duration, s (at most the step period)
      command_latency_s: 0.0                 # known command latency of the bus, s: the swing leg is controlled on its state predicted this far ahead (Smith predictor; 0: none)
      step_timing_adaptation: true           # end a step sooner while the capture point lies laterally outside the span between the stance foot and the foothold by more than step_timing_margin_m (not while the planner's horizontal thrust is applied)
      thrust_bias_feedforward: true          # shift footholds forward to cancel the thrust pitch moment about the CoM
      thrust_bias_measured_arm: true         # the foothold shift's arm is the CoM's lead over the thruster mounts measured over the last step (false: the standing pose's)
      short_first_step: true                 # start on the stepping orbit with a shortened first step
      first_stance: left_foot                # stance foot of the first step
      early_touchdown_phase: 0.75            # a touchdown detected after this phase of the step ends it
      late_touchdown_phase: 1.2              # without a detected touchdown the step ends at this phase
      contact_height_m: 0.015                # swing foot at most this high above the stance foot counts as on the ground, m
      contact_load_fraction: 0.18            # effort-implied swing foot load, as a fraction of m g - u_t, that counts as landed
    sim:
      physics_rate_hz: 1000.0                # physics step rate, Hz (integer multiple of the control rate)
      command_timeout: 0.05                  # watchdog: sim seconds without a valid command before zero thrust and joint damping only
      safe_damping: 0.5                      # joint damping of the safe command, N m s/rad
      push_duration: 0.1                     # duration of a /sim/push, sim seconds
      scripted_pushes: ''                    # pushes on the torso, 'T:FX,FY[,FZ][:DUR];...' (s, N in the world frame, s; DUR default 0.1)
      slope_deg: 0.0                         # ground inclination about a horizontal axis, deg (|.| < 60; 0: the flat ground plane; negative: downhill along the heading)
      slope_heading_deg: 0.0                 # uphill direction, deg from world +x about +z (0: the robot's starting heading)
      slope_start_m: -1.0                    # flat run-up: distance along the uphill direction from the start to the foot of the slope, m; negative: none, the robot starts standing on the slope
      gui: false                             # open the PyBullet GUI
      seed: 0                                # seed of the sensor noise and of the command drops
      command_latency_s: 0.0                 # injected command latency, sim seconds (a command applies from the first tick at least this long after it arrived)
      command_drop_fraction: 0.0             # injected loss: fraction of valid commands dropped (seeded draws)
      gyro_std: 0.0                          # gyro noise standard deviation, rad/s
      gyro_bias: [0.0, 0.0, 0.0]             # constant gyro bias (x, y, z) in base_link, rad/s
      accel_std: 0.0                         # accelerometer noise standard deviation, m/s^2
      accel_bias: [0.0, 0.0, 0.0]            # constant accelerometer bias (x, y, z) in base_link, m/s^2
      encoder_std: 0.0                       # joint position noise standard deviation, rad
      encoder_velocity_std: 0.0              # joint velocity noise standard deviation, rad/s
