"""Kinematics against closed forms: IK inverts FK, Jacobians equal finite differences, CoM sums the
link masses, and FK and CoM agree with PyBullet's links of the simulated robot."""

import numpy as np
import pytest

from harpy_leg_control.kinematics import (WorkspaceError, foot_jacobian, foot_position,
                                          foot_position_and_jacobian,
                                          inverse_kinematics, l4_knee_to_foot, leg_points,
                                          whole_body_com)


def random_leg_angles(rng, count):
    """Joint values inside a band around the standing pose where the IK branch is unique."""
    return np.column_stack([rng.uniform(-0.3, 0.3, count), rng.uniform(-1.2, 0.4, count),
                            rng.uniform(-0.3, 1.2, count)])


def test_standing_pose_puts_feet_below_the_hips(model):
    # Design: stance height 0.48 m below the torso centre with the foot under the hip frontal joint.
    for leg in range(2):
        q = model.standing_joint_positions[3 * leg:3 * leg + 3]
        foot = foot_position(model, leg, q)
        assert foot[2] == pytest.approx(-(model.standing_base_height - model.foot_radius), abs=0.005)
        assert abs(foot[0]) < 0.01
        assert foot[1] == pytest.approx(model.hip_frontal_offset[leg][1], abs=1e-9)


def test_knee_to_foot_is_the_papers_l4k(model):
    # l4^K = [-l4a cos(phi_k), 0, -(l4b + l4a sin(phi_k))] in the femur frame: with zero hip angles the
    # femur frame is the base frame, so foot - knee must equal it exactly.
    for phi_k in np.linspace(-0.3, 1.5, 7):
        points = leg_points(model, 0, np.array([0.0, 0.0, phi_k]))
        expected = [-model.tibia_length * np.cos(phi_k), 0.0,
                    -(model.tarsus_length + model.tibia_length * np.sin(phi_k))]
        np.testing.assert_allclose(points.foot - points.knee, expected, atol=1e-12)
        np.testing.assert_allclose(l4_knee_to_foot(model, phi_k), expected, atol=1e-12)


def test_segment_lengths_are_preserved(model):
    rng = np.random.default_rng(1)
    for q in random_leg_angles(rng, 50):
        points = leg_points(model, 1, q)
        assert np.linalg.norm(points.hip - points.pelvis) == pytest.approx(
            np.linalg.norm(model.hip_sagittal_offset[1]), abs=1e-12)
        assert np.linalg.norm(points.knee - points.hip) == pytest.approx(model.femur_length, abs=1e-12)


@pytest.mark.parametrize('leg', [0, 1])
def test_inverse_kinematics_inverts_forward_kinematics(model, leg):
    rng = np.random.default_rng(2 + leg)
    for q in random_leg_angles(rng, 200):
        recovered = inverse_kinematics(model, leg, foot_position(model, leg, q))
        np.testing.assert_allclose(recovered, q, atol=1e-9)


def test_inverse_kinematics_rejects_unreachable_targets(model):
    reach = model.femur_length + model.tibia_length + model.tarsus_length
    with pytest.raises(WorkspaceError, match='out of reach'):
        inverse_kinematics(model, 0, model.hip_frontal_offset[0] + np.array([0.0, 0.0, -1.5 * reach]))
    with pytest.raises(WorkspaceError):
        inverse_kinematics(model, 0, model.hip_frontal_offset[0])


@pytest.mark.parametrize('leg', [0, 1])
def test_foot_jacobian_matches_finite_differences(model, leg):
    rng = np.random.default_rng(5)
    step = 1e-6
    for q in random_leg_angles(rng, 20):
        numeric = np.column_stack([
            (foot_position(model, leg, q + step * e) - foot_position(model, leg, q - step * e)) / (2 * step)
            for e in np.eye(3)])
        np.testing.assert_allclose(foot_jacobian(model, leg, q), numeric, atol=1e-8)


