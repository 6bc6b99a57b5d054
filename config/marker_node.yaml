# Parameters of the marker node (harpy_bringup/marker_node.py): /robot_description and the 3-D scene
# on /visualization/markers for Foxglove or RViz. Run next to the graph (or hardware drivers) with
#   harpy-markers --ros-args --params-file config/marker_node.yaml -p use_sim_time:=true
harpy_markers:
  ros__parameters:
    rate_hz: 30.0                 # marker rate, Hz, decided on the /state_estimate/odom stamps (read only)
    thrust_scale_m_per_n: 0.01    # thrust arrow length per newton, m/N
    show_ground_truth: true       # also draw /sim/ground_truth/odom in frame world, when it is published
    poll_period_s: 0.02           # steady-clock period of taking the delivered inputs and drawing, s (read only)
    diagnostics_period_s: 1.0     # steady-clock period of the /diagnostics report, s (read only)
