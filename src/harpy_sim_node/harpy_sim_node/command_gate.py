"""Which command the simulation applies next: lockstep pairing, watchdog, safe command (no ROS).

Lockstep: after the sensor tick stamped t_k is published, the sim advances only once it holds a
joint command stamped exactly t_k and a thruster command received since the last advance; other
stamps are counted (stale: older than t_k, duplicate: a second one for t_k, future: newer) and
ignored. Realtime: the latest command of each kind is used, whatever its stamp.

Watchdog (both modes): a joint command older than ``command_timeout_ns`` of sim time is replaced by
joint damping only (tau = -safe_damping * joint velocity); a thruster command that old by zero thrust.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from harpy_msgs_py.samples import JointCommand


@dataclass(frozen=True)
class AppliedCommand:
    """What one step applies: torques (6,) N m, thrust (2, 3) N in base_link, and why."""

    torques: np.ndarray
    thrust: np.ndarray
    joint_watchdog: bool
    """True when the joint torques are the safe damping command."""
    thrust_watchdog: bool
    """True when the thrust is the safe zero command."""


class CommandGate:
    """Command bookkeeping of the sim node for one run (see the module docstring)."""

    def __init__(self, command_timeout_ns: int, safe_damping: float, lockstep: bool = True) -> None:
        self.lockstep = lockstep
        self.command_timeout_ns = int(command_timeout_ns)
        self.safe_damping = float(safe_damping)
        self.ignored: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        """Forget every command (sim reset); counters are kept."""
        self.tick_ns = 0
        self._tick_joint: np.ndarray | None = None
        self._tick_thrust: np.ndarray | None = None
        self._latest_joint: np.ndarray | None = None
        self.latest_joint_stamp_ns: int | None = None
        """Stamp of the latest valid joint command (the sensor tick it answers), None before one."""
        self._latest_thrust: np.ndarray | None = None
        self._joint_received_ns: int | None = None
        self._thrust_received_ns: int | None = None
        self.any_command = False

    def new_tick(self, tick_ns: int) -> None:
        """The sensor tick ``tick_ns`` was published: commands for it are awaited from now on."""
        self.tick_ns = int(tick_ns)
        self._tick_joint = None
        self._tick_thrust = None

    def offer_joint(self, command: JointCommand) -> str | None:
        """A valid joint command arrived (at sim time ``tick_ns``). Returns None when accepted for
        the current tick, else why it is ignored in lockstep ('stale_stamp', 'duplicate_stamp',
        'future_stamp'). In realtime every valid command is accepted as the latest one."""
        self._latest_joint = np.array(command.effort, dtype=float)
        self.latest_joint_stamp_ns = int(command.stamp_ns)
        self._joint_received_ns = self.tick_ns
        self.any_command = True
        if not self.lockstep:
            return None
        if command.stamp_ns < self.tick_ns:
            reason = 'stale_stamp'
        elif command.stamp_ns > self.tick_ns:
            reason = 'future_stamp'
        elif self._tick_joint is not None:
            reason = 'duplicate_stamp'
        else:
            self._tick_joint = self._latest_joint
            return None
        self.ignored[reason] += 1
        return reason

    def offer_thrust(self, forces: np.ndarray) -> None:
        """A valid thruster command (2, 3) N arrived; the newest one since the last advance counts."""
        self._latest_thrust = np.array(forces, dtype=float)
        self._thrust_received_ns = self.tick_ns
        self._tick_thrust = self._latest_thrust
        self.any_command = True

    def lockstep_ready(self) -> bool:
        """Both commands for the current tick are in."""
        return self._tick_joint is not None and self._tick_thrust is not None

    def _fresh(self, received_ns: int | None, now_ns: int) -> bool:
        return received_ns is not None and now_ns - received_ns <= self.command_timeout_ns

    def safe_torques(self, joint_velocity: np.ndarray) -> np.ndarray:
        """Joint damping only, N m."""
        return -self.safe_damping * np.asarray(joint_velocity, dtype=float)

    def lockstep_command(self) -> AppliedCommand:
        """The paired commands of the current tick (call only when :meth:`lockstep_ready`)."""
        return AppliedCommand(self._tick_joint.copy(), self._tick_thrust.copy(), False, False)

    def safe_command(self, joint_velocity: np.ndarray) -> AppliedCommand:
        """Zero thrust and joint damping (lockstep timeout)."""
        return AppliedCommand(self.safe_torques(joint_velocity), np.zeros((2, 3)), True, True)

    def latest_command(self, now_ns: int, joint_velocity: np.ndarray) -> AppliedCommand:
        """Realtime: the latest commands, each replaced by its safe value when older than the
        command timeout (sim time ``now_ns``) or absent."""
        joint_ok = self._fresh(self._joint_received_ns, now_ns)
        thrust_ok = self._fresh(self._thrust_received_ns, now_ns)
        torques = self._latest_joint.copy() if joint_ok else self.safe_torques(joint_velocity)
        thrust = self._latest_thrust.copy() if thrust_ok else np.zeros((2, 3))
        return AppliedCommand(torques, thrust, not joint_ok, not thrust_ok)
