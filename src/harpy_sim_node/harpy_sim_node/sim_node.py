"""ROS 2 node ``harpy_sim``: a thin shell around :class:`HarpyWorld` that speaks the topic contract.

Every control tick it publishes /imu/data, then /joint_states (the estimator estimates on each joint
state with the newest IMU sample), stamped with the tick's sim time; /clock goes out at
``clock_rate_hz`` (node clocks step in 1 / clock_rate_hz; message stamps are exact), the tool-only
/sim/ground_truth/odom and /sim/contacts/{left,right} at ``tool_rate_hz`` (each a
:class:`harpy_msgs_py.rates.RateGate` on the sim time), and both on the last tick before
``end_time_s``.
It applies /joint_commands (or, with ``joint_command_input: effort_array``, the ros2_control form: a
std_msgs/Float64MultiArray of six efforts on ``effort_command_topic``, which has no stamp and answers
the tick it arrives in, as a thruster command does) and /thrusters/command as
:mod:`harpy_sim_node.command_gate` decides:

- ``mode: lockstep``: tick 0 is published once /joint_states has ``min_subscribers`` subscribers
  and both command topics have a publisher;
  after tick k the world advances only when a joint command stamped t_k and a thruster command
  received since the last advance are both in. Once any command has arrived, ``lockstep_timeout``
  seconds of wall time without them apply the safe command (zero thrust, joint damping), step, and
  count it on /diagnostics. Before any command has arrived, ``lockstep_timeout`` seconds without one
  send the tick's sensors again (``repeated_ticks``): the sim sees only its own matches, and a
  message sent between two other nodes before they matched is lost on a volatile topic; every
  lockstep node answers a repeated tick by sending its answer again.
- ``mode: realtime``: each tick's sensors go out at the tick's wall time (a steady timer at the
  control rate), as a hardware driver's cycle reads them. The world steps from tick k as soon as
  the commands answering it are in (a joint command stamped t_k and a thruster command received
  since the sensors of t_k went out), and holds the sensors of tick k + 1 until their wall time;
  at that wall time without them it steps with the latest commands (a late tick). So the physics
  runs while the controllers wait for the next tick, not inside their period: the commands have
  the whole period less the sending of the sensors, as on hardware. The commands applied, and so
  the physics, are those the step at the wall time would apply while the controllers send one
  joint and one thruster command per tick, as the leg controller does; a command arriving after
  the early step applies from the next step on. With ``joint_command_input: effort_array`` (no
  stamp to tell an answer to this tick from a late one to the tick before) the world steps at the
  wall time.

``command_latency_s`` and ``command_drop_fraction`` inject a delay (on sim time) and seeded losses
(seed ``seed``) into the command link, for robustness studies; in lockstep the sim then still waits
for each tick's commands but steps with the latest delivered ones (see
:mod:`harpy_sim_node.command_gate`); drops are counted on /diagnostics (``dropped <kind>``).

Loop timing as hardware would report it (:class:`harpy_msgs_py.tick_timing.TickTiming`): for every
tick, the wall time from publishing its sensors to receiving the joint command that answers it
(``command_latency_p50_ms``, ``command_latency_p99_ms``); the late ticks (stepped with a command
that does not answer the tick just before: in lockstep only the safe command of a lockstep timeout,
``late_tick_fraction``); in realtime the overruns (ticks the sim itself stepped more than a period
late, ``overruns``); ``ticks`` stepped; and ``rtf``, sim seconds per wall second since tick 0. All
go to /diagnostics. In realtime a report also covers its own window (the time since the previous
one: ``window_late_tick_fraction``, ``window_command_latency_p99_ms``) and warns when the window
misses ``late_tick_limit`` or ``latency_p99_limit_ms`` (the loop did not keep up,
:func:`harpy_msgs_py.tick_timing.missed_limits`); it logs that warning too, so that a console shows it
during the run, once the controllers answer and at most every 10 s
(:class:`harpy_msgs_py.log_throttle.DeadlineLog`).
The sensors, /clock and the commands travel as raw CDR (:mod:`harpy_msgs_py.wire`).

The node is the clock source, so its own timers run on the steady wall clock, never on sim time.
Bad messages are rejected with the converters' reason, counted and reported on /diagnostics
(every ``diagnostics_period_s`` of steady time, and once more when the sim reaches its end time).
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any, NamedTuple, Sequence

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   push_force_from_msg)
from harpy_msgs_py.diagnostic_keys import counter_values, rejection_key, rejection_values
from harpy_msgs_py.log_throttle import DeadlineLog
from harpy_msgs_py.model import HarpyModel, load_model, with_thrust_frame
from harpy_msgs_py.names import BASE_FRAME, SIM_NODE, WORLD_FRAME
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import (DEADLINE_PARAMETERS, THRUST_FRAME_PARAMETER, ParamSpec, declare_parameters,
                                  deadline_limits_of)
from harpy_msgs_py.rates import DEFAULT_TOOL_RATE_HZ, RateGate
from harpy_msgs_py.samples import JointCommand
from harpy_msgs_py.terrain import MAX_SLOPE_DEG, SlopeTerrain
from harpy_msgs_py.tick_timing import TickTiming
from harpy_msgs_py.work_timing import PHYSICS, SENSORS, WorkTiming, timed
from harpy_sim_node.command_gate import (DEFAULT_COMMAND_TIMEOUT_S, DEFAULT_SAFE_DAMPING,
                                         AppliedCommand, CommandGate)
from harpy_sim_node.pushes import parse_pushes
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

START_CHECK_PERIOD_S = 0.01
EARLY_STEP_PERIODS = 0.25
"""Realtime: a timer firing steps a tick up to this many periods before its wall time."""
MAX_CATCH_UP_TICKS = 5
"""Realtime: ticks a late timer callback may run to catch up with the wall clock; beyond that the
sim falls behind (each tick more than a period late counts as an overrun) instead of spiralling."""


class _TickMessages(NamedTuple):
    """A tick's outputs, encoded as raw CDR when the world stepped to it, sent at its wall time."""

    stamp_ns: int
    imu: bytes
    joints: bytes
    clock: bytes | None
    """None on the ticks the clock rate skips."""
    ground_truth: bytes | None
    """None on the ticks the tool rate skips, as ``contacts`` then is empty."""
    contacts: tuple[bytes, ...]


