"""HarpyWorld against physics: free fall, thrust, the parallel linkage, contacts, sensors, limits.

Every expected value comes from mechanics (Newton/Euler, the mount geometry, the paper's l4^K) or
from the model file, never from a previous run of the simulation.
"""

import numpy as np
import pybullet
import pytest

from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import NUM_JOINTS
from harpy_msgs_py.spatial import rotation_matrix, rot_x, tilt_angle
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

NO_THRUST = np.zeros((2, 3))


@pytest.fixture
def world(model):
    sim = HarpyWorld(model)
    yield sim
    sim.close()


@pytest.fixture
def zero_g_world(model):
    """Zero gravity: the robot floats, so every external force is ours alone."""
    sim = HarpyWorld(model, SimConfig(gravity=0.0))
    sim.place_base(np.array([0.0, 0.0, 2.0]))
    yield sim
    sim.close()


def hold_pose(world, target, kp=80.0, kd=2.0):
    """Joint PD torques towards ``target`` from the (noise-free here) encoders."""
    joints = world.joint_states()
    return kp * (target - joints.position) - kd * joints.velocity


def test_reset_stands_on_both_feet(world, model):
    # Standing pose: feet touch the ground (sphere centre one radius above z = 0), base near the
    # configured standing height, sim time zero, at rest.
    feet = world.foot_positions()
    np.testing.assert_allclose(feet[:, 2], model.foot_radius, atol=1e-6)
    np.testing.assert_allclose(feet[:, 1], model.hip_frontal_offset[:, 1], atol=1e-9)
    assert world.ground_truth().position[2] == pytest.approx(model.standing_base_height, abs=0.005)
    assert world.time_ns == 0
    np.testing.assert_allclose(world.joint_states().position, model.standing_joint_positions,
                               atol=1e-12)


def test_time_is_exact_integer_nanoseconds(world):
    # 500 Hz control: each step is exactly 2,000,000 ns; 1000 steps are exactly 2 s.
    for _ in range(1000):
        world.step(np.zeros(NUM_JOINTS), NO_THRUST)
    assert world.time_ns == 2_000_000_000
    assert isinstance(world.time_ns, int)
    assert world.joint_states().stamp_ns == world.imu().stamp_ns == world.time_ns


def test_free_fall_with_zero_torque_accelerates_at_g(world, model):
    # A robot released at rest in the air with zero torques falls at g: uniform gravity gives no
    # internal forces, so every link (the base included) accelerates at -g, and the IMU (proper
    # acceleration a - g) reads zero.
    world.place_base(np.array([0.0, 0.0, 2.0]))
    world.step(np.zeros(NUM_JOINTS), NO_THRUST)
    imu = world.imu()
    base = world.ground_truth()
    dt = 1.0 / world.config.control_rate_hz
    assert base.linear_velocity[2] / dt == pytest.approx(-GRAVITY, rel=1e-3)
    np.testing.assert_allclose(imu.linear_acceleration, 0.0, atol=0.01 * GRAVITY)
    # Over 0.3 s the whole-body CoM follows z0 - g t^2 / 2 (semi-implicit Euler: within 1 cm).
    com0, _ = world.whole_body_com()
    steps = 150
    for _ in range(steps):
        world.step(np.zeros(NUM_JOINTS), NO_THRUST)
    t = (steps + 1) * dt
    com, com_velocity = world.whole_body_com()
    drop_expected = 0.5 * GRAVITY * t ** 2 - 0.5 * GRAVITY * dt ** 2
    assert com0[2] - com[2] == pytest.approx(drop_expected, abs=0.01)
    assert com_velocity[2] == pytest.approx(-GRAVITY * t, rel=1e-3)
    np.testing.assert_allclose(world.joint_states().velocity, 0.0, atol=1e-6)


def test_imu_reads_plus_g_along_body_z_at_rest(world):
    # Proper acceleration of a body at rest is -g expressed in the body: R^T [0, 0, g].
    tilted = np.array([np.sin(0.2), 0.0, 0.0, np.cos(0.2)])   # 0.4 rad about x
    world.place_base(np.array([0.0, 0.0, 2.0]), tilted)
    imu = world.imu()
    np.testing.assert_allclose(imu.linear_acceleration, rot_x(0.4).T @ [0.0, 0.0, GRAVITY],
                               atol=1e-9)
    np.testing.assert_allclose(imu.orientation, tilted, atol=1e-9)


