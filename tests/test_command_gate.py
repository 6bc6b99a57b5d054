"""CommandGate: the sim's lockstep pairing and watchdog rules, without ROS."""

import numpy as np
import pytest

from harpy_msgs_py.samples import JointCommand
from harpy_sim_node.command_gate import CommandGate

T = 2_000_000   # one 500 Hz tick, ns
TIMEOUT = 50_000_000


def test_lockstep_needs_both_commands_for_the_current_tick():
    gate = CommandGate(TIMEOUT, safe_damping=0.5)
    gate.new_tick(3 * T)
    assert not gate.lockstep_ready()
    assert gate.offer_joint(JointCommand(3 * T, np.ones(6))) is None
    assert not gate.lockstep_ready()
    gate.offer_thrust(np.full((2, 3), 2.0))
    assert gate.lockstep_ready()
    command = gate.lockstep_command()
    np.testing.assert_array_equal(command.torques, np.ones(6))
    np.testing.assert_array_equal(command.thrust, np.full((2, 3), 2.0))
    assert not command.joint_watchdog and not command.thrust_watchdog
    gate.new_tick(4 * T)
    assert not gate.lockstep_ready()   # the previous tick's pair never carries over


def test_wrong_stamps_are_ignored_and_counted():
    gate = CommandGate(TIMEOUT, safe_damping=0.5)
    gate.new_tick(3 * T)
    assert gate.offer_joint(JointCommand(2 * T, np.ones(6))) == 'stale_stamp'
    assert gate.offer_joint(JointCommand(4 * T, np.ones(6))) == 'future_stamp'
    assert gate.offer_joint(JointCommand(3 * T, np.full(6, 2.0))) is None
    assert gate.offer_joint(JointCommand(3 * T, np.full(6, 5.0))) == 'duplicate_stamp'
    gate.offer_thrust(np.zeros((2, 3)))
    np.testing.assert_array_equal(gate.lockstep_command().torques, np.full(6, 2.0))
    assert dict(gate.ignored) == {'stale_stamp': 1, 'future_stamp': 1, 'duplicate_stamp': 1}


def test_safe_command_is_zero_thrust_and_joint_damping():
    gate = CommandGate(TIMEOUT, safe_damping=0.8)
    velocity = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.0])
    command = gate.safe_command(velocity)
    np.testing.assert_array_equal(command.torques, -0.8 * velocity)
    np.testing.assert_array_equal(command.thrust, np.zeros((2, 3)))
    assert command.joint_watchdog and command.thrust_watchdog


def test_realtime_watchdog_per_command_kind():
    # Realtime uses the latest command of each kind while it is at most command_timeout old (sim
    # time); an older (or missing) one is replaced by its safe value.
    gate = CommandGate(TIMEOUT, safe_damping=0.5, lockstep=False)
    velocity = np.ones(6)
    command = gate.latest_command(0, velocity)
    assert command.joint_watchdog and command.thrust_watchdog
    gate.new_tick(10 * T)
    assert gate.offer_joint(JointCommand(0, np.full(6, 3.0))) is None   # stamps do not matter
    gate.offer_thrust(np.full((2, 3), 1.0))
    fresh = gate.latest_command(10 * T + TIMEOUT, velocity)
    np.testing.assert_array_equal(fresh.torques, np.full(6, 3.0))
    assert not fresh.joint_watchdog and not fresh.thrust_watchdog
    gate.new_tick(20 * T)
    gate.offer_thrust(np.full((2, 3), 2.0))
    late = gate.latest_command(10 * T + TIMEOUT + 1, velocity)
    np.testing.assert_array_equal(late.torques, -0.5 * velocity)
    np.testing.assert_array_equal(late.thrust, np.full((2, 3), 2.0))
    assert late.joint_watchdog and not late.thrust_watchdog
    assert not gate.ignored


def test_reset_forgets_commands():
    gate = CommandGate(TIMEOUT, safe_damping=0.5)
    gate.offer_joint(JointCommand(0, np.ones(6)))
    gate.offer_thrust(np.zeros((2, 3)))
    gate.reset()
    assert not gate.lockstep_ready() and not gate.any_command
    command = gate.latest_command(0, np.zeros(6))
    assert command.joint_watchdog and command.thrust_watchdog


# ---------------------------------------------------------------- injected latency and drops


def _lockstep_ticks(gate, ticks, velocity=np.zeros(6)):
    """Offer, at every tick k, joint effort k and thrust k (so a command names its tick) and step:
    returns the applied commands."""
    applied = []
    for k in range(ticks):
        gate.new_tick(k * T)
        gate.offer_joint(JointCommand(k * T, np.full(6, float(k))))
        gate.offer_thrust(np.full((2, 3), float(k)))
        assert gate.lockstep_ready()
        applied.append(gate.lockstep_command(velocity))
    return applied


