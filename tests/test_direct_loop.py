"""Acceptance of issue 4 in the direct loop (sim -> estimator -> planner -> leg controller, no ROS).

Thresholds are the issue's: stepping in place 20 s at u_t = 0 and 15 N with tilt < 15 deg,
|base height - z0| < 5 cm and no fall, horizontal drift < 0.10 m with the QP (without it the drift is
reported); walking 0.2 m/s forward and 0.1 m/s sideways for 10 s with the mean velocity within
0.05 m/s; lateral and sagittal pushes of 1 N s (10 N for 0.1 s) recovered, upright 3 s later, at
three points of a step (recovery depends on the gait phase at the push); issue 9's worst lateral push
at its 3 N s target, recovered with the step timing adaptation and not without; the estimator's
slip gate: stepping in place with it is the run without it, and it keeps the velocity through
issue 9's sliding touchdown (3 N s forward at 15 N); that push recovered with the stance force kept
inside the friction cone and not without, which the unpushed gaits never reach. Every run uses the state estimator (not
ground truth) and is deterministic; each runs once per module.
"""

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_bringup.metrics import ESTIMATION_LIMITS, estimation_errors_from_arrays
from harpy_leg_control.estimator import EstimatorConfig
from harpy_leg_control.leg_control import LegControlConfig
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import SensorNoise

TILT_LIMIT_DEG = 15.0
HEIGHT_LIMIT_M = 0.05
DRIFT_LIMIT_M = 0.10
VELOCITY_TOLERANCE = 0.05
PUSH_FORCE_N, PUSH_DURATION_S, RECOVERY_S = 10.0, 0.1, 3.0
PUSH_STARTS_S = (2.0, 2.06, 2.12)        # a step lasts about 0.22 s
WORST_LATERAL_PUSH_NS = 3.0              # issue 9's push target
SLIDING_PUSH_NS, SLIDING_PUSH_THRUST_N = 3.0, 15.0   # issue 9: forward, at a right touchdown
SLIDING_PUSH_WINDOW_S = 0.7              # the push and three touchdowns after it (a step lasts ~0.22 s)
LATENCY_S = 0.002                        # one control tick
SLIP_GATE_IN_PLACE_S = 10.0              # the gated in-place run, compared with the first 10 s of the 20 s one

IN_PLACE = {(thrust, qp): DirectLoopConfig(duration_s=20.0, thrust_n=thrust, use_qp=qp)
            for thrust in (0.0, 15.0) for qp in (True, False)}
IN_PLACE[(25.0, True)] = DirectLoopConfig(duration_s=20.0, thrust_n=25.0)   # beyond the issue: 57 % of m g
IN_PLACE[(30.0, True)] = DirectLoopConfig(duration_s=20.0, thrust_n=30.0)   # issue 12 item 5: 68 % of m g
HIGH_THRUST_BAND_M = 0.10                # issue 12's in-place thresholds at 30 N: height band < 10 cm
WALKS = {'forward': (0.2, 0.0), 'sideways': (0.0, 0.1)}
PUSHES = {'lateral': (0.0, PUSH_FORCE_N, 0.0), 'sagittal': (PUSH_FORCE_N, 0.0, 0.0)}
# Modest MEMS-grade noise (assumed, not from a datasheet): gyro 0.005 rad/s, accelerometer 0.05 m/s^2,
# encoders 0.5 mrad and 0.02 rad/s per sample.
NOISE = SensorNoise(gyro_std=0.005, accel_std=0.05, encoder_std=0.0005, encoder_velocity_std=0.02)


