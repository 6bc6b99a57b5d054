# Harpy robot model: the one source of every robot dimension, mass, limit and friction value.
# Units are SI (m, kg, rad, N, N m, s). Frame base_link: x forward, y left, z up, origin at the
# torso centre. Vectors are given for the LEFT leg; the loader mirrors them (y -> -y) for the right.
#
# Sources: the paper (total mass 4.5 kg, joint layout P/H/K, lower-leg linkage l4^K, z0 = 0.5 m,
# step period 0.25 s) and a public Drake model of Harpy (numbers only: offsets, lengths, masses,
# thruster mounts, foot friction). Maximum thrust is not published; 25 N per thruster is our default.

mass:
  total_kg: 4.5                  # paper; the Drake masses below add up to 4.9 kg and are scaled to this
  drake_link_masses_kg:
    torso: 2.3
    thruster: 0.36               # each, fixed to the torso
    hip: 0.27                    # each, link between hip frontal (P) and hip sagittal (H) joints
    femur: 0.2                   # each
    tibia: 0.28                  # each
    tarsus: 0.09                 # each
    foot: 0.1                    # each

geometry:
  hip_frontal_offset_m: [0.0, 0.10, 0.0]     # l1^B: torso centre -> hip frontal joint P
  hip_sagittal_offset_m: [0.0655, 0.0, 0.0]  # l2^P: P -> hip sagittal joint H
  femur_length_m: 0.150                      # l3: H -> knee K, along -z of the femur frame
  tibia_length_m: 0.320                      # l4a
  tarsus_length_m: 0.129                     # l4b
  thruster_mount_m: [-0.028, 0.20, 0.16]     # l_t^B: torso centre -> thruster force point

shapes:                          # primitive shapes; inertias follow from them and the masses
  torso_box_m: [0.20, 0.16, 0.16]
  thruster_cylinder_m: {radius: 0.04, length: 0.08}
  hip_box_m: [0.08, 0.04, 0.04]
  limb_radius_m: 0.012           # femur, tibia and tarsus are cylinders of this radius
  foot_radius_m: 0.02            # point-like spherical foot

# Joint order and names come from harpy_msgs_py.contract; every one of the six must be listed.
joints:
  left_hip_frontal:   {lower_rad: -0.30, upper_rad: 0.60, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}
  left_hip_sagittal:  {lower_rad: -1.60, upper_rad: 1.20, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}
  left_knee:          {lower_rad: -0.40, upper_rad: 1.80, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}
  right_hip_frontal:  {lower_rad: -0.60, upper_rad: 0.30, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}
  right_hip_sagittal: {lower_rad: -1.60, upper_rad: 1.20, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}
  right_knee:         {lower_rad: -0.40, upper_rad: 1.80, max_torque_nm: 20.0, max_velocity_rad_s: 30.0}

friction:
  foot: 0.5                      # Drake model
  ground: 1.0                    # PyBullet multiplies the two coefficients

thrusters:
  max_force_per_thruster_n: 25.0 # not published; a parameter
  slew_rate_n_per_s: 30.0        # the controllers raise or lower the combined thrust at most this fast
                                 # (from 0 at the start): 30 N at once unloaded the stance leg too fast
  frame: world                   # world: force in any direction, combined thrust kept vertical (the
                                 # paper's theta_T = 0); body: fixed to the torso, along its z axis only

gait:
  step_period_s: 0.25            # paper / Drake model
  nominal_height_m: 0.5          # z0 of the VLIP (paper)
  footstep_rate_hz: 250.0        # footholds are planned at this rate (the planner), and awaited at it in
                                 # lockstep (the leg controller): every 2nd 500 Hz tick (at 100 Hz and
                                 # below touchdowns were missed after pushes and at 25 N; 50 Hz fell)

standing:                        # pose the simulation resets to (feet on the ground)
  base_height_m: 0.50
  hip_frontal_rad: 0.0
  hip_sagittal_rad: -0.545
  knee_rad: 0.310
