"""The scene geometry (harpy_bringup.scene) against PyBullet's link frames and the leg kinematics.

Independent references: PyBullet's forward kinematics of the simulated robot (link frames of the URDF
at the same base pose and joint angles, and HarpyWorld's whole-body CoM from its link masses), and
eqs. (1)-(2) of harpy_leg_control.kinematics for the foot markers.
"""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from harpy_bringup.scene import (ESTIMATE_COLORS, LEG_POINTS, Scene, scene_markers, skeleton)
from harpy_leg_control.kinematics import foot_position
from harpy_msgs_py.names import FOOT_FRAMES, ODOM_FRAME, WORLD_FRAME
from harpy_msgs_py.spatial import rotation_matrix
from harpy_sim_node.world import HarpyWorld, SimConfig

POSITION = np.array([0.3, -0.2, 0.55])
ORIENTATION = np.array([0.05, -0.08, 0.3, 1.0]) / np.linalg.norm([0.05, -0.08, 0.3, 1.0])
JOINTS = np.array([0.12, -0.7, 0.5, -0.2, -0.3, 0.9])
LINK_OF_POINT = {'pelvis': 'hip', 'hip': 'femur', 'knee': 'tibia', 'ankle': 'tarsus', 'foot': 'foot'}
"""Each leg point is the origin of the URDF link that hangs from it."""


@pytest.fixture(scope='module')
def posed_world(model):
    world = HarpyWorld(model, SimConfig(gravity=0.0))
    world.place_base(POSITION, ORIENTATION)
    world.set_joint_positions(JOINTS)
    yield world
    world.close()


def link_origin(world: HarpyWorld, link: str) -> np.ndarray:
    state = pybullet.getLinkState(world.robot_id, world.link_index(link), computeForwardKinematics=1,
                                  physicsClientId=world.client_id)
    return np.array(state[4])


def test_skeleton_points_are_pybullets_link_frames(posed_world, model):
    # To a micrometre: PyBullet's link frames carry round-off of order 1e-8 m here.
    body = skeleton(model, WORLD_FRAME, POSITION, ORIENTATION, JOINTS)
    assert body.frame_id == WORLD_FRAME
    for leg, side in enumerate(('left', 'right')):
        for index, point in enumerate(LEG_POINTS):
            expected = link_origin(posed_world, f'{side}_{LINK_OF_POINT[point]}')
            np.testing.assert_allclose(body.legs[leg, index], expected, atol=1e-6, err_msg=f'{side} {point}')
        np.testing.assert_allclose(body.thrusters[leg], link_origin(posed_world, f'{side}_thruster'),
                                   atol=1e-6)
    com, _ = posed_world.whole_body_com()
    np.testing.assert_allclose(body.com, com, atol=1e-6)


def test_torso_corners_are_the_box_in_the_base_frame(model):
    body = skeleton(model, ODOM_FRAME, POSITION, ORIENTATION, JOINTS)
    local = (body.torso_corners - POSITION) @ rotation_matrix(ORIENTATION)
    np.testing.assert_allclose(np.abs(local), np.tile(0.5 * np.asarray(model.torso_box), (8, 1)), atol=1e-12)
    assert len({tuple(np.sign(row)) for row in local}) == 8


def markers_by_key(markers):
    return {(m.namespace, m.marker_id): m for m in markers}


def test_foot_markers_are_the_forward_kinematics_and_the_stance_foot_is_marked(model):
    body = skeleton(model, ODOM_FRAME, POSITION, ORIENTATION, JOINTS)
    markers = markers_by_key(scene_markers(Scene(estimate=body, stance_foot='right_foot')))
    rotation = rotation_matrix(ORIENTATION)
    for leg, foot_frame in enumerate(FOOT_FRAMES):
        foot = markers[('estimate/feet', leg)]
        expected = POSITION + rotation @ foot_position(model, leg, JOINTS[3 * leg:3 * leg + 3])
        np.testing.assert_allclose(foot.position, expected, atol=1e-12)
        assert foot.frame_id == ODOM_FRAME and foot.kind == 'sphere'
        stance = foot_frame == 'right_foot'
        assert foot.color == (ESTIMATE_COLORS.stance_foot if stance else ESTIMATE_COLORS.foot)
    # The leg line list ends each leg's last segment at the foot.
    legs = markers[('estimate/legs', 0)]
    segments = np.array(legs.points).reshape(-1, 2, 3)
    np.testing.assert_allclose(segments[3, 1], markers[('estimate/feet', 0)].position, atol=1e-12)
    np.testing.assert_allclose(segments[7, 1], markers[('estimate/feet', 1)].position, atol=1e-12)


def test_thrust_arrows_start_at_the_mounts_and_scale_the_force_into_odom(model):
    body = skeleton(model, ODOM_FRAME, POSITION, ORIENTATION, JOINTS)
    thrust = np.array([[1.0, 0.0, 10.0], [0.0, -2.0, 12.0]])   # N, base_link
    markers = markers_by_key(scene_markers(Scene(estimate=body, thrust=thrust), thrust_scale_m_per_n=0.02))
    rotation = rotation_matrix(ORIENTATION)
    for index in range(2):
        start, end = np.array(markers[('estimate/thrust', index)].points)
        np.testing.assert_allclose(start, POSITION + rotation @ model.thruster_mount[index], atol=1e-12)
        np.testing.assert_allclose(end - start, 0.02 * rotation @ thrust[index], atol=1e-12)


def test_namespaces_and_ids_are_stable_and_unknowns_are_left_out(model):
    estimate = skeleton(model, ODOM_FRAME, POSITION, ORIENTATION, JOINTS)
    truth = skeleton(model, WORLD_FRAME, POSITION + 0.01, ORIENTATION, JOINTS)
    full = Scene(estimate=estimate, stance_foot='left_foot', foothold=np.array([0.4, -0.1, 0.0]),
                 capture_point=np.array([0.35, -0.15, 0.0]), thrust=np.zeros((2, 3)), truth=truth)
    first = scene_markers(full)
    keys = [(m.namespace, m.marker_id) for m in first]
    assert len(keys) == len(set(keys))        # a viewer replaces each marker in place
    moved = Scene(estimate=skeleton(model, ODOM_FRAME, POSITION + 0.1, ORIENTATION, -JOINTS * 0.5),
                  stance_foot='right_foot', foothold=np.zeros(3), capture_point=np.ones(3),
                  thrust=np.ones((2, 3)), truth=truth)
    assert [(m.namespace, m.marker_id) for m in scene_markers(moved)] == keys
    frames = {m.namespace: m.frame_id for m in first}
    assert {frame for name, frame in frames.items() if name.startswith('ground_truth/')} == {WORLD_FRAME}
    assert {frame for name, frame in frames.items() if name.startswith('estimate/')} == {ODOM_FRAME}
    markers = markers_by_key(first)
    np.testing.assert_allclose(markers[('estimate/foothold', 0)].position, full.foothold)
    np.testing.assert_allclose(markers[('estimate/capture_point', 0)].position, full.capture_point)
    np.testing.assert_allclose(markers[('estimate/com', 0)].position, estimate.com)
    only_estimate = {m.namespace for m in scene_markers(Scene(estimate=estimate))}
    assert only_estimate == {'estimate/torso', 'estimate/legs', 'estimate/joints', 'estimate/feet',
                             'estimate/com'}