@pytest.fixture(scope='module')
def runs():
    # The runs are independent and deterministic: two worker processes (the CI machine's two cores)
    # give the results a serial run would.
    configs = {('in_place',) + key: config for key, config in IN_PLACE.items()}
    configs[('noisy',)] = DirectLoopConfig(duration_s=20.0, noise=NOISE, seed=1)
    configs[('slip_gate', 0.0)] = replace(IN_PLACE[(0.0, True)], duration_s=SLIP_GATE_IN_PLACE_S,
                                          estimator=EstimatorConfig(slip_gate=True))
    configs[('latency',)] = DirectLoopConfig(duration_s=10.0, command_latency_s=LATENCY_S)
    configs[('body', 15.0)] = DirectLoopConfig(duration_s=10.0, thrust_n=15.0, thrust_frame='body')
    for name, cmd_vel in WALKS.items():
        configs[('walk', name)] = DirectLoopConfig(duration_s=10.0, cmd_vel=cmd_vel)
    for name, force in PUSHES.items():
        for start in PUSH_STARTS_S:
            push = Push(start, force, PUSH_DURATION_S)
            configs[('push', name, start)] = DirectLoopConfig(
                duration_s=start + PUSH_DURATION_S + RECOVERY_S, pushes=(push,))
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(configs, pool.map(run_direct_loop, configs.values())))


def check_stepping(result):
    assert result.survived
    assert result.max_tilt_deg < TILT_LIMIT_DEG
    assert result.height_error_max_m < HEIGHT_LIMIT_M
    assert result.missed_touchdowns == 0 and result.leg_fallbacks == 0
    # It really steps: one step per period (4 Hz at T = 0.25 s), touchdown may come a little early.
    assert 3.5 < result.step_frequency_hz < 5.0


@pytest.mark.parametrize('thrust, qp', sorted(IN_PLACE))
def test_stepping_in_place(runs, thrust, qp):
    result = runs[('in_place', thrust, qp)]
    check_stepping(result)
    assert result.t[-1] == pytest.approx(20.0, abs=0.01)
    print(f'\nstepping in place u_t = {thrust} N, QP {"on" if qp else "off"}: drift {result.drift_m:.3f} m, '
          f'final offset {result.final_offset_m:.3f} m, tilt {result.max_tilt_deg:.2f} deg, '
          f'height error {result.height_error_max_m:.4f} m')
    if qp:
        assert result.drift_m < DRIFT_LIMIT_M


def test_qp_effort_and_joint_torques_stay_within_bounds(runs, model):
    from harpy_cp_planner.footstep_planner import PlannerConfig
    bound = np.array(PlannerConfig.from_model(model).u_max)
    for thrust in (0.0, 15.0):
        result = runs[('in_place', thrust, True)]
        assert np.all(np.abs(result.control_effort) <= bound + 1e-6)
        assert np.all(np.abs(result.joint_torque) <= model.torque_limits + 1e-9)
        assert np.all(np.linalg.norm(result.thrust, axis=2) <= model.max_thrust_per_thruster + 1e-9)
    # The combined thrust is kept vertical in the world: sum of thruster forces rotated to the world.
    from harpy_msgs_py.spatial import rotation_matrix
    # It rises from zero at the model's slew rate, so at t it is min(15 N, slew t).
    result = runs[('in_place', 15.0, True)]
    for k in range(0, len(result.t), 50):
        total = rotation_matrix(result.estimate_orientation[k]) @ result.thrust[k].sum(axis=0)
        expected = min(15.0, model.thrust_slew_n_per_s * result.t[k])
        np.testing.assert_allclose(total, [0.0, 0.0, expected], atol=1e-6)


@pytest.mark.parametrize('name', sorted(WALKS))
def test_walking_tracks_the_commanded_velocity(runs, name):
    result = runs[('walk', name)]
    check_stepping(result)
    commanded = np.array(WALKS[name])
    print(f'\nwalking {name} {commanded} m/s: mean velocity {np.round(result.mean_velocity, 4)} m/s')
    assert np.linalg.norm(result.mean_velocity - commanded) < VELOCITY_TOLERANCE


