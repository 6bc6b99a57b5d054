"""Leg controller core without the simulation: swing trajectory closed forms, stance statics (the
stance torques must produce the VLIP leg force that carries the weight not carried by thrust), thrust
setpoint handling, foothold freezing, and the no-NaN guarantee."""

import math

import numpy as np
import pytest

from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.samples import BaseState, Footstep, HorizontalThrust, JointStateSample
from harpy_leg_control.kinematics import foot_jacobian, foot_position, whole_body_com
from harpy_leg_control.leg_control import (LegControlConfig, LegController, attitude_errors,
                                           minimum_jerk, swing_reference)

PERIOD_NS = 250_000_000


def test_minimum_jerk_end_conditions():
    assert minimum_jerk(0.0) == (0.0, 0.0)
    assert minimum_jerk(1.0) == (1.0, 0.0)
    assert minimum_jerk(0.5)[0] == pytest.approx(0.5)
    # Derivative against finite differences.
    for s in np.linspace(0.05, 0.95, 7):
        numeric = (minimum_jerk(s + 1e-6)[0] - minimum_jerk(s - 1e-6)[0]) / 2e-6
        assert minimum_jerk(s)[1] == pytest.approx(numeric, rel=1e-6)


def test_swing_reference_goes_from_lift_off_over_the_apex_to_the_target():
    lift_off, target, apex, period = np.array([0.0, 0.1, 0.02]), np.array([0.1, 0.12, 0.01]), 0.05, 0.25
    np.testing.assert_allclose(swing_reference(0.0, period, lift_off, target, apex)[0], lift_off)
    np.testing.assert_allclose(swing_reference(1.0, period, lift_off, target, apex)[0], target)
    middle = swing_reference(0.5, period, lift_off, target, apex)[0]
    # b(1/2) = 1/2 and the bump 16 apex s^2 (1-s)^2 equals apex at s = 1/2.
    np.testing.assert_allclose(middle, 0.5 * (lift_off + target) + [0.0, 0.0, apex], atol=1e-12)
    for end in (0.0, 1.0, 1.1):
        np.testing.assert_allclose(swing_reference(end, period, lift_off, target, apex)[1], 0.0, atol=1e-12)
    for phase in (0.2, 0.45, 0.8):
        step = 1e-6
        numeric = (swing_reference(phase + step, period, lift_off, target, apex)[0]
                   - swing_reference(phase - step, period, lift_off, target, apex)[0]) / (2 * step * period)
        np.testing.assert_allclose(swing_reference(phase, period, lift_off, target, apex)[1], numeric,
                                   rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize('axis, index', [((1.0, 0.0, 0.0), 0), ((0.0, 1.0, 0.0), 1)])
def test_attitude_errors_of_pure_roll_and_pitch(axis, index):
    from scipy.spatial.transform import Rotation
    for angle in (-0.3, 0.1, 0.4):
        rotation = Rotation.from_rotvec(angle * np.array(axis)).as_matrix()
        errors = attitude_errors(rotation)
        assert errors[index] == pytest.approx(angle)
        assert errors[1 - index] == pytest.approx(0.0, abs=1e-12)
    # Yaw alone is no tilt.
    assert attitude_errors(Rotation.from_rotvec([0.0, 0.0, 1.0]).as_matrix()) == pytest.approx((0.0, 0.0))


def standing_inputs(model, stamp=0, velocity=None):
    q = np.array(model.standing_joint_positions, dtype=float)
    height = model.foot_radius - foot_position(model, 0, q[:3])[2]
    base_position = np.array([0.0, 0.0, height])
    com_position = base_position + whole_body_com(model, q)[0]
    joints = JointStateSample(stamp, q, np.zeros(6) if velocity is None else velocity, np.zeros(6))
    base = BaseState(stamp, base_position, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    com = BaseState(stamp, com_position, base.orientation, np.zeros(3), np.zeros(3))
    return joints, base, com, height


@pytest.mark.parametrize('thrust', [0.0, 15.0])
def test_stance_torques_carry_the_weight_minus_thrust_along_the_leg_line(model, thrust):
    joints, base, com, height = standing_inputs(model)
    controller = LegController(model, LegControlConfig(thrust_n=thrust, height_m=height))
    command = controller.update(joints, base, com, None)
    assert command.stance.foot == 'left_foot'
    assert command.joint_command.stamp_ns == joints.stamp_ns
    # Statics of a massless stance leg: tau = J^T f_e with f_e the force of the foot on the ground, so
    # the ground reaction on the robot is -f_e = -J^-T tau. Upright, at rest, at height z0: it must
    # carry m g - u_t vertically, pointing from the foot to the whole-body CoM (the VLIP leg force).
    q = joints.position[:3]
    reaction = -np.linalg.solve(foot_jacobian(model, 0, q).T, command.joint_command.effort[:3])
    assert reaction[2] == pytest.approx(model.total_mass * GRAVITY - thrust, rel=1e-9)
    leg_line = com.position - (base.position + foot_position(model, 0, q))
    np.testing.assert_allclose(reaction / reaction[2], leg_line / leg_line[2], atol=1e-9)
    # The thrusters give exactly u_t, vertical.
    np.testing.assert_allclose(command.thrusters.forces.sum(axis=0), [0.0, 0.0, thrust], atol=1e-9)
    assert command.thrust_setpoint_n == thrust
    assert np.all(np.abs(command.joint_command.effort) <= model.torque_limits)


@pytest.mark.parametrize('lean, fraction', [(0.3, 1.0), (0.8, 1.0), (0.8, 0.5), (0.8, math.inf)])
def test_the_stance_foot_force_stays_inside_the_friction_cone(model, lean, fraction):
    # The CoM lies ahead of and beside the stance foot with a horizontal / vertical distance ratio
    # ``lean``; upright and at rest the stance torques are the leg-line force only, of vertical part
    # m g - u_t and horizontal part lean times that. The ground gives at most mu f_z horizontally
    # (mu = foot x ground friction, as PyBullet combines them): beyond fraction * mu the horizontal
    # part is cut to fraction * mu f_z, in the same direction, with f_z unchanged; within, and
    # without a limit, it runs along the leg line.
    thrust = 15.0
    joints, base, com, height = standing_inputs(model)
    q = joints.position[:3]
    foot = base.position + foot_position(model, 0, q)
    up = com.position[2] - foot[2]
    direction = np.array([0.8, 0.6])                                   # unit, forward and left
    com.position = foot + np.array([*(lean * up * direction), up])
    controller = LegController(model, LegControlConfig(thrust_n=thrust, height_m=height,
                                                       stance_friction_fraction=fraction))
    command = controller.update(joints, base, com, None)
    assert command.stance.foot == 'left_foot'
    reaction = -np.linalg.solve(foot_jacobian(model, 0, q).T, command.joint_command.effort[:3])
    vertical = model.total_mass * GRAVITY - thrust
    assert reaction[2] == pytest.approx(vertical, rel=1e-9)
    ratio = min(lean, fraction * model.foot_friction * model.ground_friction)
    np.testing.assert_allclose(reaction[:2], ratio * vertical * direction, atol=1e-9)
    assert controller.cone_clamps == int(ratio < lean)


@pytest.mark.parametrize('fraction', [0.0, -1.0, math.nan])
def test_a_bad_stance_friction_fraction_is_refused(model, fraction):
    with pytest.raises(ValueError, match='stance_friction_fraction'):
        LegController(model, LegControlConfig(stance_friction_fraction=fraction))


def test_thrust_setpoint_changes_at_run_time_and_refuses_bad_values(model):
    controller = LegController(model)
    controller.set_thrust(20.0)
    assert controller.thrust_n == 20.0
    for bad in (-1.0, math.nan, model.total_mass * GRAVITY, 1e3):
        with pytest.raises(ValueError, match='combined thrust'):
            controller.set_thrust(bad)
    assert controller.thrust_n == 20.0


def test_foothold_follows_the_planner_until_frozen(model):
    joints, base, com, height = standing_inputs(model)
    controller = LegController(model, LegControlConfig(height_m=height, short_first_step=False))
    controller.update(joints, base, com, None)
    # Footsteps are stamped with the estimate they answer (the tick's stamp), i.e. after the step
    # began at stamp 0: only the freeze phase decides whether the swing follows them.
    first = np.array([0.05, -0.12, 0.0])
    late = 0.5 * (controller.config.swing_freeze_phase + 1.0)
    for fraction, position in ((0.5, first), (late, np.array([0.2, -0.3, 0.0]))):
        stamp = int(fraction * PERIOD_NS)
        joints.stamp_ns = base.stamp_ns = com.stamp_ns = stamp
        command = controller.update(joints, base, com, Footstep(stamp, position))
        assert not command.new_step
        # Swing foot (right) heads for the first foothold; after the freeze phase it keeps it.
        np.testing.assert_allclose(command.swing_target[:2], first[:2])


def test_a_footstep_planned_before_the_step_began_is_ignored(model):
    # A footstep stamped at or before the current step's start was planned for the previous swing
    # (the foot that has just landed): the new swing keeps its lift-off target until the planner
    # answers the new stance with a footstep stamped after the step's start.
    start = 10_000_000
    joints, base, com, height = standing_inputs(model, stamp=start)
    controller = LegController(model, LegControlConfig(height_m=height, short_first_step=False))
    lift_off = controller.update(joints, base, com, None).swing_target      # the step begins
    planned = np.array([0.05, -0.12, 0.0])
    for tick, footstep_stamp in ((1, start - 2_000_000), (2, start)):
        joints.stamp_ns = base.stamp_ns = com.stamp_ns = start + tick * 2_000_000
        command = controller.update(joints, base, com, Footstep(footstep_stamp, planned))
        np.testing.assert_array_equal(command.swing_target, lift_off)
    stamp = start + 3 * 2_000_000
    joints.stamp_ns = base.stamp_ns = com.stamp_ns = stamp
    command = controller.update(joints, base, com, Footstep(stamp, planned))
    np.testing.assert_allclose(command.swing_target[:2], planned[:2])


@pytest.mark.parametrize('field', ['position', 'velocity', 'effort'])
def test_non_finite_joint_input_gives_a_finite_damping_command(model, field):
    joints, base, com, _ = standing_inputs(model, velocity=np.full(6, 0.5))
    controller = LegController(model)
    getattr(joints, field)[2] = math.nan
    command = controller.update(joints, base, com, None)
    assert command.fallback and controller.fallbacks == 1
    assert np.all(np.isfinite(command.joint_command.effort))
    assert np.all(np.isfinite(command.thrusters.forces))
    if field != 'velocity':
        np.testing.assert_allclose(command.joint_command.effort, -controller.config.damping_kd * 0.5)


def test_non_finite_base_or_footstep_never_leaks(model):
    joints, base, com, _ = standing_inputs(model)
    controller = LegController(model)
    base.orientation = np.array([0.0, 0.0, 0.0, math.inf])
    assert controller.update(joints, base, com, None).fallback
    joints, base, com, _ = standing_inputs(model)
    command = controller.update(joints, base, com, Footstep(0, np.array([math.nan, 0.0, 0.0])))
    assert not command.fallback
    assert np.all(np.isfinite(command.joint_command.effort)) and np.all(np.isfinite(command.swing_target))


def test_without_a_com_estimate_the_controller_takes_the_com_from_the_base_and_joints(model):
    # The node gives no CoM (it has only the odometry): the core computes it from the base and the
    # joints by the estimator's formula, so its command is the one it gives for that CoM passed in,
    # bit for bit, on every tick of a moving, leaning base with swinging joints. A base that is not
    # finite still gives the damping fallback, never NaN.
    from harpy_msgs_py.spatial import rotation_matrix
    from harpy_leg_control.kinematics import WholeBodyCom

    com_model = WholeBodyCom(model)
    given, computed = LegController(model), LegController(model)
    for k in range(1, 40):
        joints, base, _, _ = standing_inputs(model, stamp=k * 2_000_000,
                                             velocity=0.4 * np.sin(np.arange(6) + 0.1 * k))
        base.orientation = np.array([0.02 * math.sin(0.1 * k), 0.03, 0.0, 1.0])
        base.orientation /= np.linalg.norm(base.orientation)
        base.linear_velocity = np.array([0.2, -0.1, 0.05 * math.cos(0.1 * k)])
        base.angular_velocity = np.array([0.3, -0.2, 0.1])
        com = com_model.com_state(base, rotation_matrix(base.orientation), joints.position, joints.velocity)
        expected = given.update(joints, base, com, Footstep(base.stamp_ns, np.array([0.05, -0.1, 0.0])))
        command = computed.update(joints, base, None, Footstep(base.stamp_ns, np.array([0.05, -0.1, 0.0])))
        np.testing.assert_array_equal(command.joint_command.effort, expected.joint_command.effort)
        np.testing.assert_array_equal(command.thrusters.forces, expected.thrusters.forces)
        assert not command.fallback
    base.position = np.array([math.nan, 0.0, 0.5])
    command = computed.update(joints, base, None, None)
    assert command.fallback and np.all(np.isfinite(command.joint_command.effort))


@pytest.mark.parametrize('thrust', [0.0, 15.0])
def test_first_step_is_shortened_onto_the_stepping_orbit(model, thrust):
    joints, base, com, height = standing_inputs(model)
    controller = LegController(model, LegControlConfig(thrust_n=thrust, height_m=height))
    controller.update(joints, base, com, None)
    # VLIP from rest at the half width w: y = w cosh(omega t) reaches the periodic touchdown speed
    # w omega tanh(omega T / 2) when sinh(omega t) = tanh(omega T / 2).
    omega = math.sqrt((GRAVITY - thrust / model.total_mass) / height)
    first = controller.gait.step_duration_s
    assert math.sinh(omega * first) == pytest.approx(math.tanh(0.5 * omega * model.step_period), abs=1e-6)
    assert first < model.step_period


def test_solve3_matches_numpy_and_reports_singular_matrices():
    from harpy_leg_control.leg_control import _solve3
    rng = np.random.default_rng(4)
    for _ in range(50):
        matrix, vector = rng.normal(size=(3, 3)), rng.normal(size=3)
        np.testing.assert_allclose(_solve3(matrix, vector), np.linalg.solve(matrix, vector),
                                   rtol=1e-8, atol=1e-10)
    assert _solve3(np.ones((3, 3)), np.ones(3)) is None
    assert _solve3(np.full((3, 3), np.nan), np.ones(3)) is None


@pytest.mark.parametrize('thrust', [10.0, 25.0])
def test_thrust_bias_shift_balances_the_thrust_pitch_moment(model, thrust):
    from harpy_leg_control.leg_control import BIAS_RAMP_STEPS
    joints, base, com, height = standing_inputs(model)
    controller = LegController(model, LegControlConfig(thrust_n=thrust, height_m=height,
                                                       short_first_step=False))
    # Moment balance about the whole-body CoM (standing pose): the vertical thrust u_t at the mounts'
    # centre c and the legs' vertical force m g - u_t at the foot must cancel:
    # (c_x - x_CoM) u_t + (x_foot - x_CoM) (m g - u_t) = 0.
    com_x = whole_body_com(model, np.asarray(model.standing_joint_positions))[0][0]
    mount_x = model.thruster_mount[:, 0].mean()
    shift = controller.thrust_bias_offset_m
    balance = (mount_x - com_x) * thrust + shift * (model.total_mass * GRAVITY - thrust)
    assert balance == pytest.approx(0.0, abs=1e-12)
    assert shift > 0.0                   # the mounts sit behind the CoM: feet go forward
    controller.update(joints, base, com, None)
    # Stamped with the tick it answers, after the step's start (an older one is the last step's).
    footstep = Footstep(PERIOD_NS // 4, np.array([0.02, -0.1, 0.0]))
    joints.stamp_ns = base.stamp_ns = com.stamp_ns = PERIOD_NS // 4
    first = controller.update(joints, base, com, footstep)
    np.testing.assert_allclose(first.swing_target[:2], footstep.position[:2])     # no shift on step 0
    controller.gait.steps = BIAS_RAMP_STEPS
    later = controller.update(joints, base, com, footstep)
    np.testing.assert_allclose(later.swing_target[:2], footstep.position[:2] + [shift, 0.0], atol=1e-12)


def test_a_fall_latches_zero_thrust_and_joint_damping_until_reset(model):
    # A fallen robot must not keep firing its thrusters: past the fall tilt (60 deg) the command is
    # zero thrust and pure joint damping (tau = -kd qdot), and it stays so when the torso is
    # upright again, until reset().
    velocity = np.linspace(-1.0, 1.0, 6)
    joints, base, com, height = standing_inputs(model, velocity=velocity)
    controller = LegController(model, LegControlConfig(thrust_n=15.0, height_m=height))
    assert np.linalg.norm(controller.update(joints, base, com, None).thrusters.forces.sum(axis=0)) > 14.0
    tilted = math.radians(70.0)
    fallen_base = BaseState(2_000_000, base.position, np.array([math.sin(tilted / 2), 0.0, 0.0,
                                                                math.cos(tilted / 2)]),
                            np.zeros(3), np.zeros(3))
    joints.stamp_ns = 2_000_000
    command = controller.update(joints, fallen_base, com, None)
    assert controller.fallen and command.fallback
    np.testing.assert_array_equal(command.thrusters.forces, np.zeros((2, 3)))
    np.testing.assert_allclose(command.joint_command.effort, -LegControlConfig().damping_kd * velocity)
    joints.stamp_ns = 4_000_000
    assert controller.update(joints, base, com, None).fallback
    controller.reset()
    joints.stamp_ns = 6_000_000
    assert not controller.update(joints, base, com, None).fallback


def test_a_stale_footstep_hands_the_foothold_to_the_controllers_own_capture_point(model):
    # A footstep older than footstep_timeout_s (sim time, against the CoM stamp) counts as a dead
    # planner: the swing target becomes the capture-point foothold of the planner without the QP,
    # computed here independently with the planner itself, and a fresh footstep takes over again.
    from harpy_cp_planner.footstep_planner import FootstepPlanner, PlannerConfig
    joints, base, com, height = standing_inputs(model)
    config = LegControlConfig(height_m=height, short_first_step=False, footstep_timeout_s=0.02)
    controller = LegController(model, config)
    planned = np.array([0.01, -0.1, 0.0])
    controller.update(joints, base, com, Footstep(0, planned))
    com = BaseState(0, com.position, com.orientation, np.array([0.2, 0.05, 0.0]), np.zeros(3))
    for stamp, stale in ((20_000_000, False), (22_000_000, True)):
        joints.stamp_ns = base.stamp_ns = com.stamp_ns = stamp
        command = controller.update(joints, base, com, Footstep(0, planned))
        assert controller.planner_stale == stale
    reference = FootstepPlanner(model, PlannerConfig.from_model(model, z0=height, use_qp=False))
    expected = reference.plan(com, controller.gait.stance_foot(), np.zeros(2), 0.0).footstep.position
    np.testing.assert_allclose(command.swing_target[:2], expected[:2], atol=1e-12)
    assert controller.planner_fallback_ticks == 1
    # The planner is back: its (fresh) footstep is followed again.
    joints.stamp_ns = base.stamp_ns = com.stamp_ns = 24_000_000
    command = controller.update(joints, base, com, Footstep(24_000_000, planned))
    assert not controller.planner_stale
    np.testing.assert_allclose(command.swing_target[:2], planned[:2])


def test_safe_command_is_zero_thrust_and_joint_damping(model):
    velocity = np.linspace(-2.0, 2.0, 6)
    joints, base, com, height = standing_inputs(model, velocity=velocity)
    controller = LegController(model, LegControlConfig(thrust_n=15.0, height_m=height))
    controller.update(joints, base, com, None)
    command = controller.safe_command(joints)
    np.testing.assert_array_equal(command.thrusters.forces, np.zeros((2, 3)))
    np.testing.assert_allclose(command.joint_command.effort, -controller.config.damping_kd * velocity)
    assert command.fallback and command.joint_command.stamp_ns == joints.stamp_ns


def _smallest_joint_space_inertia(world) -> float:
    """Smallest eigenvalue of the 6 x 6 joint-space mass matrix with the floating base free, kg m^2:
    PyBullet's mass matrix over base and 8 joints, reduced by the tarsus gear (tarsus = -knee),
    then the base eliminated (the joint block of the inverse, inverted)."""
    import pybullet
    from harpy_msgs_py.names import JOINT_NAMES
    cid, robot = world.client_id, world.robot_id
    movable = [index for index in range(pybullet.getNumJoints(robot, physicsClientId=cid))
               if pybullet.getJointInfo(robot, index, physicsClientId=cid)[2] != pybullet.JOINT_FIXED]
    names = [pybullet.getJointInfo(robot, index, physicsClientId=cid)[1].decode() for index in movable]
    positions = [pybullet.getJointState(robot, index, physicsClientId=cid)[0] for index in movable]
    mass = np.array(pybullet.calculateMassMatrix(robot, positions, physicsClientId=cid))
    base = mass.shape[0] - len(movable)
    reduce = np.zeros((mass.shape[0], base + len(JOINT_NAMES)))
    reduce[:base, :base] = np.eye(base)
    for column, name in enumerate(JOINT_NAMES):
        reduce[base + names.index(name), base + column] = 1.0
        if name.endswith('knee'):
            reduce[base + names.index(name.replace('knee', 'tarsus')), base + column] = -1.0
    inverse = np.linalg.inv(reduce.T @ mass @ reduce)
    return float(np.linalg.eigvalsh(np.linalg.inv(inverse[base:, base:]))[0])


def _fallen_joint_speed(world, damping_kd: float, delay_ticks: int, seconds: float = 6.0) -> float:
    """Robot dropped on its side, zero thrust, tau = -kd q_dot computed delay_ticks control ticks
    before it is applied; the largest |q_dot| over the last second, rad/s."""
    from collections import deque
    world.reset()
    tilt = math.radians(80.0)
    world.place_base(np.array([0.0, 0.0, 0.35]), np.array([math.sin(tilt / 2), 0.0, 0.0, math.cos(tilt / 2)]))
    queue, largest = deque(), 0.0
    ticks = int(seconds * 500)
    for tick in range(ticks):
        velocity = np.asarray(world.joint_states().velocity)
        queue.append(-damping_kd * velocity)
        world.step(queue.popleft() if len(queue) > delay_ticks else np.zeros(6), np.zeros((2, 3)))
        if tick >= ticks - 500:
            largest = max(largest, float(np.abs(velocity).max()))
    return largest


def test_fallback_damping_stays_stable_under_twenty_milliseconds_of_command_latency(model):
    # Delayed damping I s + kd e^(-s tau) loses its phase margin at kd tau = (pi/2) I (see
    # leg_control's module docstring). With I the smallest joint-space inertia from PyBullet's mass
    # matrix, the default kd must keep 20 ms of latency (the robustness study's largest) well inside
    # that bound, and the simulation must agree: at 20 ms the default damping brings a fallen robot
    # to rest, while twice the critical gain for 20 ms sets it shaking (the energy gain that a
    # fallen robot showed in real time with kd = 1).
    from harpy_sim_node.world import HarpyWorld, SimConfig
    with HarpyWorld(model, SimConfig()) as world:
        inertia = _smallest_joint_space_inertia(world)
        latency_s, delay_ticks = 0.02, 10          # 10 ticks of 2 ms
        critical_kd = 0.5 * math.pi * inertia / latency_s
        default_kd = LegControlConfig().damping_kd
        assert default_kd < 0.5 * critical_kd
        assert _fallen_joint_speed(world, default_kd, delay_ticks) < 0.05
        assert _fallen_joint_speed(world, 2.0 * critical_kd, delay_ticks) > 1.0


def test_horizontal_thrust_is_applied_and_its_moment_held_by_the_stance_hip(model):
    # Upright standing, left stance: the thrusters' world sum becomes (f_x, f_y, u_t), and the stance
    # hip adds the moment of f about the whole-body CoM (statics, numpy cross products of the model's
    # geometry): pitch of f at the mount centre on the sagittal joint, roll of f at the torso centre
    # (the rest of its roll the differential thrust cancels) on the frontal joint. Nothing else changes.
    from harpy_msgs_py.samples import HorizontalThrust
    thrust, force = 15.0, np.array([-12.0, 6.0])
    joints, base, com, height = standing_inputs(model)
    config = LegControlConfig(thrust_n=thrust, height_m=height)
    plain = LegController(model, config).update(joints, base, com, None)
    pushed = LegController(model, config).update(joints, base, com, None, HorizontalThrust(0, force))
    np.testing.assert_allclose(pushed.thrusters.forces.sum(axis=0), [force[0], force[1], thrust], atol=1e-9)
    f = np.array([force[0], force[1], 0.0])
    mount_centre = base.position + np.mean(model.thruster_mount, axis=0)
    pitch = np.cross(mount_centre - com.position, f)[1]
    roll = np.cross(base.position - com.position, f)[0]
    assert pitch < 0.0          # backward thrust above the CoM pitches the nose up
    difference = pushed.joint_command.effort - plain.joint_command.effort
    np.testing.assert_allclose(difference, [roll, pitch, 0.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_stale_or_non_finite_horizontal_thrust_is_not_applied(model):
    from harpy_msgs_py.samples import HorizontalThrust
    joints, base, com, height = standing_inputs(model, stamp=PERIOD_NS)
    config = LegControlConfig(thrust_n=10.0, height_m=height)
    plain = LegController(model, config).update(joints, base, com, None)
    stale_ns = PERIOD_NS - round(config.footstep_timeout_s * 1e9) - 1
    for thrust in (HorizontalThrust(stale_ns, np.array([-10.0, 0.0])),
                   HorizontalThrust(PERIOD_NS, np.array([math.nan, 1.0])),
                   HorizontalThrust(PERIOD_NS, np.array([math.inf, 0.0]))):
        command = LegController(model, config).update(joints, base, com, None, thrust)
        np.testing.assert_array_equal(command.thrusters.forces, plain.thrusters.forces)
        np.testing.assert_array_equal(command.joint_command.effort, plain.joint_command.effort)
        assert not command.fallback


def test_a_yaw_rate_command_makes_the_thrusters_yaw_moment_of_the_pd(model):
    # Upright at rest and on the reference, a yaw-rate command of omega leaves only the rate error:
    # M_z = k_d omega (harpy_leg_control.heading), made by the fore-aft difference M_z / a_y of the
    # mounts (a_y = 0.20 m). After one 2 ms tick the reference leads by omega dt: M_z gains k_p omega dt.
    from dataclasses import replace
    half_span = 0.5 * (model.thruster_mount[0][1] - model.thruster_mount[1][1])
    config = LegControlConfig(yaw_rate_rad_s=0.5)
    controller = LegController(model, config)
    for stamp, lead in ((0, 0.0), (2_000_000, 0.5 * 2e-3)):
        joints, base, com, _ = standing_inputs(model, stamp)
        forces = controller.update(joints, base, com, None).thrusters.forces
        expected = config.thruster_yaw_kd * 0.5 + config.thruster_yaw_kp * lead
        assert (forces[1, 0] - forces[0, 0]) * half_span == pytest.approx(expected, rel=1e-9)
    # Beyond max_yaw_rate_rad_s the command is limited; a non-finite one is refused.
    controller.configure(replace(config, yaw_rate_rad_s=3.0))
    assert controller.yaw_rate_rad_s == config.max_yaw_rate_rad_s
    for bad in ({'yaw_rate_rad_s': math.nan}, {'max_yaw_rate_rad_s': -1.0}, {'yaw_error_limit_rad': 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            controller.configure(replace(config, **bad))
    assert controller.yaw_rate_rad_s == config.max_yaw_rate_rad_s


def _left_stance_with_capture_point(model, controller, capture_point_y, fraction=0.2, horizontal=None):
    """Start the gait (left stance, standing pose), then one tick ``fraction`` into the step with the
    CoM moving sideways so that its capture point c + c' / omega (eqs. (15)-(16)) lies at
    ``capture_point_y`` (odom, m); ``horizontal``: the planner's horizontal thrust (odom, N)."""
    joints, base, com, height = standing_inputs(model)
    controller.update(joints, base, com, None)
    stamp = int(fraction * PERIOD_NS)
    omega = math.sqrt(GRAVITY / height)
    joints, base, com, _ = standing_inputs(model, stamp=stamp)
    com.linear_velocity = np.array([0.0, omega * (capture_point_y - com.position[1]), 0.0])
    thrust = None if horizontal is None else HorizontalThrust(stamp, np.asarray(horizontal, dtype=float))
    return controller.update(joints, base, com, None, thrust)


@pytest.mark.parametrize('beyond, hastened', [(0.02, True), (-0.02, False)])
def test_a_capture_point_beyond_the_stance_foot_hastens_the_step(model, beyond, hastened):
    # The left foot stands at y = +w; the swing (right) foot may not cross it, so a capture point more
    # than the margin beyond it cannot be caught this step: the rest of the step runs at the pace of
    # min_step_duration_s, from the phase it had (continuous).
    config = LegControlConfig(height_m=standing_inputs(model)[3], short_first_step=False)
    controller = LegController(model, config)
    q = np.array(model.standing_joint_positions, dtype=float)
    left_foot_y = foot_position(model, 0, q[:3])[1]
    command = _left_stance_with_capture_point(model, controller,
                                              left_foot_y + config.step_timing_margin_m + beyond)
    assert controller.gait.stance_leg == 0 and not command.new_step
    assert command.phase == pytest.approx(0.2)
    expected = config.min_step_duration_s if hastened else model.step_period
    assert controller.gait.step_duration_s == pytest.approx(expected)
    assert controller.gait.hastened_steps == int(hastened)


def test_a_capture_point_beyond_the_foothold_hastens_the_step_unless_switched_off(model):
    # Before the planner answers, the swing (right) foot's foothold is its lift-off point at y = -w.
    q = np.array(model.standing_joint_positions, dtype=float)
    right_foot_y = foot_position(model, 1, q[3:])[1]
    for adaptation in (True, False):
        config = LegControlConfig(height_m=standing_inputs(model)[3], short_first_step=False,
                                  step_timing_adaptation=adaptation)
        controller = LegController(model, config)
        _left_stance_with_capture_point(model, controller, right_foot_y - config.step_timing_margin_m - 0.02)
        assert controller.gait.hastened_steps == int(adaptation)


def test_no_step_is_hastened_while_the_planners_horizontal_thrust_is_applied(model):
    # With the thrust in the QP the thrusters hold the push back; hastening steps as well took less
    # (README "Step timing adaptation"), so the adaptation stands aside.
    config = LegControlConfig(height_m=standing_inputs(model)[3], short_first_step=False)
    controller = LegController(model, config)
    left_foot_y = foot_position(model, 0, np.array(model.standing_joint_positions[:3], dtype=float))[1]
    _left_stance_with_capture_point(model, controller, left_foot_y + config.step_timing_margin_m + 0.02,
                                    horizontal=(0.0, -10.0))
    assert controller.gait.hastened_steps == 0
    assert controller.gait.step_duration_s == pytest.approx(model.step_period)


@pytest.mark.parametrize('changes', [dict(min_step_duration_s=0.0), dict(min_step_duration_s=0.3),
                                     dict(step_timing_margin_m=-0.01), dict(step_timing_margin_m=math.inf)])
def test_bad_step_timing_settings_are_refused(model, changes):
    with pytest.raises(ValueError):
        LegController(model, LegControlConfig(**changes))


def test_list_and_integer_inputs_give_the_commands_of_float_arrays(model):
    """The compiled kernels take float64 arrays; the controller converts other numbers itself."""
    joints, base, com, height = standing_inputs(model, velocity=np.array([0.1, -0.2, 0.3, 0.0, 0.1, -0.1]))
    listed = JointStateSample(joints.stamp_ns, joints.position.tolist(), joints.velocity.tolist(),
                              np.zeros(6, dtype=int))
    listed_base = BaseState(base.stamp_ns, base.position.tolist(), [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    commands = [LegController(model, LegControlConfig(height_m=height)).update(j, b, None, None)
                for j, b in ((joints, base), (listed, listed_base))]
    assert not commands[0].fallback and not commands[1].fallback
    np.testing.assert_array_equal(commands[1].joint_command.effort, commands[0].joint_command.effort)
    np.testing.assert_array_equal(commands[1].thrusters.forces, commands[0].thrusters.forces)


@pytest.mark.parametrize('field, value', [('position', np.zeros(5)), ('velocity', [[0.0] * 3, [0.0]]),
                                          ('effort', np.full(6, np.nan))])
def test_misshaped_or_non_finite_joints_give_the_fallback(model, field, value):
    """The compiled kernels do not check bounds: the controller refuses such input before them."""
    joints, base, _, height = standing_inputs(model)
    setattr(joints, field, value)
    controller = LegController(model, LegControlConfig(height_m=height))
    command = controller.update(joints, base, None, None)
    assert command.fallback and controller.fallbacks == 1
    assert np.all(np.isfinite(command.joint_command.effort))