def test_pd_locked_standing_robot_stays_up(world, model):
    # Point feet give no moment about the line through the feet, so in pitch the PD-locked robot is
    # an inverted pendulum: the test balances it with a fore-aft thrust F_x = -(m g / h)(3 e + 0.5 e')
    # (e: CoM ahead of the feet, h: thruster height over the ground; 3x the static balance). The legs
    # locked by PD must then carry the whole weight: contact normal forces sum to m g, the base keeps
    # its height and the torso stays level.
    mass = model.total_mass
    target = model.standing_joint_positions
    base0 = world.ground_truth().position.copy()
    normal_sum = []
    for step in range(1000):
        com, com_velocity = world.whole_body_com()
        feet = world.foot_positions()
        height = base0[2] + model.thruster_mount[0, 2]
        error = com[0] - feet[:, 0].mean()
        force_x = -(mass * GRAVITY / height) * (3.0 * error + 0.5 * com_velocity[0])
        thrust = np.array([[force_x / 2, 0.0, 0.0], [force_x / 2, 0.0, 0.0]])
        world.step(hold_pose(world, target, kp=150.0, kd=3.0), thrust)
        if step >= 500:
            left, right = world.contact_forces()
            normal_sum.append(left.force[2] + right.force[2])
    base = world.ground_truth()
    assert base.position[2] == pytest.approx(base0[2], abs=0.01)
    assert tilt_angle(base.orientation) < np.radians(3.0)
    assert np.mean(normal_sum) == pytest.approx(mass * GRAVITY, rel=0.02)


def test_contact_forces_obey_newton(world, model):
    # Whole-body Newton: m dv_com/dt = contact forces + push + m g, every control period
    # (1 kHz here so that one step is one physics step). Checks signs and frames of the contacts.
    world = HarpyWorld(model, SimConfig(control_rate_hz=1000.0))
    try:
        mass = model.total_mass
        push = np.array([3.0, 2.0, 0.0])
        for _ in range(40):
            _, v0 = world.whole_body_com()
            world.push(push, 0.001)
            world.step(hold_pose(world, model.standing_joint_positions), NO_THRUST)
            _, v1 = world.whole_body_com()
            left, right = world.contact_forces()
            expected = left.force + right.force + push + mass * np.array([0.0, 0.0, -GRAVITY])
            np.testing.assert_allclose(mass * (v1 - v0) / 1e-3, expected, atol=0.05)
        assert left.force[2] > 0.0 and right.force[2] > 0.0
    finally:
        world.close()


def test_upward_thrust_accelerates_at_thrust_over_mass(zero_g_world, model):
    # Zero gravity, combined upward thrust T: the whole-body CoM accelerates at T / m (Newton); the
    # joints are held by PD so the torso moves with it, and the IMU reads T / m along body z.
    world = zero_g_world
    thrust_total = 20.0
    thrust = np.array([[0.0, 0.0, thrust_total / 2], [0.0, 0.0, thrust_total / 2]])
    target = world.joint_states().position
    _, v0 = world.whole_body_com()
    steps = 50
    for _ in range(steps):
        world.step(hold_pose(world, target), thrust)
    _, v1 = world.whole_body_com()
    acceleration = (v1[2] - v0[2]) * world.config.control_rate_hz / steps
    assert acceleration == pytest.approx(thrust_total / model.total_mass, rel=0.02)
    assert world.imu().linear_acceleration[2] == pytest.approx(thrust_total / model.total_mass,
                                                               rel=0.02)


def test_differential_thrust_gives_the_mount_roll_torque(zero_g_world, model):
    # Left thruster +F z, right -F z: net force zero, moment sum(r_i x f_i) = (2 F y_mount, 0, 0)
    # from the mount geometry (the x offsets cancel). Euler: dL/dt equals that moment.
    world = zero_g_world
    force = 2.0
    thrust = np.array([[0.0, 0.0, force], [0.0, 0.0, -force]])
    mounts = model.thruster_mount
    expected_torque = np.cross(mounts[0], thrust[0]) + np.cross(mounts[1], thrust[1])
    assert expected_torque[0] == pytest.approx(2 * force * mounts[0, 1])
    target = world.joint_states().position
    momentum0 = world.angular_momentum()
    com0, _ = world.whole_body_com()
    steps = 25
    for _ in range(steps):
        world.step(hold_pose(world, target), thrust)
    elapsed = steps / world.config.control_rate_hz
    change = world.angular_momentum() - momentum0
    np.testing.assert_allclose(change, expected_torque * elapsed,
                               atol=0.02 * np.linalg.norm(expected_torque) * elapsed)
    # Zero net force: the CoM stays put (up to the constraint solver's residual, far below the
    # F t / m = 0.02 m/s one thruster alone would give).
    com, com_velocity = world.whole_body_com()
    np.testing.assert_allclose(com_velocity, 0.0, atol=1e-4)
    np.testing.assert_allclose(com, com0, atol=1e-5)


