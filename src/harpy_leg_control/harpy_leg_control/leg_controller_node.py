"""ROS 2 shell around :class:`harpy_leg_control.leg_control.LegController` (node ``harpy_leg_controller``).

Subscribes /joint_states, /state_estimate/odom and /planner/footstep; publishes
/joint_commands and /thrusters/command (stamped with the joint-state stamp t_k), /gait/stance_foot
(latched, whenever a new step begins) and /thrusters/combined_setpoint (latched: the combined thrust
u_t in N as the z of a Vector3Stamped in the world frame; published at start-up and whenever the
``thrust_n`` parameter changes). Never uses /sim/... topics.

/cmd_vel (geometry_msgs/Twist): only angular.z is used here, the yaw-rate command (rad/s; linear x, y
are the planner's). It sets the core's ``yaw_rate_rad_s`` (:mod:`harpy_leg_control.heading`, beyond
the paper) from the next tick on; beyond ``max_yaw_rate_rad_s`` it is clamped, logged with the reason
and counted (``cmd_vel_clamped``); a non-finite one is rejected and the previous command stays, and
so is a non-zero one when the thrusters are fixed to the torso (``thrust_frame`` body: no yaw moment).

/planner/horizontal_thrust (geometry_msgs/Vector3Stamped, odom, x, y in N; the planner's
``thrust_in_qp``, beyond the paper) is not paired: its latest valid message goes to the core, which
applies it while it is fresh (``footstep_timeout_s``). The planner publishes it just before the
footstep of the same tick; across two topics DDS does not promise that order, so in lockstep a tick
may still apply the previous plan's thrust (one planning period, 4 ms, older). A message with
NaN/inf, a frame other than odom, a non-zero z or |f| beyond the two thrusters' limits is rejected,
counted and logged, and the previous one stays.

The whole-body CoM comes from the odometry and the joint state through the model
(:meth:`harpy_leg_control.kinematics.WholeBodyCom.com_state`, the formula the estimator's
/state_estimate/com uses), not from /state_estimate/com: the tick's command then waits for one
estimator message, not two (the estimator sends the CoM estimate, for the planner, after the
odometry). Input pairing is :class:`harpy_msgs_py.synchronizer.StampSynchronizer`, triggered by
the odometry (the estimator's answer to the joint state). ``lockstep: false`` (the default:
hardware, real time): every odometry is answered at once with the latest joint state and footstep;
a joint state older than ``max_input_age_s`` is stale (no command: the driver's watchdog takes over)
and none is sent before the first estimate. ``lockstep: true`` (the graph with a lockstep sim; the
cycle of :mod:`harpy_msgs_py.contract`): one command per tick, computed once the joint state and
odometry of the same stamp t_k have arrived, in either order, and on the ticks where the planner
plans (``footstep_rate_hz``, the planner's rate gate applied to the same stamps) its footstep of t_k
too; on the other ticks the latest footstep is used.
The sensors are subscribed with the ``sensor_qos`` reliability (best effort matches every driver).

Faults: a footstep older than ``footstep_timeout_s`` makes the core place the swing foot itself
(:mod:`harpy_leg_control.leg_control`, "planner loss"). In lockstep a tick whose only missing input
is the footstep waits at most ``footstep_wait_s`` of wall time; then the planner counts as gone and
footsteps are no longer awaited until one arrives again (a restarted planner takes over). In
realtime a joint state that arrives while the last answered odometry is more than
``max_estimate_age_s`` older is answered with zero thrust and joint damping (the estimator is
silent). Each is reported on /diagnostics and logged when it begins and ends.
The hot-path topics travel as raw CDR (:mod:`harpy_msgs_py.wire`). Malformed messages are rejected,
counted per topic and reason, and reported on /diagnostics, as are the synchroniser's drops and
stale inputs, the core's fallbacks (damping commands), IK clips, thrust clamps, missed touchdowns and
steps hastened by the step timing adaptation.

Parameters (config/leg_controller_node.yaml): ``thrust_n``, the gains of
:class:`~harpy_leg_control.leg_control.LegControlConfig` and ``thrust_bias_feedforward``
(changeable at run time; a bad value is refused with the reason); the gait settings of
:class:`~harpy_leg_control.gait.GaitConfig` (the step period comes from config/harpy.yaml),
``short_first_step``, ``lockstep``, ``sensor_qos``, ``footstep_rate_hz``, ``max_input_age_s``,
``max_estimate_age_s``, ``footstep_wait_s``, ``diagnostics_period_s``, ``max_pending`` and
``joint_command_output`` / ``effort_command_topic`` (read only: the joint torques also or instead as
the Float64MultiArray a ros2_control effort controller takes, see config/ros2_control_controllers.yaml;
thruster commands stay on /thrusters/command).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import fields, replace
from typing import Any, Callable, Sequence

import numpy as np
from geometry_msgs.msg import Twist, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from harpy_msgs_py import contract
from harpy_msgs_py import wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   stamp_to_ns, stance_foot_to_msg, vector_from_msg, vector_to_msg)
from harpy_msgs_py.diagnostic_keys import counter_values, rejection_key, rejection_values
from harpy_msgs_py.log_throttle import REPEAT_LOG_PERIOD_S, LogThrottle
from harpy_msgs_py.model import HarpyModel, load_model
from harpy_msgs_py.names import (BASE_FRAME, FOOT_FRAMES, LEG_CONTROLLER_NODE, ODOM_FRAME,
                                 WORLD_FRAME)
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, declare_parameters, declare_thrust_frame
from harpy_msgs_py.rates import RateGate
from harpy_msgs_py.samples import BaseState, HorizontalThrust, JointStateSample
from harpy_msgs_py.synchronizer import Match, StampSynchronizer, synchronized_callback
from harpy_msgs_py.work_timing import ANSWER, CORE, WorkTiming

from harpy_cp_planner import vlip
from harpy_leg_control.gait import GaitConfig
from harpy_leg_control.heading import clamp_yaw_rate
from harpy_leg_control.leg_control import MAX_COMMAND_LATENCY_S, LegCommand, LegControlConfig, LegController

JOINT_COMMAND_OUTPUTS = ('joint_state', 'effort_array', 'both')
_DEFAULTS = LegControlConfig()
_GAIT_DEFAULTS = GaitConfig()
_GAIT_PARAMETERS = ('first_stance', 'early_touchdown_phase', 'late_touchdown_phase', 'contact_height_m',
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
    ParamSpec('lockstep', False, 'compute once joints and odom (and, on planning ticks, the '
              'footstep) of one stamp are here; false: answer each odometry with the latest inputs',
              read_only=True),
    ParamSpec('sensor_qos', 'best_effort', 'reliability of the /joint_states subscription (best_effort '
              'matches reliable and best-effort drivers)', choices=tuple(contract.SENSOR_RELIABILITY),
              read_only=True),
    ParamSpec('max_input_age_s', 0.02, 'realtime: a joint state older than this (against the '
              'odometry stamp) is stale, s', minimum=0.0, maximum=10.0, read_only=True),
    ParamSpec('max_estimate_age_s', 0.04, 'realtime: a joint state arriving this long (sim s) after the '
              'last answered odometry gets zero thrust and joint damping', minimum=0.001,
              maximum=10.0, read_only=True),
    ParamSpec('footstep_wait_s', 0.5, 'lockstep: wall seconds a tick waits for the planner\'s footstep '
              'before the planner counts as gone', minimum=0.001, maximum=3600.0, read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'period of the /diagnostics report, steady (wall) time, s',
              minimum=0.01, maximum=60.0, read_only=True),
    ParamSpec('max_pending', 50, 'unmatched messages kept per input while waiting for the others',
              minimum=1, maximum=10000, read_only=True),
    ParamSpec('joint_command_output', 'joint_state', 'joint_state: /joint_commands (sensor_msgs/JointState); '
              'effort_array: std_msgs/Float64MultiArray of the six efforts in contract joint order on '
              'effort_command_topic, for a ros2_control effort controller; both: each command on both',
              choices=JOINT_COMMAND_OUTPUTS, read_only=True),
    ParamSpec('effort_command_topic', contract.EFFORT_ARRAY_TOPIC, 'topic of the effort array commands',
              read_only=True),
)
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


_INPUTS = ('joints', 'odom', 'footstep')


def parameter_specs(model: HarpyModel) -> tuple[ParamSpec, ...]:
    """The node's parameters; ``footstep_rate_hz`` defaults to the model's ``gait.footstep_rate_hz``."""
    return PARAMETERS + (
        ParamSpec('footstep_rate_hz', model.footstep_rate_hz, 'lockstep: the planner\'s rate, Hz (its '
                  'footstep is awaited on the ticks its rate gate passes; default gait.footstep_rate_hz)',
                  minimum=0.1, maximum=10000.0, read_only=True),)


class LegControllerNode(Node):
    """The ``harpy_leg_controller`` node; ``node_kwargs`` go to rclpy's Node (context,
    parameter_overrides, ...), ``model`` defaults to config/harpy.yaml."""

    def __init__(self, model: HarpyModel | None = None, **node_kwargs: Any) -> None:
        super().__init__(LEG_CONTROLLER_NODE, **node_kwargs)
        self._model = declare_thrust_frame(self, model if model is not None else load_model())
        self._controller: LegController | None = None
        self._values = declare_parameters(self, parameter_specs(self._model), check=self._check_parameters,
                                          apply=self._apply_parameters)
        values = self._values
        gait = GaitConfig(step_period_s=self._model.step_period,
                          **{name: values[name] for name in _GAIT_PARAMETERS})
        self._controller = LegController(self._model, replace(config_from(values), gait=gait,
                                                              thrust_slew_n_per_s=self._model.thrust_slew_n_per_s))
        lockstep = bool(values['lockstep'])
        self._footstep_gate = RateGate(values['footstep_rate_hz'])
        max_age = round(values['max_input_age_s'] * 1e9)
        # Triggered by the odometry, the last message of a tick to arrive (the estimator answers
        # the joint state with it): in realtime every input is then the one of this tick, not the
        # previous tick's.
        self._sync = StampSynchronizer(
            _INPUTS, trigger='odom', mode='exact' if lockstep else 'latest',
            max_pending=int(values['max_pending']),
            max_age_ns={'joints': max_age, 'odom': None, 'footstep': None},
            required=self._required)
        self._lockstep = lockstep
        self._planner_present = True
        """Lockstep: footsteps are awaited on planning ticks (False once a wait timed out, until the
        next footstep arrives)."""
        self._max_estimate_age_ns = round(values['max_estimate_age_s'] * 1e9)
        self._footstep_wait_s = float(values['footstep_wait_s'])
        self.footstep_waits_expired = 0
        """Lockstep: ticks that went on without their footstep after ``footstep_wait_s``."""
        self._estimate_wall = time.monotonic()
        self._estimate_lost = False
        self.estimate_timeouts = 0
        """Realtime: joint states answered with the safe command because the estimate was silent."""
        self._was_planner_stale = False
        self._commands = 0
        self._last_answer: list[tuple[Any, bytes]] = []   # publisher and bytes of the last command
        self.repeated_answers = 0
        self._rejected: Counter[str] = Counter()
        self._reject_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self._clamp_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self._update_seconds = 0.0
        self._timing = WorkTiming((CORE, ANSWER))

        output = values['joint_command_output']
        self._joint_pub = contract.JOINT_COMMANDS.publisher(self) if output != 'effort_array' else None
        self._effort_array_pub = (self.create_publisher(Float64MultiArray, values['effort_command_topic'],
                                                        contract.COMMAND_QOS)
                                  if output != 'joint_state' else None)
        self._thruster_pub = contract.THRUSTER_COMMAND.publisher(self)
        self._stance_pub = contract.STANCE_FOOT.publisher(self)
        self._setpoint_pub = contract.THRUST_SETPOINT.publisher(self)
        self._diag_pub = contract.DIAGNOSTICS.publisher(self)
        joint_qos = contract.per_tick_qos(contract.sensor_subscription_qos(values['sensor_qos']), lockstep)
        contract.JOINT_STATES.subscribe(self, self._make_callback(contract.JOINT_STATES.name, 'joints',
                                                                  wire.decode_joint_state, self._on_unmatched_joints),
                                        qos=joint_qos, raw=True)
        contract.STATE_ESTIMATE.subscribe(
            self, self._make_callback(contract.STATE_ESTIMATE.name, 'odom', self._decode_estimate),
            qos=contract.stack_per_tick_qos(contract.STATE_ESTIMATE.subscription_qos, lockstep), raw=True)
        contract.FOOTSTEP.subscribe(self, self._make_callback(contract.FOOTSTEP.name, 'footstep',
                                                              self._decode_footstep), raw=True)
        self._horizontal_thrust: HorizontalThrust | None = None
        contract.HORIZONTAL_THRUST.subscribe(self, self._on_horizontal_thrust)
        self._clamped_yaw_rate = 0
        contract.CMD_VEL.subscribe(self, self._on_cmd_vel)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(values['diagnostics_period_s']), self._publish_diagnostics, clock=steady)
        if lockstep:
            self.create_timer(min(0.05, 0.5 * self._footstep_wait_s), self._check_footstep_wait,
                              clock=steady)
        self._publish_setpoint()

    @property
    def horizontal_thrust(self) -> HorizontalThrust | None:
        """Latest valid planned horizontal thrust (None before the first)."""
        return self._horizontal_thrust

    @property
    def controller(self) -> LegController:
        """The pure core this node runs."""
        assert self._controller is not None
        return self._controller

    # ------------------------------------------------------------ parameters

    def _check_parameters(self, values: dict[str, Any]) -> str | None:
        """Cross-parameter check, without side effects: the reason a change is refused, or None."""
        try:
            vlip.check_thrust_below_weight(float(values['thrust_n']), self._model.total_mass, what='thrust_n')
        except ValueError as error:
            return str(error)
        try:
            if self._controller is not None:
                LegController(self._model, config_from(values, self._controller.config))
            else:
                gait = GaitConfig(step_period_s=self._model.step_period,
                                  **{name: values[name] for name in _GAIT_PARAMETERS})
                LegController(self._model, replace(config_from(values), gait=gait))
        except ValueError as error:
            return str(error)
        return None

    def _apply_parameters(self, values: dict[str, Any]) -> None:
        """Reconfigure the controller with accepted values; publish a changed thrust setpoint."""
        config = config_from(values, self._controller.config)
        changed = config.thrust_n != self._controller.thrust_n
        self._controller.configure(config)
        if changed:
            self._publish_setpoint()

    def _publish_setpoint(self) -> None:
        thrust = self.controller.thrust_n
        stamp = self.get_clock().now().nanoseconds
        self._setpoint_pub.publish(vector_to_msg(stamp, WORLD_FRAME, np.array([0.0, 0.0, thrust])))

    # ------------------------------------------------------------ inputs

    def _required(self, name: str, stamp_ns: int) -> bool:
        """Lockstep: the footstep is awaited only on the ticks the planner plans (its rate gate),
        while the planner is there."""
        return name != 'footstep' or (self._lockstep and self._planner_present
                                      and self._footstep_gate.due(stamp_ns))

    def _decode_estimate(self, data: bytes) -> BaseState:
        """The base estimate of an odometry message, which must be odom -> base_link."""
        state, frame_id, child_frame_id = wire.decode_odometry(data)
        if (frame_id, child_frame_id) != (ODOM_FRAME, BASE_FRAME):
            raise MessageValidationError('wrong_frame', f'estimate must be {ODOM_FRAME!r} -> {BASE_FRAME!r}, '
                                                        f'got {frame_id!r} -> {child_frame_id!r}')
        self._estimate_wall = time.monotonic()
        return state

    def _decode_footstep(self, data: bytes):
        footstep = wire.decode_footstep(data)
        if not self._planner_present:
            self._planner_present = True
            self.get_logger().info('footsteps arrive again: awaiting them on planning ticks')
        return footstep

    def _on_horizontal_thrust(self, msg: Vector3Stamped) -> None:
        """Keep a valid planned horizontal thrust (see the module docstring); reject a bad one."""
        topic = contract.HORIZONTAL_THRUST.name
        try:
            force = vector_from_msg(msg)
            if msg.header.frame_id != ODOM_FRAME:
                raise MessageValidationError('wrong_frame', f'frame must be {ODOM_FRAME!r}, got '
                                                            f'{msg.header.frame_id!r}')
            limit = 2.0 * self._model.max_thrust_per_thruster
            if force[2] != 0.0 or not float(np.hypot(force[0], force[1])) <= limit:
                raise MessageValidationError('out_of_range', f'horizontal thrust {force.tolist()} N: z must '
                                                             f'be 0 and |(x, y)| <= {limit:g} N')
        except MessageValidationError as error:
            self._reject(topic, error.reason, str(error))
            return
        self._horizontal_thrust = HorizontalThrust(stamp_to_ns(msg.header.stamp), force[:2])

    def _on_cmd_vel(self, msg: Twist) -> None:
        """Take angular.z as the yaw-rate command (see the module docstring)."""
        requested = float(msg.angular.z)
        if not math.isfinite(requested):
            self._reject(contract.CMD_VEL.name, 'not_finite', f'angular.z must be finite, got {requested}')
            return
        controller = self.controller
        if controller.allocator.body_fixed and requested != 0.0:
            self._reject(contract.CMD_VEL.name, 'no_yaw_authority',
                         f'angular.z {requested} rad/s: thrusters fixed to the torso (thrust_frame body) '
                         'make no yaw moment, so the heading is not commanded')
            return
        limit = controller.config.max_yaw_rate_rad_s
        if clamp_yaw_rate(requested, limit) != requested:
            self._clamped_yaw_rate += 1
            if self._clamp_log.ready(time.monotonic()):
                self.get_logger().warning(f'cmd_vel angular.z {requested} rad/s beyond max_yaw_rate_rad_s {limit}: '
                                          f'clamped to {clamp_yaw_rate(requested, limit)}')
        if requested != controller.config.yaw_rate_rad_s:
            controller.configure(replace(controller.config, yaw_rate_rad_s=requested))

    def _on_unmatched_joints(self, joints: JointStateSample) -> None:
        """A joint state that completed no tick: in lockstep a repeated tick is answered again; in
        realtime a silent estimate makes the command safe."""
        last = self._sync.last_stamp_ns
        if self._lockstep and joints.stamp_ns == last:
            # The sim sent the last tick again: its command was lost (at start-up, before every
            # peer had matched). Send it again.
            self.repeated_answers += 1
            for publisher, data in self._last_answer:
                publisher.publish(data)
            return
        if self._lockstep or last is None or joints.stamp_ns - last <= self._max_estimate_age_ns:
            return
        # Realtime, the estimate is silent: the driver gets zero thrust and damping from us rather
        # than the last command held until its watchdog fires.
        if not self._estimate_lost:
            self._estimate_lost = True
            self.get_logger().error(f'no state estimate for {(joints.stamp_ns - last) / 1e9:.3f} s: '
                                    'zero thrust and joint damping')
        self.estimate_timeouts += 1
        self._publish_command(self.controller.safe_command(joints))

    def _check_footstep_wait(self) -> None:
        """Lockstep: a tick complete but for the footstep, waiting longer than footstep_wait_s."""
        if not self._planner_present or not self._sync.pending_counts()['odom'] \
                or time.monotonic() - self._estimate_wall < self._footstep_wait_s:
            return
        self._planner_present = False
        match = self._sync.retry()
        if match is None:           # something else is missing too: not the planner's fault
            self._planner_present = True
            return
        self.footstep_waits_expired += 1
        self.get_logger().warning(f'no footstep for {self._footstep_wait_s:g} s: the planner counts as '
                                  'gone, the feet follow the controller\'s own capture point')
        self._on_match(match)

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        self._rejected[rejection_key(topic, reason)] += 1
        if self._reject_log.ready(time.monotonic()):
            self.get_logger().warning(f'rejected {topic}: {detail}')

    def _make_callback(self, topic: str, name: str, decode: Callable[[bytes], Any],
                       on_unmatched: Callable[[Any], None] | None = None) -> Callable[[bytes], None]:
        def reject(error: ValueError) -> None:
            self._reject(topic, getattr(error, 'reason', 'invalid'), str(error))
        return synchronized_callback(self._sync, name, decode, self._on_match, reject,
                                     on_unmatched=on_unmatched, timing=self._timing)

    def _on_match(self, match: Match) -> None:
        if match.restarted:
            # Time went back (the simulation was reset, its clock restarted): start the gait
            # afresh and forget a fall.
            self.get_logger().info('sensor time went back: restarting the gait')
            self._controller = LegController(self._model, self.controller.config)
            self._footstep_gate.reset()
        self._footstep_gate.take(match.stamp_ns)
        if self._estimate_lost:
            self._estimate_lost = False
            self.get_logger().info('state estimate back: control resumes')
        controller = self.controller
        had_stance = controller.gait.started
        start = time.perf_counter()
        samples = match.samples
        command: LegCommand = controller.update(samples['joints'], samples['odom'], None, samples['footstep'],
                                                self._horizontal_thrust)
        answer_start = time.perf_counter()
        self._update_seconds = answer_start - start
        if controller.planner_stale != self._was_planner_stale:
            self._was_planner_stale = controller.planner_stale
            if controller.planner_stale:
                self.get_logger().warning('footstep stale: the swing foot follows the controller\'s own '
                                          'capture point')
            else:
                self.get_logger().info('fresh footsteps again: following the planner')
        if command.new_step or not had_stance:
            self._stance_pub.publish(stance_foot_to_msg(command.stance))
        self._publish_command(command)
        timing = self._timing
        timing.add(CORE, self._update_seconds)
        timing.add(ANSWER, time.perf_counter() - answer_start)
        timing.tick()

    def _publish_command(self, command: LegCommand) -> None:
        self._commands += 1
        answer = [(self._thruster_pub, wire.encode_thruster_command(command.thrusters))]
        if self._effort_array_pub is not None:
            answer.append((self._effort_array_pub, wire.encode_effort_array(command.joint_command.effort)))
        if self._joint_pub is not None:
            answer.append((self._joint_pub, wire.encode_joint_command(command.joint_command)))
        for publisher, data in answer:
            publisher.publish(data)
        self._last_answer = answer

    # ------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        controller = self.controller
        rejected_total = sum(self._rejected.values())
        values: dict[str, object] = {
            'commands': self._commands,
            'repeated_answers': self.repeated_answers,
            'fallbacks': controller.fallbacks,
            'fallen': controller.fallen,
            'planner_stale': controller.planner_stale,
            'planner_fallback_ticks': controller.planner_fallback_ticks,
            'planner_present': self._planner_present,
            'footstep_waits_expired': self.footstep_waits_expired,
            'estimate_lost': self._estimate_lost,
            'estimate_timeouts': self.estimate_timeouts,
            'restarts': self._sync.restarts,
            'ik_clips': controller.ik_clips,
            'thrust_clamps': controller.thrust_clamps,
            'cone_clamps': controller.cone_clamps,
            'steps': controller.gait.steps,
            'missed_touchdowns': controller.gait.missed_touchdowns,
            'hastened_steps': controller.gait.hastened_steps,
            'stance_foot': controller.gait.stance_foot().foot if controller.gait.started else 'none',
            'thrust_n': controller.thrust_n,
            'yaw_rate_rad_s': controller.yaw_rate_rad_s,
            'cmd_vel_clamped': self._clamped_yaw_rate,
            'last_stamp_ns': self._sync.last_stamp_ns if self._sync.last_stamp_ns is not None else 'none',
            'update_time_us': self._update_seconds * 1e6,
            **self._timing.diagnostic_values(),
        }
        values.update(counter_values('pending', self._sync.pending_counts()))
        values.update(rejection_values(self._rejected))
        values.update(counter_values('sync', self._sync.counters))
        problems = rejected_total + controller.fallbacks
        level = 'error' if controller.fallen or self._estimate_lost else 'warn' \
            if problems or controller.planner_stale else 'ok'
        message = (f'{rejected_total} inputs rejected, {controller.fallbacks} fallback commands'
                   if problems else 'ok')
        if controller.planner_stale:
            message = 'planner silent: own capture-point foot placement; ' + message
        if self._estimate_lost:
            message = 'no state estimate: zero thrust, joint damping; ' + message
        if controller.fallen:
            message = 'fallen: zero thrust, joint damping; ' + message
        status = diagnostic_status(f'{LEG_CONTROLLER_NODE}: control', 'harpy', level, message, values)
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``harpy-leg-controller`` / ``ros2 run harpy_leg_control harpy-leg-controller``."""
    return run_node(LegControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
