"""The leg controller stage's parameters (``leg.`` in the control node) and its config from them.

Each gain of :class:`~harpy_leg_control.leg_control.LegControlConfig` with its unit and range; the
gait settings of :class:`~harpy_leg_control.gait.GaitConfig` (read only; the step period comes from
config/harpy.yaml). A value the core refuses is refused with the core's reason.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

from harpy_msgs_py.names import FOOT_FRAMES
from harpy_msgs_py.params import ParamSpec

from harpy_leg_control.gait import GaitConfig
from harpy_leg_control.leg_control import MAX_COMMAND_LATENCY_S, LegControlConfig

_DEFAULTS = LegControlConfig()
_GAIT_DEFAULTS = GaitConfig()
GAIT_PARAMETERS = ('first_stance', 'early_touchdown_phase', 'late_touchdown_phase', 'contact_height_m',
                    'contact_load_fraction')
_GAINS: dict[str, str] = {
    'swing_apex_m': 'apex height of the swing foot above the lift-off/landing line, m',
    'swing_freeze_phase': 'swing phase after which the foothold stops following the planner',
    'touchdown_depth_m': 'the swing trajectory ends this far below the stance foot height, m',
    'stance_friction_fraction': 'the stance foot force stays within this fraction of the friction '
                                'cone: |f_h| <= fraction * mu * f_z (mu: the model\'s foot-ground friction)',
    'height_kp': 'stance height stiffness, N/m',
    'height_kd': 'stance height damping, N s/m',
    'stance_roll_kp': 'torso roll stiffness of the stance hip frontal joint, N m/rad',
    'stance_roll_kd': 'torso roll damping of the stance hip frontal joint, N m s/rad',
    'stance_pitch_kp': 'torso pitch stiffness of the stance hip sagittal joint, N m/rad',
    'stance_pitch_kd': 'torso pitch damping of the stance hip sagittal joint, N m s/rad',
    'pitch_ref_rad': 'torso pitch reference, rad',
    'thruster_roll_kp': 'differential-thrust roll stiffness, N m/rad',
    'thruster_roll_kd': 'differential-thrust roll damping, N m s/rad',
    'thruster_yaw_kp': 'differential-thrust yaw stiffness on the heading error (the reference advances '
                       'at the /cmd_vel angular.z yaw-rate command), N m/rad',
    'thruster_yaw_kd': 'differential-thrust damping of the yaw-rate error to the /cmd_vel angular.z '
                       'command, N m s/rad',
    'yaw_ref_rad': 'heading reference, rad (odom)',
    'max_yaw_rate_rad_s': '|cmd_vel angular.z| limit, rad/s: a larger yaw-rate command is clamped, '
                          'logged and counted',
    'yaw_error_limit_rad': 'while turning, the heading reference stays within this of the heading, rad '
                           '(no wind-up when the thrusters saturate; must be > 0)',
    'damping_kd': 'joint damping of the fallback command, N m s/rad',
    'swing_frequency_rad_s': 'natural frequency of the swing joint error dynamics, rad/s',
    'swing_damping_ratio': 'damping ratio of the swing joint error dynamics',
    'footstep_timeout_s': 'a footstep older than this (sim s, against the CoM stamp) is stale: the '
                          'controller places the swing foot itself',
    'step_timing_margin_m': 'step timing adaptation: the capture point lies this far (m) laterally '
                            'outside the span between the stance foot and the foothold before the '
                            'step is hastened',
    'min_step_duration_s': 'step timing adaptation: a hastened step runs at the pace of a step of '
                           'this duration, s (at most the step period)',
}
_SIGNED = ('pitch_ref_rad', 'yaw_ref_rad')

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('thrust_n', float(_DEFAULTS.thrust_n),
              'combined thrust u_t, N, kept vertical in the world (must stay below m g)',
              minimum=0.0, maximum=1000.0),
    *(ParamSpec(name, float(getattr(_DEFAULTS, name)), description,
                minimum=-3.2 if name in _SIGNED else 0.0, maximum=1e5)
      for name, description in _GAINS.items()),
    ParamSpec('command_latency_s', float(_DEFAULTS.command_latency_s),
              'known command latency of the bus, s: the swing leg is controlled on its state predicted '
              'this far ahead (Smith predictor; 0: none)', minimum=0.0, maximum=MAX_COMMAND_LATENCY_S),
    ParamSpec('step_timing_adaptation', _DEFAULTS.step_timing_adaptation,
              'end a step sooner while the capture point lies laterally outside the span between the '
              'stance foot and the foothold by more than step_timing_margin_m (not while the '
              "planner's horizontal thrust is applied)"),
    ParamSpec('thrust_bias_feedforward', True,
              'shift footholds forward to cancel the thrust pitch moment about the CoM'),
    ParamSpec('thrust_bias_measured_arm', _DEFAULTS.thrust_bias_measured_arm,
              "the foothold shift's arm is the CoM's lead over the thruster mounts measured over the last "
              'step (false: the standing pose\'s)'),
    ParamSpec('short_first_step', True, 'start on the stepping orbit with a shortened first step',
              read_only=True),
    ParamSpec('first_stance', _GAIT_DEFAULTS.first_stance, 'stance foot of the first step',
              choices=FOOT_FRAMES, read_only=True),
    ParamSpec('early_touchdown_phase', _GAIT_DEFAULTS.early_touchdown_phase,
              'a touchdown detected after this phase of the step ends it', minimum=0.05, maximum=1.0,
              read_only=True),
    ParamSpec('late_touchdown_phase', _GAIT_DEFAULTS.late_touchdown_phase,
              'without a detected touchdown the step ends at this phase', minimum=1.0, maximum=3.0,
              read_only=True),
    ParamSpec('contact_height_m', _GAIT_DEFAULTS.contact_height_m,
              'swing foot at most this high above the stance foot counts as on the ground, m',
              minimum=0.0, maximum=0.2, read_only=True),
    ParamSpec('contact_load_fraction', _GAIT_DEFAULTS.contact_load_fraction,
              'effort-implied swing foot load, as a fraction of m g - u_t, that counts as landed',
              minimum=0.01, maximum=0.99, read_only=True),
)
_CONFIG_FIELDS = {field.name for field in fields(LegControlConfig)}


_CONFIG_FIELDS = {field.name for field in fields(LegControlConfig)}


def config_from(values: dict[str, Any], base: LegControlConfig = _DEFAULTS) -> LegControlConfig:
    """LegControlConfig from parameter values (unknown names ignored)."""
    changes: dict[str, Any] = {}
    for name, value in values.items():
        if name not in _CONFIG_FIELDS:
            continue
        if isinstance(value, bool):
            changes[name] = value
        else:
            changes[name] = float(value)
    return replace(base, **changes)

