"""config/ros2_control_controllers.yaml, the controller_manager file a ros2_control user loads:
its joint lists are the contract's joint order, its frame and rate the contract's."""

import yaml

from harpy_bringup.driver_check import reference_timing
from harpy_msgs_py.contract import EFFORT_ARRAY_TOPIC
from harpy_msgs_py.model import config_dir
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES


def test_the_controllers_follow_the_contract():
    config = yaml.safe_load((config_dir() / 'ros2_control_controllers.yaml').read_text())
    manager = config['controller_manager']['ros__parameters']
    assert manager['update_rate'] == reference_timing().control_rate_hz
    assert manager['effort_controller']['type'] == 'effort_controllers/JointGroupEffortController'
    # A forward_command_controller named effort_controller subscribes ~/commands: the leg controller's
    # default effort_command_topic.
    assert EFFORT_ARRAY_TOPIC == '/effort_controller/commands'
    for controller in ('joint_state_broadcaster', 'effort_controller'):
        assert tuple(config[controller]['ros__parameters']['joints']) == JOINT_NAMES
    assert config['joint_state_broadcaster']['ros__parameters']['interfaces'] == ['position', 'velocity', 'effort']
    assert config['imu_sensor_broadcaster']['ros__parameters']['frame_id'] == BASE_FRAME