@pytest.mark.parametrize('start', PUSH_STARTS_S)
@pytest.mark.parametrize('name', sorted(PUSHES))
def test_push_of_one_newton_second_is_recovered(runs, model, name, start):
    result = runs[('push', name, start)]
    check_stepping(result)
    # The push really moved the robot: against the same run without it (the in-place run at 0 N with
    # the QP, identical up to the push: deterministic), the whole-body CoM velocity at the end of
    # the push changed by impulse / total mass (config/harpy.yaml) along the push. The feet stay on
    # the ground meanwhile, and the ground's horizontal force also changes in those 0.1 s (the
    # stance leg resists, a touchdown in the window adds its impact), which no series records: the
    # check allows +/- 40 %, far from the 0 of a push not applied or the 2 of one applied twice.
    unpushed = runs[('in_place', 0.0, True)]
    axis = int(np.argmax(np.abs(PUSHES[name])))
    before = result.t < start
    np.testing.assert_array_equal(result.com_velocity[before], unpushed.com_velocity[:before.sum()])
    end = int(np.searchsorted(result.t, start + PUSH_DURATION_S))
    change = result.com_velocity[end, axis] - unpushed.com_velocity[end, axis]
    expected = PUSH_FORCE_N * PUSH_DURATION_S / model.total_mass
    assert 0.6 * expected < change < 1.4 * expected
    assert result.t[-1] >= start + PUSH_DURATION_S + RECOVERY_S - 0.01
    assert result.tilt_deg[-1] < TILT_LIMIT_DEG


@pytest.fixture(scope='module')
def worst_lateral_push(runs):
    """The robustness study's worst lateral case at 0 N, at the issue's target of 3 N s: a +y push
    (30 N for 0.1 s) as the left foot lands (the first left touchdown after 2 s of the unpushed
    gait), towards the foot that has just become the stance foot; with and without the leg
    controller's step timing adaptation."""
    unpushed = runs[('in_place', 0.0, True)]
    switches = np.flatnonzero(np.diff(unpushed.stance)) + 1
    start = float(next(unpushed.t[i] for i in switches if unpushed.t[i] >= 2.0 and unpushed.stance[i] == 0))
    push = Push(start, (0.0, WORST_LATERAL_PUSH_NS / PUSH_DURATION_S, 0.0), PUSH_DURATION_S)
    configs = {adaptation: DirectLoopConfig(duration_s=start + PUSH_DURATION_S + RECOVERY_S, pushes=(push,),
                                            leg_control=LegControlConfig(step_timing_adaptation=adaptation))
               for adaptation in (True, False)}
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(configs, pool.map(run_direct_loop, configs.values())))


def test_the_worst_lateral_push_is_recovered_with_step_timing_adaptation(worst_lateral_push):
    # The swing foot may not cross the stance foot the push drives the CoM towards. Without the
    # adaptation the outward step comes a full step later and the robot falls sideways; with it the
    # crossing-limited step ends sooner and the free foot steps out in time.
    adapted, nominal = worst_lateral_push[True], worst_lateral_push[False]
    assert not nominal.survived
    assert adapted.survived and adapted.hastened_steps >= 1
    assert adapted.tilt_deg[-1] < TILT_LIMIT_DEG
    assert adapted.missed_touchdowns == 0 and adapted.leg_fallbacks == 0


@pytest.fixture(scope='module')
def sliding_push(runs):
    """Issue 9's forward push of 3 N s (30 N for 0.1 s) at 15 N as the right foot lands (the first
    right touchdown after 2 s of the unpushed gait, phase 1/2 of the robustness study's stride),
    after which a landing foot slides at the friction cone's edge; with and without the
    estimator's slip gate, until three touchdowns after the push. The leg controller's stance force
    is not limited to the cone (``stance_friction_fraction`` inf): with the limit the foot slides
    less, and this is a test of the estimator through a slide."""
    unpushed = runs[('in_place', SLIDING_PUSH_THRUST_N, True)]
    switches = np.flatnonzero(np.diff(unpushed.stance)) + 1
    start = float(next(unpushed.t[i] for i in switches if unpushed.t[i] >= 2.0 and unpushed.stance[i] == 1))
    push = Push(start, (SLIDING_PUSH_NS / PUSH_DURATION_S, 0.0, 0.0), PUSH_DURATION_S)
    configs = {gate: DirectLoopConfig(duration_s=start + SLIDING_PUSH_WINDOW_S, thrust_n=SLIDING_PUSH_THRUST_N,
                                      pushes=(push,), estimator=EstimatorConfig(slip_gate=gate),
                                      leg_control=LegControlConfig(stance_friction_fraction=math.inf))
               for gate in (True, False)}
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(configs, pool.map(run_direct_loop, configs.values())))