def _rates_problem(values: dict[str, Any]) -> str | None:
    ratio = values['physics_rate_hz'] / values['control_rate_hz']
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
        return (f'physics_rate_hz ({values["physics_rate_hz"]}) must be an integer multiple of '
                f'control_rate_hz ({values["control_rate_hz"]})')
    return None


def _slope_problem(slope_deg: float) -> str | None:
    try:
        SlopeTerrain(slope_deg=slope_deg)
    except ValueError as error:
        return str(error)
    return None


def _pushes_problem(text: str) -> str | None:
    try:
        parse_pushes(text)
    except ValueError as error:
        return f'scripted_pushes: {error}'
    return None


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('mode', 'lockstep', 'lockstep: advance on the command for each tick; realtime: paced '
              'to the wall clock with the latest command', choices=('lockstep', 'realtime'),
              read_only=True),
    ParamSpec('control_rate_hz', 500.0, 'sensor/command tick rate, Hz', minimum=1.0, maximum=5000.0,
              read_only=True),
    ParamSpec('physics_rate_hz', 1000.0, 'physics step rate, Hz (integer multiple of the control '
              'rate)', minimum=1.0, maximum=20000.0, read_only=True),
    ParamSpec('command_timeout', DEFAULT_COMMAND_TIMEOUT_S, 'watchdog: sim seconds without a valid '
              'command before zero thrust and joint damping only', minimum=0.0, maximum=10.0),
    ParamSpec('lockstep_timeout', 1.0, 'lockstep: wall seconds to wait for the commands of a tick '
              'before stepping with the safe command', minimum=0.001, maximum=3600.0),
    ParamSpec('min_subscribers', 1, 'lockstep: /joint_states subscribers needed before tick 0 '
              '(and, unless 0, a publisher on each command topic)',
              minimum=0, maximum=100),
    ParamSpec('min_tool_subscribers', 0, 'lockstep: /sim/ground_truth/odom subscribers (monitors, '
              'recorders) needed before tick 0, so that tools see the run from its start',
              minimum=0, maximum=100),
    ParamSpec('start_delay_s', 0.0, 'wall seconds between the peers matching and tick 0 (lets the '
              'subscribers of other processes finish discovery, so they see tick 0)', minimum=0.0,
              maximum=60.0, read_only=True),
    ParamSpec('safe_damping', DEFAULT_SAFE_DAMPING, 'joint damping of the safe command, N m s/rad',
              minimum=0.0, maximum=100.0),
    ParamSpec('push_duration', 0.1, 'duration of a /sim/push, sim seconds', minimum=0.001,
              maximum=10.0),
    ParamSpec('realtime_factor', 1.0, 'realtime mode: sim seconds per wall second (below 1 on a machine '
              'too slow for the controllers to keep up with the wall clock)', minimum=0.01, maximum=10.0,
              read_only=True),
    ParamSpec('clock_rate_hz', 100.0, 'rate of /clock, Hz (sim time as node clocks see it; at the '
              'control rate or below)', minimum=0.1, maximum=10000.0, read_only=True),
    ParamSpec('tool_rate_hz', DEFAULT_TOOL_RATE_HZ, 'rate of the tool-only outputs (ground truth, contacts), Hz',
              minimum=0.1, maximum=10000.0, read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics, steady (wall) time, s',
              minimum=0.05, maximum=60.0, read_only=True),
    *DEADLINE_PARAMETERS,
    ParamSpec('end_time_s', 0.0, 'sim time at which the simulation stops advancing, s (0 = never)',
              minimum=0.0, maximum=1.0e6),
    ParamSpec('scripted_pushes', '', "pushes on the torso, 'T:FX,FY[,FZ][:DUR];...' (s, N in the "
              "world frame, s; DUR default 0.1)", check=_pushes_problem, read_only=True),
    ParamSpec('slope_deg', 0.0, f'ground inclination about a horizontal axis, deg (|.| < {MAX_SLOPE_DEG:g}; '
              '0: the flat ground plane; negative: downhill along the heading)', check=_slope_problem,
              read_only=True),
    ParamSpec('slope_heading_deg', 0.0, 'uphill direction, deg from world +x about +z (0: the robot\'s '
              'starting heading)', minimum=-360.0, maximum=360.0, read_only=True),
    ParamSpec('slope_start_m', -1.0, 'flat run-up: distance along the uphill direction from the start to the '
              'foot of the slope, m; negative: none, the robot starts standing on the slope',
              minimum=-1.0, maximum=1.0e4, read_only=True),
    ParamSpec('gui', False, 'open the PyBullet GUI', read_only=True),
    ParamSpec('seed', 0, 'seed of the sensor noise and of the command drops', minimum=0,
              maximum=2 ** 31 - 1, read_only=True),
    ParamSpec('command_latency_s', 0.0, 'injected command latency, sim seconds (a command applies from '
              'the first tick at least this long after it arrived)', minimum=0.0, maximum=1.0,
              read_only=True),
    ParamSpec('command_drop_fraction', 0.0, 'injected loss: fraction of valid commands dropped '
              '(seeded draws)', minimum=0.0, maximum=0.99, read_only=True),
    ParamSpec('gyro_std', 0.0, 'gyro noise standard deviation, rad/s', minimum=0.0, maximum=10.0,
              read_only=True),
    ParamSpec('gyro_bias', [0.0, 0.0, 0.0], 'constant gyro bias (x, y, z) in base_link, rad/s',
              length=3, minimum=-10.0, maximum=10.0, read_only=True),
    ParamSpec('accel_std', 0.0, 'accelerometer noise standard deviation, m/s^2', minimum=0.0,
              maximum=100.0, read_only=True),
    ParamSpec('accel_bias', [0.0, 0.0, 0.0], 'constant accelerometer bias (x, y, z) in base_link, '
              'm/s^2', length=3, minimum=-100.0, maximum=100.0, read_only=True),
    ParamSpec('encoder_std', 0.0, 'joint position noise standard deviation, rad', minimum=0.0,
              maximum=1.0, read_only=True),
    ParamSpec('encoder_velocity_std', 0.0, 'joint velocity noise standard deviation, rad/s',
              minimum=0.0, maximum=100.0, read_only=True),
    ParamSpec('robot_model', '', "robot model YAML; '' = the installed config/harpy.yaml",
              read_only=True),
    THRUST_FRAME_PARAMETER,
    ParamSpec('joint_command_input', 'joint_state', "joint_state: /joint_commands (sensor_msgs/JointState, "
              "stamped); effort_array: six efforts in contract order (std_msgs/Float64MultiArray, the "
              "ros2_control form) on effort_command_topic, each answering the tick it arrives in",
              choices=contract.JOINT_COMMAND_INPUTS, read_only=True),
    ParamSpec('effort_command_topic', contract.EFFORT_ARRAY_TOPIC, 'topic of the effort array commands',
              read_only=True),
)


