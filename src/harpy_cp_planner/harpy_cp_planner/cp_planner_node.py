"""``harpy_cp_planner`` node: thin ROS shell around :class:`FootstepPlanner`.

Subscribes
- /state_estimate/com (nav_msgs/Odometry, frame ``odom``, child ``com``): whole-body CoM; with
  ``lockstep`` false (real time) the newest only, best effort (``contract.stack_per_tick_qos``). The
  planner runs at ``rate_hz`` (default ``gait.footstep_rate_hz`` of config/harpy.yaml): the first
  estimate of each period (:class:`harpy_msgs_py.rates.RateGate`, decided on the stamps, so the
  lockstep leg controller knows which ticks bring a footstep) is planned at once and answered with a
  footstep stamped with the estimate's stamp; the others are not decoded. Planning runs as an
  executor task queued behind the callbacks already waiting, so in one process the leg controller's
  command, answering the same estimate, reaches the sim before the planner's work is done.
- /cmd_vel (geometry_msgs/Twist): linear x, y in the robot's heading frame (base_link convention),
  rotated into odom with the estimate's yaw. Zero until the first message.
- /gait/stance_foot (nav_msgs/Odometry, see harpy_msgs_py.contract): the stance foot. Until the first
  message the planner assumes left stance at the CoM ground position offset by ``stance_half_width``
  to the left (:func:`default_stance`), with no gait running (``stepping=False``).
- /thrusters/combined_setpoint (geometry_msgs/Vector3Stamped, z = combined vertical thrust, N): used
  when ``thrust_source`` is ``topic`` (``thrust_n`` until the first message); with ``parameter``
  the thrust is the parameter ``thrust_n``.

Publishes /planner/footstep for every plan; for tools only, at ``tool_rate_hz`` (default 100 Hz, of the
planned estimates the first of each period of their stamps), /planner/capture_point (xi of eq. 17
added to the CoM ground position) and /planner/control_effort (x, y = the QP's u_0, m/s); with ``thrust_in_qp`` /planner/horizontal_thrust
(x, y = the QP's first horizontal thrust f, N, odom; beyond the paper, off by default: then nothing
is published on it) and, every ``diagnostics_period_s`` of steady time, /diagnostics (solve times,
QP status counts, fallbacks, clips, rejected inputs).

Rejections: a CoM estimate with NaN/inf, a bad quaternion or wrong frames, or one the planner refuses
(e.g. thrust >= m g), is counted by reason and not planned; if a good footstep exists it is re-sent
with the rejected estimate's stamp so a lockstep consumer is not stalled. No NaN is ever published.
Bad cmd_vel, stance or thrust messages are counted and ignored (the previous value stays). A
cmd_vel beyond ``max_cmd_vel`` is clamped per axis, logged with the reason and counted.

Parameters (config/cp_planner_node.yaml) are validated on start and on every change; a bad
``ros2 param set`` is refused with the reason.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import Twist, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   finite_array, stance_foot_from_msg, vector_from_msg)
from harpy_msgs_py.diagnostic_keys import U_MAX_X, U_MAX_Y, counter_values, rejection_key, rejection_values
from harpy_msgs_py.log_throttle import REPEAT_LOG_PERIOD_S, LogThrottle
from harpy_msgs_py.model import HarpyModel, load_model
from harpy_msgs_py.names import COM_FRAME, ODOM_FRAME, PLANNER_NODE
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, declare_parameters, declare_thrust_frame
from harpy_msgs_py.rates import DEFAULT_TOOL_RATE_HZ, RateGate
from harpy_msgs_py.samples import BaseState, Footstep, StanceFoot
from harpy_msgs_py.work_timing import ANSWER, CORE, WorkTiming, timed

from harpy_cp_planner import vlip
from harpy_cp_planner.condensed_qp import DEFAULT_GAIN, DEFAULT_Q, DEFAULT_R, SolverSettings
from harpy_cp_planner.footstep_planner import (FootstepPlanner, PlannerConfig, cmd_vel_to_odom,
                                               default_reach_limit, default_stance)

THRUST_SOURCES = ('parameter', 'topic')


def parameter_specs(model: HarpyModel) -> list[ParamSpec]:
    """The node's parameters; robot-derived defaults come from ``model``."""
    nominal = PlannerConfig.from_model(model)
    return [
        ParamSpec('q_diag', list(DEFAULT_Q),
                  'diagonal of Q for [p_x, p_y, xi_x, xi_y] (paper: 100, 100, 0.1, 0.1)',
                  minimum=0.0, length=4),
        ParamSpec('r_diag', list(DEFAULT_R), 'diagonal of R for [u_x, u_y] (paper: 50, 55), > 0', length=2,
                  check=lambda value: None if min(value) > 0.0 else f'r_diag must be > 0, got {list(value)}'),
        ParamSpec('k_gain', list(DEFAULT_GAIN), 'capture point gains K_x, K_y of eq. 17, > 0', length=2,
                  check=lambda value: None if min(value) > 0.0 else f'k_gain must be > 0, got {list(value)}'),
        ParamSpec('horizon', nominal.horizon, 'QP horizon N, steps', minimum=1, maximum=200),
        ParamSpec('dt', nominal.dt, 'QP step, s (default: a tenth of the step period)',
                  minimum=1e-4, maximum=1.0),
        ParamSpec('u_max', list(nominal.u_max), 'box bound |u_k| per axis (x, y), m/s', length=2,
                  check=lambda value: None if min(value) > 0.0 else f'u_max must be > 0, got {list(value)}'),
        ParamSpec('x_d', list(nominal.x_d), 'state reference [p_x, p_y, xi_x, xi_y], m', length=4),
        ParamSpec('z0', nominal.z0, 'VLIP height z0, m (default: gait.nominal_height_m)',
                  minimum=0.05, maximum=2.0),
        ParamSpec('mass_kg', nominal.mass, 'robot mass m, kg (default: the model total)',
                  minimum=0.1, maximum=100.0),
        ParamSpec('thrust_source', 'topic', "combined thrust from 'parameter' (thrust_n) or 'topic' "
                  '(/thrusters/combined_setpoint z)', choices=THRUST_SOURCES),
        ParamSpec('thrust_n', 0.0, 'combined vertical thrust |u_t,c|, N; must stay below m g',
                  minimum=0.0, maximum=1000.0),
        ParamSpec('use_qp', True, 'false: u = 0, the plain velocity capture point (paper: without QP)'),
        ParamSpec('thrust_in_qp', nominal.thrust_in_qp, 'the QP also chooses the horizontal thrust f '
                  '(x, y, N), published on /planner/horizontal_thrust (beyond the paper; false: its form)'),
        ParamSpec('thrust_r_diag', list(nominal.thrust_r_diag), 'R of the horizontal thrust [f_x, f_y] '
                  'with thrust_in_qp, per N^2, > 0', length=2,
                  check=lambda value: None if min(value) > 0.0 else f'thrust_r_diag must be > 0, got {list(value)}'),
        ParamSpec('thrust_reserve_n', nominal.thrust_reserve_n, 'with thrust_in_qp: magnitude each thruster '
                  'keeps free for roll/yaw differential thrust, N', minimum=0.0, maximum=100.0),
        ParamSpec('predict_touchdown', False, 'plan from the CoM state the LIP predicts at touchdown '
                  '(false: from the current state, the plain instantaneous capture point)'),
        ParamSpec('track_gait_orbit', True, 'QP regulates the deviation from the periodic in-place gait '
                  '(false: the raw state against x_d, as printed in the paper)'),
        ParamSpec('stance_half_width', nominal.stance_half_width,
                  'lateral distance of each foot from the centre line, m', minimum=0.0, maximum=0.5),
        ParamSpec('step_period', nominal.step_period, 'gait step period T, s', minimum=0.01, maximum=5.0),
        ParamSpec('reach_limit', nominal.reach_limit, 'max horizontal hip (H) -> foot distance, m',
                  minimum=0.01, maximum=1.0),
        ParamSpec('friction_reach', nominal.friction_reach, 'max horizontal foothold -> CoM distance, m '
                  '(the leg force along that line stays inside the friction cone; default from the model '
                  'friction and z0)', minimum=0.01, maximum=1.0),
        ParamSpec('min_foot_separation', nominal.min_foot_separation,
                  'min lateral distance of the swing foot from the stance foot, m', minimum=0.0, maximum=0.5),
        ParamSpec('thrust_tolerance_n', nominal.thrust_tolerance_n,
                  'rebuild the QP matrices when the thrust moves more than this, N',
                  minimum=0.0, maximum=100.0),
        ParamSpec('eps_abs', nominal.solver.eps_abs, 'OSQP absolute tolerance', minimum=1e-12, maximum=1.0),
        ParamSpec('eps_rel', nominal.solver.eps_rel, 'OSQP relative tolerance', minimum=1e-12, maximum=1.0),
        ParamSpec('max_iter', nominal.solver.max_iter, 'OSQP iteration limit', minimum=1, maximum=1_000_000),
        ParamSpec('time_limit_s', nominal.solver.time_limit_s,
                  'OSQP time limit, s (0 = none; a limit makes lockstep runs load dependent)',
                  minimum=0.0, maximum=1.0),
        ParamSpec('rate_hz', model.footstep_rate_hz, 'planning rate, Hz: the first CoM estimate of '
                  'each 1/rate_hz period of its stamps is planned (default: gait.footstep_rate_hz)',
                  minimum=0.1, maximum=10000.0, read_only=True),
        ParamSpec('lockstep', False, 'lockstep graph: every CoM estimate delivered reliably (keep last 10); '
                  'false (real time, as next to hardware): the newest only, best effort', read_only=True),
        ParamSpec('tool_rate_hz', DEFAULT_TOOL_RATE_HZ, 'rate of the tool-only outputs (capture point, '
                  'control effort), Hz: of the planned estimates, the first of each 1/tool_rate_hz period '
                  'of their stamps', minimum=0.1, maximum=10000.0, read_only=True),
        ParamSpec('max_cmd_vel', [0.7, 0.25], '|cmd_vel| limit per axis (x, y), m/s: a larger command is '
                  'clamped (measured in the direct loop, 10 s from rest: 0.7 forward and 0.25 sideways '
                  'walk; 0.3 sideways tilts 16 deg)', length=2, minimum=0.0, maximum=10.0),
        ParamSpec('max_cmd_acceleration', nominal.max_cmd_acceleration, 'acceleration limit on the '
                  'commanded velocity the planner follows, m/s^2 (a step on /cmd_vel becomes a ramp)',
                  minimum=0.01, maximum=100.0),
        ParamSpec('walking_orbit', nominal.walking_orbit, 'footholds and QP orbit of the periodic gait at '
                  'the commanded velocity (false: the plain capture point of eq. 17 at speed)'),
        ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics, steady (wall) time, s',
                  minimum=0.05, maximum=60.0, read_only=True),
    ]