def test_the_slip_gate_keeps_the_velocity_through_a_sliding_touchdown(sliding_push):
    # Trusting every contact foot, the estimator reads the sliding landing foot as the body moving:
    # issue 9 measured -2.4 m/s against a true +0.05 m/s. The gate passes a contact foot whose
    # velocity innovation is below sqrt(16.27 S), S ~ foot_velocity_noise^2 = 0.01 (m/s)^2, i.e.
    # about 0.4 m/s, and releases it above: the estimate stays within that of the truth (0.5 m/s
    # allowed), where the trusting one is off by more than 1 m/s.
    gated, trusting = sliding_push[True], sliding_push[False]
    errors = {gate: np.abs(result.estimate_velocity[:, :2] - result.base_velocity[:, :2]).max()
              for gate, result in sliding_push.items()}
    assert errors[False] > 1.0
    assert errors[True] < 0.5
    assert gated.slipping_foot_updates > 0 and trusting.slipping_foot_updates == 0


@pytest.fixture(scope='module')
def sliding_push_recovery(runs):
    """The sliding push (see ``sliding_push``) until RECOVERY_S after it, with the leg controller's
    stance friction cone (the default) and without (``stance_friction_fraction`` inf)."""
    unpushed = runs[('in_place', SLIDING_PUSH_THRUST_N, True)]
    switches = np.flatnonzero(np.diff(unpushed.stance)) + 1
    start = float(next(unpushed.t[i] for i in switches if unpushed.t[i] >= 2.0 and unpushed.stance[i] == 1))
    push = Push(start, (SLIDING_PUSH_NS / PUSH_DURATION_S, 0.0, 0.0), PUSH_DURATION_S)
    configs = {cone: DirectLoopConfig(duration_s=start + PUSH_DURATION_S + RECOVERY_S,
                                      thrust_n=SLIDING_PUSH_THRUST_N, pushes=(push,),
                                      leg_control=LegControlConfig(stance_friction_fraction=1.0 if cone else math.inf))
               for cone in (True, False)}
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('spawn')) as pool:
        return dict(zip(configs, pool.map(run_direct_loop, configs.values())))


def test_the_sliding_push_is_recovered_with_the_stance_force_inside_the_friction_cone(sliding_push_recovery):
    # After the push the footholds land 0.17-0.19 m ahead of the CoM, which is 0.45 m above the
    # foot: along the leg line the stance force's horizontal / vertical ratio is 0.39-0.43, and
    # the attitude torques add to it until the demand leaves the cone, mu = 0.5. Beyond it the
    # ground cannot hold the foot: the leg drives it forward (the right foot travels 31 cm over
    # its second stance after the push), the lean and the demand grow, and the robot falls. With
    # the demand kept on the cone the foot travels 8 cm and the robot recovers.
    inside, unlimited = sliding_push_recovery[True], sliding_push_recovery[False]
    assert not unlimited.survived and unlimited.cone_clamps == 0
    assert inside.survived and inside.cone_clamps > 0
    assert inside.tilt_deg[-1] < TILT_LIMIT_DEG
    assert inside.missed_touchdowns == 0 and inside.leg_fallbacks == 0


def test_unpushed_gaits_never_reach_the_friction_cone(runs):
    # The stance force's demand stays inside the cone without a push: the limit never acts, and
    # these gaits are those of the force along the leg line.
    for key in (('in_place', 0.0, True), ('in_place', 0.0, False), ('in_place', 15.0, True),
                ('in_place', 15.0, False), ('in_place', 25.0, True), ('in_place', 30.0, True), ('noisy',),
                ('latency',), ('body', 15.0), ('walk', 'forward'), ('walk', 'sideways')):
        assert runs[key].cone_clamps == 0, key