def _build_world(p: dict[str, Any]) -> HarpyWorld:
    """The world of the node's parameter values ``p``."""
    return world_from_parameters(p, with_thrust_frame(load_model(p['robot_model'] or None), p['thrust_frame']))


def world_from_parameters(p: dict[str, Any], model: HarpyModel) -> HarpyWorld:
    """The world of ``model`` with the sim parameters ``p`` (rates, noise, seed, pushes, GUI, slope; a
    negative ``slope_start_m``: no run-up): the sim node's, and the control loop's with the sim inside."""
    noise = SensorNoise(gyro_std=p['gyro_std'], gyro_bias=tuple(p['gyro_bias']),
                        accel_std=p['accel_std'], accel_bias=tuple(p['accel_bias']),
                        encoder_std=p['encoder_std'], encoder_velocity_std=p['encoder_velocity_std'])
    return HarpyWorld(model, SimConfig(
        physics_rate_hz=p['physics_rate_hz'], control_rate_hz=p['control_rate_hz'], gui=p['gui'],
        noise=noise, seed=p['seed'], pushes=parse_pushes(p['scripted_pushes']), slope_deg=p['slope_deg'],
        slope_heading_deg=p['slope_heading_deg'],
        slope_start_m=p['slope_start_m'] if p['slope_start_m'] >= 0.0 else None))


