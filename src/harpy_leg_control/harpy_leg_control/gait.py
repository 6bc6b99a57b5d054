"""Gait clock of Harpy's stepping: which foot is in stance, the swing phase, and touchdown (no ROS).

A step starts when one foot becomes the stance foot and lasts nominally one step period T
(``gait.step_period_s`` in config/harpy.yaml). It ends at touchdown of the swing foot once the phase
has reached ``early_touchdown_phase``, or unconditionally at ``late_touchdown_phase`` (a missed
touchdown is counted). The feet then swap roles.

Touchdown is detected the way hardware can: from kinematics (swing foot height above the stance
foot, with the torso orientation) and joint effort (the vertical ground force the swing leg's
measured torques imply), never from a simulated contact sensor.

The first step may be shorter (``start(..., first_step_s=...)``): starting from rest with the CoM
midway between the feet is off the periodic orbit of stepping in place, where every step begins with
the CoM crossing the centre line towards the new stance foot at the speed
w omega tanh(omega T / 2) (w the stance half width). From rest at distance w the VLIP
y(t) = w cosh(omega t) reaches that speed at sinh(omega t) = tanh(omega T / 2) (eqs. 11-12), which is
:func:`first_step_duration`; a full first step would instead throw the CoM sideways at twice that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harpy_msgs_py.names import FOOT_FRAMES
from harpy_msgs_py.samples import StanceFoot

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class GaitConfig:
    """Stepping clock settings. Phases are fractions of the step period."""

    step_period_s: float = 0.25
    first_stance: str = FOOT_FRAMES[0]
    early_touchdown_phase: float = 0.75
    """A touchdown detected after this phase ends the step."""
    late_touchdown_phase: float = 1.2
    """Without a detected touchdown the step ends here anyway."""
    contact_height_m: float = 0.015
    """Swing foot centre at most this high above the stance foot centre counts as on the ground."""
    contact_load_fraction: float = 0.18
    """The swing foot counts as loaded when the vertical ground force its leg's joint efforts imply
    exceeds this fraction of the weight the legs carry (m g - u_t): about 8 N without thrust. A fixed
    force would come too late when thrust carries most of the weight (the swing leg then lifts the
    body before the step ends)."""

    def __post_init__(self) -> None:
        if not self.step_period_s > 0.0:
            raise ValueError(f'step_period_s must be > 0, got {self.step_period_s}')
        if self.first_stance not in FOOT_FRAMES:
            raise ValueError(f'first_stance must be one of {FOOT_FRAMES}, got {self.first_stance!r}')
        if not 0.0 < self.contact_load_fraction < 1.0:
            raise ValueError(f'contact_load_fraction must be in (0, 1), got {self.contact_load_fraction}')
        if not 0.0 < self.early_touchdown_phase <= 1.0 < self.late_touchdown_phase:
            raise ValueError('need 0 < early_touchdown_phase <= 1 < late_touchdown_phase, got '
                             f'{self.early_touchdown_phase}, {self.late_touchdown_phase}')


def first_step_duration(omega: float, step_period_s: float) -> float:
    """Duration of the first step from rest, s: asinh(tanh(omega T / 2)) / omega (see module docstring)."""
    return math.asinh(math.tanh(0.5 * omega * step_period_s)) / omega


def touchdown_detected(height_above_stance_m: float, vertical_force_n: float, supported_weight_n: float,
                       config: GaitConfig) -> bool:
    """Kinematic height and effort-implied load of the swing foot both say it is on the ground;
    ``supported_weight_n`` is what the legs carry, m g - u_t (N)."""
    return (height_above_stance_m <= config.contact_height_m
            and vertical_force_n >= config.contact_load_fraction * supported_weight_n)


class GaitClock:
    """Stance/swing assignment over time. Leg index 0 is the left leg, 1 the right."""

    def __init__(self, config: GaitConfig) -> None:
        self.config = config
        self._period_ns = int(round(config.step_period_s * NS_PER_S))
        self._duration_ns = self._period_ns
        self.stance_leg = FOOT_FRAMES.index(config.first_stance)
        self.step_start_ns: int | None = None
        self.steps = 0
        self.missed_touchdowns = 0
        self.stance_position = np.zeros(3)

    @property
    def started(self) -> bool:
        return self.step_start_ns is not None

    @property
    def swing_leg(self) -> int:
        return 1 - self.stance_leg

    @property
    def period_s(self) -> float:
        """Nominal step period T, s."""
        return self._period_ns / NS_PER_S

    @property
    def step_duration_s(self) -> float:
        """Planned duration of the current step, s (T except possibly for the first step)."""
        return self._duration_ns / NS_PER_S

    def start(self, stamp_ns: int, stance_position: np.ndarray, first_step_s: float | None = None) -> None:
        """Begin the first step at ``stamp_ns`` with the configured first stance foot at
        ``stance_position`` (odom, m); it lasts ``first_step_s`` (default: one step period)."""
        if first_step_s is not None:
            if not 0.0 < first_step_s <= self.period_s:
                raise ValueError(f'first step must last (0, {self.period_s}] s, got {first_step_s}')
            self._duration_ns = int(round(first_step_s * NS_PER_S))
        self.step_start_ns = int(stamp_ns)
        self.stance_position = np.array(stance_position, dtype=float)

    def phase(self, stamp_ns: int) -> float:
        """Time since the step began over its planned duration (0 at lift-off, 1 at planned touchdown)."""
        if self.step_start_ns is None:
            return 0.0
        return (stamp_ns - self.step_start_ns) / self._duration_ns

    def update(self, stamp_ns: int, touchdown: bool, swing_position: np.ndarray) -> bool:
        """Advance to ``stamp_ns``; swap stance and swing when the step ends. ``swing_position``
        (odom, m) becomes the new stance foot's position. Returns True when a new step began."""
        phase = self.phase(stamp_ns)
        ended = (touchdown and phase >= self.config.early_touchdown_phase) \
            or phase >= self.config.late_touchdown_phase
        if not ended:
            return False
        if not touchdown:
            self.missed_touchdowns += 1
        self.stance_leg = self.swing_leg
        self.step_start_ns = int(stamp_ns)
        self._duration_ns = self._period_ns
        self.stance_position = np.array(swing_position, dtype=float)
        self.steps += 1
        return True

    def stance_foot(self) -> StanceFoot:
        """The publishable gait state (/gait/stance_foot)."""
        return StanceFoot(step_start_ns=int(self.step_start_ns or 0),
                          foot=FOOT_FRAMES[self.stance_leg],
                          position=self.stance_position.copy())
