"""Swing and stance control of Harpy's legs and the LegController that composes them (no ROS).

Per control tick the :class:`LegController` takes the measured joints, the estimated base (odom)
and the planner's footstep, and returns joint torques, thruster forces, the gait state and the
combined thrust setpoint. The whole-body CoM it uses follows from the base and the joints by the
estimator's formula (:meth:`harpy_leg_control.kinematics.WholeBodyCom.com_state`), unless the
caller gives one (a test, ground truth):

- gait (:mod:`harpy_leg_control.gait`): stepping clock and touchdown detection from kinematics and
  joint effort;
- swing leg: a smooth foot trajectory from its lift-off point to the planner's foothold with an
  apex height (:func:`swing_reference`), frozen late in the swing; tracked with closed-form IK and
  joint torques M(q) (omega_n^2 e + 2 zeta omega_n e_dot) (e: joint error, the reference's joint
  velocities through the foot Jacobian; M(q): the leg's mass matrix,
  :class:`harpy_leg_control.kinematics.LegInertia`), i.e. the same error dynamics, of natural
  frequency omega_n and damping ratio zeta, on each of the leg's modes (see "Swing under latency");
- step timing adaptation (``step_timing_adaptation``, beyond the paper): while the capture point
  xi = c + c' / omega of the whole-body CoM estimate (eqs. (15)-(16), omega from the applied thrust)
  lies laterally more than ``step_timing_margin_m`` outside the span between the stance foot and the
  swing foot's foothold (:func:`harpy_leg_control.gait.frontal_capture_point_excess`), the rest of
  the step runs at the pace of a step of ``min_step_duration_s`` (:meth:`GaitClock.hasten`; why, in
  :mod:`harpy_leg_control.gait`). The worst lateral push (towards the stance foot just after it
  landed: the swing foot may not cross it) then gets its outward step a step sooner. It is off
  while the planner's horizontal thrust is applied: together they took less than the thrust alone
  (robustness study, worst phases: 7.4-10.1 N s instead of 12.3-16 N s). The margin, 0.1 m, lies
  above what the unpushed gaits reach (0.081 m, sideways at the 0.25 m/s command limit, where the
  trailing foot is crossing-limited; at most -0.02 m in place, turning and forward walking up to
  0.7 m/s), so they are unchanged bit for bit;
- stance leg: a ground reaction force along the line from the foot to the whole-body CoM (the VLIP's
  leg force, eq. (9) with lambda along r) whose vertical part holds the base at height z0, mapped to
  joint torques with the foot Jacobian transpose, plus torso roll and pitch held by the stance hip;
- stance friction cone (``stance_friction_fraction``, beyond the paper): with a point foot the stance
  leg's three torques are one foot force, f = -J^-T tau. Along the leg line its horizontal / vertical
  ratio is d / h (d, h: the CoM's horizontal and vertical distance from the foot), and the attitude
  torques add to it; where that demand leaves the cone |f_h| <= mu f_z (mu the foot-ground friction
  coefficient), the ground cannot give it and the leg accelerates the foot instead: the foot slides
  ahead, d grows, and so does the demand. The controller then keeps the demand on the cone
  (|f_h| scaled down to ``stance_friction_fraction`` mu f_z, f_z kept, so the height is held) and
  the foot holds. The force then passes off the CoM, so the robot pitches; that is what the
  ground can give. Issue 9's forward push at 15 N (3 N s at a right touchdown) fell from such a
  slide. Stepping in place, turning and walking at 0.2 m/s forward and 0.1-0.25 m/s sideways never
  reach the cone (measured in the direct loop), so they are unchanged; walking forward at 0.5 and
  0.7 m/s reaches it on 56 and 31 ticks in 10 s. It stands aside while the planner's horizontal
  thrust is applied: with the limit there, a forward push of 9 N s at 0 N (tests/test_direct_loop.py)
  tilted the torso 22 deg instead of 6, and it fell when the limit also took in the hip's hold of
  the thrust moment;
- thrusters (:mod:`harpy_leg_control.thrust_allocation`): combined thrust u_t vertical in the world
  and differential thrust for roll and yaw; the yaw PD follows the heading reference of a yaw-rate
  command (``yaw_rate_rad_s``, :mod:`harpy_leg_control.heading`, beyond the paper).
- horizontal thrust (the planner's ``thrust_in_qp``, beyond the paper): the planner's first horizontal
  thrust f (odom, N; :class:`harpy_msgs_py.samples.HorizontalThrust`) is added to the combined force
  while it is fresh (no older than ``footstep_timeout_s``, finite; else none, and none while the
  controller places the feet itself). Its moment about the whole-body CoM is held by the stance hip
  as a feed-forward torque: the pitch moment (c_w - x_CoM) x f (c_w the mount centre, 0.16 m above
  the torso centre, so fore-aft thrust pitches the torso) on the hip sagittal joint, and the roll
  moment the differential thrust leaves, (x_B - x_CoM) x f (the thrusters cancel f's roll about the
  torso centre x_B), on the hip frontal joint.
- thrust slew (``thrust_slew_n_per_s``, off in the core; the node and the direct loop set the model's
  ``thrusters.slew_rate_n_per_s``): the combined thrust the thrusters apply follows the setpoint u_t
  at a limited rate, from zero on the first tick; the planner, which gets the setpoint u_t, slews it
  the same way from its first plan (:func:`harpy_cp_planner.vlip.slewed_thrust`).
  Switched on at full value from standing, 30 N (68 % of the weight) unloaded the stance leg at once:
  the torso tipped 6 deg, the base rose 5 cm and the robot ran 0.12 m forward in its first second
  (measured in the direct loop, 10 s in place); rising at 30 N/s over the first second, 2.3 deg,
  1.4 cm and 0.03 m.
- thrusters fixed to the torso (the model's ``thrust_frame`` 'body', beyond the paper): the
  allocation commands magnitudes along the torso z axis (u_t then follows the torso tilt, its vertical
  part u_t cos theta_T is what the stance force subtracts, as it is measured from the commanded
  forces), roll by differential thrust, no yaw moment and no horizontal thrust (a planner's is
  ignored).
- thrust pitch bias: the thrusters' mount centre c lies behind the whole-body CoM (c_x - x_CoM < 0 in
  the standing pose), so the vertical u_t pitches the robot nose down with (x_CoM - c_x) u_t about
  the CoM. On average only the legs' vertical ground force m g - u_t can cancel it, which needs the
  feet (x_CoM - c_x) u_t / (m g - u_t) ahead of the CoM; the planner's foothold is shifted forward
  (heading frame) by that amount (``thrust_bias_feedforward``). It uses the thrust setpoint and
  the geometry only, never the instantaneous thruster forces. The arm x_CoM - c_x is the standing
  pose's on the first step; with ``thrust_bias_measured_arm`` (default) it is then the mean, over the
  previous step, of the estimated whole-body CoM's lead over the mount centre (heading frame). At
  high thrust the standing value is far off: stepping with the feet ahead of the CoM carries the legs'
  mass forward, so the arm grows with the shift itself (measured at 30 N: 0.058 m against 0.039 m
  standing), and the ratio u_t / (m g - u_t) (2.1 at 30 N, 0.5 at 15 N) multiplies the error. With
  the standing arm the foothold fell 4 cm short at 30 N, the QP's input sat at its bound and the robot
  drifted 0.2 m forward.

Torques are clamped to the model's limits. Nothing non-finite ever leaves: bad inputs or a
non-finite result give a joint-damping fallback command (counted in :attr:`LegController.fallbacks`).

Planner loss: a footstep older than ``footstep_timeout_s`` (sim time, against the CoM stamp), or none
that long after the gait started, is stale. The controller then places the swing foot itself with
the planner's capture-point placement without the QP (eq. (17) of the same VLIP, stepping in place:
:class:`harpy_cp_planner.footstep_planner.FootstepPlanner` with ``use_qp=False``, at the model's
``gait.footstep_rate_hz`` like the planner), and counts the
ticks in :attr:`LegController.planner_fallback_ticks`; a fresh footstep takes over again.

The gains and their margins under command latency: :mod:`harpy_leg_control.leg_control_config`.
"""