class SimNode(Node):
    """The ``harpy_sim`` node. ``node_kwargs`` go to :class:`rclpy.node.Node` (context,
    parameter_overrides, cli_args, ...)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(SIM_NODE, **node_kwargs)
        self._world: HarpyWorld | None = None
        self.params = declare_parameters(self, PARAMETERS, _rates_problem)
        p = self.params
        self._world = _build_world(p)
        self.lockstep = p['mode'] == 'lockstep'
        self.gate = CommandGate(self._timeout_ns(), p['safe_damping'], self.lockstep,
                                latency_ns=round(p['command_latency_s'] * 1e9),
                                drop_fraction=p['command_drop_fraction'], seed=p['seed'])
        self.rejected: Counter[str] = Counter()
        self.timing = TickTiming()
        self._deadline_log = DeadlineLog()
        self.lockstep_timeouts = 0
        self.watchdog_engagements = 0
        self._watchdog = (False, False)
        self._last_command: AppliedCommand | None = None
        self._held: _TickMessages | None = None       # realtime: stepped to, not yet sent
        self._joint_answered = False    # realtime: the published tick's commands are in
        self._thrust_answered = False
        self._started = False
        self._matched_wall_ns: int | None = None
        self._tick_wall_ns = 0          # steady-clock time the current tick was published
        self._repeat_wall_ns = 0        # ... or last sent again (lockstep start-up)
        self.repeated_ticks = 0
        self._origin_wall_ns = 0        # steady-clock time of tick 0 (realtime: shifted by skipped ticks)
        self._finished_wall_ns = 0      # steady-clock time the end time was reached (0: not yet)
        self._tool_gate = RateGate(p['tool_rate_hz'])
        self._clock_gate = RateGate(p['clock_rate_hz'])

        self._pub_clock = contract.CLOCK.publisher(self)
        self._pub_joints = contract.JOINT_STATES.publisher(self)
        self._pub_imu = contract.IMU.publisher(self)
        self._pub_truth = contract.GROUND_TRUTH.publisher(self)
        self._pub_contacts = (contract.CONTACT_LEFT.publisher(self), contract.CONTACT_RIGHT.publisher(self))
        self._pub_diagnostics = contract.DIAGNOSTICS.publisher(self)
        command_qos = contract.stack_per_tick_qos(contract.COMMAND_QOS, self.lockstep)   # real time: the newest
        self.work_timing = WorkTiming((PHYSICS, SENSORS))
        if p['joint_command_input'] == 'effort_array':
            joint_subscription = self.create_subscription(
                Float64MultiArray, p['effort_command_topic'], timed(self._on_effort_array, self.work_timing),
                command_qos, raw=True)
        else:
            joint_subscription = contract.JOINT_COMMANDS.subscribe(
                self, timed(self._on_joint_command, self.work_timing), qos=command_qos, raw=True)
        self._command_subscriptions = [
            joint_subscription,
            contract.THRUSTER_COMMAND.subscribe(self, timed(self._on_thruster_command, self.work_timing),
                                                qos=command_qos, raw=True)]
        contract.PUSH.subscribe(self, self._on_push)
        self.create_service(Trigger, '~/reset', self._on_reset)

        # Timers on the steady clock; wall times are read with time.monotonic_ns (the same
        # CLOCK_MONOTONIC, without rclpy's Time objects on the tick path).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.create_timer(START_CHECK_PERIOD_S, self._on_lockstep_timer, clock=steady)
        else:
            self.create_timer(1.0 / (p['control_rate_hz'] * p['realtime_factor']),
                              timed(self._on_realtime_timer, self.work_timing), clock=steady)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'{p["mode"]} simulation at {p["control_rate_hz"]:g} Hz control / '
            f'{p["physics_rate_hz"]:g} Hz physics, model {self._world.model.source}')

    @property
    def world(self) -> HarpyWorld:
        """The simulated world (for in-process tools and tests)."""
        return self._world

    def _timeout_ns(self) -> int:
        return int(round(self.params['command_timeout'] * 1e9))

    def _sync_gate(self) -> None:
        """Apply runtime parameter changes (command_timeout, safe_damping) to the gate."""
        self.gate.command_timeout_ns = self._timeout_ns()
        self.gate.safe_damping = float(self.params['safe_damping'])

    # ------------------------------------------------------------------------------ publishing

    def _encode_tick(self) -> _TickMessages:
        """The current tick's messages; takes the clock and tool rate gates for it."""
        world = self._world
        stamp_ns = world.time_ns
        tools = self._tool_gate.take(stamp_ns) or self.finished
        return _TickMessages(
            stamp_ns, wire.encode_imu(world.imu()), wire.encode_joint_state(world.joint_states()),
            wire.encode_clock(stamp_ns) if self._clock_gate.take(stamp_ns) else None,
            wire.encode_odometry(world.ground_truth(), WORLD_FRAME, BASE_FRAME) if tools else None,
            tuple(wire.encode_contact(contact, WORLD_FRAME) for contact in world.contact_forces())
            if tools else ())

    def _send_tick(self, messages: _TickMessages) -> None:
        # The IMU first: the estimator estimates on each joint state with the newest IMU sample.
        # /clock after the sensors: in one process its four deliveries would run before the
        # estimator's, on the command's path.
        self._pub_imu.publish(messages.imu)
        self._pub_joints.publish(messages.joints)
        self._tick_wall_ns = self._repeat_wall_ns = time.monotonic_ns()
        stamp_ns = messages.stamp_ns
        self.timing.sensors_published(stamp_ns // self._world.control_period_ns, self._tick_wall_ns)
        if messages.clock is not None:
            self._pub_clock.publish(messages.clock)
        self.gate.new_tick(stamp_ns)
        self._joint_answered = self._thrust_answered = False
        if messages.ground_truth is not None:
            self._pub_truth.publish(messages.ground_truth)
            for publisher, contact in zip(self._pub_contacts, messages.contacts):
                publisher.publish(contact)
        if self.finished:
            self._finished_wall_ns = self._tick_wall_ns
            self._publish_diagnostics()

    def _publish_tick(self) -> None:
        """Send the current tick's messages now (tick 0, a reset)."""
        self._held = None
        self._send_tick(self._encode_tick())

    @property
    def finished(self) -> bool:
        """True once the sim time has reached ``end_time_s`` (when set): the world stands still."""
        end_s = self.params['end_time_s']
        return end_s > 0.0 and self._world.time_ns >= round(end_s * 1e9)

    def _step(self, command: AppliedCommand) -> None:
        """Step the world with ``command``, track the watchdog, and encode the new tick's messages,
        held until :meth:`_send_held`."""
        period_ns = self._world.control_period_ns
        tick = self._world.time_ns // period_ns
        if command.joint_watchdog:
            answered = None
        elif self.lockstep and not self.gate.injecting:
            answered = tick             # lockstep pairs the command of exactly this tick
        else:
            answered = self.gate.latest_joint_stamp_ns // period_ns
        self.timing.tick_stepped(tick, answered)
        step_start = time.perf_counter()
        self._world.step(command.torques, command.thrust)
        sensors_start = time.perf_counter()
        self._last_command = command
        watchdog = (command.joint_watchdog, command.thrust_watchdog)
        if any(watchdog) and not any(self._watchdog):
            self.watchdog_engagements += 1
            self.get_logger().warning('command watchdog: applying zero thrust / joint damping')
        self._watchdog = watchdog
        self._held = self._encode_tick()
        work = self.work_timing
        work.add(PHYSICS, sensors_start - step_start)
        work.add(SENSORS, time.perf_counter() - sensors_start)
        work.tick()

    def _send_held(self) -> None:
        """Send the tick :meth:`_step` encoded (realtime: at its wall time)."""
        start = time.perf_counter()
        messages, self._held = self._held, None
        self._send_tick(messages)
        self.work_timing.add(SENSORS, time.perf_counter() - start)

    def _advance(self, command: AppliedCommand) -> None:
        """Step the world with ``command`` and send the new tick at once (lockstep, late ticks)."""
        if self.finished:
            return
        self._step(command)
        self._send_held()

    # ------------------------------------------------------------------------------ callbacks

    def _reject(self, topic: str, reason: str, detail: str) -> None:
        key = rejection_key(topic, reason)
        if self.rejected[key] == 0:
            self.get_logger().warning(f'rejected input on {topic} ({reason}): {detail}')
        self.rejected[key] += 1

    def _on_joint_command(self, data: bytes) -> None:
        try:
            command = wire.decode_joint_command(data)
        except MessageValidationError as error:
            self._reject(contract.JOINT_COMMANDS.name, error.reason, str(error))
            return
        self.timing.command_received(command.stamp_ns // self._world.control_period_ns,
                                     time.monotonic_ns())
        self.gate.offer_joint(command)
        self._joint_answered = self._joint_answered or command.stamp_ns == self.gate.tick_ns
        self._try_advance()

    def _on_effort_array(self, data: bytes) -> None:
        try:
            effort = wire.decode_effort_array(data)
        except MessageValidationError as error:
            self._reject(self.params['effort_command_topic'], error.reason, str(error))
            return
        # No stamp in the array: like the thruster command, it answers the tick it arrives in.
        command = JointCommand(self.gate.tick_ns, effort)
        self.timing.command_received(command.stamp_ns // self._world.control_period_ns, time.monotonic_ns())
        self.gate.offer_joint(command)
        # Never an early step on it: a late answer to the tick before cannot be told from this
        # tick's, so the world steps at the wall time with the latest array, as before.
        self._try_advance()

    def _on_thruster_command(self, data: bytes) -> None:
        try:
            command = wire.decode_thruster_command(data)
        except MessageValidationError as error:
            self._reject(contract.THRUSTER_COMMAND.name, error.reason, str(error))
            return
        self.gate.offer_thrust(command.forces)
        self._thrust_answered = True
        self._try_advance()

    def _on_push(self, msg) -> None:
        try:
            force = push_force_from_msg(msg)
        except MessageValidationError as error:
            self._reject(contract.PUSH.name, error.reason, str(error))
            return
        self._world.push(force, self.params['push_duration'])
        self.get_logger().info(f'push {force.tolist()} N for {self.params["push_duration"]} s')

    def _on_reset(self, request, response):
        self._world.reset()
        self._origin_wall_ns = time.monotonic_ns()
        self._finished_wall_ns = 0
        self._sync_gate()
        self.gate.reset()
        self._watchdog = (False, False)
        if self._started:
            self._publish_tick()
        response.success = True
        response.message = 'reset to the standing pose, sim time 0'
        return response

    def _try_advance(self) -> None:
        """Lockstep: advance once the tick's commands are paired. Realtime: once they have answered
        the published tick, step and hold the next tick until its wall time."""
        if not self._started:
            return
        if self.lockstep:
            if self.gate.lockstep_ready():
                self._sync_gate()
                self._advance(self.gate.lockstep_command(self._world.joint_states().velocity))
        elif self._joint_answered and self._thrust_answered and self._held is None and not self.finished:
            self._step_with_latest()

    def _step_with_latest(self) -> None:
        """Realtime: step with the latest commands (the gate's watchdog applied), holding the next tick."""
        self._sync_gate()
        self._step(self.gate.latest_command(self._world.time_ns, self._world.joint_states().velocity))

    def _peers_matched(self) -> bool:
        """Lockstep start condition: enough /joint_states subscribers and, unless min_subscribers
        is 0, a publisher on each command topic (a command sent before its publisher matched would
        be lost, and the sim would wait at tick 0 for ever)."""
        needed = self.params['min_subscribers']
        if self._pub_joints.get_subscription_count() < needed:
            return False
        if self._pub_truth.get_subscription_count() < self.params['min_tool_subscribers']:
            return False
        return needed == 0 or all(subscription.get_publisher_count() >= 1
                                  for subscription in self._command_subscriptions)

    def _ready_to_start(self) -> bool:
        """The peers have matched, ``start_delay_s`` of wall time ago."""
        if not self._peers_matched():
            self._matched_wall_ns = None
            return False
        now_ns = time.monotonic_ns()
        if self._matched_wall_ns is None:
            self._matched_wall_ns = now_ns
        return now_ns - self._matched_wall_ns >= self.params['start_delay_s'] * 1e9

    def _on_lockstep_timer(self) -> None:
        if self.finished:
            return
        if not self._started:
            if self._ready_to_start():
                self._started = True
                self._origin_wall_ns = time.monotonic_ns()
                self._publish_tick()
            return
        waited_s = (time.monotonic_ns() - self._repeat_wall_ns) / 1e9
        if not self.gate.any_command and waited_s > self.params['lockstep_timeout']:
            # No command yet: the tick's sensors (or an answer on the way) went to a peer that had not
            # matched yet. Send the tick again; every node answers a repeated tick again.
            self.repeated_ticks += 1
            self.get_logger().warning(f'no command for tick {self._world.time_ns} ns in {waited_s:.1f} s: '
                                      'sending it again')
            self._repeat_wall_ns = time.monotonic_ns()
            self._pub_imu.publish(wire.encode_imu(self._world.imu()))
            self._pub_joints.publish(wire.encode_joint_state(self._world.joint_states()))
        elif self.gate.any_command and waited_s > self.params['lockstep_timeout']:
            self.lockstep_timeouts += 1
            self._sync_gate()
            velocity = self._world.joint_states().velocity
            self._advance(self.gate.safe_command(velocity))

    def _on_realtime_timer(self) -> None:
        if self.finished and self._held is None:
            return
        now_ns = time.monotonic_ns()
        if not self._started:
            # As on hardware, the clock starts once the controllers are there (min_subscribers).
            if self._ready_to_start():
                self._started = True
                self._origin_wall_ns = now_ns
                self._publish_tick()
            return
        period_ns = self._world.control_period_ns
        wall_period_ns = period_ns / self.params['realtime_factor']
        # Ticks whose wall time is less than EARLY_STEP_PERIODS away: the timer fires about one
        # period apart at its own phase, a little before the ticks' wall times (tick 0 set the origin
        # when its firing was dispatched), and flooring would step none, then two back to back. Not
        # rounded either: a firing dispatched more than half a period late would then also step the
        # next tick at once, before any command could answer this one (a late tick).
        sent_tick = self._world.time_ns // period_ns - (self._held is not None)
        due = int((now_ns - self._origin_wall_ns) / wall_period_ns + EARLY_STEP_PERIODS) - sent_tick
        for _ in range(due - 1):
            self.timing.overrun()       # a tick stepped more than one period after its wall time
        if due > MAX_CATCH_UP_TICKS:
            self._origin_wall_ns += int((due - MAX_CATCH_UP_TICKS) * wall_period_ns)
            due = MAX_CATCH_UP_TICKS
        for _ in range(due):
            if self._held is None:
                if self.finished:
                    return
                self._step_with_latest()
            self._send_held()

    @property
    def rtf(self) -> float | None:
        """Sim seconds per wall second from tick 0 to now, or to the end time once reached (None
        before tick 0)."""
        if not self._started:
            return None
        wall_ns = (self._finished_wall_ns or time.monotonic_ns()) - self._origin_wall_ns
        return self._world.time_ns / wall_ns if wall_ns > 0 else None

    # ------------------------------------------------------------------------------ diagnostics

    def diagnostics_values(self) -> dict[str, object]:
        """Counters and state reported on /diagnostics."""
        values: dict[str, object] = {
            'mode': self.params['mode'],
            'sim_time_s': self._world.time_ns / 1e9,
            'started': self._started,
            'watchdog_joint': self._watchdog[0],
            'watchdog_thrust': self._watchdog[1],
            'watchdog_engagements': self.watchdog_engagements,
            'lockstep_timeouts': self.lockstep_timeouts,
            'repeated_ticks': self.repeated_ticks,
            'rtf': self.rtf,
            **self.timing.as_dict(),
            **self.work_timing.diagnostic_values(),
        }
        values.update(rejection_values(self.rejected))
        values.update(counter_values('ignored', self.gate.ignored))
        values.update(counter_values('dropped', self.gate.dropped))
        if self._last_command is not None:
            values['applied_thrust_n'] = float(np.linalg.norm(self._world.applied_thrust))
        return values

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        problems = []
        if not self.lockstep:
            # One tick of wall time: the control period over realtime_factor.
            tick_ms = self._world.control_period_ns / 1e6 / float(self.params['realtime_factor'])
            window_values, behind = self.timing.report_window(deadline_limits_of(self.params, tick_ms))
            values.update(window_values)
            if behind:
                problems.append(behind)
            if self._deadline_log.ready(behind, self.timing.answered, time.monotonic()):
                self.get_logger().warning(behind)
        if any(self._watchdog):
            problems.append('command watchdog engaged (zero thrust, joint damping)')
        if self.lockstep_timeouts:
            problems.append(f'{self.lockstep_timeouts} lockstep timeouts')
        if self.rejected:
            problems.append(f'{sum(self.rejected.values())} rejected inputs')
        level = 'warn' if problems else 'ok'
        status = diagnostic_status(f'{SIM_NODE}: commands', SIM_NODE, level,
                                   '; '.join(problems) or 'ok', values)
        self._pub_diagnostics.publish(diagnostic_array(self._world.time_ns, [status]))

    def destroy_node(self) -> None:
        if self._world is not None:
            self._world.close()
        super().destroy_node()


def build_sim_node(context: rclpy.context.Context | None = None,
                   parameter_overrides: Sequence[Parameter] | dict[str, Any] | None = None,
                   **node_kwargs: Any) -> SimNode:
    """Factory for in-process graphs: ``parameter_overrides`` as Parameters or a name -> value dict."""
    if isinstance(parameter_overrides, dict):
        parameter_overrides = [Parameter(name, value=value)
                               for name, value in parameter_overrides.items()]
    return SimNode(context=context, parameter_overrides=list(parameter_overrides or []),
                   **node_kwargs)


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``harpy-sim-node`` / ``ros2 run harpy_sim_node harpy-sim-node``)."""
    return run_node(SimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
