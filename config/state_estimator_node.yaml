# Parameters of the state estimator node (harpy_leg_control/state_estimator_node.py).
# Run: harpy-state-estimator --ros-args --params-file config/state_estimator_node.yaml
# Noise densities are per sqrt(s) (variance added per step = density^2 dt); the others are standard
# deviations per sample. Defaults are those of harpy_leg_control.estimator.EstimatorConfig.
# With the simulation add use_sim_time (e.g. -p use_sim_time:=true); the estimate itself is timed
# by the sensor stamps only; /diagnostics goes out on the steady clock.
harpy_state_estimator:
  ros__parameters:
    accel_noise_density: 0.2           # m/s^2/sqrt(Hz), IMU acceleration -> velocity process noise
    base_position_noise_density: 0.001 # m/sqrt(s)
    stance_foot_noise_density: 0.002   # m/sqrt(s), a contact foot may slip a little
    swing_foot_noise_density: 2.0      # m/sqrt(s), a swing foot goes where the leg puts it
    foot_position_noise: 0.003         # m, relative foot position from the kinematics
    foot_velocity_noise: 0.1           # m/s, base velocity from a contact foot's kinematics
    foot_height_noise: 0.003           # m, contact foot centre at z = foot_radius (flat ground)
    contact_height_tolerance_m: 0.01   # m, contact from kinematics when the gait gives no stance foot
    initial_position_std: 0.001        # m
    initial_velocity_std: 0.1          # m/s
    rolling_feet: true                 # contact foot spheres roll without slipping (false: centres fixed)
    gyro_bias_time_constant_s: 2.0     # s, averaging time of the gyro bias estimate (IMU orientation)
    slip_gate: false                   # true: a contact foot failing the no-slip test is released (README Reliability: why off)
    slip_gate_threshold: 16.27         # d^2 of a contact foot's 3 velocity rows: chi-square 3 dof, 99.9 % (unpushed in place <= 10)
    lockstep: false                    # true: pair IMU and joint state of one stamp (read only)
    sensor_qos: best_effort            # sensor reliability: best_effort matches every driver (read only)
    max_imu_age_s: 0.02                # realtime: an IMU sample older than this is stale, s (read only)
    diagnostics_period_s: 1.0          # s of steady time, /diagnostics at 1 Hz (read only)
    max_pending: 50                    # unpaired samples kept per sensor (read only)