from __future__ import annotations

import math

import numpy as np

from harpy_msgs_py.finite import all_finite
from harpy_msgs_py.model import GRAVITY, HarpyModel
from harpy_msgs_py.names import NUM_JOINTS
from harpy_msgs_py.rates import RateGate
from harpy_msgs_py.samples import (BaseState, Footstep, HorizontalThrust, JointCommand, JointStateSample,
                                   ThrusterCommand)
from harpy_msgs_py.spatial import cos_tilt, cross3, rotation_matrix, yaw_angle

from harpy_cp_planner import vlip
from harpy_cp_planner.footstep_planner import FootstepPlanner, PlannerConfig
from harpy_leg_control import leg_kernels as kernels
from harpy_leg_control.gait import (GaitClock, GaitConfig, first_step_duration, frontal_capture_point_excess,
                                    touchdown_detected)
from harpy_leg_control.heading import HeadingReference, clamp_yaw_rate, yaw_moment
from harpy_leg_control.kinematics import LegInertia, WholeBodyCom, model_leg_constants
from harpy_leg_control.latency import InFlightCommands
from harpy_leg_control.leg_control_config import MAX_COMMAND_LATENCY_S, LegCommand, LegControlConfig
from harpy_leg_control.leg_helpers import (_mtv, _solve3, attitude_errors, checked_sample, minimum_jerk,
                                           swing_reference)