def test_push_changes_momentum_by_its_impulse(zero_g_world, model):
    # A push F for dt on a free body changes the CoM velocity by F dt / m (to 0.1 %: the joint
    # constraint solver leaves small momentum residuals); a scripted push does the same at its start
    # time and nothing before.
    world = zero_g_world
    force = np.array([10.0, -5.0, 2.0])
    world.push(force, 0.1)
    target = world.joint_states().position
    for _ in range(60):
        world.step(hold_pose(world, target), NO_THRUST)
    _, velocity = world.whole_body_com()
    np.testing.assert_allclose(velocity, force * 0.1 / model.total_mass, rtol=1e-3, atol=1e-5)

    scripted = HarpyWorld(model, SimConfig(gravity=0.0, pushes=(Push(0.1, (0.0, 9.0, 0.0), 0.05),)))
    try:
        scripted.place_base(np.array([0.0, 0.0, 2.0]))
        for _ in range(50):
            scripted.step(np.zeros(NUM_JOINTS), NO_THRUST)
        assert np.linalg.norm(scripted.whole_body_com()[1]) < 1e-9
        for _ in range(50):
            scripted.step(np.zeros(NUM_JOINTS), NO_THRUST)
        np.testing.assert_allclose(scripted.whole_body_com()[1],
                                   [0.0, 9.0 * 0.05 / model.total_mass, 0.0], atol=1e-4)
    finally:
        scripted.close()


def test_linkage_follows_l4k_and_keeps_tarsus_orientation(model):
    # Paper eq. (2): the foot relative to the knee, in the femur frame, is
    # l4^K = [-l4a cos(phi_k), 0, -(l4b + l4a sin(phi_k))], and the tarsus keeps the femur frame's
    # orientation. The knees are driven by PD torque only (1 kHz control, zero gravity, floating);
    # the tarsus follows through the gear.
    world = HarpyWorld(model, SimConfig(gravity=0.0, control_rate_hz=1000.0))
    world.place_base(np.array([0.0, 0.0, 2.0]))
    rng = np.random.default_rng(7)
    pb, cid, robot = pybullet, world.client_id, world.robot_id
    lower, upper = model.position_lower, model.position_upper
    for _ in range(8):
        target = world.joint_states().position.copy()
        for leg in range(2):
            target[3 * leg + 2] = rng.uniform(lower[3 * leg + 2] + 0.05, upper[3 * leg + 2] - 0.05)
        for _ in range(400):
            world.step(hold_pose(world, target, kp=30.0, kd=1.0), NO_THRUST)
        for leg, side in enumerate(('left', 'right')):
            femur = pb.getLinkState(robot, world.link_index(f'{side}_femur'), physicsClientId=cid)
            knee = pb.getLinkState(robot, world.link_index(f'{side}_tibia'), physicsClientId=cid)
            tarsus = pb.getLinkState(robot, world.link_index(f'{side}_tarsus'), physicsClientId=cid)
            foot = world.foot_positions()[leg]
            phi_k = world.joint_states().position[3 * leg + 2]
            assert phi_k == pytest.approx(target[3 * leg + 2], abs=0.05)
            rotation = rotation_matrix(np.array(femur[5]))
            l4k = [-model.tibia_length * np.cos(phi_k), 0.0,
                   -(model.tarsus_length + model.tibia_length * np.sin(phi_k))]
            np.testing.assert_allclose(rotation.T @ (foot - np.array(knee[4])), l4k, atol=1e-3)
            relative = rotation.T @ rotation_matrix(np.array(tarsus[5]))
            angle = np.arccos(np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0))
            assert angle < 1e-3
    world.close()


