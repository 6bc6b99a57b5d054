# ros2_control controllers for running the Harpy stack on a robot whose joints are exposed through
# ros2_control (a controller_manager parameter file, not a parameter file of this stack's nodes).
# With it:
#   - joint_state_broadcaster publishes /joint_states (position, velocity, effort) for the six joints;
#   - effort_controller (effort_controllers/JointGroupEffortController, a forward_command_controller)
#     takes /effort_controller/commands, std_msgs/Float64MultiArray of the six efforts in N m, in the
#     order of its `joints` list, which must be the contract's (harpy_msgs_py/names.py JOINT_NAMES);
#   - imu_sensor_broadcaster publishes the torso IMU as sensor_msgs/Imu on ~/imu: remap it to
#     /imu/data (e.g. --ros-args -r /imu_sensor_broadcaster/imu:=/imu/data).
# Then run the leg controller with -p joint_command_output:=effort_array (or `both`); thruster
# commands stay on /thrusters/command, for a driver node of the thrusters' own.
# Check the result with `harpy check-driver --effort-array` before the robot stands: a plain
# forward_command_controller keeps applying its last command for ever, so unless the hardware
# interface has a watchdog of its own, the `watchdog` check fails, as it should.
# tests/test_ros2_control_config.py checks the joint lists against the contract and the rate
# against the reference driver's (config/sim_node.yaml).
controller_manager:
  ros__parameters:
    update_rate: 500  # Hz, the contract's control rate

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    effort_controller:
      type: effort_controllers/JointGroupEffortController

    imu_sensor_broadcaster:
      type: imu_sensor_broadcaster/IMUSensorBroadcaster

joint_state_broadcaster:
  ros__parameters:
    joints:
      - left_hip_frontal
      - left_hip_sagittal
      - left_knee
      - right_hip_frontal
      - right_hip_sagittal
      - right_knee
    interfaces:
      - position
      - velocity
      - effort

effort_controller:
  ros__parameters:
    joints:
      - left_hip_frontal
      - left_hip_sagittal
      - left_knee
      - right_hip_frontal
      - right_hip_sagittal
      - right_knee

imu_sensor_broadcaster:
  ros__parameters:
    sensor_name: imu
    frame_id: base_link