def test_unpushed_gaits_are_never_hastened(runs):
    # The step timing adaptation's margin lies above what the unpushed gaits reach: they are the
    # paper's gait, unchanged.
    for key in (('in_place', 0.0, True), ('in_place', 15.0, True), ('in_place', 30.0, True),
                ('walk', 'forward'), ('walk', 'sideways')):
        assert runs[key].hastened_steps == 0, key


def test_feet_that_hold_pass_the_no_slip_test(runs):
    # Stepping in place the stance foot holds (it lands nearly at rest and its horizontal force
    # stays inside the friction cone), so the estimator's slip gate releases no foot in 10 s and
    # the run is the first 10 s of the one without the gate, bit for bit.
    gated, trusting = runs[('slip_gate', 0.0)], runs[('in_place', 0.0, True)]
    ticks = len(gated.t)
    assert gated.slipping_foot_updates == 0 and gated.t[-1] < SLIP_GATE_IN_PLACE_S < trusting.t[-1]
    np.testing.assert_array_equal(gated.t, trusting.t[:ticks])
    np.testing.assert_array_equal(gated.estimate_velocity, trusting.estimate_velocity[:ticks])
    np.testing.assert_array_equal(gated.base_position, trusting.base_position[:ticks])


def test_stepping_in_place_with_sensor_noise(runs):
    result = runs[('noisy',)]
    check_stepping(result)
    assert result.drift_m < DRIFT_LIMIT_M


def test_stepping_in_place_with_one_tick_of_command_latency(runs):
    # Every torque applied 2 ms (one tick) after it was computed, on top of the zero-order hold's
    # half tick. The swing leg's error dynamics are damped at 2 zeta omega_n = 120 1/s on every mode
    # (torques scaled by the leg's mass matrix), so delayed damping stays far inside the loop's
    # bound 2 zeta omega_n tau < pi/2 (0.3 at tau = 2.5 ms; the former joint PD, k_d / I = 700 1/s
    # on the shank mode, broke it and fell within a second).
    result = runs[('latency',)]
    check_stepping(result)
    assert result.drift_m < DRIFT_LIMIT_M


@pytest.mark.parametrize('key', [('in_place', 0.0, True), ('in_place', 15.0, True), ('walk', 'forward'),
                                 ('walk', 'sideways'), ('noisy',)])
def test_estimate_in_the_loop_meets_the_estimator_limits(runs, key):
    # The estimator feeds the controller in every run above; against ground truth it must stay within
    # issue 4's limits (velocity RMS, position drift per 10 s, tilt error).
    result = runs[key]
    errors = estimation_errors_from_arrays(
        np.round(result.t * 1e9).astype(np.int64), result.estimate_position, result.estimate_velocity,
        result.estimate_orientation, result.base_position, result.base_velocity, result.base_orientation)
    for name, limit in ESTIMATION_LIMITS.items():
        assert errors[name] < limit, (name, errors[name])


def test_direct_loop_is_deterministic():
    config = DirectLoopConfig(duration_s=1.0, noise=NOISE, seed=3)
    first, second = run_direct_loop(config), run_direct_loop(config)
    np.testing.assert_array_equal(first.base_position, second.base_position)
    np.testing.assert_array_equal(first.joint_torque, second.joint_torque)


def test_message_round_trips_leave_the_trajectory_unchanged():
    # The ROS graph passes the same values through the topic messages (float64 fields; the odometry
    # twist rotated into base_link and back, quaternions renormalised): the loop with every crossing
    # round-tripped through harpy_msgs_py.convert must stay on the direct loop's trajectory to far
    # below the graph's 1 mm reproduction target (only float round-off may differ).
    config = DirectLoopConfig(duration_s=4.0, cmd_vel=(0.2, 0.0))
    direct = run_direct_loop(config)
    wired = run_direct_loop(replace(config, via_messages=True))
    assert len(direct.t) == len(wired.t)
    assert np.abs(direct.base_position - wired.base_position).max() < 1e-9
    np.testing.assert_allclose(direct.joint_torque, wired.joint_torque, atol=1e-6)