def test_commands_are_clamped_to_the_model_limits(world, model):
    # Torques beyond the limit are applied at the limit (sign kept); each thruster's force is
    # scaled to max_thrust_per_thruster in norm, keeping its direction.
    torques = np.array([100.0, -100.0, 3.0, -50.0, 0.5, 1e6])
    thrust = np.array([[30.0, 40.0, 0.0], [0.0, 0.0, 10.0]])   # |left| = 50 N
    world.step(torques, thrust)
    limits = model.torque_limits
    np.testing.assert_allclose(world.applied_torques, np.clip(torques, -limits, limits))
    np.testing.assert_allclose(world.joint_states().effort, world.applied_torques)
    limit = model.max_thrust_per_thruster
    np.testing.assert_allclose(world.applied_thrust[0], np.array([30.0, 40.0, 0.0]) * limit / 50.0)
    np.testing.assert_allclose(world.applied_thrust[1], thrust[1])


@pytest.mark.parametrize('bad', ['torque_nan', 'thrust_inf', 'torque_shape', 'thrust_shape'])
def test_bad_commands_raise_and_are_never_applied(world, bad):
    torques = np.zeros(NUM_JOINTS)
    thrust = NO_THRUST.copy()
    if bad == 'torque_nan':
        torques[2] = np.nan
    elif bad == 'thrust_inf':
        thrust[1, 2] = np.inf
    elif bad == 'torque_shape':
        torques = np.zeros(5)
    else:
        thrust = np.zeros(6)
    world.step(np.full(NUM_JOINTS, 0.5), NO_THRUST)
    before = world.time_ns
    with pytest.raises(ValueError):
        world.step(torques, thrust)
    assert world.time_ns == before
    np.testing.assert_allclose(world.applied_torques, 0.5)


def test_sensor_noise_has_the_configured_statistics_and_is_seeded(model):
    # Encoder noise: N(0, std) around the true angle; gyro: bias + N(0, std). Sample statistics of
    # 400 draws lie within 4 standard errors; the same seed gives identical samples.
    noise = SensorNoise(gyro_std=0.01, gyro_bias=(0.02, 0.0, -0.01), accel_std=0.1,
                        accel_bias=(0.0, 0.3, 0.0), encoder_std=0.002, encoder_velocity_std=0.05)
    runs = []
    for _ in range(2):
        world = HarpyWorld(model, SimConfig(gravity=0.0, noise=noise, seed=3))
        world.place_base(np.array([0.0, 0.0, 2.0]))
        samples = []
        for _ in range(400):
            world.step(np.zeros(NUM_JOINTS), NO_THRUST)
            samples.append((world.joint_states().position - world.true_joint_positions(),
                            world.imu().angular_velocity - world.ground_truth().angular_velocity,
                            world.imu().linear_acceleration))
        world.close()
        runs.append(samples)
    encoder = np.array([s[0] for s in runs[0]])
    gyro = np.array([s[1] for s in runs[0]])
    accel = np.array([s[2] for s in runs[0]])
    n = len(encoder)
    np.testing.assert_allclose(encoder.mean(axis=0), 0.0, atol=4 * 0.002 / np.sqrt(n))
    np.testing.assert_allclose(encoder.std(axis=0), 0.002, rtol=0.2)
    np.testing.assert_allclose(gyro.mean(axis=0), noise.gyro_bias, atol=4 * 0.01 / np.sqrt(n))
    np.testing.assert_allclose(accel.mean(axis=0), noise.accel_bias, atol=4 * 0.1 / np.sqrt(n))
    for a, b in zip(runs[0], runs[1]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_reset_restores_the_initial_state(world, model):
    initial = world.ground_truth()
    for _ in range(200):
        world.step(np.full(NUM_JOINTS, 2.0), np.full((2, 3), 3.0))
    world.reset()
    again = world.ground_truth()
    assert world.time_ns == 0
    np.testing.assert_allclose(again.position, initial.position, atol=1e-12)
    np.testing.assert_allclose(again.linear_velocity, 0.0)
    np.testing.assert_allclose(world.joint_states().velocity, 0.0)


def test_pybullet_links_agree_with_the_kinematics_module(world, model):
    # One geometry, two implementations: the URDF built from the model and the closed-form
    # kinematics of eqs. (1)-(2) (harpy_leg_control.kinematics) must put every joint, the feet and
    # the whole-body CoM at the same place, for random joint angles and a tilted base (to 1 um:
    # PyBullet's link transforms are single precision).
    from harpy_leg_control.kinematics import leg_points, whole_body_com
    rng = np.random.default_rng(11)
    pb, cid, robot = pybullet, world.client_id, world.robot_id
    lower, upper = model.position_lower, model.position_upper
    for _ in range(20):
        q = rng.uniform(lower, upper)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, 0.5)
        orientation = np.append(axis * np.sin(angle / 2), np.cos(angle / 2))
        base = np.array([0.3, -0.2, 1.5])
        world.set_joint_positions(q)
        world.place_base(base, orientation)
        rotation = rotation_matrix(orientation)
        feet = world.foot_positions()
        for leg, side in enumerate(('left', 'right')):
            points = leg_points(model, leg, q[3 * leg:3 * leg + 3])
            for link, point in ((f'{side}_hip', points.pelvis), (f'{side}_femur', points.hip),
                                (f'{side}_tibia', points.knee), (f'{side}_foot', points.foot)):
                frame = pb.getLinkState(robot, world.link_index(link), computeForwardKinematics=1,
                                        physicsClientId=cid)[4]
                np.testing.assert_allclose(frame, base + rotation @ point, atol=1e-6)
            np.testing.assert_allclose(feet[leg], base + rotation @ points.foot, atol=1e-6)
        com, _ = world.whole_body_com()
        np.testing.assert_allclose(com, base + rotation @ whole_body_com(model, q)[0], atol=1e-6)


