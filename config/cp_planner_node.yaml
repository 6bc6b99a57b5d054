# Parameters of the harpy_cp_planner node (capture point + condensed QP footstep planner).
# Run: harpy-cp-planner --ros-args --params-file config/cp_planner_node.yaml
# Robot-derived values (z0, mass_kg, stance_half_width, step_period, reach_limit, friction_reach, and rate_hz =
# gait.footstep_rate_hz, which the leg controller shares) default to
# config/harpy.yaml and are not repeated here; set them here only to override the model.
harpy_cp_planner:
  ros__parameters:
    q_diag: [100.0, 100.0, 0.1, 0.1]   # Q for [p_x, p_y, xi_x, xi_y] (paper)
    r_diag: [50.0, 55.0]               # R for [u_x, u_y] (paper)
    k_gain: [1.0, 1.0]                 # K_x, K_y of eq. 17 (paper)
    horizon: 20                        # N steps
    dt: 0.025                          # QP step, s: a tenth of the 0.25 s step period (N dt = 2 steps)
    u_max: [0.1, 0.1]                  # |u_k| per axis, m/s (paper: unpublished; 0.2+ fell at 0 N in the direct loop)
    x_d: [0.0, 0.0, 0.0, 0.0]          # state reference (paper)
    thrust_source: topic               # 'topic': the u_t the leg controller applies (/thrusters/combined_setpoint z,
                                       # set by its thrust_n), or 'parameter': thrust_n below
    thrust_n: 0.0                      # combined vertical thrust, N (< m g): with 'parameter', and before the first setpoint
    use_qp: true                       # false: plain velocity capture point (paper's comparison)
    thrust_in_qp: false                # true: the QP also chooses the horizontal thrust (beyond the paper)
    thrust_r_diag: [0.01, 0.01]        # R for [f_x, f_y] with thrust_in_qp, per N^2
    thrust_reserve_n: 5.0              # N per thruster kept for roll/yaw differential thrust (thrust_in_qp)
    track_gait_orbit: true             # QP ignores the in-place gait's own lateral sway
    predict_touchdown: false           # true: plan from the LIP-predicted CoM state at step_start + T
    min_foot_separation: 0.05          # m
    thrust_tolerance_n: 0.05           # N
    eps_abs: 1.0e-7
    eps_rel: 1.0e-7
    max_iter: 4000
    time_limit_s: 0.0                  # 0 = none (deterministic lockstep)
    lockstep: false                    # true: every CoM estimate reliably (lockstep sim); false: the newest, best effort (read only)
    tool_rate_hz: 100.0                # Hz, /planner/capture_point and /planner/control_effort (tools only)
    max_cmd_vel: [0.7, 0.25]           # |cmd_vel| limit per axis (x, y), m/s; beyond it clamped (direct loop:
                                       # 0.7 forward walks; 0.3 sideways tilts 16 deg)
    max_cmd_acceleration: 1.0          # m/s^2: the planner ramps the commanded velocity at this rate
    walking_orbit: true                # footholds of the periodic LIP gait at the commanded velocity
    diagnostics_period_s: 1.0          # steady time, s
