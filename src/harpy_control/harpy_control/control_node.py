"""``harpy_control``: one control loop per tick, as ros2_control's controller manager runs it.

Each tick reads the hardware, runs the chain (estimator, planner every 2nd tick, leg controller; in
memory, :mod:`harpy_control.chain`), writes the hardware, then publishes what tools observe
(:mod:`harpy_control.observers`; never before the write, skipped and counted when it would miss the
deadline). The hardware is the ``hardware`` parameter (:mod:`harpy_control.hardware`):

- ``sim``: the PyBullet world in this process, stepped by the loop. ``mode: lockstep`` runs as fast
  as it can, deterministic and equal to the direct loop tick for tick, in batches on the executor
  (other nodes of the process run between them); ``mode: realtime`` runs each tick at its wall-clock
  deadline (a steady timer at the control period over ``realtime_factor``). The sim's parameters are
  the sim node's under ``sim.``; /sim/push pushes the torso. The run stands still at ``end_time_s``.
- ``topics``: today's contract (:mod:`harpy_control.topic_hardware`), for real drivers and the sim
  node as its own process; the loop runs when a tick's sensors arrive.
- ``fake_bus``: the driver template's bus in this process (the robot hanging in its harness), read
  at each tick's wall time.

``estimator_source`` and ``planner_source`` (``loop`` or ``topic``) take a stage from outside instead:
the estimate from /state_estimate/odom, the footstep (and horizontal thrust) from a
``harpy-cp-planner`` node. /cmd_vel sets the walking velocity (linear x, y, clamped to
``planner.max_cmd_vel``) and the yaw rate (angular.z, clamped to ``leg.max_yaw_rate_rad_s``).

Loop timing (:mod:`harpy_control.loop`) goes to /diagnostics every ``diagnostics_period_s`` under
the sim's keys (``command_latency_p50_ms``, ``command_latency_p99_ms``, ``late_tick_fraction``,
``overruns``, ``ticks``, ``rtf``), with each stage's time per tick and the observation skips. A stage
that raises is reported once (error on the console and /diagnostics) and the chain falls back to the
safe command; the node lives on.
"""

from __future__ import annotations

import time
from dataclasses import replace
from collections import Counter
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import Twist, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status, finite_array,
                                   push_force_from_msg, stamp_to_ns, vector_from_msg)
from harpy_msgs_py.diagnostic_keys import rejection_key, rejection_values
from harpy_msgs_py.log_throttle import REPEAT_LOG_PERIOD_S, DeadlineLog, LogThrottle
from harpy_msgs_py.model import load_model
from harpy_msgs_py.names import BASE_FRAME, CONTROL_NODE, ODOM_FRAME
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import DEADLINE_PARAMETERS, ParamSpec, declare_parameters, declare_thrust_frame, \
    deadline_limits_of
from harpy_msgs_py.samples import HorizontalThrust

from harpy_control import stage_params as stages
from harpy_control.chain import SOURCES, ControlChain
from harpy_control.hardware_setup import HARDWARE, build_hardware, sim_specs
from harpy_control.loop import OBSERVE, ControlLoop, PendingTick, RealtimePacer, TickResult
from harpy_control.observers import Observers, rate_specs
from harpy_control.topic_hardware import JOINT_COMMAND_OUTPUTS
from harpy_cp_planner.footstep_planner import FootstepPlanner
from harpy_leg_control.estimator import StateEstimator
from harpy_leg_control.heading import clamp_yaw_rate
from harpy_leg_control.leg_control import LegController

