"""Shared fixtures. DDS isolation: every test session picks a ROS domain id of its own (from its
pid) and keeps discovery on localhost, so two runs on one machine never see each other."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_DOMAIN_ID'] = str(100 + os.getpid() % 100)


@pytest.fixture(scope='session')
def domain_id() -> int:
    """The ROS domain id of this test session (also exported as ROS_DOMAIN_ID for subprocesses)."""
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture
def ros_context(domain_id):
    """A fresh rclpy context on this session's domain; shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    context.try_shutdown()


@pytest.fixture(scope='session')
def model():
    """The robot model from config/harpy.yaml."""
    from harpy_msgs_py.model import load_model
    return load_model()


WALK_DURATION_S = 3.0
WALK_VELOCITY_M_S = 0.2


@pytest.fixture(scope='session')
def walking_bag(tmp_path_factory, domain_id):
    """Bag of a short recorded lockstep graph run walking forward at WALK_VELOCITY_M_S for
    WALK_DURATION_S of sim time (shared by the marker and render tests: one run for both)."""
    from harpy_bringup.graph import GraphOptions, run_graph
    bag_dir = tmp_path_factory.mktemp('walking') / 'bag'
    result = run_graph(GraphOptions(duration_s=WALK_DURATION_S, cmd_vel=(WALK_VELOCITY_M_S, 0.0),
                                    record_dir=bag_dir), domain_id=domain_id)
    assert result.summary.survived
    return bag_dir
