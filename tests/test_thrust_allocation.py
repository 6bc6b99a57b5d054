"""Thrust allocation against statics: the two thruster forces must add up to the commanded combined
thrust (vertical in the world), and their moments about the base origin, from the mount geometry
l_t^B of config/harpy.yaml, must equal the commanded roll and yaw moments; per-thruster limits hold."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harpy_leg_control.thrust_allocation import ThrustAllocator


def moments(model, forces):
    """Sum over thrusters of p_T x f (base frame, about the base origin)."""
    return sum(np.cross(model.thruster_mount[i], forces[i]) for i in range(2))


def random_rotations(count, max_angle, seed):
    rng = np.random.default_rng(seed)
    vectors = rng.normal(size=(count, 3))
    vectors *= (rng.uniform(0, max_angle, count) / np.linalg.norm(vectors, axis=1))[:, None]
    return Rotation.from_rotvec(vectors).as_matrix()


def test_forces_sum_to_vertical_thrust_and_moments_match(model):
    allocator = ThrustAllocator(model)
    rng = np.random.default_rng(0)
    for rotation in random_rotations(50, 0.4, 1):
        thrust = rng.uniform(0.0, 30.0)
        roll, yaw = rng.uniform(-1.0, 1.0, 2)
        forces, clamped = allocator.allocate(rotation, thrust, roll, yaw)
        assert not clamped
        # Sum of forces, rotated to the world, is the vertical combined thrust (theta_T = 0).
        np.testing.assert_allclose(rotation @ forces.sum(axis=0), [0.0, 0.0, thrust], atol=1e-9)
        moment = moments(model, forces)
        assert moment[0] == pytest.approx(roll, abs=1e-9)
        assert moment[2] == pytest.approx(yaw, abs=1e-9)
        # Pitch is not allocatable: it is whatever the combined force gives at the mounts' centre.
        centre = model.thruster_mount.mean(axis=0)
        assert moment[1] == pytest.approx(np.cross(centre, forces.sum(axis=0))[1], abs=1e-9)
        # No internal lateral squeeze: the y components are equal.
        assert forces[0, 1] == pytest.approx(forces[1, 1], abs=1e-12)


def test_zero_thrust_gives_a_pure_couple(model):
    allocator = ThrustAllocator(model)
    forces, _ = allocator.allocate(np.eye(3), 0.0, 2.0, -0.5)
    np.testing.assert_allclose(forces[0], -forces[1], atol=1e-12)
    # Roll moment 2 N m from opposite vertical forces on a lever of 2 * 0.20 m: 5 N each.
    half_span = model.thruster_mount[0][1]
    assert forces[0, 2] == pytest.approx(2.0 / (2 * half_span))
    assert forces[0, 0] == pytest.approx(0.5 / (2 * half_span))


def test_differential_is_reduced_first_when_a_thruster_saturates(model):
    allocator = ThrustAllocator(model)
    limit = model.max_thrust_per_thruster
    thrust = 1.6 * limit                         # each thruster carries 0.8 of its limit
    forces, clamped = allocator.allocate(np.eye(3), thrust, 10.0, 0.0)
    assert clamped
    assert np.all(np.linalg.norm(forces, axis=1) <= limit + 1e-9)
    assert np.linalg.norm(forces, axis=1).max() == pytest.approx(limit)
    # The combined thrust is kept; the roll moment keeps its sign but shrinks to what fits:
    # (0.8 + d) limit = limit per thruster -> d = 0.2 limit, moment = 2 * half_span * 0.2 limit.
    np.testing.assert_allclose(forces.sum(axis=0), [0.0, 0.0, thrust], atol=1e-9)
    half_span = model.thruster_mount[0][1]
    assert moments(model, forces)[0] == pytest.approx(2 * half_span * 0.2 * limit)


def test_combined_thrust_beyond_both_thrusters_is_scaled(model):
    allocator = ThrustAllocator(model)
    limit = model.max_thrust_per_thruster
    forces, clamped = allocator.allocate(np.eye(3), 3.0 * limit, 1.0, 1.0)
    assert clamped
    np.testing.assert_allclose(forces, [[0.0, 0.0, limit], [0.0, 0.0, limit]], atol=1e-9)


def test_horizontal_thrust_adds_to_the_combined_force_with_the_same_moments(model):
    # The planner's horizontal thrust f (world x, y): the sum of the forces in the world is
    # (f_x, f_y, u_t), roll and yaw moments about the base origin are still the commanded ones.
    allocator = ThrustAllocator(model)
    rng = np.random.default_rng(4)
    for rotation in random_rotations(50, 0.3, 5):
        thrust = rng.uniform(0.0, 20.0)
        f_x, f_y = rng.uniform(-10.0, 10.0, 2)
        roll, yaw = rng.uniform(-0.5, 0.5, 2)
        forces, clamped = allocator.allocate(rotation, thrust, roll, yaw, f_x, f_y)
        assert not clamped
        np.testing.assert_allclose(rotation @ forces.sum(axis=0), [f_x, f_y, thrust], atol=1e-9)
        moment = moments(model, forces)
        assert moment[0] == pytest.approx(roll, abs=1e-9)
        assert moment[2] == pytest.approx(yaw, abs=1e-9)
        assert np.all(np.linalg.norm(forces, axis=1) <= allocator.max_per_thruster + 1e-9)


def test_horizontal_thrust_within_the_budget_keeps_each_thruster_in_its_limit(model):
    # Upright, with the horizontal thrust at the planner's budget for 15 N (reserve 0), each thruster
    # carries (f / 2, u_t / 2), exactly its limit: no clamping and no thruster beyond it.
    from harpy_cp_planner.footstep_planner import horizontal_thrust_budget
    allocator = ThrustAllocator(model)
    limit = allocator.max_per_thruster
    budget = horizontal_thrust_budget(15.0, limit, 0.0)
    assert budget == pytest.approx(2.0 * np.sqrt(limit ** 2 - 7.5 ** 2))
    forces, clamped = allocator.allocate(np.eye(3), 15.0, 0.0, 0.0, -budget, 0.0)
    np.testing.assert_allclose(np.linalg.norm(forces, axis=1), limit, rtol=1e-12)
    np.testing.assert_allclose(forces[:, 0], -0.5 * budget)
    assert not clamped


def test_yaw_moment_is_the_half_span_times_the_fore_aft_thrust_difference(model):
    # Turning (harpy_leg_control.heading): upright, with no roll moment, a yaw moment M is made only
    # by a fore-aft difference. From the mounts of config/harpy.yaml, +/- a (0, a_y, 0) about their
    # centre, the differential part d = (f_L - f_R) / 2 gives 2 (a x d)_z = -2 a_y d_x, so
    # M = a_y (f_R,x - f_L,x): a right thruster pushing forward and a left one backward turn the
    # robot to the left (+z). The common thrust stays vertical and equal on both sides.
    allocator = ThrustAllocator(model)
    mounts = np.asarray(model.thruster_mount, dtype=float)
    half_span = 0.5 * (mounts[0, 1] - mounts[1, 1])
    assert half_span == pytest.approx(0.20)              # the Drake model's +/-0.20 m mounts
    for thrust, yaw in ((0.0, 0.5), (15.0, -1.2), (30.0, 2.0)):
        forces, clamped = allocator.allocate(np.eye(3), thrust, 0.0, yaw)
        assert not clamped
        left, right = forces
        assert right[0] - left[0] == pytest.approx(yaw / half_span, abs=1e-12)
        assert right[0] == pytest.approx(-left[0], abs=1e-12)       # no net fore-aft force
        np.testing.assert_allclose([left[1], left[2], right[1], right[2]],
                                   [0.0, thrust / 2, 0.0, thrust / 2], atol=1e-12)
        np.testing.assert_allclose(moments(model, forces), [0.0, np.cross(mounts.mean(axis=0),
                                                                          forces.sum(axis=0))[1], yaw],
                                   atol=1e-12)


def test_body_fixed_thrusters_push_along_the_torso_z_axis(model):
    # Thrusters fixed to the torso: each force is along base z, so the combined force in the world is
    # u_t R_B e_z, the torso's z axis (third column of the rotation): it tilts with the torso and its
    # vertical part is u_t cos(tilt) = u_t R_B[2, 2]. The roll moment about base x, sum y_i f_i, is
    # the command; no yaw moment can be made (forces along z at x = c_x give none).
    from harpy_msgs_py.model import with_thrust_frame
    allocator = ThrustAllocator(with_thrust_frame(model, 'body'))
    assert allocator.body_fixed
    rng = np.random.default_rng(2)
    for rotation in random_rotations(50, 0.4, 3):
        thrust = rng.uniform(5.0, 30.0)
        roll, yaw = rng.uniform(-0.5, 0.5, 2)
        forces, clamped = allocator.allocate(rotation, thrust, roll, yaw, horizontal_x=3.0, horizontal_y=-2.0)
        assert not clamped
        np.testing.assert_array_equal(forces[:, :2], 0.0)
        world_total = rotation @ forces.sum(axis=0)
        np.testing.assert_allclose(world_total, thrust * rotation[:, 2], atol=1e-9)
        assert world_total[2] == pytest.approx(thrust * np.cos(np.arccos(rotation[2, 2])), abs=1e-9)
        moment = moments(model, forces)
        assert moment[0] == pytest.approx(roll, abs=1e-9)
        assert moment[2] == pytest.approx(0.0, abs=1e-12)


def test_body_fixed_thrusters_only_push_and_stay_within_their_limit(model):
    # Magnitudes stay in [0, T]: at 2 N combined a 1 N m roll command (needs 2.5 N of differential
    # at |a| = 0.2 m) is cut to the 1 N one thruster can drop; above 2 T the sum is cut to 2 T.
    from harpy_msgs_py.model import with_thrust_frame
    allocator = ThrustAllocator(with_thrust_frame(model, 'body'))
    limit = model.max_thrust_per_thruster
    forces, clamped = allocator.allocate(np.eye(3), 2.0, 1.0, 0.0)
    assert clamped
    np.testing.assert_allclose(forces[:, 2], [2.0, 0.0], atol=1e-12)
    forces, clamped = allocator.allocate(np.eye(3), 2.0 * limit + 10.0, 0.5, 0.0)
    assert clamped
    np.testing.assert_allclose(forces[:, 2], [limit, limit], atol=1e-12)