@pytest.mark.parametrize('latency_ms, delay_ticks', [(2.0, 1), (6.0, 3), (5.0, 3), (10.0, 5)])
def test_latency_delays_every_command_by_whole_ticks(latency_ms, delay_ticks):
    # By definition a command received at t_k applies from the first tick t_m >= t_k + latency:
    # m = k + ceil(latency / T). Before the first one arrives the watchdog's safe command applies.
    gate = CommandGate(TIMEOUT, safe_damping=0.5, latency_ns=round(latency_ms * 1e6))
    velocity = np.arange(6.0)
    applied = _lockstep_ticks(gate, 40, velocity)
    for k, command in enumerate(applied):
        if k < delay_ticks:
            np.testing.assert_array_equal(command.torques, -0.5 * velocity)
            np.testing.assert_array_equal(command.thrust, np.zeros((2, 3)))
            assert command.joint_watchdog and command.thrust_watchdog
        else:
            np.testing.assert_array_equal(command.torques, np.full(6, float(k - delay_ticks)))
            np.testing.assert_array_equal(command.thrust, np.full((2, 3), float(k - delay_ticks)))
            assert not command.joint_watchdog and not command.thrust_watchdog
    assert gate.latest_joint_stamp_ns == (39 - delay_ticks) * T
    assert not gate.dropped and not gate.ignored


def test_latency_in_realtime_and_watchdog_age_counts_from_delivery():
    # Realtime: commands received at tick 0 (stamps do not matter) are delivered at 20 ms; the
    # watchdog (5 ms) counts from delivery, so they apply from 20 ms to 25 ms, then the safe command.
    latency, timeout = 20_000_000, 5_000_000
    gate = CommandGate(timeout, safe_damping=0.5, lockstep=False, latency_ns=latency)
    gate.new_tick(0)
    gate.offer_joint(JointCommand(0, np.full(6, 7.0)))
    gate.offer_thrust(np.full((2, 3), 3.0))
    velocity = np.ones(6)
    for now, expected in ((latency - T, None), (latency, 7.0), (latency + timeout, 7.0),
                          (latency + timeout + T, None)):
        command = gate.latest_command(now, velocity)
        if expected is None:
            np.testing.assert_array_equal(command.torques, -0.5 * velocity)
            assert command.joint_watchdog and command.thrust_watchdog
        else:
            np.testing.assert_array_equal(command.torques, np.full(6, expected))
            np.testing.assert_array_equal(command.thrust, np.full((2, 3), 3.0))
            assert not command.joint_watchdog


def binomial_bound(trials, probability, sigmas=4.0):
    """|count - n p| allowed for a Binomial(n, p) draw: ``sigmas`` standard deviations."""
    return sigmas * np.sqrt(trials * probability * (1.0 - probability))


@pytest.mark.parametrize('fraction', [0.01, 0.05, 0.1, 0.3])
def test_drops_match_the_fraction_and_dropped_commands_never_apply(fraction):
    # Each command is dropped independently with probability p: the count is Binomial(n, p). In
    # lockstep without latency a delivered command applies at its own tick, a dropped one never
    # (the tick then repeats the latest delivered command, well within the watchdog timeout).
    ticks = 5000
    gate = CommandGate(TIMEOUT, safe_damping=0.5, drop_fraction=fraction, seed=7)
    applied = _lockstep_ticks(gate, ticks)
    for kind in CommandGate.KINDS:
        assert abs(gate.dropped[kind] - ticks * fraction) <= binomial_bound(ticks, fraction)
    values = np.array([command.torques[0] for command in applied if not command.joint_watchdog])
    own_tick = np.array([command.torques[0] == k for k, command in enumerate(applied)])
    assert own_tick.sum() == ticks - gate.dropped['joint_command']
    assert np.all(np.diff(values) >= 0)          # never an older command after a newer one
    thrust_own = np.array([command.thrust[0, 0] == k for k, command in enumerate(applied)])
    assert thrust_own.sum() == ticks - gate.dropped['thruster_command']


def test_drops_are_seeded_per_kind_whatever_the_arrival_order():
    def drops(seed, joint_first):
        gate = CommandGate(TIMEOUT, safe_damping=0.5, drop_fraction=0.2, seed=seed)
        pattern = []
        for k in range(300):
            gate.new_tick(k * T)
            before = dict(gate.dropped)
            offers = [lambda: gate.offer_joint(JointCommand(k * T, np.zeros(6))),
                      lambda: gate.offer_thrust(np.zeros((2, 3)))]
            for offer in (offers if joint_first else offers[::-1]):
                offer()
            pattern.append(tuple(gate.dropped[kind] - before.get(kind, 0) for kind in gate.KINDS))
        return pattern
    assert drops(3, joint_first=True) == drops(3, joint_first=False)
    assert drops(3, joint_first=True) != drops(4, joint_first=True)


def test_reset_restarts_the_drop_draws_and_empties_the_delay_line():
    gate = CommandGate(TIMEOUT, safe_damping=0.5, drop_fraction=0.3, seed=1, latency_ns=4 * T)
    first = [c.torques[0] for c in _lockstep_ticks(gate, 200)]
    gate.reset()
    second = [c.torques[0] for c in _lockstep_ticks(gate, 200)]
    assert first == second


@pytest.mark.parametrize('kwargs', [{'latency_ns': -1}, {'drop_fraction': 1.0},
                                    {'drop_fraction': -0.1}, {'drop_fraction': float('nan')}])
def test_bad_fault_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        CommandGate(TIMEOUT, safe_damping=0.5, **kwargs)


def test_injected_lockstep_needs_the_joint_velocity_for_the_safe_command():
    gate = CommandGate(TIMEOUT, safe_damping=0.5, latency_ns=T)
    gate.new_tick(0)
    gate.offer_joint(JointCommand(0, np.ones(6)))
    gate.offer_thrust(np.zeros((2, 3)))
    with pytest.raises(ValueError, match='joint velocity'):
        gate.lockstep_command()
