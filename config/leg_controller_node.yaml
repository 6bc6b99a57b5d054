# Parameters of the leg controller node (harpy_leg_control/leg_controller_node.py).
# Run: harpy-leg-controller --ros-args --params-file config/leg_controller_node.yaml
# Defaults are those of harpy_leg_control.leg_control.LegControlConfig (tuned in the direct loop,
# harpy_bringup/direct_loop.py). Gains and thrust can be changed at run time (ros2 param set), the
# parameters marked read only cannot; a bad value is refused with the reason. The step period comes
# from config/harpy.yaml (gait.step_period_s). With the simulation add use_sim_time:=true.
harpy_leg_controller:
  ros__parameters:
    thrust_n: 0.0                         # combined thrust u_t, N, kept vertical in the world (must stay below m g)
    swing_apex_m: 0.05                    # apex height of the swing foot above the lift-off/landing line, m
    swing_freeze_phase: 0.9               # swing phase after which the foothold stops following the planner
    touchdown_depth_m: 0.01               # the swing trajectory ends this far below the stance foot height, m
    stance_friction_fraction: 1.0         # stance foot force kept within this fraction of the friction cone, |f_h| <= fraction mu f_z
    height_kp: 800.0                      # stance height stiffness, N/m
    height_kd: 60.0                       # stance height damping, N s/m
    stance_roll_kp: 30.0                  # torso roll stiffness of the stance hip frontal joint, N m/rad
    stance_roll_kd: 1.0                   # torso roll damping of the stance hip frontal joint, N m s/rad
    stance_pitch_kp: 40.0                 # torso pitch stiffness of the stance hip sagittal joint, N m/rad
    stance_pitch_kd: 1.5                  # torso pitch damping of the stance hip sagittal joint, N m s/rad
    pitch_ref_rad: 0.0                    # torso pitch reference, rad
    thruster_roll_kp: 20.0                # differential-thrust roll stiffness, N m/rad
    thruster_roll_kd: 1.5                 # differential-thrust roll damping, N m s/rad
    thruster_yaw_kp: 5.0                  # differential-thrust yaw stiffness on the heading error, N m/rad (reference advances at cmd_vel angular.z)
    thruster_yaw_kd: 1.0                  # differential-thrust damping of the yaw-rate error to cmd_vel angular.z, N m s/rad
    yaw_ref_rad: 0.0                      # heading reference, rad (odom)
    max_yaw_rate_rad_s: 1.0               # |cmd_vel angular.z| limit, rad/s; beyond it clamped, logged, counted
    yaw_error_limit_rad: 0.3              # while turning the heading reference stays within this of the heading, rad (> 0)
    damping_kd: 0.05                      # joint damping of the fallback command, N m s/rad (stable up to ~95 ms latency)
    footstep_timeout_s: 0.1               # footstep older than this (sim s): own capture-point foot placement
    swing_frequency_rad_s: 50.0           # swing joint error dynamics: natural frequency, rad/s (torques M(q) (w^2 e + 2 z w e'))
    swing_damping_ratio: 1.0              # swing joint error dynamics: damping ratio
    command_latency_s: 0.0                # known command latency of the bus, s: swing Smith predictor (0: none)
    step_timing_adaptation: true          # hasten a step while the capture point runs laterally outside the stance foot..foothold span
    step_timing_margin_m: 0.1             # ... by more than this, m (the unpushed gaits reach at most 0.081 m)
    min_step_duration_s: 0.15             # ... to the pace of a step of this duration, s (at most the step period)
    thrust_bias_feedforward: true         # shift footholds forward to cancel the thrust pitch moment about the CoM
    thrust_bias_measured_arm: true        # ... with the CoM's lead over the mounts measured over the last step
    short_first_step: true                # start on the stepping orbit with a shortened first step (read only)
    first_stance: left_foot               # stance foot of the first step (read only)
    early_touchdown_phase: 0.75           # a touchdown detected after this phase of the step ends it (read only)
    late_touchdown_phase: 1.2             # without a detected touchdown the step ends at this phase (read only)
    contact_height_m: 0.015               # swing foot this close above the stance foot is on the ground, m (read only)
    contact_load_fraction: 0.18           # effort-implied load / (m g - u_t) that counts as landed (read only)
    lockstep: false                       # false: answer each odometry with the latest inputs; true: pair by stamp (read only)
    sensor_qos: best_effort               # /joint_states reliability: best_effort matches every driver (read only)
    max_input_age_s: 0.02                 # realtime: joints older than the odometry by this are stale, s (read only)
    max_estimate_age_s: 0.04              # realtime: joint state this long after the last estimate -> zero thrust, damping, s (read only)
    footstep_wait_s: 0.5                  # lockstep: wall s a tick waits for the footstep before the planner counts as gone (read only)
    diagnostics_period_s: 1.0             # period of the /diagnostics report, steady time, s (read only)
    max_pending: 50                       # unmatched messages kept per input while waiting (read only)
    joint_command_output: joint_state     # joint_state | effort_array (ros2_control Float64MultiArray) | both (read only)
    effort_command_topic: /effort_controller/commands  # topic of the effort array commands (read only)
