"""CommandGate: the sim's lockstep pairing and watchdog rules, without ROS."""

import numpy as np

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