LOCKSTEP_BATCH_S = 0.005
"""Lockstep: wall time one executor task runs ticks for before yielding to the process's other nodes."""

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('hardware', 'topics', 'sim: the PyBullet world in this process; topics: the topic contract '
              '(drivers, or the sim node as a process); fake_bus: the driver template\'s bus',
              choices=HARDWARE, read_only=True),
    ParamSpec('mode', 'realtime', 'lockstep: tick as fast as the loop runs (sim, fake_bus), or pair the '
              'sensors of one stamp (topics); realtime: wall-clock deadlines', choices=('lockstep', 'realtime'),
              read_only=True),
    ParamSpec('estimator_source', 'loop', 'loop: the estimator runs in the loop; topic: the newest '
              '/state_estimate/odom from outside', choices=SOURCES, read_only=True),
    ParamSpec('planner_source', 'loop', 'loop: the planner runs in the loop; topic: the newest '
              '/planner/footstep from a harpy-cp-planner node', choices=SOURCES, read_only=True),
    ParamSpec('control_rate_hz', 500.0, 'tick rate, Hz', minimum=1.0, maximum=5000.0, read_only=True),
    ParamSpec('realtime_factor', 1.0, 'realtime (sim, fake_bus): sim seconds per wall second',
              minimum=0.01, maximum=10.0, read_only=True),
    ParamSpec('end_time_s', 0.0, 'sim: the loop stops at this sim time, s (0 = never)', minimum=0.0,
              maximum=1.0e6, read_only=True),
    ParamSpec('wait_for_cmd_vel', False, 'sim, fake_bus: tick 0 waits for the first /cmd_vel (a graph script '
              'sets the velocity command before the run starts, so lockstep stays deterministic)', read_only=True),
    ParamSpec('min_tool_subscribers', 0, 'sim: /sim/ground_truth/odom subscribers (recorders, monitors) '
              'awaited before tick 0', minimum=0, maximum=100, read_only=True),
    ParamSpec('sensor_qos', 'best_effort', 'topics: reliability of the sensor subscriptions',
              choices=tuple(contract.SENSOR_RELIABILITY), read_only=True),
    ParamSpec('max_imu_age_s', 0.02, 'topics, realtime: an IMU sample older than this (against the joint '
              'state) is stale, s', minimum=0.0, maximum=10.0, read_only=True),
    ParamSpec('max_estimate_age_s', 0.04, 'estimator_source topic: an outside estimate older than this '
              '(against the joint state) gives the safe command, s', minimum=0.001, maximum=10.0,
              read_only=True),
    ParamSpec('plan_after_command', 'auto', 'when the planner in the loop plans: after the tick\'s command is '
              'written (true: off the command\'s path, the leg controller takes the newest plan), before the '
              'leg controller (false: the direct loop\'s order, tick for tick); auto: after in real time, '
              'before in lockstep', choices=('auto', 'true', 'false'), read_only=True),
    ParamSpec('footstep_wait_s', 0.5, 'lockstep, planner_source topic: wall seconds a planning tick waits for '
              'its footstep before the planner counts as gone (the leg controller then places the feet '
              'itself once the last footstep is stale)', minimum=0.001, maximum=3600.0, read_only=True),
    ParamSpec('joint_command_output', 'joint_state', 'topics: /joint_commands, the ros2_control effort '
              'array on effort_command_topic, or both', choices=JOINT_COMMAND_OUTPUTS, read_only=True),
    ParamSpec('effort_command_topic', contract.EFFORT_ARRAY_TOPIC, 'topic of the effort array', read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics, steady (wall) time, s', minimum=0.05,
              maximum=60.0, read_only=True),
    *DEADLINE_PARAMETERS,
)