@pytest.mark.parametrize('thrust', [0.0, 15.0])
def test_a_dead_planner_is_replaced_by_the_leg_controllers_own_capture_point(thrust):
    # Issue 9: the planner stops for 11 s. Once its last footstep is footstep_timeout_s old the leg
    # controller places the feet itself, so every tick of the outage but the first timeout's worth
    # uses its own foothold, the robot keeps stepping within the stepping limits, and the planner
    # takes over again when it is back. Without the fallback (a timeout longer than the run) the
    # same outage is a fall.
    outage = (1.0, 12.0)
    config = DirectLoopConfig(duration_s=13.0, thrust_n=thrust, planner_outage_s=outage)
    result = run_direct_loop(config)
    check_stepping(result)
    timeout = config.leg_control.footstep_timeout_s
    expected_ticks = (outage[1] - outage[0] - timeout) * config.control_rate_hz
    assert abs(result.planner_fallback_ticks - expected_ticks) <= 2
    no_fallback = replace(config, leg_control=replace(config.leg_control, footstep_timeout_s=100.0))
    assert not run_direct_loop(no_fallback).survived


def test_injected_latency_delays_the_applied_torques_by_exactly_the_latency():
    # The sim's command gate in the loop: by definition a command computed at t_k applies from the
    # first tick at or after t_k + latency, here 5 ms -> 3 ticks (6 ms) later; the first 3 ticks
    # have no delivered command and step with the watchdog's safe command. (Whether the robot
    # survives the latency is the robustness study's question, not this test's.)
    delay_ticks = 3
    result = run_direct_loop(DirectLoopConfig(duration_s=0.3, command_latency_s=0.005))
    assert len(result.t) > 20 * delay_ticks
    np.testing.assert_array_equal(result.applied_joint_torque[delay_ticks:],
                                  result.joint_torque[:-delay_ticks])
    assert result.watchdog_ticks == delay_ticks
    assert not any(result.dropped_commands.values())


def test_injected_drops_match_the_seeded_fraction():
    # Binomial(n, p) drops per command kind; a tick whose joint command was dropped repeats the
    # latest delivered one, so exactly n - dropped ticks apply their own command.
    fraction = 0.1
    result = run_direct_loop(DirectLoopConfig(duration_s=2.0, command_drop_fraction=fraction, seed=2))
    ticks = len(result.t)
    assert ticks == 1000
    for kind, dropped in result.dropped_commands.items():
        assert abs(dropped - ticks * fraction) <= 4.0 * np.sqrt(ticks * fraction * (1 - fraction)), kind
    own = np.all(result.applied_joint_torque == result.joint_torque, axis=1)
    assert own.sum() == ticks - result.dropped_commands['joint_command']
    assert result.watchdog_ticks == 0


THRUST_QP_PUSHES = {'sagittal': (90.0, 0.0, 0.0), 'lateral': (0.0, 40.0, 0.0)}
"""9 N s forward and 4 N s sideways for 0.1 s at t = 2.5 s, u_t = 0: above what the paper's form
takes at this phase (forward it survives 6 N s here, with footholds kept within the friction reach,
and falls from 7 N s; sideways its worst-phase limit is about 2 N s, harpy robustness) and below the
worst-phase limits measured with the thrust in the QP (9.75 and 7.88 N s, README "Thrust inside the
QP"). The test checks that the paper's form falls at this phase. Both runs go without the leg
controller's step timing adaptation (beyond the paper too), with which the paper's form takes the
sideways push: this test compares the QP's two forms alone."""


def _thrust_qp_push_run(force, thrust_in_qp):
    push = Push(2.5, force, 0.1)
    return run_direct_loop(DirectLoopConfig(duration_s=5.6, pushes=(push,), thrust_in_qp=thrust_in_qp,
                                            leg_control=LegControlConfig(step_timing_adaptation=False)))