def test_feet_report_no_contact_in_the_air(world):
    # A foot off the ground carries no contact force (and the contact force is never invented).
    world.place_base(np.array([0.0, 0.0, 2.0]))
    world.step(np.zeros(NUM_JOINTS), NO_THRUST)
    left, right = world.contact_forces()
    np.testing.assert_array_equal(left.force, 0.0)
    np.testing.assert_array_equal(right.force, 0.0)


def test_contacts_are_solved_from_the_first_step_on(model):
    # Before any step no contact has been solved for the new pose (zero, not a stale value). From
    # the first step on the contact impulse obeys the impulse theorem: the sum of F_z dt over the
    # steps equals m (v_z(t) - v_z(0)) + m g t (1 kHz control, so each step reports its own force).
    world = HarpyWorld(model, SimConfig(control_rate_hz=1000.0))
    try:
        for _ in range(5):
            world.step(np.zeros(NUM_JOINTS), NO_THRUST)
        world.reset()
        assert all(np.array_equal(c.force, np.zeros(3)) for c in world.contact_forces())
        impulse = 0.0
        steps = 200
        for _ in range(steps):
            world.step(hold_pose(world, model.standing_joint_positions), NO_THRUST)
            left, right = world.contact_forces()
            impulse += (left.force[2] + right.force[2]) * 1e-3
        _, com_velocity = world.whole_body_com()
        mass = model.total_mass
        assert impulse == pytest.approx(mass * com_velocity[2] + mass * GRAVITY * steps * 1e-3,
                                        rel=0.01)
    finally:
        world.close()


def test_accelerometer_in_free_fall_reads_zero_and_thrust_adds_to_g(world, model):
    # Proper acceleration shows only non-gravitational forces: a tilted robot falling freely reads
    # zero in base_link. With a combined thrust T along body z, Newton gives the whole-body CoM
    # acceleration g + R [0, 0, T / m].
    tilt = np.array([np.sin(0.25), 0.0, 0.0, np.cos(0.25)])   # 0.5 rad roll
    world.place_base(np.array([0.0, 0.0, 3.0]), tilt)
    for _ in range(3):
        world.step(np.zeros(NUM_JOINTS), NO_THRUST)
    np.testing.assert_allclose(world.imu().linear_acceleration, 0.0, atol=0.01 * GRAVITY)
    target = world.joint_states().position
    thrust_total = 16.0
    thrust = np.array([[0.0, 0.0, thrust_total / 2], [0.0, 0.0, thrust_total / 2]])
    for _ in range(10):
        _, v0 = world.whole_body_com()
        world.step(hold_pose(world, target), thrust)
        _, v1 = world.whole_body_com()
        rotation = rotation_matrix(world.ground_truth().orientation)
        expected = np.array([0.0, 0.0, -GRAVITY]) + rotation @ [0.0, 0.0, thrust_total / model.total_mass]
        np.testing.assert_allclose((v1 - v0) * world.config.control_rate_hz, expected, atol=0.05)


