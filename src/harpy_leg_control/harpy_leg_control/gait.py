"""Gait clock of Harpy's stepping: which foot is in stance, the swing phase, and touchdown (no ROS).

A step starts when one foot becomes the stance foot and lasts nominally one step period T
(``gait.step_period_s`` in config/harpy.yaml). It ends at touchdown of the swing foot once the phase
has reached ``early_touchdown_phase``, or unconditionally at ``late_touchdown_phase`` (a missed
touchdown is counted). The feet then swap roles.

Touchdown is detected the way hardware can: from kinematics (swing foot height above the stance
foot, with the torso orientation) and joint effort (the vertical ground force the swing leg's
measured torques imply), never from a simulated contact sensor.

Step timing adaptation (beyond the paper; :meth:`GaitClock.hasten`, the leg controller decides
when with :func:`frontal_capture_point_excess`): the rest of a step may run at the pace of a shorter
step. The phase stays continuous and from then on advances at 1 / ``duration_s`` instead of 1 / T,
so the swing reference (a function of the phase) reaches its foothold sooner and touchdown is
accepted, or forced, sooner.

On the VLIP the capture point xi = c + c' / omega (c the CoM; eqs. (15)-(16) with eqs. (11)-(12))
moves away from the stance foot f as xi' = omega (xi - f), so in the frontal plane
xi_y(t) = f_y + (xi_y(0) - f_y) e^(omega t). The swing foot's foothold u may not cross the stance
foot (the planner's ``min_foot_separation``) and lies within the planner's friction and reach
limits. When xi lies laterally outside the span between f and u, the step cannot end well: beyond
the stance foot no foothold of the swing foot catches it, beyond the foothold the foothold falls
short, and in both cases the distance grows by the factor e^(omega t) as long as the step lasts.
What helps then is to end the step sooner: after a crossing-limited touchdown the free foot, the one
on the side the capture point runs to, can step out a step sooner; after a limited outward step the
capture point has run out less far (the discrete-time counterpart is the step-timing adaptation of
Khadiv et al., "Step timing adjustment: a step toward generating robust gaits", Humanoids 2016).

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


def frontal_capture_point_excess(capture_point: tuple[float, float], stance: tuple[float, float],
                                 foothold: tuple[float, float], yaw: float) -> float:
    """How far the capture point lies laterally outside the span between the stance foot and the
    swing foot's foothold, m (negative: inside, by the distance to the nearer of the two). All three
    are horizontal (x, y) in odom, m; lateral is the heading frame's y axis for the heading ``yaw``
    (rad). See the module docstring for why a positive excess calls for a shorter step."""
    sin_yaw, cos_yaw = math.sin(yaw), math.cos(yaw)

    def lateral(point: tuple[float, float]) -> float:
        return cos_yaw * point[1] - sin_yaw * point[0]
    xi, f, u = lateral(capture_point), lateral(stance), lateral(foothold)
    return max(xi - max(f, u), min(f, u) - xi)


class GaitClock:
    """Stance/swing assignment over time. Leg index 0 is the left leg, 1 the right."""

    def __init__(self, config: GaitConfig) -> None:
        self.config = config
        self._period_ns = int(round(config.step_period_s * NS_PER_S))
        self._duration_ns = self._period_ns
        self.stance_leg = FOOT_FRAMES.index(config.first_stance)
        self.step_start_ns: int | None = None
        self._pace_start_ns = 0
        self._pace_start_phase = 0.0
        self._hastened = False
        self.steps = 0
        self.hastened_steps = 0
        """Steps whose pace :meth:`hasten` made faster."""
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
        """Duration of a step at the current step's pace, s: the phase advances at 1 / this (T, the
        shortened first step's, or a hastened step's)."""
        return self._duration_ns / NS_PER_S

    def start(self, stamp_ns: int, stance_position: np.ndarray, first_step_s: float | None = None) -> None:
        """Begin the first step at ``stamp_ns`` with the configured first stance foot at
        ``stance_position`` (odom, m); it lasts ``first_step_s`` (default: one step period)."""
        if first_step_s is not None:
            if not 0.0 < first_step_s <= self.period_s:
                raise ValueError(f'first step must last (0, {self.period_s}] s, got {first_step_s}')
            self._duration_ns = int(round(first_step_s * NS_PER_S))
        self.step_start_ns = self._pace_start_ns = int(stamp_ns)
        self._pace_start_phase = 0.0
        self.stance_position = np.array(stance_position, dtype=float)

    def phase(self, stamp_ns: int) -> float:
        """Progress of the step (0 at lift-off, 1 at planned touchdown): time since the step began
        over its duration, at the faster pace from a :meth:`hasten` on."""
        if self.step_start_ns is None:
            return 0.0
        return self._pace_start_phase + (stamp_ns - self._pace_start_ns) / self._duration_ns

    def hasten(self, stamp_ns: int, duration_s: float) -> bool:
        """Run the rest of the current step, from ``stamp_ns`` on, at the pace of a step lasting
        ``duration_s`` (s): the phase stays continuous and then advances at 1 / ``duration_s``.
        True if that made the step faster (a step already as fast or faster is left alone)."""
        duration_ns = int(round(duration_s * NS_PER_S))
        if self.step_start_ns is None or duration_ns >= self._duration_ns:
            return False
        self._pace_start_phase = self.phase(stamp_ns)
        self._pace_start_ns = int(stamp_ns)
        if not self._hastened:
            self._hastened = True
            self.hastened_steps += 1
        self._duration_ns = duration_ns
        return True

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
        self.step_start_ns = self._pace_start_ns = int(stamp_ns)
        self._pace_start_phase = 0.0
        self._hastened = False
        self._duration_ns = self._period_ns
        self.stance_position = np.array(swing_position, dtype=float)
        self.steps += 1
        return True

    def stance_foot(self) -> StanceFoot:
        """The publishable gait state (/gait/stance_foot)."""
        return StanceFoot(step_start_ns=int(self.step_start_ns or 0),
                          foot=FOOT_FRAMES[self.stance_leg],
                          position=self.stance_position.copy())