@pytest.mark.parametrize('name', sorted(THRUST_QP_PUSHES))
def test_thrust_in_the_qp_survives_a_push_the_papers_form_does_not(model, name):
    from harpy_cp_planner.footstep_planner import horizontal_thrust_budget
    force = THRUST_QP_PUSHES[name]
    paper, with_thrust = (_thrust_qp_push_run(force, flag) for flag in (False, True))
    assert not paper.survived
    assert with_thrust.survived and with_thrust.max_tilt_deg < TILT_LIMIT_DEG
    assert with_thrust.leg_fallbacks == 0
    # The planned thrust opposes the push and stays within the thrusters' budget (25 N each, 5 N
    # kept for roll/yaw); no thruster ever exceeds its limit.
    planned = with_thrust.horizontal_thrust
    budget = horizontal_thrust_budget(0.0, model.max_thrust_per_thruster, 5.0)
    assert np.all(np.hypot(planned[:, 0], planned[:, 1]) <= budget * (1.0 + 1e-6))
    axis = 0 if name == 'sagittal' else 1
    after_push = (with_thrust.t >= 2.5) & (with_thrust.t < 2.7)
    assert planned[after_push, axis].min() < -0.5 * budget
    assert np.all(np.linalg.norm(with_thrust.thrust, axis=2) <= model.max_thrust_per_thruster + 1e-9)
    np.testing.assert_array_equal(paper.horizontal_thrust, 0.0)


def test_ten_milliseconds_of_command_latency_are_taken_with_the_swing_predictor():
    # 10 ms injected (5 ticks, plus the hold's half tick): the swing loop's delay margin is gone
    # (crossover 103 rad/s: 65 deg of lag against 76 deg of margin, harpy_leg_control.latency) and the
    # robot falls within about a second; told the latency, the leg controller predicts the swing leg
    # over it from the accelerations in flight and keeps stepping.
    latency = 0.010
    told = run_direct_loop(DirectLoopConfig(duration_s=8.0, command_latency_s=latency,
                                            leg_control=LegControlConfig(command_latency_s=latency)))
    check_stepping(told)
    assert told.drift_m < DRIFT_LIMIT_M
    untold = run_direct_loop(DirectLoopConfig(duration_s=3.0, command_latency_s=latency))
    assert not untold.survived


def test_thirty_newtons_of_thrust_steps_in_place(runs, model):
    # Issue 12 item 5: 30 N combined (68 % of m g, the feet carry about 14 N) in place for 20 s with
    # tilt < 15 deg, a height band < 10 cm and drift < 0.10 m (test_stepping_in_place checks the
    # rest). The applied thrust rises from 0 at the model's slew rate and then holds the setpoint.
    result = runs[('in_place', 30.0, True)]
    band = result.run_summary.height_max_m - result.run_summary.height_min_m
    assert result.survived and result.t[-1] == pytest.approx(20.0, abs=0.01)
    assert result.max_tilt_deg < TILT_LIMIT_DEG
    assert band < HIGH_THRUST_BAND_M
    assert result.drift_m < DRIFT_LIMIT_M
    total = np.linalg.norm(result.thrust.sum(axis=1), axis=1)
    ramp_s = 30.0 / model.thrust_slew_n_per_s
    rising = result.t < ramp_s - 0.01
    assert np.all(total[rising] <= model.thrust_slew_n_per_s * result.t[rising] + 0.5)
    settled = result.t > ramp_s + 0.01
    np.testing.assert_allclose(np.median(total[settled]), 30.0, rtol=0.01)


def test_thrusters_fixed_to_the_torso_step_in_place(runs, model):
    # thrust_frame 'body' at 15 N: every commanded force is along base z (magnitudes only) and
    # pushes, and the robot steps in place within the in-place thresholds over 10 s.
    result = runs[('body', 15.0)]
    check_stepping(result)
    assert result.drift_m < DRIFT_LIMIT_M
    np.testing.assert_array_equal(result.thrust[:, :, :2], 0.0)
    assert np.all(result.thrust[:, :, 2] >= 0.0)
    assert np.all(result.thrust[:, :, 2] <= model.max_thrust_per_thruster)