def test_gyro_is_the_body_frame_angular_velocity(model):
    # Body-frame rates compose on the right: R(t + dt) = R(t) exp([w_body]x dt) (trapezoidal w over
    # one 1 ms step). A robot spinning freely in zero gravity (joints held) tells the body-frame
    # reading (error ~1e-6 rad) from a world-frame one (error > 1e-4 rad at this orientation).
    from scipy.spatial.transform import Rotation
    world = HarpyWorld(model, SimConfig(gravity=0.0, control_rate_hz=1000.0))
    try:
        world.place_base(np.array([0.0, 0.0, 2.0]),
                         Rotation.from_euler('xyz', [0.0, 1.0, 0.8]).as_quat())
        pybullet.resetBaseVelocity(world.robot_id, (0, 0, 0), (1.5, -0.7, 2.0),
                                   physicsClientId=world.client_id)
        target = world.joint_states().position
        world.step(hold_pose(world, target), NO_THRUST)
        for _ in range(5):
            before = Rotation.from_quat(world.ground_truth().orientation)
            gyro_before = world.imu().angular_velocity
            world.step(hold_pose(world, target), NO_THRUST)
            after = Rotation.from_quat(world.ground_truth().orientation)
            np.testing.assert_array_equal(world.imu().angular_velocity,
                                          world.ground_truth().angular_velocity)
            step = Rotation.from_rotvec(0.5 * (gyro_before + world.imu().angular_velocity) * 1e-3)
            assert ((before * step).inv() * after).magnitude() < 1e-5
            assert ((step * before).inv() * after).magnitude() > 1e-4
    finally:
        world.close()


def test_two_worlds_with_the_same_commands_are_bit_identical(model):
    # PyBullet DIRECT is deterministic: the same closed loop (PD on the noisy encoders, seeded
    # noise, a scripted push) in two worlds gives exactly the same states.
    config = SimConfig(noise=SensorNoise(encoder_std=0.001, gyro_std=0.01), seed=5,
                       pushes=(Push(0.1, (3.0, -2.0, 0.0), 0.05),))
    trajectories = []
    for _ in range(2):
        world = HarpyWorld(model, config)
        states = []
        for _ in range(150):
            world.step(hold_pose(world, model.standing_joint_positions), NO_THRUST)
            states.append(np.concatenate([world.joint_states().position, world.imu().angular_velocity,
                                          world.ground_truth().position]))
        world.close()
        trajectories.append(np.array(states))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


def test_body_fixed_thrusters_push_along_the_torso_z_axis(model):
    # thrusters.frame 'body': only the base z part of each command acts (fixed mounts), so in zero
    # gravity the whole-body CoM accelerates at (f_L,z + f_R,z) / m along the torso's z axis, the
    # third column of the base rotation (from scipy, not the sim); the sideways parts of the command
    # and a pulling (negative z) command do nothing.
    from scipy.spatial.transform import Rotation

    from harpy_msgs_py.model import with_thrust_frame
    world = HarpyWorld(with_thrust_frame(model, 'body'), SimConfig(gravity=0.0))
    try:
        rotation = Rotation.from_euler('xy', [20.0, -15.0], degrees=True)
        world.place_base(np.array([0.0, 0.0, 2.0]), rotation.as_quat())
        thrust = np.array([[3.0, -2.0, 10.0], [-4.0, 1.0, 10.0]])
        target = world.joint_states().position
        _, v0 = world.whole_body_com()
        steps = 10          # 20 ms: the mounts' pitch moment turns the torso by < 0.01 rad
        for _ in range(steps):
            world.step(hold_pose(world, target), thrust)
        np.testing.assert_array_equal(world.applied_thrust, [[0.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
        _, v1 = world.whole_body_com()
        acceleration = (v1 - v0) * world.config.control_rate_hz / steps
        expected = 20.0 / model.total_mass * rotation.as_matrix()[:, 2]
        np.testing.assert_allclose(acceleration, expected, atol=0.02 * np.linalg.norm(expected))
        world.step(hold_pose(world, target), np.array([[0.0, 0.0, -5.0], [1.0, 0.0, -1.0]]))
        np.testing.assert_array_equal(world.applied_thrust, 0.0)
    finally:
        world.close()