class ControlNode(Node):
    """The ``harpy_control`` node (see the module docstring); ``node_kwargs`` go to rclpy's Node."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(CONTROL_NODE, **node_kwargs)
        self._model = model = declare_thrust_frame(self, load_model())
        self.params = p = declare_parameters(self, PARAMETERS + rate_specs())
        self.loop: ControlLoop | None = None
        self.chain = self._declare_stages()
        self.lockstep = p['mode'] == 'lockstep'
        self.chain.plan_after_command = p['plan_after_command'] == 'true' or (
            p['plan_after_command'] == 'auto' and not self.lockstep)
        sim = declare_parameters(self, sim_specs()) if p['hardware'] == 'sim' else {}
        self.hardware = build_hardware(self, p, sim, model, self._on_frame, self._reject)
        self.loop = ControlLoop(self.hardware, self.chain,
                                await_outside_plan=self.lockstep and p['planner_source'] == 'topic')
        self._pending: PendingTick | None = None
        self._pending_wall = 0.0
        self.footstep_waits_expired = 0
        self.world = getattr(self.hardware, 'world', None)
        rates = {name[len('publish.'):-len('_hz')]: value for name, value in p.items() if name.startswith('publish.')}
        self.observers = Observers(self, rates, sim_inside=self.world is not None,
                                   commands_observed=p['hardware'] != 'topics')
        self.observers.publish_setpoint(self.chain.controller.thrust_n)
        self.rejected: Counter[str] = Counter()
        self._reject_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self._clamp_log = LogThrottle(REPEAT_LOG_PERIOD_S)
        self.cmd_vel_clamped = 0
        self._deadline_log = DeadlineLog()
        self._reported_failure: str | None = None
        self._pacer = RealtimePacer(self.hardware.control_period_ns, p['realtime_factor'])
        self._started = False
        self._cmd_vel_received = False
        self._origin_wall_ns = 0
        self._diag_pub = contract.DIAGNOSTICS.publisher(self)
        self._subscribe_inputs(sim)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics, clock=steady)
        if p['hardware'] != 'topics':
            period_s = 0.001 if self.lockstep else self._pacer.wall_period_ns / 1e9
            self._tick_timer = self.create_timer(period_s, self._on_timer, clock=steady)
        if self.loop.await_outside_plan:
            self.create_timer(0.01, self._check_footstep_wait, clock=steady)

    # ------------------------------------------------------------ set-up

    def _declare_stages(self) -> ControlChain:
        """Declare each stage's parameters under its prefix and build the chain of cores."""
        model, p = self._model, self.params
        self._estimator_values = declare_parameters(
            self, stages.estimator_specs(), check=lambda v: _reason(stages.estimator_config, v),
            apply=lambda v: self.chain.estimator.configure(stages.estimator_config(v)))
        self._planner_values = declare_parameters(
            self, stages.planner_specs(model), check=lambda v: _reason(stages.planner_config, v, model),
            apply=lambda v: self.chain.planner.reconfigure(stages.planner_config(v, model)))
        self._leg_values = declare_parameters(
            self, stages.leg_specs(), check=lambda v: stages.check_leg(v, model, self._running_controller()),
            apply=self._apply_leg)
        controller = LegController(model, stages.leg_config(self._leg_values, model))
        return ControlChain(
            model, StateEstimator(model, stages.estimator_config(self._estimator_values)),
            FootstepPlanner(model, stages.planner_config(self._planner_values, model)), controller,
            model.footstep_rate_hz, p['estimator_source'], p['planner_source'],
            round(p['max_estimate_age_s'] * 1e9))

    def _running_controller(self) -> LegController | None:
        return self.chain.controller if self.loop is not None else None

    def _apply_leg(self, values: dict[str, Any]) -> None:
        controller = self.chain.controller
        controller.configure(stages.leg_config(values, self._model, controller.config))
        self.observers.publish_setpoint(controller.thrust_n)

    def _subscribe_inputs(self, sim: dict[str, Any]) -> None:
        contract.CMD_VEL.subscribe(self, self._on_cmd_vel)
        if self.world is not None:
            self._push_duration_s = sim['sim.push_duration']
            contract.PUSH.subscribe(self, self._on_push)
        if self.params['planner_source'] == 'topic':
            contract.FOOTSTEP.subscribe(self, self._on_footstep, raw=True)
            contract.HORIZONTAL_THRUST.subscribe(self, self._on_horizontal_thrust)
        if self.params['estimator_source'] == 'topic':
            contract.STATE_ESTIMATE.subscribe(self, self._on_estimate, raw=True)

    # ------------------------------------------------------------ the loop

    def _on_timer(self) -> None:
        """sim and fake_bus: lockstep batches, or the real-time ticks that are due."""
        now = time.monotonic_ns()
        if not self._started:
            if self._pub_count_ok():
                self._started, self._origin_wall_ns = True, now
                self._pacer.start(now)
                if self.world is not None:          # tick 0's sensors and ground truth, as a sim node sends them
                    self.observers.publish_world(self.world)
            return
        if self.finished:
            return
        if self.lockstep:
            self._run_lockstep_batch()
            return
        overruns = self._pacer.overruns
        for tick in self._pacer.due_ticks(now):
            self._run_tick(tick * self.hardware.control_period_ns, self._pacer.deadline_ns(tick))
            if self.finished:
                self._publish_diagnostics()     # the end time's figures, once
                break
        for _ in range(self._pacer.overruns - overruns):
            self.loop.timing.overrun()

    def _pub_count_ok(self) -> bool:
        if self.params['wait_for_cmd_vel'] and not self._cmd_vel_received:
            return False
        needed = self.params['min_tool_subscribers']
        return needed == 0 or self.count_subscribers(contract.GROUND_TRUTH.name) >= needed

    def _run_lockstep_batch(self) -> None:
        end = time.perf_counter() + LOCKSTEP_BATCH_S
        period = self.hardware.control_period_ns
        while not self.finished and self._pending is None and time.perf_counter() < end:
            self._run_tick(self.loop.ticks * period, None)
        if self.finished:
            self._publish_diagnostics()         # the end time's figures, once

    def _on_frame(self) -> None:
        """topics: a tick's sensors are paired: run it, with a deadline one period from now."""
        if self.hardware.restarted:
            self.get_logger().info('sensor time went back: restarting the chain')
            self.chain.estimator.reset()
            self.chain.restart()
        self._run_tick(0, time.monotonic_ns() + self.hardware.control_period_ns)

    def _run_tick(self, now_ns: int, deadline_wall_ns: int | None) -> TickResult | None:
        start = time.perf_counter()
        result = self.loop.tick(now_ns, deadline_wall_ns)
        if result is None:
            return None
        if isinstance(result, PendingTick):        # the outside planner plans on this tick's CoM
            self._pending, self._pending_wall = result, time.monotonic()
            self.observers.publish_com(result.estimate.com)
            self.loop.work.add_callback(time.perf_counter() - start)
            return None
        return self._after_tick(result, start)

    def _finish_pending(self) -> None:
        start = time.perf_counter()
        pending, self._pending = self._pending, None
        self._after_tick(self.loop.finish(pending), start, com_sent=True)

    def _check_footstep_wait(self) -> None:
        """Lockstep: a planning tick that waited footstep_wait_s goes on without its footstep."""
        if self._pending is None or time.monotonic() - self._pending_wall < self.params['footstep_wait_s']:
            return
        self.chain.outside_planner_present = False
        self.footstep_waits_expired += 1
        self.get_logger().warning(f'no footstep for {self.params["footstep_wait_s"]:g} s: the planner counts as '
                                  'gone, the feet follow the controller\'s own capture point')
        self._finish_pending()

    def _after_tick(self, result: TickResult, start: float, com_sent: bool = False) -> TickResult:
        """What follows a tick's write: a failure's report, the observations, the timing."""
        deadline_wall_ns = result.deadline_wall_ns
        if self.chain.failure is not None and self._reported_failure is None:
            self._reported_failure = self.chain.failure
            self.get_logger().error(f'stage failed, safe command (zero thrust, joint damping) from now on: '
                                    f'{self.chain.failure}')
            self._publish_diagnostics()
        deadline_s = float('inf')
        if deadline_wall_ns is not None:
            deadline_s = time.perf_counter() + (deadline_wall_ns - time.monotonic_ns()) * 1e-9
        observe = time.perf_counter()
        self.observers.publish_tick(result, self.world, deadline_s, com_sent, final=self.finished)
        end = time.perf_counter()
        self.loop.work.add(OBSERVE, end - observe)
        self.loop.work.add_callback(end - start)
        return result

    @property
    def finished(self) -> bool:
        """sim: the world has reached ``end_time_s`` (when set) and stands still."""
        end_s = self.params['end_time_s']
        return self.world is not None and end_s > 0.0 and self.world.time_ns >= round(end_s * 1e9)

    # ------------------------------------------------------------ inputs

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        self.rejected[rejection_key(topic, reason)] += 1
        if self._reject_log.ready(time.monotonic()):
            self.get_logger().warning(f'rejected {topic}: {detail}')

    def _clamped(self, detail: str) -> None:
        """A command taken within its limit: counted (``cmd_vel_clamped``), logged at most once a second."""
        self.cmd_vel_clamped += 1
        if self._clamp_log.ready(time.monotonic()):
            self.get_logger().warning(detail)

    def _on_cmd_vel(self, msg: Twist) -> None:
        """linear x, y: the walking velocity (heading frame); angular.z: the yaw rate."""
        topic = contract.CMD_VEL.name
        self._cmd_vel_received = True
        try:
            linear = finite_array((msg.linear.x, msg.linear.y), 2, 'cmd_vel.linear')
            yaw_rate = float(finite_array((msg.angular.z,), 1, 'cmd_vel.angular.z')[0])
        except MessageValidationError as error:
            self._reject(topic, error.reason, str(error))
            return
        limit = np.asarray(self._planner_values['planner.max_cmd_vel'], dtype=float)
        self.chain.cmd_vel_heading = np.clip(linear, -limit, limit)
        if not np.array_equal(self.chain.cmd_vel_heading, linear):
            self._clamped(f'cmd_vel linear {linear.tolist()} m/s beyond planner.max_cmd_vel {limit.tolist()}: '
                          f'clamped to {self.chain.cmd_vel_heading.tolist()}')
        controller = self.chain.controller
        if controller.allocator.body_fixed and yaw_rate != 0.0:
            self._reject(topic, 'no_yaw_authority', 'thrusters fixed to the torso make no yaw moment')
            return
        clamped = clamp_yaw_rate(yaw_rate, controller.config.max_yaw_rate_rad_s)
        if clamped != yaw_rate:
            self._clamped(f'cmd_vel angular.z {yaw_rate} rad/s beyond leg.max_yaw_rate_rad_s: clamped to {clamped}')
        if yaw_rate != controller.config.yaw_rate_rad_s:
            controller.configure(replace(controller.config, yaw_rate_rad_s=yaw_rate))

    def _on_push(self, msg) -> None:
        try:
            force = push_force_from_msg(msg)
        except MessageValidationError as error:
            self._reject(contract.PUSH.name, error.reason, str(error))
            return
        self.world.push(force, self._push_duration_s)

    def _on_footstep(self, data: bytes) -> None:
        try:
            footstep = wire.decode_footstep(data)
            _check_not_older(footstep.stamp_ns, self.chain.footstep, 'footstep')
        except MessageValidationError as error:
            self._reject(contract.FOOTSTEP.name, error.reason, str(error))
            return
        self.chain.offer_footstep(footstep)
        if not self.chain.outside_planner_present:
            self.chain.outside_planner_present = True
            self.get_logger().info('footsteps arrive again: awaiting them on planning ticks')
        if self._pending is not None and footstep.stamp_ns == self._pending.stamp_ns:
            self._finish_pending()

    def _on_horizontal_thrust(self, msg: Vector3Stamped) -> None:
        try:
            force, frame_id, stamp_ns = vector_from_msg(msg), msg.header.frame_id, stamp_to_ns(msg.header.stamp)
            limit = 2.0 * self._model.max_thrust_per_thruster
            if frame_id != ODOM_FRAME or force[2] != 0.0 or not float(np.hypot(force[0], force[1])) <= limit:
                raise MessageValidationError('out_of_range', f'horizontal thrust {list(force)} N in {frame_id!r}: '
                                                             f'odom, z = 0 and |(x, y)| <= {limit:g} N')
            _check_not_older(stamp_ns, self.chain.horizontal_thrust, 'horizontal thrust')
        except MessageValidationError as error:
            self._reject(contract.HORIZONTAL_THRUST.name, error.reason, str(error))
            return
        self.chain.offer_horizontal_thrust(HorizontalThrust(stamp_ns, np.array(force[:2])))

    def _on_estimate(self, data: bytes) -> None:
        try:
            state, frame_id, child_frame_id = wire.decode_odometry(data)
            if (frame_id, child_frame_id) != (ODOM_FRAME, BASE_FRAME):
                raise MessageValidationError('wrong_frame', f'estimate must be {ODOM_FRAME!r} -> {BASE_FRAME!r}, '
                                                            f'got {frame_id!r} -> {child_frame_id!r}')
            _check_not_older(state.stamp_ns, self.chain.outside_estimate, 'estimate')
        except MessageValidationError as error:
            self._reject(contract.STATE_ESTIMATE.name, error.reason, str(error))
            return
        self.chain.offer_estimate(state)

    # ------------------------------------------------------------ diagnostics

    @property
    def rtf(self) -> float | None:
        """Sim seconds per wall second since tick 0 (sim inside only)."""
        if self.world is None or not self._started:
            return None
        wall_ns = time.monotonic_ns() - self._origin_wall_ns
        return self.world.time_ns / wall_ns if wall_ns > 0 else None

    def diagnostics_values(self) -> dict[str, object]:
        chain, controller = self.chain, self.chain.controller
        values: dict[str, object] = {
            'hardware': self.params['hardware'], 'mode': self.params['mode'],
            'estimator_source': chain.estimator_source, 'planner_source': chain.planner_source,
            'failure': chain.failure or 'none', 'rtf': self.rtf, 'plans': chain.plans,
            'estimate_timeouts': chain.estimate_timeouts, 'fallbacks': controller.fallbacks,
            'fallen': controller.fallen, 'planner_stale': controller.planner_stale,
            'planner_present': chain.planner_enabled and chain.outside_planner_present,
            'footstep_waits_expired': self.footstep_waits_expired, 'planner_fallback_ticks': controller.planner_fallback_ticks,
            'steps': controller.gait.steps, 'missed_touchdowns': controller.gait.missed_touchdowns,
            'thrust_n': controller.thrust_n, 'cmd_vel_clamped': self.cmd_vel_clamped,
            **self.loop.timing.as_dict(),
            **self.loop.work.diagnostic_values(),
            **{f'skipped {name}': count for name, count in self.observers.skipped.items()},
        }
        if self.world is not None:
            values['sim_time_s'] = self.world.time_ns / 1e9
            values['watchdog_ticks'] = self.hardware.watchdog_ticks
            applied = self.hardware.last_applied
            values['applied_thrust_n'] = float(np.linalg.norm(applied.thrust)) if applied is not None else 0.0
        values.update(rejection_values(self.rejected))
        return values

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        problems = []
        if self.chain.failure is not None:
            problems.append(f'stage failed, safe command: {self.chain.failure}')
        if not self.lockstep and self.params['hardware'] != 'topics':
            tick_ms = self._pacer.wall_period_ns / 1e6
            window_values, behind = self.loop.timing.report_window(deadline_limits_of(self.params, tick_ms))
            values.update(window_values)
            if behind:
                problems.append(behind)
            if self._deadline_log.ready(behind, self.loop.timing.answered, time.monotonic()):
                self.get_logger().warning(behind)
        if self.rejected:
            problems.append(f'{sum(self.rejected.values())} rejected inputs')
        level = 'error' if self.chain.failure else 'warn' if problems else 'ok'
        status = diagnostic_status(f'{CONTROL_NODE}: loop', CONTROL_NODE, level, '; '.join(problems) or 'ok', values)
        stamp = self.world.time_ns if self.world is not None else self.get_clock().now().nanoseconds
        self._diag_pub.publish(diagnostic_array(stamp, [status]))

    def destroy_node(self) -> None:
        if getattr(self, 'hardware', None) is not None:
            self.hardware.close()
        super().destroy_node()


def _check_not_older(stamp_ns: int, current, what: str) -> None:
    """Refuse an outside stage's output older than the one in use (a stray or replayed message; a
    restarted run clears the one in use first)."""
    if current is not None and stamp_ns < current.stamp_ns:
        raise MessageValidationError('older', f'{what} stamped {stamp_ns} ns is older than the one in use '
                                              f'({current.stamp_ns} ns)')


def _reason(build, *args) -> str | None:
    """The ValueError message of ``build(*args)``, or None when it builds."""
    try:
        build(*args)
    except ValueError as error:
        return str(error)
    return None


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``harpy-control`` / ``ros2 run harpy_control harpy-control``."""
    return run_node(ControlNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