from harpy_leg_control.thrust_allocation import ThrustAllocator

__all__ = ['BIAS_RAMP_STEPS', 'MAX_COMMAND_LATENCY_S', 'LegCommand', 'LegControlConfig', 'LegController',
           'attitude_errors', 'minimum_jerk', 'swing_reference']
"""The public names, as before the settings and helpers moved to leg_control_config and leg_helpers."""


BIAS_RAMP_STEPS = 4
"""The thrust-bias foothold shift grows over the first steps (0 on the first, full from this one on):
starting from rest the CoM stands over the feet, and a full shift at once throws it backwards."""

class LegController:
    """Gait, swing and stance control and thrust allocation; one :meth:`update` per control tick."""

    def __init__(self, model: HarpyModel, config: LegControlConfig = LegControlConfig()) -> None:
        self.model = model
        self.config = config
        gait_config = config.gait or GaitConfig(step_period_s=model.step_period)
        self.gait = GaitClock(gait_config)
        self.allocator = ThrustAllocator(model)
        self._mount_centre = np.array(self.allocator.mount_centre)
        self._torque_limits = np.asarray(model.torque_limits, dtype=float)
        self._leg_inertia = (LegInertia(model, 0), LegInertia(model, 1))
        self._whole_body_com = WholeBodyCom(model)
        self._legs = model_leg_constants(model)
        # Per-tick arrays the kernels write into (feet rows left, right; see _control).
        self._foot_positions, self._foot_jacobians = np.empty((2, 3)), np.empty((2, 3, 3))
        self._feet_relative, self._feet_odom = np.empty((2, 3)), np.empty((2, 3))
        self._mass = model.total_mass
        self._friction = model.foot_friction * model.ground_friction   # PyBullet multiplies the two
        self._min_leg_height = 0.25 * model.nominal_height
        standing_com = self._whole_body_com(np.asarray(model.standing_joint_positions))[0]
        mount_centre_x = 0.5 * (model.thruster_mount[0][0] + model.thruster_mount[1][0])
        self._bias_arm = float(standing_com[0] - mount_centre_x)
        self._arm_sum, self._arm_samples = 0.0, 0
        self._thrust_n = 0.0
        self._heading_reference = HeadingReference()
        self._applied_thrust_n = 0.0
        self._applied_stamp_ns: int | None = None
        self._omega_key: tuple[float, float] | None = None           # see _omega
        self._omega_value = math.nan
        self.configure(config)
        self._lift_off = np.zeros(3)
        self._target = np.zeros(3)
        self._ground_z = 0.0
        self._last_thrust = np.zeros((2, 3))
        self.fallbacks = 0
        self.planner_fallback_ticks = 0
        """Ticks on which the swing foot followed the controller's own capture-point placement."""
        self._own_planner = FootstepPlanner(model, PlannerConfig.from_model(
            model, z0=self.height, use_qp=False))
        self._own_plan_gate = RateGate(model.footstep_rate_hz)
        self._own_footstep: Footstep | None = None
        self._gait_start_ns: int | None = None
        self._planner_stale = False
        self.ik_clips = 0
        self.thrust_clamps = 0
        self.cone_clamps = 0
        """Ticks on which the stance foot's force was held on the friction cone."""
        self.fallen = False
        """Latched once the torso tilt exceeded ``fall_tilt_rad``."""

    # ------------------------------------------------------------------ run-time settings

    def configure(self, config: LegControlConfig) -> None:
        """Use new gains and settings from the next tick on; the gait state is kept (the gait
        settings themselves are fixed at construction). Raises ValueError for a bad thrust or swing
        dynamics (frequency and damping ratio must be finite and > 0)."""
        if not (math.isfinite(config.swing_frequency_rad_s) and config.swing_frequency_rad_s > 0.0):
            raise ValueError(f'swing_frequency_rad_s must be finite and > 0, got {config.swing_frequency_rad_s}')
        if not (math.isfinite(config.swing_damping_ratio) and config.swing_damping_ratio > 0.0):
            raise ValueError(f'swing_damping_ratio must be finite and > 0, got {config.swing_damping_ratio}')
        if not (math.isfinite(config.command_latency_s) and 0.0 <= config.command_latency_s <= MAX_COMMAND_LATENCY_S):
            raise ValueError(f'command_latency_s must be in [0, {MAX_COMMAND_LATENCY_S}] s, '
                             f'got {config.command_latency_s}')
        if not math.isfinite(config.yaw_rate_rad_s):
            raise ValueError(f'yaw_rate_rad_s must be finite, got {config.yaw_rate_rad_s}')
        if not (math.isfinite(config.max_yaw_rate_rad_s) and config.max_yaw_rate_rad_s >= 0.0):
            raise ValueError(f'max_yaw_rate_rad_s must be finite and >= 0, got {config.max_yaw_rate_rad_s}')
        if not (math.isfinite(config.yaw_error_limit_rad) and config.yaw_error_limit_rad > 0.0):
            raise ValueError(f'yaw_error_limit_rad must be finite and > 0, got {config.yaw_error_limit_rad}')
        if not (math.isfinite(config.step_timing_margin_m) and config.step_timing_margin_m >= 0.0):
            raise ValueError(f'step_timing_margin_m must be finite and >= 0, got {config.step_timing_margin_m}')
        if not 0.0 < config.min_step_duration_s <= self.gait.period_s:
            raise ValueError(f'min_step_duration_s must be in (0, {self.gait.period_s}] s (the step period), '
                             f'got {config.min_step_duration_s}')
        if not config.stance_friction_fraction > 0.0:
            raise ValueError(f'stance_friction_fraction must be > 0, got {config.stance_friction_fraction}')
        if not (math.isfinite(config.thrust_slew_n_per_s) and config.thrust_slew_n_per_s >= 0.0):
            raise ValueError(f'thrust_slew_n_per_s must be finite and >= 0, got {config.thrust_slew_n_per_s}')
        previous, self.config = self.config, config
        try:
            self.set_thrust(config.thrust_n)
        except ValueError:
            self.config = previous
            raise
        self.height = self.model.nominal_height if config.height_m is None else float(config.height_m)
        self.yaw_rate_rad_s = clamp_yaw_rate(config.yaw_rate_rad_s, config.max_yaw_rate_rad_s)
        """The yaw-rate command in use, rad/s (after the limit)."""
        self._footstep_timeout_ns = round(config.footstep_timeout_s * 1e9)
        omega = config.swing_frequency_rad_s
        self._swing_stiffness = omega * omega                              # 1/s^2
        self._swing_damping = 2.0 * config.swing_damping_ratio * omega     # 1/s
        self._in_flight = InFlightCommands(config.command_latency_s) if config.command_latency_s > 0.0 else None
        self._stance_gain_values = self._stance_gains()

    @property
    def thrust_bias_offset_m(self) -> float:
        """Forward foothold shift that cancels the thrust's pitch moment about the CoM, m (full value,
        reached after the first BIAS_RAMP_STEPS steps)."""
        return self._bias_offset

    @property
    def thrust_n(self) -> float:
        """Combined thrust setpoint u_t, N."""
        return self._thrust_n

    def set_thrust(self, thrust_n: float) -> None:
        """Change u_t (N); must be finite, >= 0 and below the robot's weight m g (the VLIP then has
        no real omega) and within what the two thrusters can give."""
        thrust_n = vlip.check_thrust_below_weight(thrust_n, self._mass)
        weight = self._mass * GRAVITY
        if thrust_n < 0.0 or thrust_n > 2.0 * self.model.max_thrust_per_thruster:
            raise ValueError(f'combined thrust must be in [0, {2.0 * self.model.max_thrust_per_thruster}] N '
                             f'(two thrusters of {self.model.max_thrust_per_thruster} N), got {thrust_n}')
        self._thrust_n = thrust_n
        self._bias_ratio = thrust_n / (weight - thrust_n) if self.config.thrust_bias_feedforward else 0.0
        self._bias_offset = self._bias_arm * self._bias_ratio

    # ------------------------------------------------------------------ the tick

    def update(self, joints: JointStateSample, base: BaseState, com: BaseState | None,
               footstep: Footstep | None, horizontal_thrust: HorizontalThrust | None = None) -> LegCommand:
        """One control tick; see the module docstring. Stamps the joint command with ``joints.stamp_ns``.
        ``com``: the whole-body CoM state (odom), or None to compute it from ``base`` and ``joints``
        (as the node and the direct loop do). ``horizontal_thrust``: the planner's latest (None: none
        planned, the paper's form)."""
        sample, base = checked_sample(joints), checked_sample(base)
        if not (sample is not None and base is not None
                and kernels.finite7(sample.position, sample.velocity, sample.effort, base.position, base.orientation,
                                   base.linear_velocity, base.angular_velocity)
                and abs(math.sqrt(sum(value * value for value in base.orientation.tolist())) - 1.0) < 1e-3):
            return self._fallback(joints)
        joints = sample
        rotation = rotation_matrix(base.orientation)
        if com is None:
            com = self._whole_body_com.com_state(base, rotation, joints.position, joints.velocity)
        else:
            com = checked_sample(com)
            if com is None or not kernels.finite2(com.position, com.linear_velocity):
                return self._fallback(joints)
        if cos_tilt(base.orientation) < math.cos(self.config.fall_tilt_rad):
            self.fallen = True
        if self.fallen:
            self._last_thrust = np.zeros((2, 3))
            return self._fallback(joints)
        try:
            footstep = self._fresh_footstep(footstep, com)
            horizontal = (self._fresh_horizontal_thrust(horizontal_thrust, com)
                          if horizontal_thrust is not None and not self.allocator.body_fixed else None)
            command = self._control(joints, base, com, rotation, footstep, horizontal)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return self._fallback(joints)
        if not kernels.finite_command(command.joint_command.effort, command.thrusters.forces):
            return self._fallback(joints)
        self._last_thrust = command.thrusters.forces
        return command

    @property
    def planner_stale(self) -> bool:
        """True while the last tick used the controller's own foot placement (planner silent)."""
        return self._planner_stale

    def _fresh_footstep(self, footstep: Footstep | None, com: BaseState) -> Footstep | None:
        """The planner's footstep, or while it is stale the controller's own (None before the gait
        has run ``footstep_timeout_s``: the swing then keeps its lift-off target)."""
        timeout_ns = self._footstep_timeout_ns
        if footstep is not None and com.stamp_ns - footstep.stamp_ns <= timeout_ns:
            self._planner_stale = False
            return footstep
        if not self.gait.started or self._gait_start_ns is None \
                or com.stamp_ns - self._gait_start_ns <= timeout_ns:
            return footstep
        self._planner_stale = True
        self.planner_fallback_ticks += 1
        if self._own_plan_gate.take(com.stamp_ns) or self._own_footstep is None:
            self._own_footstep = self._own_planner.plan(com, self.gait.stance_foot(), np.zeros(2),
                                                        self._applied_thrust_n).footstep
        return self._own_footstep

    def _fresh_horizontal_thrust(self, thrust: HorizontalThrust, com: BaseState) -> tuple[float, float] | None:
        """(f_x, f_y) odom, N, of the planner's horizontal thrust if it is fresh and finite and the
        planner's footsteps are followed, else None."""
        if self._planner_stale or com.stamp_ns - thrust.stamp_ns > self._footstep_timeout_ns:
            return None
        f_x, f_y = (float(value) for value in thrust.force)
        if not (math.isfinite(f_x) and math.isfinite(f_y)) or not (f_x or f_y):
            return None
        return f_x, f_y

    def _control(self, joints: JointStateSample, base: BaseState, com: BaseState, rotation: np.ndarray,
                 footstep: Footstep | None, horizontal: tuple[float, float] | None = None) -> LegCommand:
        """One tick's command from checked inputs (``rotation``: R of the base orientation): gait
        advance, swing target, thrusters, stance and swing torques, clamp."""
        gait = self.gait
        stamp = joints.stamp_ns
        self._slew_thrust(stamp)
        heading = yaw_angle(base.orientation)
        positions, jacobians, feet_rel, feet_odom = (self._foot_positions, self._foot_jacobians,
                                                     self._feet_relative, self._feet_odom)
        kernels.feet(self._legs, joints.position, rotation, base.position, positions, jacobians, feet_rel, feet_odom)
        kinematics = [(positions[leg], jacobians[leg]) for leg in range(2)]   # base_link; feet_rel: world axes
        new_step = self._advance_gait(stamp, joints.effort, rotation, kinematics, feet_odom)
        if self.config.thrust_bias_measured_arm:
            self._measure_bias_arm(rotation, heading, base, com, new_step)
        self._update_target(footstep, heading, gait.phase(stamp))
        if self.config.step_timing_adaptation and not new_step and horizontal is None:
            self._adapt_step_timing(stamp, heading, com, feet_odom[gait.stance_leg])
        phase = gait.phase(stamp)
        thrust, vertical_thrust, roll, pitch = self._thrust_command(rotation, heading, base, stamp, horizontal)

        # The stance and swing torques come from compiled kernels (leg_kernels): numpy's and
        # Python's per-call overhead on 3-vectors dominated the controller's cost.
        torques = np.zeros(NUM_JOINTS)
        stance = gait.stance_leg
        kernels.stance_torques(self._stance_gain_values, rotation, base.position, base.angular_velocity, com.position,
                               positions[stance], jacobians[stance], joints.velocity[3 * stance:3 * stance + 3],
                               feet_rel[stance], vertical_thrust, roll, pitch, torques[3 * stance:3 * stance + 3])
        if horizontal is None:
            self._keep_in_friction_cone(rotation, jacobians[stance], torques[3 * stance:3 * stance + 3])
        else:
            self._hold_thrust_moment(torques, rotation.tolist(), base, com, horizontal)
        self._swing_torques(torques, rotation, base, joints, kinematics[gait.swing_leg], phase)
        return LegCommand(joint_command=JointCommand(stamp, self._clamped(torques)),
                          thrusters=ThrusterCommand(thrust), stance=gait.stance_foot(),
                          thrust_setpoint_n=self._thrust_n, new_step=new_step, phase=phase,
                          swing_target=self._target.copy())

    def _advance_gait(self, stamp: int, effort: np.ndarray, rotation: np.ndarray, kinematics: list,
                      feet_odom: list[np.ndarray]) -> bool:
        """Start the gait on the first tick, else advance it (touchdown from foot height and load);
        True when a new step began."""
        gait = self.gait
        if not gait.started:
            first = first_step_duration(vlip.omega(self._applied_thrust_n, self._mass, self.height), gait.period_s) \
                if self.config.short_first_step else None
            gait.start(stamp, feet_odom[gait.stance_leg], first)
            self._gait_start_ns = stamp
            self._begin_swing(feet_odom[gait.swing_leg], feet_odom[gait.stance_leg])
            return False
        swing = gait.swing_leg
        touchdown = False
        if gait.phase(stamp) >= gait.config.early_touchdown_phase:
            height = float(feet_odom[swing][2] - feet_odom[gait.stance_leg][2])
            load = self._vertical_load(kinematics[swing][1], effort[3 * swing:3 * swing + 3], rotation)
            touchdown = touchdown_detected(height, load, self._mass * GRAVITY - self._applied_thrust_n,
                                           gait.config)
        if gait.update(stamp, touchdown, feet_odom[swing]):
            self._begin_swing(feet_odom[gait.swing_leg], feet_odom[gait.stance_leg])
            return True
        return False

    def _adapt_step_timing(self, stamp: int, heading: float, com: BaseState, stance_foot: np.ndarray) -> None:
        """Hasten the step while the capture point xi = c + c'/omega (eqs. (15)-(16)) lies laterally
        more than the margin outside the span between the stance foot and the swing target (see the
        module docstring); ``heading`` is the torso's yaw, rad."""
        config = self.config
        omega = self._omega()
        p_x, p_y, _ = com.position.tolist()
        v_x, v_y, _ = com.linear_velocity.tolist()
        capture_point = (p_x + v_x / omega, p_y + v_y / omega)            # eqs. (15)-(16), c + c' / omega
        target = self._target.tolist()
        excess = frontal_capture_point_excess((capture_point[0], capture_point[1]),
                                              (float(stance_foot[0]), float(stance_foot[1])),
                                              (target[0], target[1]), heading)
        if excess > config.step_timing_margin_m:
            self.gait.hasten(stamp, config.min_step_duration_s)

    def _omega(self) -> float:
        """VLIP omega (rad/s) of the applied thrust and the held height, recomputed when they change."""
        key = (self._applied_thrust_n, self.height)
        if key != self._omega_key:
            self._omega_key, self._omega_value = key, vlip.omega(self._applied_thrust_n, self._mass, self.height)
        return self._omega_value

    def _slew_thrust(self, stamp: int) -> None:
        """Move the applied combined thrust towards the setpoint by at most the slew rate times the
        time since the last tick (see the module docstring)."""
        self._applied_thrust_n = vlip.slewed_thrust(self._applied_thrust_n, self._thrust_n,
                                                    self.config.thrust_slew_n_per_s, self._applied_stamp_ns, stamp)
        self._applied_stamp_ns = stamp

    @property
    def applied_thrust_n(self) -> float:
        """Combined thrust the thrusters are commanded now, N (the setpoint after the slew limit)."""
        return self._applied_thrust_n

    def _measure_bias_arm(self, rotation: np.ndarray, heading: float, base: BaseState, com: BaseState,
                          new_step: bool) -> None:
        """Accumulate the CoM's lead over the mount centre (heading frame, m); on a new step the
        previous step's mean becomes the thrust-bias arm (see the module docstring)."""
        if new_step and self._arm_samples:
            self._bias_arm = self._arm_sum / self._arm_samples
            self._bias_offset = self._bias_arm * self._bias_ratio
            self._arm_sum, self._arm_samples = 0.0, 0
        mount = base.position + rotation @ self._mount_centre
        lead = com.position - mount
        self._arm_sum += float(lead[0] * math.cos(heading) + lead[1] * math.sin(heading))
        self._arm_samples += 1

    def _update_target(self, footstep: Footstep | None, heading: float, phase: float) -> None:
        """Follow the footstep (plus the thrust-bias shift along the heading) until the swing freezes.

        A footstep planned before this step began (stamped at or before its start) belongs to the
        foot that has just landed: until the planner answers the new stance, the swing keeps its
        lift-off target."""
        gait, config = self.gait, self.config
        if (footstep is not None and footstep.stamp_ns > gait.step_start_ns
                and phase < config.swing_freeze_phase and all_finite(footstep.position)):
            bias = self._bias_offset * min(1.0, gait.steps / BIAS_RAMP_STEPS)
            self._target = np.array([footstep.position[0] + bias * math.cos(heading),
                                     footstep.position[1] + bias * math.sin(heading),
                                     self._ground_z - config.touchdown_depth_m])

    def _hold_thrust_moment(self, torques: list[float], r: list[list[float]], base: BaseState,
                            com: BaseState, horizontal: tuple[float, float]) -> None:
        """Stance hip feed-forward against the moment of the horizontal thrust about the CoM (see the
        module docstring): pitch (mount centre arm) on the sagittal joint, roll (torso centre arm,
        the rest is the thrusters' differential) on the frontal joint. Torque +M on the hip turns
        the torso by -M, as the stance PD's signs take it."""
        f_x, f_y = horizontal
        centre = self.allocator.mount_centre
        base_p, com_p = base.position.tolist(), com.position.tolist()
        to_base = [base_p[i] - com_p[i] for i in range(3)]                      # CoM -> torso centre
        to_mount = [to_base[i] + r[i][0] * centre[0] + r[i][1] * centre[1] + r[i][2] * centre[2]
                    for i in range(3)]                                          # CoM -> mount centre
        force = [f_x, f_y, 0.0]
        pitch_moment = _mtv(r, cross3(to_mount, force))[1]
        roll_moment = _mtv(r, cross3(to_base, force))[0]
        stance = self.gait.stance_leg
        torques[3 * stance] += roll_moment
        torques[3 * stance + 1] += pitch_moment

    def _thrust_command(self, rotation: np.ndarray, heading: float, base: BaseState, stamp_ns: int,
                        horizontal: tuple[float, float] | None = None) -> tuple[np.ndarray, float, float, float]:
        """Thruster forces (2, 3) (u_t vertical in the world plus the planner's horizontal thrust, roll
        and yaw by differential thrust), their vertical sum (N), and the torso roll and pitch errors
        (rad)."""
        config, omega_base = self.config, base.angular_velocity
        roll, pitch = attitude_errors(rotation)
        yaw_rate = self.yaw_rate_rad_s
        reference = self._heading_reference.update(stamp_ns, config.yaw_ref_rad, heading, yaw_rate,
                                                   config.yaw_error_limit_rad)
        roll_moment = -config.thruster_roll_kp * roll - config.thruster_roll_kd * omega_base[0]
        turn_moment = yaw_moment(heading, reference, float(omega_base[2]), yaw_rate,
                                 config.thruster_yaw_kp, config.thruster_yaw_kd)
        if horizontal is None:
            thrust, clamped = self.allocator.allocate(rotation, self._applied_thrust_n, roll_moment, turn_moment)
        else:
            thrust, clamped = self.allocator.allocate(rotation, self._applied_thrust_n, roll_moment, turn_moment,
                                                      horizontal[0], horizontal[1])
        if clamped:
            self.thrust_clamps += 1
        return thrust, float(rotation[2] @ (thrust[0] + thrust[1])), roll, pitch

    def _stance_gains(self) -> np.ndarray:
        """The stance kernel's settings (:func:`harpy_leg_control.leg_kernels.stance_torques`): weight
        m g (N), height kp, kd, target height (m), foot radius (m), minimum leg height (m), roll kp,
        kd, pitch kp, kd, pitch reference (rad); built by :meth:`configure`."""
        config = self.config
        return np.array([self._mass * GRAVITY, config.height_kp, config.height_kd, self.height, self.model.foot_radius,
                         self._min_leg_height, config.stance_roll_kp, config.stance_roll_kd, config.stance_pitch_kp,
                         config.stance_pitch_kd, config.pitch_ref_rad])

    def _keep_in_friction_cone(self, rotation: np.ndarray, jacobian: np.ndarray, torques: np.ndarray) -> None:
        """Scale the horizontal part of the stance foot's force f = -J^-T tau (odom axes) down to
        ``stance_friction_fraction`` mu f_z where it lies beyond, keeping f_z, and map it back to the
        stance ``torques`` (3,) (see the module docstring)."""
        force = np.empty(3)
        if not kernels.stance_foot_force(rotation, jacobian, torques, force):
            return
        f_x, f_y, f_z = force.tolist()
        limit = self.config.stance_friction_fraction * self._friction
        horizontal = math.hypot(f_x, f_y)
        if not (f_z > 0.0 and horizontal > limit * f_z):
            return
        scale = limit * f_z / horizontal
        kernels.stance_torques_of_force(rotation, jacobian, scale * f_x, scale * f_y, f_z, torques)
        self.cone_clamps += 1

    def _swing_torques(self, torques: np.ndarray, rotation: np.ndarray, base: BaseState, joints: JointStateSample,
                       swing_kinematics: tuple, phase: float) -> None:
        """Swing leg torques into ``torques``: the swing reference (odom) in the base frame, IK (towards
        the current foot where out of reach, counted in :attr:`ik_clips`) and joint PD with the
        reference's joint velocities as feed-forward, scaled by the leg's mass matrix."""
        config, swing = self.config, self.gait.swing_leg
        in_flight = self._in_flight
        if in_flight is not None:                 # the command acts one latency later: aim there
            phase += config.command_latency_s / self.gait.step_duration_s
        q_des, qd_des = np.empty(3), np.empty(3)
        outcome = kernels.swing_targets(self._legs[swing], phase, self.gait.step_duration_s, self._lift_off,
                                        self._target, config.swing_apex_m, rotation, base.position,
                                        base.linear_velocity, base.angular_velocity, swing_kinematics[0],
                                        swing_kinematics[1], q_des, qd_des)
        if outcome == kernels.SWING_UNREACHABLE:
            raise ValueError(f'leg {swing}: current foot position {swing_kinematics[0].tolist()} has no IK solution')
        self.ik_clips += outcome == kernels.SWING_CLIPPED
        q_swing, qd_swing = joints.position[3 * swing:3 * swing + 3], joints.velocity[3 * swing:3 * swing + 3]
        if in_flight is not None:                 # Smith predictor (harpy_leg_control.latency)
            q_swing, qd_swing = in_flight.predict(q_swing, qd_swing, joints.stamp_ns)
        acceleration = np.empty(3)
        inertia = self._leg_inertia[swing]
        kernels.swing_torques(inertia.constants, inertia.links, self._swing_stiffness, self._swing_damping, q_des,
                              qd_des, q_swing, qd_swing, acceleration, torques[3 * swing:3 * swing + 3])
        if in_flight is not None:
            in_flight.record(joints.stamp_ns, acceleration)

    def _clamped(self, torques: np.ndarray) -> np.ndarray:
        """Joint torques (6,) clamped to the model's limits in place, N m."""
        np.clip(torques, -self._torque_limits, self._torque_limits, out=torques)
        return torques

    # ------------------------------------------------------------------ helpers

    def _begin_swing(self, swing_foot_odom: np.ndarray, stance_foot_odom: np.ndarray) -> None:
        self._lift_off = np.array(swing_foot_odom, dtype=float)
        if self._in_flight is not None:
            self._in_flight.clear()
        self._ground_z = float(stance_foot_odom[2])
        self._target = np.array([swing_foot_odom[0], swing_foot_odom[1],
                                 self._ground_z - self.config.touchdown_depth_m])

    @staticmethod
    def _vertical_load(jacobian: np.ndarray, effort: np.ndarray, rotation: np.ndarray) -> float:
        """Upward ground force on a foot implied by its leg's measured joint efforts, N (world z).

        Static, massless-leg estimate: the foot pushes the ground with f_e = J^-T tau (base frame),
        so the ground pushes the foot up with -(R f_e)_z.
        """
        pushed = _solve3(jacobian.T, np.asarray(effort, dtype=float))
        if pushed is None:
            return 0.0
        return float(-(rotation[2, :] @ pushed))

    def reset(self) -> None:
        """Forget a fall (after the robot was set upright again, e.g. a simulation reset)."""
        self.fallen = False

    def safe_command(self, joints: JointStateSample) -> LegCommand:
        """Zero thrust and joint damping, stamped with ``joints`` (an input is lost, e.g. the state
        estimate stopped); counted in :attr:`fallbacks`."""
        self._last_thrust = np.zeros((2, 3))
        return self._fallback(joints)

    def _fallback(self, joints: JointStateSample) -> LegCommand:
        """Joint damping (or zero torque if velocities are bad), last good thrust (zero once fallen)."""
        self.fallbacks += 1
        try:
            velocity = np.asarray(joints.velocity, dtype=float)
        except (TypeError, ValueError):          # ragged or non-numeric: no damping to compute
            velocity = np.full(NUM_JOINTS, math.nan)
        if velocity.shape == (NUM_JOINTS,) and all_finite(velocity):
            torques = np.clip(-self.config.damping_kd * velocity, -self._torque_limits, self._torque_limits)
        else:
            torques = np.zeros(NUM_JOINTS)
        stance = self.gait.stance_foot()
        return LegCommand(joint_command=JointCommand(int(joints.stamp_ns), torques),
                          thrusters=ThrusterCommand(self._last_thrust.copy()), stance=stance,
                          thrust_setpoint_n=self._thrust_n, phase=self.gait.phase(int(joints.stamp_ns)),
                          swing_target=self._target.copy(), fallback=True)
