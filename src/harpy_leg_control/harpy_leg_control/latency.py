"""Swing-leg prediction over a known command latency (no ROS): the leg controller's Smith predictor.

A command computed from the state measured at t acts on the robot only from t + tau (tau: the bus's
command latency, the leg controller's ``command_latency_s``). The swing leg's torques are
M(q) a (a: the commanded joint acceleration of the error dynamics, see
:mod:`harpy_leg_control.leg_control`), so to the controller the swing leg is a double integrator
q_ddot = a per joint. Its state at t + tau then follows from the measured q, q_dot and the
accelerations already sent but not yet applied (in flight): the Smith predictor of that plant. The
PD acts on the predicted state, so its loop sees no delay as far as the model holds (gravity, the
base's motion and the other leg are left out; they act on a 0.1 s swing through tau ~ 10 ms only).

Why the swing loop (the delay margin): the error dynamics e_ddot = -omega_n^2 e - 2 zeta omega_n e_dot
have the open loop L(s) = (omega_n^2 + 2 zeta omega_n s) e^(-s tau) / s^2. With omega_n = 50 rad/s
and zeta = 1 it crosses over at omega_c = 103 rad/s with a phase margin of 76 deg without delay;
the delay costs omega_c tau, 59 deg at the 10 ms the sim injects (65 deg at the 11 ms it acts as,
holding each command for one 2 ms tick), which leaves 11 deg: the robot falls within a second.
(omega_n = 30 rad/s crosses over at 62 rad/s and keeps 37 deg; it steps with 10 ms, but tracks the
swing more loosely.) Predicting the position alone
(q + q_dot tau) does not help: it adds omega_n^2 tau of damping and moves omega_c up. The prediction
from the in-flight accelerations removes the delay from the loop instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def predict_double_integrator(position: np.ndarray, velocity: np.ndarray,
                              commands: Sequence[tuple[int, np.ndarray]], now_ns: int,
                              latency_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity of q_ddot = a at ``now_ns + latency_ns`` from the measured ones at
    ``now_ns``.

    ``commands``: (stamp ns, acceleration) of the commands sent before ``now_ns``, oldest first; one
    sent at s acts from s + latency until the next one acts (zero-order hold). Between ``now_ns``
    and the first one acting, the acceleration is zero (unknown, e.g. after the leg changed role).
    Units as given (rad, rad/s, rad/s^2; times ns).
    """
    if latency_ns < 0:
        raise ValueError(f'latency must be >= 0 ns, got {latency_ns}')
    q = np.array(position, dtype=float)
    qd = np.array(velocity, dtype=float)
    end = now_ns + latency_ns
    clock = now_ns
    for index, (stamp, acceleration) in enumerate(commands):
        start = max(stamp + latency_ns, now_ns)
        stop = commands[index + 1][0] + latency_ns if index + 1 < len(commands) else end
        stop = min(stop, end)
        if stop <= start:
            continue
        coast = (start - clock) * 1e-9
        q += qd * coast
        clock = start
        dt = (stop - start) * 1e-9
        a = np.asarray(acceleration, dtype=float)
        q += qd * dt + 0.5 * a * dt * dt
        qd += a * dt
        clock = stop
    q += qd * ((end - clock) * 1e-9)
    return q, qd


class InFlightCommands:
    """The swing accelerations sent within the last latency, for :func:`predict_double_integrator`."""

    def __init__(self, latency_s: float) -> None:
        self.latency_ns = round(latency_s * 1e9)
        self._commands: list[tuple[int, np.ndarray]] = []

    def __len__(self) -> int:
        """Commands kept (those that may still act)."""
        return len(self._commands)

    def clear(self) -> None:
        """Forget the commands (the swing leg changed: its in-flight torques were stance torques)."""
        self._commands.clear()

    def predict(self, position: np.ndarray, velocity: np.ndarray, now_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Predicted swing joints at now + latency (drops commands that act before now)."""
        commands, latency = self._commands, self.latency_ns
        while len(commands) > 1 and commands[1][0] + latency <= now_ns:
            commands.pop(0)
        return predict_double_integrator(position, velocity, commands, now_ns, latency)

    def record(self, stamp_ns: int, acceleration: Sequence[float]) -> None:
        """Remember the acceleration of the command sent for ``stamp_ns``."""
        self._commands.append((int(stamp_ns), np.array(acceleration, dtype=float)))
