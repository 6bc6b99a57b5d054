"""Every topic's name and ROS message type name, without rclpy (pure Python).

The single spelling of each topic name. :mod:`harpy_msgs_py.contract` builds the rclpy topics
(message classes, QoS) on these and checks at import that each class matches its type name; code
that must not import rclpy (bag tools, driver checks, studies) imports the names from here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TopicName:
    """A topic's name and its message type as ``pkg/msg/Type``."""

    name: str
    type_name: str
    hardware: bool = True
    """False for simulation-only topics (``/sim/...``) that control nodes must never use."""


CLOCK = TopicName('/clock', 'rosgraph_msgs/msg/Clock')
JOINT_STATES = TopicName('/joint_states', 'sensor_msgs/msg/JointState')
IMU = TopicName('/imu/data', 'sensor_msgs/msg/Imu')
JOINT_COMMANDS = TopicName('/joint_commands', 'sensor_msgs/msg/JointState')
THRUSTER_COMMAND = TopicName('/thrusters/command', 'std_msgs/msg/Float64MultiArray')
CMD_VEL = TopicName('/cmd_vel', 'geometry_msgs/msg/Twist')
STATE_ESTIMATE = TopicName('/state_estimate/odom', 'nav_msgs/msg/Odometry')
COM_ESTIMATE = TopicName('/state_estimate/com', 'nav_msgs/msg/Odometry')
CAPTURE_POINT = TopicName('/planner/capture_point', 'geometry_msgs/msg/PointStamped')
FOOTSTEP = TopicName('/planner/footstep', 'geometry_msgs/msg/PoseStamped')
CONTROL_EFFORT = TopicName('/planner/control_effort', 'geometry_msgs/msg/Vector3Stamped')
HORIZONTAL_THRUST = TopicName('/planner/horizontal_thrust', 'geometry_msgs/msg/Vector3Stamped')
STANCE_FOOT = TopicName('/gait/stance_foot', 'nav_msgs/msg/Odometry')
THRUST_SETPOINT = TopicName('/thrusters/combined_setpoint', 'geometry_msgs/msg/Vector3Stamped')
DIAGNOSTICS = TopicName('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
GROUND_TRUTH = TopicName('/sim/ground_truth/odom', 'nav_msgs/msg/Odometry', hardware=False)
CONTACT_LEFT = TopicName('/sim/contacts/left', 'geometry_msgs/msg/WrenchStamped', hardware=False)
CONTACT_RIGHT = TopicName('/sim/contacts/right', 'geometry_msgs/msg/WrenchStamped', hardware=False)
PUSH = TopicName('/sim/push', 'geometry_msgs/msg/WrenchStamped', hardware=False)
ROBOT_DESCRIPTION = TopicName('/robot_description', 'std_msgs/msg/String')
MARKERS = TopicName('/visualization/markers', 'visualization_msgs/msg/MarkerArray')

EFFORT_ARRAY_TOPIC = '/effort_controller/commands'
"""Default topic of the ros2_control form of the joint command (see :mod:`harpy_msgs_py.contract`)."""
