"""Footstep planner core: placements derived from the linear pendulum's closed-form solution."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harpy_cp_planner import vlip
from harpy_cp_planner.footstep_planner import (FRICTION_MARGIN, FootstepPlanner, PlannerConfig, cmd_vel_to_odom,
                                               default_reach_limit, default_stance, ramp_velocity,
                                               walking_step_offset)
from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.samples import BaseState, StanceFoot

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def com_state(stamp_ns, position, velocity, orientation=IDENTITY) -> BaseState:
    return BaseState(stamp_ns, np.array(position, dtype=float), np.array(orientation, dtype=float),
                     np.array(velocity, dtype=float), np.zeros(3))


def yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)])


def lip_step(x: float, v: float, foot: float, omega: float, duration: float) -> tuple[float, float]:
    """Exact LIP flow p'' = omega^2 (x - foot) over ``duration``."""
    p = x - foot
    ch, sh = math.cosh(omega * duration), math.sinh(omega * duration)
    return foot + p * ch + v / omega * sh, p * omega * sh + v * ch


def test_default_reach_from_leg_lengths(model):
    leg = 0.9 * (model.femur_length + model.tibia_length + model.tarsus_length)
    drop = model.nominal_height - model.foot_radius
    assert default_reach_limit(model, model.nominal_height) == pytest.approx(math.sqrt(leg ** 2 - drop ** 2))
    with pytest.raises(ValueError, match='cannot reach'):
        default_reach_limit(model, 1.0)


def test_plain_capture_point_placement(model):
    config = PlannerConfig.from_model(model, use_qp=False, stance_half_width=0.0, min_foot_separation=0.0,
                                      predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    thrust = 15.0
    omega = math.sqrt((GRAVITY - thrust / model.total_mass) / model.nominal_height)
    com = com_state(5_000_000, [0.2, -0.1, 0.5], [0.15, -0.08, 0.0])
    result = planner.plan(com, StanceFoot(0, 'right_foot', np.array([0.2, -0.2, 0.0])), np.zeros(2), thrust)
    assert result.omega == pytest.approx(omega, rel=1e-12)
    expected = np.array([0.2 + 0.15 / omega, -0.1 - 0.08 / omega, 0.0])
    np.testing.assert_allclose(result.capture_point, expected, atol=1e-12)
    np.testing.assert_allclose(result.footstep.position, expected, atol=1e-12)
    assert result.footstep.stamp_ns == 5_000_000
    assert result.swing_foot == 'left_foot'
    np.testing.assert_array_equal(result.control_effort, 0.0)
    assert result.qp_status == 'disabled' and not result.clipped


def test_stepping_in_place_is_periodic(model):
    """Periodic LIP gait with feet at +/- w: touchdown at the centre line with |y'| = w omega tanh(omega T/2).

    Started on that orbit, the planner's footholds (taken at each touchdown) must keep it: feet at
    exactly +/- w and the same touchdown speed every step.
    """
    config = PlannerConfig.from_model(model, use_qp=False)
    planner = FootstepPlanner(model, config)
    w, period = config.stance_half_width, config.step_period
    omega = vlip.omega(0.0, config.mass, config.z0)
    y, v = 0.0, w * omega * math.tanh(0.5 * omega * period)     # right stance ends, moving left
    stance = StanceFoot(0, 'right_foot', np.array([0.0, -w, 0.0]))
    for step in range(8):
        stamp = (step + 1) * 250_000_000
        result = planner.plan(com_state(stamp, [0.0, y, config.z0], [0.0, v, 0.0]), stance, np.zeros(2), 0.0)
        foot = result.footstep.position
        side = 1.0 if result.swing_foot == 'left_foot' else -1.0
        assert foot[1] == pytest.approx(side * w, abs=1e-12)
        assert foot[0] == pytest.approx(0.0, abs=1e-12)
        y, v = lip_step(y, v, foot[1], omega, period)
        assert abs(v) == pytest.approx(w * omega * math.tanh(0.5 * omega * period), rel=1e-9)
        assert y == pytest.approx(0.0, abs=1e-9)
        stance = StanceFoot(stamp, result.swing_foot, foot)


def _sagittal_run(model, use_qp: bool, steps: int = 24) -> list[float]:
    """CoM displaced 5 cm ahead of its reference at rest; one planned foothold per touchdown."""
    config = PlannerConfig.from_model(model, use_qp=use_qp, stance_half_width=0.0, min_foot_separation=0.0,
                                      predict_touchdown=False)      # planned exactly at touchdown
    planner = FootstepPlanner(model, config)
    omega = vlip.omega(0.0, config.mass, config.z0)
    planner.plan(com_state(0, [0.0, 0.0, config.z0], [0.0, 0.0, 0.0]),
                 StanceFoot(0, 'left_foot', np.zeros(3)), np.zeros(2), 0.0)    # reference at x = 0
    x, v, history = 0.05, 0.0, []
    for step in range(1, steps + 1):
        stamp = step * 250_000_000
        foot_name = 'left_foot' if step % 2 else 'right_foot'
        result = planner.plan(com_state(stamp, [x, 0.0, config.z0], [v, 0.0, 0.0]),
                              StanceFoot(stamp, foot_name, np.zeros(3)), np.zeros(2), 0.0)
        x, v = lip_step(x, v, result.footstep.position[0], omega, config.step_period)
        history.append(x)
    return history


def test_qp_returns_body_to_reference_and_plain_capture_point_drifts(model):
    with_qp, without_qp = _sagittal_run(model, True), _sagittal_run(model, False)
    # Without the QP the capture point only stops the CoM: the 5 cm offset stays.
    np.testing.assert_allclose(without_qp, 0.05, atol=1e-12)
    # With it the body goes back to its reference.
    assert abs(with_qp[-1]) < 1e-3 and max(abs(x) for x in with_qp) <= 0.05 + 1e-9


def _lateral_run(model, use_qp: bool, track_gait_orbit: bool, steps: int = 40):
    """In-place gait started with 30 % too much lateral speed; footholds planned at each touchdown
    (the point-mass LIP has no friction limit)."""
    config = PlannerConfig.from_model(model, use_qp=use_qp, track_gait_orbit=track_gait_orbit,
                                      u_max=(0.5, 0.5), friction_reach=math.inf)
    planner = FootstepPlanner(model, config)
    w, period = config.stance_half_width, config.step_period
    omega = vlip.omega(0.0, config.mass, config.z0)
    stance = StanceFoot(0, 'right_foot', np.array([0.0, -w, 0.0]))
    planner.plan(com_state(0, [0.0, 0.0, config.z0], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    y, v, feet = 0.0, 1.3 * w * omega * math.tanh(0.5 * omega * period), []
    for step in range(1, steps + 1):
        stamp = step * 250_000_000
        result = planner.plan(com_state(stamp, [0.0, y, config.z0], [0.0, v, 0.0]), stance,
                              np.zeros(2), 0.0)
        y, v = lip_step(y, v, result.footstep.position[1], omega, period)
        feet.append(result.footstep.position[1])
        stance = StanceFoot(stamp, result.swing_foot, result.footstep.position)
    return np.array(feet), y, w


def test_lateral_push_recovery_with_and_without_qp(model):
    """The paper's comparison, lateral: with the QP (tracking the gait orbit) the feet return to
    +/- w about the reference; the plain capture point recovers the gait but its centre drifts; the
    QP regulating the raw state to x_d = 0 widens the gait (it fights the gait's own sway)."""
    feet, y, w = _lateral_run(model, use_qp=True, track_gait_orbit=True)
    np.testing.assert_allclose(np.abs(feet[-4:]), w, atol=1e-4)
    np.testing.assert_allclose(feet[-4:] + feet[-5:-1], 0.0, atol=2e-4)     # centred on the reference
    assert abs(y) < 1e-4
    feet, y, w = _lateral_run(model, use_qp=False, track_gait_orbit=True)
    centre = 0.5 * (feet[-1] + feet[-2])
    assert abs(centre) > 0.01                                              # drifted off the reference
    np.testing.assert_allclose(abs(feet[-1] - feet[-2]), 2.0 * w, atol=1e-4)
    feet, _, w = _lateral_run(model, use_qp=True, track_gait_orbit=False)
    assert np.min(np.abs(feet[-4:])) > 2.0 * w


def test_qp_idle_on_the_in_place_orbit(model):
    """Along the periodic orbit (closed form) the QP state is zero at every tick of the step."""
    config = PlannerConfig.from_model(model)
    planner = FootstepPlanner(model, config)
    w, period = config.stance_half_width, config.step_period
    omega = vlip.omega(0.0, config.mass, config.z0)
    planner.plan(com_state(0, [0.0, 0.0, config.z0], [0.0, 0.0, 0.0]),
                 StanceFoot(0, 'left_foot', np.array([0.0, w, 0.0])), np.zeros(2), 0.0)
    start = 1_000_000_000
    stance = StanceFoot(start, 'left_foot', np.array([0.0, w, 0.0]))
    for tick in range(0, 126, 5):
        elapsed = tick * 0.002
        # left stance: CoM relative to the foot at +w is -w cosh(omega (t - T/2)) / cosh(omega T / 2)
        y = w - w * math.cosh(omega * (elapsed - 0.5 * period)) / math.cosh(0.5 * omega * period)
        v = -w * omega * math.sinh(omega * (elapsed - 0.5 * period)) / math.cosh(0.5 * omega * period)
        result = planner.plan(com_state(start + tick * 2_000_000, [0.0, y, config.z0], [0.0, v, 0.0]),
                              stance, np.zeros(2), 0.0)
        np.testing.assert_allclose(result.state, 0.0, atol=1e-12)
        np.testing.assert_allclose(result.control_effort, 0.0, atol=1e-9)


def test_touchdown_prediction_follows_the_lip(model):
    """Mid-step, the foothold is the capture point of the LIP state at touchdown (closed-form flow
    about the stance foot); on the in-place orbit it is therefore the same at every tick: +/- w."""
    config = PlannerConfig.from_model(model, use_qp=False, predict_touchdown=True)
    planner = FootstepPlanner(model, config)
    w, period = config.stance_half_width, config.step_period
    omega = vlip.omega(0.0, config.mass, config.z0)
    stance = StanceFoot(1_000_000_000, 'left_foot', np.array([0.02, w, 0.0]))
    result = planner.plan(com_state(1_100_000_000, [0.05, 0.03, config.z0], [0.1, 0.2, 0.0]), stance,
                          np.zeros(2), 0.0)
    remaining = period - 0.1
    assert result.touchdown_in_s == pytest.approx(remaining)
    relative, velocity = np.array([0.03, 0.03 - w]), np.array([0.1, 0.2])
    position = stance.position[:2] + relative * math.cosh(omega * remaining) \
        + velocity * math.sinh(omega * remaining) / omega
    velocity = relative * omega * math.sinh(omega * remaining) + velocity * math.cosh(omega * remaining)
    np.testing.assert_allclose(result.capture_point[:2], position + velocity / omega, atol=1e-12)
    for tick in range(0, 125, 4):
        elapsed = tick * 0.002
        y = w - w * math.cosh(omega * (elapsed - 0.5 * period)) / math.cosh(0.5 * omega * period)
        v = -w * omega * math.sinh(omega * (elapsed - 0.5 * period)) / math.cosh(0.5 * omega * period)
        stance = StanceFoot(2_000_000_000, 'left_foot', np.array([0.0, w, 0.0]))
        result = planner.plan(com_state(2_000_000_000 + tick * 2_000_000, [0.0, y, config.z0],
                                        [0.0, v, 0.0]), stance, np.zeros(2), 0.0)
        np.testing.assert_allclose(result.footstep.position, [0.0, -w, 0.0], atol=1e-12)


def _pushed_gait(model, use_qp: bool, kick, steps: int = 30) -> tuple[np.ndarray, list]:
    """Tick-by-tick (2 ms) in-place LIP gait, touchdown prediction on; the foothold is frozen at 75 %
    of each step (as the leg controller does); ``kick`` (m/s) is added to the CoM velocity in step 3."""
    config = PlannerConfig.from_model(model, use_qp=use_qp, predict_touchdown=True)
    planner = FootstepPlanner(model, config)
    w, period, tick_s = config.stance_half_width, config.step_period, 0.002
    omega = vlip.omega(0.0, config.mass, config.z0)
    ticks = int(round(period / tick_s))
    position = np.zeros(2)
    velocity = np.array([0.0, -w * omega * math.tanh(0.5 * omega * period)])   # right stance begins
    stance, stamp, feet = StanceFoot(0, 'right_foot', np.array([0.0, -w, 0.0])), 0, []
    for step in range(steps):
        for tick in range(ticks):
            if step == 3 and tick == ticks // 3:
                velocity = velocity + np.asarray(kick)
            result = planner.plan(com_state(stamp, [position[0], position[1], config.z0],
                                            [velocity[0], velocity[1], 0.0]), stance, np.zeros(2), 0.0)
            if tick < 0.75 * ticks:
                foothold, swing = result.footstep.position, result.swing_foot
            relative = position - stance.position[:2]
            growth, rate = math.cosh(omega * tick_s), math.sinh(omega * tick_s)
            position = stance.position[:2] + relative * growth + velocity * rate / omega
            velocity = relative * omega * rate + velocity * growth
            stamp += 2_000_000
        stance = StanceFoot(stamp, swing, foothold)
        feet.append(foothold[:2])
    return position, feet


@pytest.mark.parametrize('kick', [(0.2, 0.0), (0.0, 0.15)])
def test_pushed_gait_returns_with_qp_and_drifts_without(model, kick):
    w = PlannerConfig.from_model(model).stance_half_width
    position, feet = _pushed_gait(model, True, kick)
    np.testing.assert_allclose(position, 0.0, atol=2e-3)
    np.testing.assert_allclose(np.abs(feet[-1]), [0.0, w], atol=2e-3)
    position, feet = _pushed_gait(model, False, kick)
    centre = 0.5 * (feet[-1] + feet[-2])
    assert np.linalg.norm(centre) > 0.03                 # the plain capture point stops, but elsewhere
    np.testing.assert_allclose(abs(feet[-1][1] - feet[-2][1]), 2.0 * w, atol=2e-3)


def test_qp_effort_steers_back_and_uses_eq_17(model):
    config = PlannerConfig.from_model(model, stance_half_width=0.0, min_foot_separation=0.0,
                                      predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    planner.plan(com_state(0, [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    result = planner.plan(com_state(2_000_000, [0.04, 0.0, 0.5], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    u_0 = result.control_effort
    assert u_0[0] < 0.0                       # body ahead of its reference: move back
    assert abs(u_0[0]) <= config.u_max[0] + 1e-12
    np.testing.assert_allclose(result.state, [0.04, 0.0, 0.0, 0.0], atol=1e-15)
    # foot at CoM + K (p' - (cmd + u_0)) / omega: ahead of the CoM, so the CoM is pushed backwards
    np.testing.assert_allclose(result.footstep.position[:2],
                               np.array([0.04, 0.0]) - u_0 / result.omega, atol=1e-12)


def test_reference_moves_with_commanded_velocity(model):
    config = PlannerConfig.from_model(model, predict_touchdown=False, max_cmd_acceleration=math.inf)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    cmd = np.array([0.2, -0.1])
    planner.plan(com_state(0, [1.0, 2.0, 0.5], [0.0, 0.0, 0.0]), stance, cmd, 0.0)
    for tick in range(1, 501):
        planner.plan(com_state(tick * 2_000_000, [1.0, 2.0, 0.5], [0.0, 0.0, 0.0]), stance, cmd, 0.0)
    np.testing.assert_allclose(planner.reference, [1.0 + 0.2, 2.0 - 0.1], atol=1e-12)
    # a stamp going backwards (reset of sim time) restarts the reference at the CoM
    planner.plan(com_state(0, [3.0, 3.0, 0.5], [0.0, 0.0, 0.0]), stance, cmd, 0.0)
    np.testing.assert_allclose(planner.reference, [3.0, 3.0])


def test_reach_clip(model):
    config = PlannerConfig.from_model(model, use_qp=False, predict_touchdown=False, friction_reach=math.inf)
    planner = FootstepPlanner(model, config)
    com = com_state(0, [0.0, 0.0, 0.5], [2.0, 0.0, 0.0])
    result = planner.plan(com, StanceFoot(0, 'right_foot', np.array([0.0, -0.1, 0.0])), np.zeros(2), 0.0)
    hip = model.hip_frontal_offset[0][:2] + model.hip_sagittal_offset[0][:2]    # left leg's H
    assert result.clipped and result.clip_reason == 'reach'
    assert np.linalg.norm(result.footstep.position[:2] - hip) == pytest.approx(config.reach_limit, rel=1e-12)
    # the capture point itself is reported unclipped
    assert result.capture_point[0] == pytest.approx(2.0 / result.omega)


def test_friction_clip_keeps_the_leg_force_inside_the_friction_cone(model):
    # The VLIP leg force runs from the foot to the CoM: horizontal / vertical = d / z0 at a foothold d
    # from the CoM (horizontally). The default limit uses FRICTION_MARGIN of the contact's friction
    # coefficient, the product of the foot's and the ground's in PyBullet (config/harpy.yaml).
    config = PlannerConfig.from_model(model, use_qp=False, predict_touchdown=False)
    mu = model.foot_friction * model.ground_friction
    assert config.friction_reach / config.z0 == pytest.approx(FRICTION_MARGIN * mu, rel=1e-12)
    planner = FootstepPlanner(model, config)
    com_xy = np.array([0.3, 0.2])
    com = com_state(0, [com_xy[0], com_xy[1], 0.5], [0.0, 1.5, 0.0])   # capture point 0.34 m to the left
    result = planner.plan(com, StanceFoot(0, 'right_foot', np.array([0.3, 0.1, 0.0])), np.zeros(2), 0.0)
    assert result.clipped and result.clip_reason == 'friction'
    offset = result.footstep.position[:2] - com_xy
    assert np.linalg.norm(offset) == pytest.approx(config.friction_reach, rel=1e-12)
    unclipped = result.capture_point[:2] - com_xy       # same direction (the lateral offset is along y)
    assert offset[0] == pytest.approx(0.0, abs=1e-12) and offset[1] > 0.0 and unclipped[1] > offset[1]
    with pytest.raises(ValueError, match='friction_reach'):
        PlannerConfig.from_model(model, friction_reach=0.0)


def test_crossing_clip(model):
    config = PlannerConfig.from_model(model, use_qp=False, predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    result = planner.plan(com_state(0, [0.0, 0.05, 0.5], [0.0, 0.6, 0.0]), stance, np.zeros(2), 0.0)
    assert result.swing_foot == 'right_foot'
    assert result.clipped and 'crossing' in result.clip_reason
    assert result.footstep.position[1] == pytest.approx(0.1 - config.min_foot_separation)


def test_lateral_offset_follows_heading(model):
    config = PlannerConfig.from_model(model, use_qp=False, predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    yaw = 0.5 * math.pi
    com = com_state(0, [0.0, 0.0, 0.5], [0.0, 0.0, 0.0], yaw_quaternion(yaw))
    stance = default_stance(com, config.stance_half_width)
    np.testing.assert_allclose(stance.position, [-config.stance_half_width, 0.0, 0.0], atol=1e-12)
    result = planner.plan(com, stance, np.zeros(2), 0.0)
    lateral = config.stance_half_width * (1.0 - math.tanh(0.5 * result.omega * config.step_period))
    np.testing.assert_allclose(result.footstep.position, [lateral, 0.0, 0.0], atol=1e-12)  # right foot
    np.testing.assert_allclose(cmd_vel_to_odom(np.array([0.3, 0.0]), yaw_quaternion(yaw)), [0.0, 0.3],
                               atol=1e-12)


def test_thrust_change_rebuilds_qp_only_when_needed(model):
    config = PlannerConfig.from_model(model, predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    com = com_state(0, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0])
    planner.plan(com, stance, np.zeros(2), 0.0)
    omega_0 = planner.qp.omega
    result = planner.plan(com, stance, np.zeros(2), 0.01)                   # within tolerance
    assert planner.qp.omega == omega_0 and result.omega != omega_0
    thrust = 0.5 * model.total_mass * GRAVITY
    result = planner.plan(com, stance, np.zeros(2), thrust)
    expected = math.sqrt(0.5 * GRAVITY / config.z0)
    assert result.omega == pytest.approx(expected, rel=1e-12)
    assert planner.qp.omega == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(result.control_effort, planner.qp.solve_unconstrained(result.state)[0],
                               atol=1e-6)


def test_reconfigure_rebuilds_qp_and_keeps_reference(model):
    config = PlannerConfig.from_model(model)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    planner.plan(com_state(0, [0.3, 0.0, 0.5], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    planner.reconfigure(PlannerConfig.from_model(model, horizon=10, r_diag=(5.0, 5.0),
                                                 track_gait_orbit=False, predict_touchdown=False))
    assert planner.qp.horizon == 10
    np.testing.assert_allclose(planner.reference, [0.3, 0.0])
    result = planner.plan(com_state(2_000_000, [0.32, 0.0, 0.5], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    np.testing.assert_allclose(result.state[:2], [0.02, 0.0], atol=1e-12)
    np.testing.assert_allclose(result.control_effort, planner.qp.solve_unconstrained(result.state)[0],
                               atol=1e-6)


def test_bad_inputs_raise_clear_errors(model):
    planner = FootstepPlanner(model, PlannerConfig.from_model(model))
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    good = com_state(0, [0.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='below the weight'):
        planner.plan(good, stance, np.zeros(2), model.total_mass * GRAVITY)
    with pytest.raises(ValueError, match='finite'):
        planner.plan(com_state(0, [np.nan, 0.0, 0.5], [0.0, 0.0, 0.0]), stance, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match='cmd_vel'):
        planner.plan(good, stance, np.array([0.0, np.inf]), 0.0)
    with pytest.raises(ValueError, match='stance foot'):
        planner.plan(good, StanceFoot(0, 'middle_foot', np.zeros(3)), np.zeros(2), 0.0)


@pytest.mark.parametrize('overrides, message', [
    ({'r_diag': (0.0, 55.0)}, 'r_diag'),
    ({'q_diag': (100.0, 100.0, 0.1)}, 'q_diag'),
    ({'horizon': 0}, 'horizon'),
    ({'u_max': (0.5, -0.1)}, 'u_max'),
    ({'z0': -0.5, 'reach_limit': 0.2}, 'z0'),
    ({'gain': (1.0, float('nan'))}, 'gain'),
])
def test_config_validation(model, overrides, message):
    with pytest.raises(ValueError, match=message):
        PlannerConfig.from_model(model, **overrides)


def test_no_orbit_before_the_gait_runs(model):
    config = PlannerConfig.from_model(model, predict_touchdown=False)
    planner = FootstepPlanner(model, config)
    com = com_state(0, [0.0, 0.0, config.z0], [0.0, 0.0, 0.0])
    stance = default_stance(com, config.stance_half_width)
    standing = planner.plan(com, stance, np.zeros(2), 0.0, stepping=False)
    np.testing.assert_array_equal(standing.state, 0.0)
    np.testing.assert_allclose(standing.control_effort, 0.0, atol=1e-12)
    # at the start of a left stance step the orbit moves towards the left foot: xi_y = w tanh(omega T/2)
    stepping = planner.plan(com, stance, np.zeros(2), 0.0)
    expected = config.stance_half_width * math.tanh(0.5 * stepping.omega * config.step_period)
    np.testing.assert_allclose(stepping.state, [0.0, 0.0, 0.0, -expected], atol=1e-12)


def test_horizontal_thrust_budget_from_the_thruster_limit():
    from harpy_cp_planner.footstep_planner import horizontal_thrust_budget
    # Each thruster: |(f / 2, u_t / 2)| <= T - reserve. 25 N thrusters, 5 N reserve, no vertical
    # thrust: 40 N combined; at 15 N vertical 2 sqrt(20^2 - 7.5^2) = 37.08 N; at 40 N none is left.
    assert horizontal_thrust_budget(0.0, 25.0, 5.0) == pytest.approx(40.0)
    assert horizontal_thrust_budget(15.0, 25.0, 5.0) == pytest.approx(2.0 * math.sqrt(400.0 - 56.25))
    assert horizontal_thrust_budget(40.0, 25.0, 5.0) == 0.0
    assert horizontal_thrust_budget(45.0, 25.0, 5.0) == 0.0


def test_thrust_in_qp_opposes_a_push_within_the_budget(model):
    # A forward-left velocity error (a push): the QP's horizontal thrust points against it, stays
    # inside the thrusters' budget at each thrust, and the foothold is the one of the paper's form
    # up to the (slightly different) u_0. Off: exactly zero, and the shared read-only array.
    stance = StanceFoot(0, 'right_foot', np.array([0.0, -0.1, 0.0]))
    com = com_state(5_000_000, [0.0, 0.0, 0.5], [0.6, 0.3, 0.0])
    off = FootstepPlanner(model, PlannerConfig.from_model(model))
    result_off = off.plan(com, stance, np.zeros(2), 0.0, stepping=False)
    np.testing.assert_array_equal(result_off.horizontal_thrust, 0.0)
    assert not result_off.horizontal_thrust.flags.writeable
    for thrust in (0.0, 15.0):
        planner = FootstepPlanner(model, PlannerConfig.from_model(model, thrust_in_qp=True))
        result = planner.plan(com, stance, np.zeros(2), thrust, stepping=False)
        f = result.horizontal_thrust
        budget = 2.0 * math.sqrt((model.max_thrust_per_thruster - 5.0) ** 2 - (thrust / 2.0) ** 2)
        assert planner.qp.thrust_max_n == pytest.approx(budget)
        assert float(np.hypot(*f)) <= budget * (1.0 + 1e-6)
        assert f[0] < -1.0 and f[1] < -1.0
        assert np.all(np.abs(result.footstep.position - result_off.footstep.position) < 0.05)


def test_thrust_in_qp_config_validation(model):
    with pytest.raises(ValueError, match='thrust_r_diag'):
        PlannerConfig.from_model(model, thrust_in_qp=True, thrust_r_diag=(0.0, 0.01))
    with pytest.raises(ValueError, match='thrust_reserve_n'):
        PlannerConfig.from_model(model, thrust_reserve_n=-1.0)


def test_ramp_velocity_limits_the_change_per_time():
    # From rest towards (0.3, 0.4) (length 0.5) at 1 m/s^2: 0.1 s moves 0.1 m/s along the change.
    np.testing.assert_allclose(ramp_velocity(np.zeros(2), np.array([0.3, 0.4]), 1.0, 0.1), [0.06, 0.08],
                               atol=1e-15)
    # Within reach: the target itself; no limit (inf): the target at once; time going back: no change.
    np.testing.assert_array_equal(ramp_velocity(np.array([0.25, 0.0]), np.array([0.3, 0.0]), 1.0, 0.1),
                                  [0.3, 0.0])
    np.testing.assert_array_equal(ramp_velocity(np.zeros(2), np.array([5.0, -5.0]), math.inf, 0.002),
                                  [5.0, -5.0])
    np.testing.assert_array_equal(ramp_velocity(np.array([0.1, 0.0]), np.zeros(2), 1.0, -1.0), [0.1, 0.0])


def test_reference_integrates_the_ramped_command(model):
    # A step command of length |c| ramped at a: the reference moves c (t - t_r / 2) after t_r = |c| / a
    # (trapezoid), and the ramped command reaches c. Each tick adds its own ramped command times the
    # tick (rectangle rule), which during the ramp adds a dt^2 n / 2 = c dt / 2 (n = t_r / dt ticks).
    acceleration = 0.5
    config = PlannerConfig.from_model(model, predict_touchdown=False, max_cmd_acceleration=acceleration)
    planner = FootstepPlanner(model, config)
    stance = StanceFoot(0, 'left_foot', np.array([0.0, 0.1, 0.0]))
    cmd = np.array([0.3, -0.4])
    for tick in range(0, 501):
        planner.plan(com_state(tick * 2_000_000, [1.0, 2.0, 0.5], [0.0, 0.0, 0.0]), stance, cmd, 0.0)
    ramp_time = float(np.linalg.norm(cmd)) / acceleration
    dt = 0.002
    np.testing.assert_allclose(planner.reference,
                               np.array([1.0, 2.0]) + cmd * (1.0 - 0.5 * ramp_time) + 0.5 * cmd * dt, atol=1e-9)
    np.testing.assert_allclose(planner.ramped_cmd_vel, cmd, atol=1e-15)
    with pytest.raises(ValueError, match='max_cmd_acceleration'):
        PlannerConfig.from_model(model, max_cmd_acceleration=0.0)


def periodic_walking_touchdown(step_length: float, omega: float, period: float) -> tuple[float, float]:
    """CoM position (relative to the stance foot) and velocity at the start of a step of the periodic
    LIP gait with steps of ``step_length``: x(0) = -L/2 and the flow over T must give x(T) = L/2,
    x'(T) = x'(0); solved as a linear system in x'(0) (independent of the closed form in the code)."""
    x0 = -0.5 * step_length
    ch, sh = math.cosh(omega * period), math.sinh(omega * period)
    # x(T) = x0 ch + v0 sh / omega = L / 2  ->  v0 = (L/2 - x0 ch) omega / sh
    v0 = (0.5 * step_length - x0 * ch) * omega / sh
    x_end, v_end = lip_step(x0, v0, 0.0, omega, period)
    assert x_end == pytest.approx(0.5 * step_length) and v_end == pytest.approx(v0)
    return x_end, v_end


@pytest.mark.parametrize('speed', [0.2, 0.5])
def test_walking_step_offset_lands_the_periodic_gait(model, speed):
    # At the end of a step of the periodic LIP gait at mean speed v (steps v T), the CoM is v T / 2
    # past the stance foot at the orbit's velocity; the next foot must land v T / 2 ahead of the CoM.
    # The planner's rule, capture point (eq. 17) plus the walking offset, must put it there.
    config = PlannerConfig.from_model(model, use_qp=False, stance_half_width=0.0, min_foot_separation=0.0,
                                      predict_touchdown=False, max_cmd_acceleration=math.inf)
    planner = FootstepPlanner(model, config)
    omega, period = vlip.omega(0.0, config.mass, config.z0), config.step_period
    x_end, v_end = periodic_walking_touchdown(speed * period, omega, period)
    com = com_state(0, [x_end, 0.0, 0.5], [v_end, 0.0, 0.0])
    result = planner.plan(com, StanceFoot(0, 'left_foot', np.zeros(3)), np.array([speed, 0.0]), 0.0)
    assert result.footstep.position[0] == pytest.approx(x_end + 0.5 * speed * period, abs=1e-12)
    offset = walking_step_offset(np.array([speed, 0.0]), omega, period, np.array(config.gain))
    assert offset[0] == pytest.approx(x_end + 0.5 * speed * period - x_end - (v_end - speed) / omega)


def test_qp_is_idle_on_the_walking_orbit(model):
    # Along the periodic walking gait at 0.4 m/s (CoM from the LIP flow of the orbit's start state)
    # the QP state, after the in-place and walking orbits are subtracted, stays zero: no correction.
    speed = 0.4
    config = PlannerConfig.from_model(model, stance_half_width=0.0, min_foot_separation=0.0,
                                      predict_touchdown=False, max_cmd_acceleration=math.inf)
    planner = FootstepPlanner(model, config)
    omega, period = vlip.omega(0.0, config.mass, config.z0), config.step_period
    x_end, v0 = periodic_walking_touchdown(speed * period, omega, period)
    stance = StanceFoot(0, 'left_foot', np.zeros(3))
    middle = round(0.5 * period * 1e9)
    for stamp in range(middle, round(period * 1e9), 2_000_000):      # from mid-step: r = CoM there
        x, v = lip_step(-x_end, v0, 0.0, omega, stamp * 1e-9)
        result = planner.plan(com_state(stamp, [x, 0.0, 0.5], [v, 0.0, 0.0]), stance,
                              np.array([speed, 0.0]), 0.0)
        np.testing.assert_allclose(result.state, 0.0, atol=1e-9)
        np.testing.assert_allclose(result.control_effort, 0.0, atol=1e-6)


def test_body_fixed_thrust_shifts_the_capture_point_along_the_tilt(model):
    # thrust_frame 'body': theta_T is the estimated torso tilt. For a torso pitched forward by theta
    # the capture point moves ahead by u sin(theta) / (m omega_T^2) with omega_T^2 = (g - u cos theta
    # / m) / z0 (eq. 10, the VLIP about the shifted equilibrium), against the world-frame planner's.
    theta, thrust = math.radians(6.0), 25.0
    pitched = np.array([0.0, math.sin(0.5 * theta), 0.0, math.cos(0.5 * theta)])   # about +y: z leans to +x
    com = com_state(2_000_000, [0.0, 0.0, 0.5], [0.1, 0.0, 0.0], pitched)
    stance = StanceFoot(0, 'right_foot', np.array([0.0, -0.1, 0.0]))
    results = {}
    for frame in ('world', 'body'):
        config = PlannerConfig.from_model(model, use_qp=False, thrust_frame=frame)
        results[frame] = FootstepPlanner(model, config).plan(com, stance, np.zeros(2), thrust)
    omega_t = math.sqrt((GRAVITY - thrust * math.cos(theta) / model.total_mass) / model.nominal_height)
    assert results['body'].omega == pytest.approx(omega_t, rel=1e-12)
    shift = thrust * math.sin(theta) / (model.total_mass * omega_t ** 2)
    expected_x = 0.0 + 0.1 / omega_t + shift
    assert results['body'].capture_point[0] == pytest.approx(expected_x, abs=1e-12)
    assert results['world'].capture_point[0] == pytest.approx(0.1 / results['world'].omega, abs=1e-12)
    with pytest.raises(ValueError, match='horizontal thrust'):
        PlannerConfig.from_model(model, thrust_frame='body', thrust_in_qp=True)
