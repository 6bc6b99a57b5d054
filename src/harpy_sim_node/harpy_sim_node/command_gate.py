"""Which command the simulation applies next: lockstep pairing, watchdog, safe command (no ROS).

Lockstep: after the sensor tick stamped t_k is published, the sim advances only once it holds a
joint command stamped exactly t_k and a thruster command received since the last advance; other
stamps are counted (stale: older than t_k, duplicate: a second one for t_k, future: newer) and
ignored. Realtime: the latest command of each kind is used, whatever its stamp.

Watchdog (both modes): a joint command older than ``command_timeout_ns`` of sim time is replaced by
joint damping only (tau = -safe_damping * joint velocity); a thruster command that old by zero thrust.

Injected link faults (robustness studies; both off by default), on sim time:

- ``latency_ns``: a command received at sim time t (the tick it arrived in) becomes applicable at
  t + latency, i.e. from the first tick stamped at or after it: the delay is rounded up to whole
  control periods (5 ms at 500 Hz acts as 6 ms). The watchdog counts a command's age from then.
- ``drop_fraction``: each valid command is dropped with this probability and never applied (counted
  in ``dropped``). One seeded generator per command kind (from ``seed``), so the order in which
  joint and thruster commands arrive does not change which are dropped; a reset restarts them.

With either fault active, lockstep still waits for the commands of tick t_k (the controllers have
answered, which keeps runs deterministic), but then steps like realtime: the latest command of each
kind that has been delivered by t_k, under the watchdog.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from harpy_msgs_py.samples import JointCommand

DEFAULT_COMMAND_TIMEOUT_S = 0.05
"""Watchdog timeout, sim seconds (the sim node's ``command_timeout`` default)."""
DEFAULT_SAFE_DAMPING = 0.5
"""Joint damping of the safe command, N m s/rad (the sim node's ``safe_damping`` default)."""


@dataclass(frozen=True)
class AppliedCommand:
    """What one step applies: torques (6,) N m, thrust (2, 3) N in base_link, and why."""

    torques: np.ndarray
    thrust: np.ndarray
    joint_watchdog: bool
    """True when the joint torques are the safe damping command."""
    thrust_watchdog: bool
    """True when the thrust is the safe zero command."""


class _Link:
    """One command kind's way into the sim: seeded drops, a delay line on sim time, and the latest
    delivered command (value, the stamp it carries, and the sim time it was delivered at)."""

    def __init__(self, latency_ns: int, drop_fraction: float, seed: np.random.SeedSequence) -> None:
        self.latency_ns = latency_ns
        self.drop_fraction = drop_fraction
        self._rng = np.random.default_rng(seed)
        self._in_flight: deque[tuple[int, np.ndarray, int | None]] = deque()
        self.value: np.ndarray | None = None
        self.stamp_ns: int | None = None
        self.delivered_ns: int | None = None

    def send(self, now_ns: int, value: np.ndarray, stamp_ns: int | None) -> bool:
        """A command received at sim time ``now_ns``; False when the injected loss drops it."""
        if self.drop_fraction > 0.0 and self._rng.random() < self.drop_fraction:
            return False
        self._in_flight.append((now_ns + self.latency_ns, value, stamp_ns))
        if self.latency_ns == 0:
            self.deliver(now_ns)
        return True

    def deliver(self, now_ns: int) -> None:
        """Every command whose delivery time has come by ``now_ns`` arrives, in order."""
        while self._in_flight and self._in_flight[0][0] <= now_ns:
            self.delivered_ns, self.value, self.stamp_ns = self._in_flight.popleft()


class CommandGate:
    """Command bookkeeping of the sim node for one run (see the module docstring). ``latency_ns``
    >= 0 and ``0 <= drop_fraction < 1`` inject link faults (``seed`` seeds the drops)."""

    KINDS = ('joint_command', 'thruster_command')

    def __init__(self, command_timeout_ns: int, safe_damping: float, lockstep: bool = True,
                 latency_ns: int = 0, drop_fraction: float = 0.0, seed: int = 0) -> None:
        if not latency_ns >= 0:
            raise ValueError(f'command latency must be >= 0 ns, got {latency_ns}')
        if not 0.0 <= drop_fraction < 1.0:
            raise ValueError(f'command drop fraction must be in [0, 1), got {drop_fraction}')
        self.lockstep = lockstep
        self.command_timeout_ns = int(command_timeout_ns)
        self.safe_damping = float(safe_damping)
        self.latency_ns = int(latency_ns)
        self.drop_fraction = float(drop_fraction)
        self.seed = int(seed)
        self.injecting = self.latency_ns > 0 or self.drop_fraction > 0.0
        """True when latency or drops are injected (lockstep then steps with delivered commands)."""
        self.ignored: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        """Commands the injected loss dropped, per kind (``KINDS``)."""
        self.reset()

    def reset(self) -> None:
        """Forget every command, including those in flight (sim reset); counters are kept."""
        self.tick_ns = 0
        self._tick_joint: np.ndarray | None = None
        self._tick_thrust: np.ndarray | None = None
        seeds = np.random.SeedSequence(self.seed).spawn(len(self.KINDS))
        self._joint, self._thrust = (_Link(self.latency_ns, self.drop_fraction, seed) for seed in seeds)
        self.any_command = False

    @property
    def latest_joint_stamp_ns(self) -> int | None:
        """Stamp of the latest delivered joint command (the sensor tick it answers), None before one."""
        return self._joint.stamp_ns

    def new_tick(self, tick_ns: int) -> None:
        """The sensor tick ``tick_ns`` was published: commands for it are awaited from now on."""
        self.tick_ns = int(tick_ns)
        self._tick_joint = None
        self._tick_thrust = None

    def offer_joint(self, command: JointCommand) -> str | None:
        """A valid joint command arrived (at sim time ``tick_ns``). Returns None when accepted for
        the current tick, else why it is ignored in lockstep ('stale_stamp', 'duplicate_stamp',
        'future_stamp'). In realtime every valid command is accepted as the latest one. Injected
        loss and latency act after this pairing (see the module docstring)."""
        effort = np.array(command.effort, dtype=float)
        if not self._joint.send(self.tick_ns, effort, int(command.stamp_ns)):
            self.dropped['joint_command'] += 1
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
            self._tick_joint = effort
            return None
        self.ignored[reason] += 1
        return reason

    def offer_thrust(self, forces: np.ndarray) -> None:
        """A valid thruster command (2, 3) N arrived; the newest one since the last advance counts."""
        thrust = np.array(forces, dtype=float)
        if not self._thrust.send(self.tick_ns, thrust, None):
            self.dropped['thruster_command'] += 1
        self._tick_thrust = thrust
        self.any_command = True

    def lockstep_ready(self) -> bool:
        """Both commands for the current tick are in."""
        return self._tick_joint is not None and self._tick_thrust is not None

    def _fresh(self, delivered_ns: int | None, now_ns: int) -> bool:
        return delivered_ns is not None and now_ns - delivered_ns <= self.command_timeout_ns

    def safe_torques(self, joint_velocity: np.ndarray) -> np.ndarray:
        """Joint damping only, N m."""
        return -self.safe_damping * np.asarray(joint_velocity, dtype=float)

    def lockstep_command(self, joint_velocity: np.ndarray | None = None) -> AppliedCommand:
        """The paired commands of the current tick (call only when :meth:`lockstep_ready`); with
        injected faults the latest delivered ones (:meth:`latest_command` at the tick's time, which
        needs the joint velocity, rad/s, for the safe torques)."""
        if self.injecting:
            if joint_velocity is None:
                raise ValueError('with injected command faults lockstep_command needs the joint velocity')
            return self.latest_command(self.tick_ns, joint_velocity)
        return AppliedCommand(self._tick_joint.copy(), self._tick_thrust.copy(), False, False)

    def safe_command(self, joint_velocity: np.ndarray) -> AppliedCommand:
        """Zero thrust and joint damping (lockstep timeout)."""
        return AppliedCommand(self.safe_torques(joint_velocity), np.zeros((2, 3)), True, True)

    def latest_command(self, now_ns: int, joint_velocity: np.ndarray) -> AppliedCommand:
        """Realtime: the latest commands, each replaced by its safe value when older than the
        command timeout (sim time ``now_ns``) or absent."""
        joint, thruster = self._joint, self._thrust
        joint.deliver(now_ns)
        thruster.deliver(now_ns)
        joint_ok = self._fresh(joint.delivered_ns, now_ns)
        thrust_ok = self._fresh(thruster.delivered_ns, now_ns)
        torques = joint.value.copy() if joint_ok else self.safe_torques(joint_velocity)
        thrust = thruster.value.copy() if thrust_ok else np.zeros((2, 3))
        return AppliedCommand(torques, thrust, not joint_ok, not thrust_ok)
