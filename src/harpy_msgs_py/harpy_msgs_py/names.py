"""Names shared by every part of the stack: joints, frames, nodes (no ROS imports).

Topic names, types and QoS live in :mod:`harpy_msgs_py.contract`; this module holds the facts that
pure cores need too.
"""

JOINT_NAMES: tuple[str, ...] = (
    'left_hip_frontal',
    'left_hip_sagittal',
    'left_knee',
    'right_hip_frontal',
    'right_hip_sagittal',
    'right_knee',
)
"""The six actuated joints, in the order every array of joint values uses."""

NUM_JOINTS = len(JOINT_NAMES)
LEGS: tuple[str, ...] = ('left', 'right')
"""Leg order; leg i owns joints 3 i .. 3 i + 2 (hip frontal, hip sagittal, knee)."""

THRUSTERS: tuple[str, ...] = ('left', 'right')
THRUSTER_AXES: tuple[str, ...] = ('x', 'y', 'z')

WORLD_FRAME = 'world'
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
COM_FRAME = 'com'
FOOT_FRAMES: tuple[str, ...] = ('left_foot', 'right_foot')

SIM_NODE = 'harpy_sim'
PLANNER_NODE = 'harpy_cp_planner'
RECORDER_NODE = 'harpy_recorder'
MARKER_NODE = 'harpy_markers'
CONTROL_NODE = 'harpy_control'
"""The control loop (estimator, planner and leg controller chained in one node)."""