def config_from_parameters(values: dict[str, Any], model: HarpyModel) -> PlannerConfig:
    """PlannerConfig from the parameter values; ``ValueError`` with the reason when inconsistent."""
    solver = SolverSettings(eps_abs=values['eps_abs'], eps_rel=values['eps_rel'],
                            max_iter=values['max_iter'], time_limit_s=values['time_limit_s'])
    default_reach_limit(model, values['z0'])      # refuses a z0 the legs cannot reach the ground from
    return PlannerConfig(
        mass=values['mass_kg'], z0=values['z0'], stance_half_width=values['stance_half_width'],
        step_period=values['step_period'], reach_limit=values['reach_limit'],
        q_diag=tuple(values['q_diag']), r_diag=tuple(values['r_diag']), gain=tuple(values['k_gain']),
        horizon=values['horizon'], dt=values['dt'], u_max=tuple(values['u_max']),
        x_d=tuple(values['x_d']), use_qp=values['use_qp'], track_gait_orbit=values['track_gait_orbit'],
        predict_touchdown=values['predict_touchdown'],
        min_foot_separation=values['min_foot_separation'], friction_reach=values['friction_reach'],
        thrust_tolerance_n=values['thrust_tolerance_n'], solver=solver,
        thrust_in_qp=values['thrust_in_qp'], thrust_r_diag=tuple(values['thrust_r_diag']),
        thrust_reserve_n=values['thrust_reserve_n'],
        max_cmd_acceleration=values['max_cmd_acceleration'], walking_orbit=values['walking_orbit'],
        thrust_frame=model.thrust_frame, thrust_slew_n_per_s=model.thrust_slew_n_per_s)


