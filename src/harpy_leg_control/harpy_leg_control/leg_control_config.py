"""Settings and output of the leg controller (:class:`harpy_leg_control.leg_control.LegController`,
no ROS), and why its gains are what they are under command latency.

Damping under latency: the damping command tau = -k_d q_dot is computed from a joint velocity that is
one command latency tau_d old when applied. On a mode of effective inertia I (the other joints and
the floating base free) the loop I s + k_d e^(-s tau_d) has crossover k_d / I and phase margin
pi/2 - k_d tau_d / I, so it pumps energy in once k_d tau_d > (pi/2) I. Harpy's most mobile mode (both
legs swinging at hip and knee against the torso) has I = 3.0e-3 kg m^2, the smallest eigenvalue of
the joint-space mass matrix with the base free (tests/test_leg_control.py computes it from
PyBullet's), so the default k_d = 0.05 N m s/rad stays stable up to about 95 ms of latency: beyond
the 50 ms for which a driver holds the last command before its watchdog's own, local damping takes
over, plus the pipeline. The earlier 1.0 was stable only up to about 5 ms, which is what made a
fallen robot gain energy in real time (0.1, stable to 48 ms, still shook on a starved machine).

Swing under latency: by the same bound a joint PD with one damping gain k_d on every joint is as
fast on the leg's light mode (the shank, about 6e-3 kg m^2 with the base fixed) as it is slow on
the heavy one (the whole leg about the hip, about 8e-2 kg m^2): the former PD, k_p = 150 N m/rad and
k_d = 4 N m s/rad, damped the light mode at k_d / I = 700 1/s and fell with one tick (2 ms) of added
command latency. Scaling the gains by M(q) gives every mode the damping 2 zeta omega_n (100 1/s at
the default 50 rad/s), far inside the bound at a few ms.

Stance attitude under latency: the stance hip holds the torso's roll and pitch against its small
inertia, so these PD loops have the highest crossover of the controller and lose phase first as the
command ages. Measured in the direct loop (stepping in place 10 s at 0 and 15 N): with pitch and
roll damping of 3 and 2 N m s/rad and omega_n = 60 rad/s the robot fell with 6 ms of command
latency; with the defaults 1.5 and 1 N m s/rad and 50 rad/s it steps in place with 8 ms (every
acceptance run of tests/test_direct_loop.py meets its limits with none) and falls with 10 ms.
What falls at 10 ms is the swing loop, not the stance loops: with omega_n = 30 rad/s the robot
steps in place with 10 ms at the default stance gains. With ``command_latency_s`` set to the bus's
latency the swing PD acts on the swing leg's state predicted over that latency from the
accelerations in flight (:mod:`harpy_leg_control.latency`, a Smith predictor), which keeps
omega_n = 50 rad/s and takes 10 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from harpy_msgs_py.samples import JointCommand, StanceFoot, ThrusterCommand

from harpy_leg_control.gait import GaitConfig

MAX_COMMAND_LATENCY_S = 0.05
"""Largest command latency the predictor accepts, s (the driver's own watchdog holds a command no
longer than this)."""


@dataclass(frozen=True)
class LegControlConfig:
    """Gains and settings of the leg controller. SI units; angles rad."""

    thrust_n: float = 0.0
    """Combined thrust u_t, N, vertical in the world (changeable at run time)."""
    height_m: float | None = None
    """Base height z0 the stance leg holds above the ground, m; None: the model's nominal height."""
    gait: GaitConfig | None = None
    """None: GaitConfig with the model's step period."""
    short_first_step: bool = True
    """Start on the stepping orbit with a shortened first step (see :mod:`harpy_leg_control.gait`)."""
    thrust_bias_feedforward: bool = True
    """Shift footholds to cancel the thrust's pitch moment about the CoM (see the module docstring)."""
    thrust_slew_n_per_s: float = 0.0
    """Largest rate of change of the applied combined thrust, N/s, from zero on the first tick (0: the
    setpoint at once); see the module docstring."""
    thrust_bias_measured_arm: bool = True
    """The shift's arm is the CoM's lead over the mount centre measured over the last step (else the
    standing pose's); see the module docstring."""
    step_timing_adaptation: bool = True
    """End a step sooner while the capture point runs laterally outside the span between the stance
    foot and the foothold (see the module docstring; not while the planner's horizontal thrust is
    applied)."""
    step_timing_margin_m: float = 0.1
    """How far outside that span (m) the capture point must lie before the step is hastened."""
    min_step_duration_s: float = 0.15
    """A hastened step's remaining swing runs at the pace of a step of this duration, s (at most the
    step period)."""
    swing_apex_m: float = 0.05
    stance_friction_fraction: float = 1.0
    """The stance foot's force stays within this fraction of the friction cone, |f_h| <= fraction *
    mu * f_z (mu: the model's foot-ground friction coefficient; > 0, math.inf: no limit; not while
    the planner's horizontal thrust is applied); see the module docstring."""
    swing_freeze_phase: float = 0.9
    """After this swing phase the foothold no longer follows the planner."""
    touchdown_depth_m: float = 0.01
    """The swing trajectory ends this far below the stance foot's height, so the foot meets the
    ground even when the body sits slightly high."""
    swing_frequency_rad_s: float = 50.0
    """Natural frequency omega_n of the swing leg's joint error dynamics, rad/s (see the module
    docstring: the joint torques are M(q) (omega_n^2 e + 2 zeta omega_n e_dot))."""
    swing_damping_ratio: float = 1.0
    """Damping ratio zeta of the swing leg's joint error dynamics."""
    height_kp: float = 800.0
    height_kd: float = 60.0
    stance_roll_kp: float = 30.0
    stance_roll_kd: float = 1.0
    stance_pitch_kp: float = 40.0
    stance_pitch_kd: float = 1.5
    pitch_ref_rad: float = 0.0
    thruster_roll_kp: float = 20.0
    thruster_roll_kd: float = 1.5
    thruster_yaw_kp: float = 5.0
    thruster_yaw_kd: float = 1.0
    yaw_ref_rad: float = 0.0
    command_latency_s: float = 0.0
    """Known command latency of the bus, s (measured on the hardware; 0: none, the paper's
    controller). The swing leg's PD then acts on its state predicted this far ahead from the
    commands in flight, and aims at the reference of that time (Smith predictor,
    :mod:`harpy_leg_control.latency`)."""
    yaw_rate_rad_s: float = 0.0
    """Commanded yaw rate, rad/s (odom z; /cmd_vel angular.z): the heading reference advances at it,
    limited to +/- ``max_yaw_rate_rad_s`` (:mod:`harpy_leg_control.heading`; changeable at run time)."""
    max_yaw_rate_rad_s: float = 1.0
    """Limit of the yaw-rate command, rad/s."""
    yaw_error_limit_rad: float = 0.3
    """While turning, the heading reference stays within this of the heading, rad (no wind-up)."""
    damping_kd: float = 0.05
    """Joint damping of the fallback command, N m s/rad (kept low enough to stay stable under command
    latency: see the module docstring)."""
    footstep_timeout_s: float = 0.1
    """A footstep older than this (sim s, against the CoM stamp) is stale: the controller then
    places the swing foot itself (see the module docstring)."""
    fall_tilt_rad: float = math.radians(60.0)
    """Torso tilt beyond which the robot has fallen: from then on zero thrust and joint damping only
    (a fallen robot must not keep firing its thrusters), until :meth:`LegController.reset`.

    Not the run's fall verdict (:func:`harpy_bringup.metrics.has_fallen`, 45 deg): this latch acts on
    the robot and cannot be undone without a reset, so it sits beyond the verdict on purpose. It
    never cuts the thrust of a robot a run still counts as standing, and between the two the
    controller keeps trying to recover."""


@dataclass
class LegCommand:
    """One tick's output of the leg controller."""

    joint_command: JointCommand
    thrusters: ThrusterCommand
    stance: StanceFoot
    thrust_setpoint_n: float
    new_step: bool = False
    """True on the tick a new step (new stance foot) began."""
    phase: float = 0.0
    swing_target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Foothold the swing foot is heading for (odom, m)."""
    fallback: bool = False