def test_whole_body_com_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(7)
    step = 1e-6
    q = np.concatenate(random_leg_angles(rng, 2))
    _, jacobian = whole_body_com(model, q)
    numeric = np.column_stack([
        (whole_body_com(model, q + step * e)[0] - whole_body_com(model, q - step * e)[0]) / (2 * step)
        for e in np.eye(6)])
    np.testing.assert_allclose(jacobian, numeric, atol=1e-9)


def test_whole_body_com_of_a_symmetric_pose(model):
    # Mirror-symmetric pose: the CoM lies on the sagittal plane (y = 0), and below the torso centre
    # because every leg link hangs below it while the thrusters sit only 0.16 m above.
    com, _ = whole_body_com(model, np.asarray(model.standing_joint_positions))
    assert com[1] == pytest.approx(0.0, abs=1e-12)
    assert com[2] < 0.0
    # Legs carry (4.5 - torso - 2 thrusters) / 4.5 of the mass: the CoM shift is bounded by that
    # share times the deepest point (the foot).
    leg_share = 1.0 - (model.masses.torso + 2 * model.masses.thruster) / model.total_mass
    assert com[2] > -leg_share * model.standing_base_height


@pytest.mark.parametrize('leg', [0, 1])
def test_fast_foot_position_and_jacobian_equal_the_reference_forms(model, leg):
    # The scalar form (behind foot_position and foot_jacobian) must be the same eqs. (1)-(2) as the
    # chain of rotation matrices in leg_points (checked against geometry and PyBullet); its Jacobian
    # is checked against finite differences above.
    rng = np.random.default_rng(11 + leg)
    for q in random_leg_angles(rng, 50):
        position, _ = foot_position_and_jacobian(model, leg, q)
        np.testing.assert_allclose(position, leg_points(model, leg, q).foot, atol=1e-12)


def test_forward_kinematics_matches_pybullet_link_positions(model):
    # The simulation builds its own chain from config/harpy.yaml (joint origins, axes, the geared
    # tarsus); eqs. (1)-(2) must put P, H, K and the foot where PyBullet puts those link frames, to
    # 1 mm, for random joint angles and a random base pose. The whole-body CoM must match too.
    import pybullet
    from scipy.spatial.transform import Rotation

    from harpy_sim_node.world import HarpyWorld, SimConfig

    rng = np.random.default_rng(21)
    with HarpyWorld(model, SimConfig()) as world:
        cid, robot = world.client_id, world.robot_id
        for _ in range(10):
            q = np.concatenate(random_leg_angles(rng, 2))
            position = rng.uniform(-1.0, 1.0, 3) + [0.0, 0.0, 1.0]
            orientation = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3)).as_quat()
            world.place_base(position, orientation)
            world.set_joint_positions(q)
            rotation = Rotation.from_quat(orientation).as_matrix()
            for leg, side in enumerate(('left', 'right')):
                points = leg_points(model, leg, q[3 * leg:3 * leg + 3])
                for point, link in ((points.pelvis, 'hip'), (points.hip, 'femur'),
                                    (points.knee, 'tibia'), (points.foot, 'foot')):
                    state = pybullet.getLinkState(robot, world.link_index(f'{side}_{link}'),
                                                  computeForwardKinematics=1, physicsClientId=cid)
                    np.testing.assert_allclose(position + rotation @ point, state[4], atol=1e-3,
                                               err_msg=f'{side} {link}')
            states = pybullet.getLinkStates(robot, list(range(world.num_links)), computeForwardKinematics=1,
                                            physicsClientId=cid)
            masses = [pybullet.getDynamicsInfo(robot, link, physicsClientId=cid)[0]
                      for link in range(-1, world.num_links)]
            centres = np.vstack([position] + [state[0] for state in states])
            expected_com = np.asarray(masses) @ centres / sum(masses)
            np.testing.assert_allclose(position + rotation @ whole_body_com(model, q)[0], expected_com,
                                       atol=1e-3)