class CpPlannerNode(Node):
    """The planner node; ``node_kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides...)."""

    def __init__(self, model: HarpyModel | None = None, **node_kwargs) -> None:
        super().__init__(PLANNER_NODE, **node_kwargs)
        self._model = declare_thrust_frame(self, model if model is not None else load_model())
        self._params = declare_parameters(self, parameter_specs(self._model), check=self._check_parameters,
                                          apply=self._apply_parameters)
        self._config = config_from_parameters(self._params, self._model)
        self._planner = FootstepPlanner(self._model, self._config)
        self._rate = RateGate(self._params['rate_hz'])
        self._tool_gate = RateGate(self._params['tool_rate_hz'])
        self._pending: BaseState | None = None      # CoM estimate waiting to be planned on
        self._plan_queued = False

        self._cmd_heading = np.zeros(2)
        self._stance: StanceFoot | None = None
        self._thrust_topic: float | None = None
        self._last_footstep = None
        self._answered_stamp_ns: int | None = None  # stamp of the last footstep sent, and its bytes
        self._answer: bytes = b''
        self.repeated_answers = 0
        self._rejected: Counter[str] = Counter()
        self._clamped_cmd_vel = 0
        self._clamp_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self._statuses: Counter[str] = Counter()
        self._clips: Counter[str] = Counter()
        self._plans = 0
        self._fallbacks = 0
        self._window_times: list[float] = []
        self._window_problems = 0
        self._last_omega = float('nan')

        self._footstep_pub = contract.FOOTSTEP.publisher(self)
        self._capture_pub = contract.CAPTURE_POINT.publisher(self)
        self._effort_pub = contract.CONTROL_EFFORT.publisher(self)
        self._horizontal_thrust_pub = contract.HORIZONTAL_THRUST.publisher(self)
        self._diagnostics_pub = contract.DIAGNOSTICS.publisher(self)
        self._work = WorkTiming((CORE, ANSWER))
        self._plan_task = timed(self._plan_pending, self._work)    # an executor task, timed
        contract.COM_ESTIMATE.subscribe(self, timed(self._on_com, self._work), raw=True,
                                        qos=contract.stack_per_tick_qos(contract.COM_ESTIMATE.subscription_qos,
                                                                        self._params['lockstep']))
        contract.CMD_VEL.subscribe(self, self._on_cmd_vel)
        contract.STANCE_FOOT.subscribe(self, self._on_stance)
        contract.THRUST_SETPOINT.subscribe(self, self._on_thrust)
        self._diagnostics_timer = self.create_timer(
            self._params['diagnostics_period_s'], self._publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------ set-up helpers

    def _check_parameters(self, values: dict[str, Any]) -> str | None:
        """Cross-parameter check (on start and on every change), without side effects."""
        try:
            config = config_from_parameters(values, self._model)
            vlip.omega(values['thrust_n'], config.mass, config.z0)
        except ValueError as error:
            return str(error)
        return None

    def _apply_parameters(self, values: dict[str, Any]) -> None:
        """Keep the accepted config; the planner takes it on its next plan."""
        self._config = config_from_parameters(values, self._model)

    # ------------------------------------------------------------ inputs

    @property
    def planner_config(self) -> PlannerConfig:
        """Configuration of the planner core in use."""
        return self._planner.config

    @property
    def stance(self) -> StanceFoot | None:
        """Latest valid stance foot message (None before the first)."""
        return self._stance

    @property
    def cmd_vel(self) -> np.ndarray:
        """The velocity command in use (x, y), heading frame, m/s (after clamping to max_cmd_vel)."""
        return self._cmd_heading.copy()

    @property
    def topic_thrust(self) -> float | None:
        """Latest valid combined thrust from the setpoint topic, N (None before the first)."""
        return self._thrust_topic

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected inputs so far, by ``<source>/<reason>`` (source: the topic, or ``plan``)."""
        return dict(self._rejected)

    def _reject(self, source: str, reason: str, detail: str) -> None:
        key = rejection_key(source, reason)
        if self._rejected[key] == 0:
            self.get_logger().warning(f'rejected {source} input ({detail}); further ones are counted')
        self._rejected[key] += 1
        self._window_problems += 1

    def _on_cmd_vel(self, msg: Twist) -> None:
        try:
            command = finite_array((msg.linear.x, msg.linear.y), 2, 'cmd_vel.linear')
        except MessageValidationError as error:
            self._reject(contract.CMD_VEL.name, error.reason, str(error))
            return
        limit = np.asarray(self._params['max_cmd_vel'], dtype=float)
        self._cmd_heading = np.clip(command, -limit, limit)
        if not np.array_equal(self._cmd_heading, command):
            self._clamped_cmd_vel += 1
            if self._clamp_log.ready(time.monotonic()):
                self.get_logger().warning(f'cmd_vel {command.tolist()} m/s beyond max_cmd_vel {limit.tolist()}: '
                                          f'clamped to {self._cmd_heading.tolist()}')

    def _on_stance(self, msg: Odometry) -> None:
        try:
            self._stance = stance_foot_from_msg(msg)
        except MessageValidationError as error:
            self._reject(contract.STANCE_FOOT.name, error.reason, str(error))

    def _on_thrust(self, msg: Vector3Stamped) -> None:
        try:
            thrust = float(vector_from_msg(msg)[2])
            if thrust < 0.0:
                raise MessageValidationError('out_of_range', f'combined thrust z = {thrust:.4g} N must be >= 0')
            try:
                vlip.check_thrust_below_weight(thrust, self._config.mass, what='combined thrust z')
            except ValueError as error:
                raise MessageValidationError('out_of_range', str(error)) from None
            self._thrust_topic = thrust
        except MessageValidationError as error:
            self._reject(contract.THRUST_SETPOINT.name, error.reason, str(error))

    def _thrust(self) -> float:
        if self._params['thrust_source'] == 'topic' and self._thrust_topic is not None:
            return self._thrust_topic
        return float(self._params['thrust_n'])

    # ------------------------------------------------------------ planning

    def _on_com(self, data: bytes) -> None:
        try:
            stamp_ns = wire.stamp_ns_of(data)
        except MessageValidationError as error:
            self._reject(contract.COM_ESTIMATE.name, error.reason, str(error))
            return
        if not self._rate.due(stamp_ns):
            if stamp_ns == self._answered_stamp_ns:
                # Lockstep: the estimate of the last planned tick came again (the sim sent the tick
                # again because its answer was lost): send the footstep again.
                self.repeated_answers += 1
                self._footstep_pub.publish(self._answer)
            return
        try:
            com, frame_id, child_frame_id = wire.decode_odometry(data)
            if frame_id != ODOM_FRAME or child_frame_id != COM_FRAME:
                raise MessageValidationError(
                    'wrong_frame', f'CoM estimate must be {ODOM_FRAME!r} -> {COM_FRAME!r}, got '
                                   f'{frame_id!r} -> {child_frame_id!r}')
        except MessageValidationError as error:
            # Not answered (its stamp cannot be trusted either) and not taken by the rate gate: a
            # malformed message must not use up a planning period.
            self._reject(contract.COM_ESTIMATE.name, error.reason, str(error))
            return
        self._rate.take(stamp_ns)
        self._pending = com
        executor = self.executor
        if executor is None:
            self._plan_pending()
        elif not self._plan_queued:
            # After the callbacks already queued: the estimate that brought this tick went to the
            # leg controller too, and its command must reach the sim before the planner's ~0.3 ms
            # of work (in one process the executor runs callbacks first in, first out).
            self._plan_queued = True
            executor.create_task(self._plan_task)

    def _plan_pending(self) -> None:
        """Plan on the latest estimate that passed the rate gate (a newer one replaces a waiting one)."""
        self._plan_queued = False
        if self._pending is None:
            return
        com, self._pending = self._pending, None
        stamp_ns = com.stamp_ns
        if self._planner.config is not self._config:
            self._planner.reconfigure(self._config)
        stance = self._stance if self._stance is not None else default_stance(
            com, self._config.stance_half_width)
        plan_start = time.perf_counter()
        try:
            result = self._planner.plan(com, stance, cmd_vel_to_odom(self._cmd_heading, com.orientation),
                                        self._thrust(), stepping=self._stance is not None)
        except ValueError as error:
            self._reject('plan', 'invalid_input', str(error))
            self._hold(stamp_ns)
            return
        outputs = (result.footstep.position, result.capture_point, result.control_effort)
        if self._planner.config.thrust_in_qp:
            outputs += (result.horizontal_thrust,)
        if not all(np.all(np.isfinite(values)) for values in outputs):
            self._reject('plan', 'not_finite', 'planner output is not finite')
            self._hold(stamp_ns)
            return
        answer_start = time.perf_counter()
        if self._planner.config.thrust_in_qp:    # before the footstep: it is applied with it
            force = (result.horizontal_thrust[0], result.horizontal_thrust[1], 0.0)
            self._horizontal_thrust_pub.publish(wire.encode_vector3_stamped(stamp_ns, ODOM_FRAME, force))
        self._send_footstep(result.footstep)
        if self._tool_gate.take(stamp_ns):
            self._capture_pub.publish(wire.encode_point_stamped(stamp_ns, ODOM_FRAME, result.capture_point))
            effort = (result.control_effort[0], result.control_effort[1], 0.0)
            self._effort_pub.publish(wire.encode_vector3_stamped(stamp_ns, ODOM_FRAME, effort))
        self._work.add(CORE, answer_start - plan_start)
        self._work.add(ANSWER, time.perf_counter() - answer_start)
        self._work.tick()
        self._plans += 1
        self._statuses[result.qp_status] += 1
        self._fallbacks += int(result.fallback_used)
        self._window_problems += int(result.fallback_used)
        if result.clipped:
            self._clips[result.clip_reason] += 1
        self._window_times.append(result.qp_solve_time_s)
        self._last_omega = result.omega

    def _hold(self, stamp_ns: int) -> None:
        """Re-send the last good footstep with ``stamp_ns`` (keeps a lockstep consumer going)."""
        if self._last_footstep is None:
            return
        self._send_footstep(Footstep(stamp_ns, self._last_footstep.position))

    def _send_footstep(self, footstep: Footstep) -> None:
        self._answer = wire.encode_footstep(footstep)
        self._answered_stamp_ns = footstep.stamp_ns
        self._last_footstep = footstep
        self._footstep_pub.publish(self._answer)

    # ------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        times_ms = np.array(self._window_times) * 1e3
        self._window_times = []
        problems = self._window_problems
        self._window_problems = 0
        values: dict[str, object] = {
            'plans': self._plans,
            'repeated_answers': self.repeated_answers,
            'omega_rad_s': self._last_omega,
            'thrust_n': self._thrust(),
            'thrust_source': self._params['thrust_source'],
            'use_qp': self._params['use_qp'],
            'thrust_in_qp': self._params['thrust_in_qp'],
            U_MAX_X: float(self._planner.config.u_max[0]),
            U_MAX_Y: float(self._planner.config.u_max[1]),
            'solves_in_window': int(times_ms.size),
            'solve_time_median_ms': float(np.median(times_ms)) if times_ms.size else float('nan'),
            'solve_time_max_ms': float(np.max(times_ms)) if times_ms.size else float('nan'),
            **self._work.diagnostic_values(),
            'fallbacks': self._fallbacks,
            'cmd_vel_clamped': self._clamped_cmd_vel,
        }
        values.update(counter_values('status', self._statuses))
        values.update(counter_values('clipped', self._clips))
        values.update(rejection_values(self._rejected))
        level = 'warn' if problems else 'ok'
        if problems:
            message = f'{problems} rejected inputs or QP fallbacks since the last report'
        else:
            message = 'planning' if self._plans else 'waiting for /state_estimate/com'
        status = diagnostic_status(f'{PLANNER_NODE}: capture point QP', PLANNER_NODE, level, message, values)
        self._diagnostics_pub.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point: ``harpy-cp-planner --ros-args --params-file config/cp_planner_node.yaml``."""
    return run_node(CpPlannerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