def test_leg_mass_matrix_equals_pybullets_with_the_base_fixed(model):
    # Independent reference: PyBullet's mass matrix of the simulated robot (floating base, all
    # joints, the tarsus geared to -knee), whose joint block is the fixed-base mass matrix; at the
    # standing pose and at random poses within +-0.4 rad of it, both legs.
    import pybullet
    from harpy_leg_control.kinematics import LegInertia
    from harpy_msgs_py.names import JOINT_NAMES
    from harpy_sim_node.world import HarpyWorld, SimConfig
    world = HarpyWorld(model, SimConfig(gui=False))
    cid, robot = world.client_id, world.robot_id
    movable = [index for index in range(pybullet.getNumJoints(robot, physicsClientId=cid))
               if pybullet.getJointInfo(robot, index, physicsClientId=cid)[2] != pybullet.JOINT_FIXED]
    names = [pybullet.getJointInfo(robot, index, physicsClientId=cid)[1].decode() for index in movable]
    rng = np.random.default_rng(3)
    inertias = [LegInertia(model, leg) for leg in range(2)]
    for trial in range(4):
        q = np.array(model.standing_joint_positions) + (rng.uniform(-0.4, 0.4, 6) if trial else 0.0)
        positions = [0.0] * len(movable)
        for column, name in enumerate(JOINT_NAMES):
            positions[names.index(name)] = q[column]
            if name.endswith('knee'):
                positions[names.index(name.replace('knee', 'tarsus'))] = -q[column]
        mass = np.array(pybullet.calculateMassMatrix(robot, positions, physicsClientId=cid))
        base = mass.shape[0] - len(movable)
        reduce = np.zeros((mass.shape[0], base + 6))
        reduce[:base, :base] = np.eye(base)
        for column, name in enumerate(JOINT_NAMES):
            reduce[base + names.index(name), base + column] = 1.0
            if name.endswith('knee'):
                reduce[base + names.index(name.replace('knee', 'tarsus')), base + column] = -1.0
        joints = (reduce.T @ mass @ reduce)[base:, base:]
        for leg in range(2):
            np.testing.assert_allclose(inertias[leg].mass_matrix(q[3 * leg + 1], q[3 * leg + 2]),
                                       joints[3 * leg:3 * leg + 3, 3 * leg:3 * leg + 3], atol=1e-9)


def test_com_state_from_the_base_and_joints_equals_pybullets_whole_body_com(model):
    # The CoM state the estimator publishes and the leg controller computes for itself: from the
    # true base state and joints of a robot tumbling in the air under random torques and thrust
    # (joint rates up to ~30 rad/s, body rates up to ~10 rad/s), p + R c_B(q) and
    # v + R (omega x c_B + J_c q_dot) must be PyBullet's mass-weighted mean of its link positions and
    # velocities. The model's links are the simulation's, so only the solver's linkage constraint
    # separates them (measured ~1e-8 m, ~2e-6 m/s): the bounds are 1e-6 m and 1e-4 m/s.
    from harpy_msgs_py.spatial import rotation_matrix
    from harpy_sim_node.world import HarpyWorld, SimConfig

    from harpy_leg_control.kinematics import WholeBodyCom

    rng = np.random.default_rng(3)
    com_model = WholeBodyCom(model)
    with HarpyWorld(model, SimConfig()) as world:
        world.place_base(np.array([0.0, 0.0, 1.5]))
        torques = rng.uniform(-3.0, 3.0, 6)
        thrust = np.array([[1.0, 0.5, 3.0], [-0.5, 0.2, 2.0]])
        fastest = 0.0
        for _ in range(60):
            world.step(torques, thrust)
            truth, joints = world.ground_truth(), world.joint_states()
            com = com_model.com_state(truth, rotation_matrix(truth.orientation), joints.position,
                                      joints.velocity)
            position, velocity = world.whole_body_com()
            np.testing.assert_allclose(com.position, position, atol=1e-6)
            np.testing.assert_allclose(com.linear_velocity, velocity, atol=1e-4)
            np.testing.assert_array_equal(com.orientation, truth.orientation)
            fastest = max(fastest, float(np.abs(joints.velocity).max()))
    assert fastest > 10.0       # the legs really moved
