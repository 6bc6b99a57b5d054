"""The whole Harpy graph from one script, standing in for a launch file.

In-process (default): the control node (:mod:`harpy_control.control_node`: the estimator, planner
and leg controller in one loop per tick, with the simulator inside it), the marker node
(/robot_description and /visualization/markers) and, with ``record_dir``, the recorder run in one
process, each with its own parameter file from ``config/``; in real time the control node spins on
an executor and a thread of its own (:mod:`harpy_bringup.loop_thread`), the tools on the graph's.
``--multiprocess``: the robot's layout, each node its own process (its console script with
``--ros-args --params-file``) over DDS: the sim node, the control node over the sim's topics, the
planner node (the planner stage from a topic) and the tools; this process keeps only the monitor,
so the same graph also runs across machines with a shared ROS_DOMAIN_ID.

Lockstep (default) is deterministic: the loop ticks as fast as it can with the sim inside, or the sim
node advances one tick when the commands answering the previous tick arrive (see the lockstep cycle
in :mod:`harpy_msgs_py.contract`). The run ends when the sim reaches ``duration_s`` of sim time (it
stops there by itself) or on Ctrl-C.

Node faults, as under launch: a node process that dies is reported in one line (its name and exit
code) and the others keep running; with ``respawn`` it is started again. When the sim dies the run
ends there, with its summary and a finalised bag. ``kills`` scripts such faults as a drill: at a
sim time the node dies (its process gets SIGKILL; in-process, the node is destroyed, and the planner,
a stage of the loop, stops planning: the leg controller's planner-loss fallback takes over).

Real-time priority (``realtime_priority``): in real time the control path -- the sim node and the
control node, which must answer every 2 ms tick -- runs under SCHED_FIFO at that priority (their
node processes' ``realtime_priority`` parameter); the planner and the tools stay on the normal
scheduler. In lockstep the planner joins them (each planning tick waits for its footstep).
In-process, every thread of this process runs at that priority during the run.

BLAS threads (``blas_threads``, default 1): every node process's ``blas_threads`` parameter, or
in-process this process's BLAS/LAPACK libraries during the run (:mod:`harpy_msgs_py.blas_threads`).

Discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless ``network`` is set;
then the environment's discovery settings apply (ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS).
One graph per ROS domain: another publisher of /clock (a second run's sim, a bag played with its
clock) would drive this graph's node clocks, and its sim's sensors would reach this graph's nodes, so
the run refuses to start beside one and stops when one appears (:func:`check_no_other_clock`).
DDS discovery between busy processes took up to about 3 s here, so the check may see another graph
only after the run has started. Other publishers of the sim's topics are allowed: fault drills
inject malformed /joint_states into a running graph.
"""

from __future__ import annotations

import importlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from harpy_bringup.errors import GraphError
from harpy_bringup.loop_thread import LoopThread
from harpy_bringup.metrics import RunSummary, summarize
from harpy_control.observers import rate_specs
from harpy_msgs_py import contract, wire
from harpy_msgs_py.blas_threads import limit_blas_threads
from harpy_msgs_py.convert import MessageValidationError, stance_foot_from_msg
from harpy_msgs_py.model import config_dir, load_model
from harpy_msgs_py.node_main import EXECUTOR_ENV, apply_realtime_priority, set_realtime_priority
from harpy_msgs_py.names import CONTROL_NODE, MARKER_NODE, PLANNER_NODE, RECORDER_NODE, SIM_NODE
from harpy_msgs_py.work_timing import means_from_diagnostics
from harpy_sim_node.pushes import Push

MONITOR_NODE = 'harpy_graph_monitor'
MONITOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
"""The monitor's ground truth: every message of a lockstep run (batches of ticks at up to 500 Hz)."""
TIMING_KEYS = ('command_latency_p50_ms', 'command_latency_p99_ms', 'late_tick_fraction', 'overruns', 'rtf',
               'ticks', 'late_tick_limit', 'latency_p99_limit_ms')
"""Loop timing the sim reports on /diagnostics (see :mod:`harpy_sim_node.sim_node`; the limits in
realtime only)."""
CMD_VEL_PERIOD_S = 0.2
DRAIN_S = 0.1
"""Wall seconds the executor runs queued events of a node removed in-process before it is destroyed."""
STALL_S = 30.0
"""Wall seconds without sim progress after which the run is given up as stalled."""
CHECK_PERIOD_S = 0.25
"""Wall seconds between the graph script's checks (progress, stalls, node processes, other clocks)."""
EXECUTORS = ('events', 'single')
"""'events' = rclpy.experimental.EventsExecutor (the default: measured faster, see bench/graph_speed.py),
'single' = SingleThreadedExecutor."""


@dataclass(frozen=True)
class GraphOptions:
    """What one run of the graph does."""

    duration_s: float = 20.0
    thrust_n: float | None = None          # combined thrust u_t; None = the leg controller's file
    cmd_vel: tuple[float, float] = (0.0, 0.0)
    yaw_rate_rad_s: float = 0.0
    """/cmd_vel angular.z, rad/s: the leg controller's yaw-rate command (beyond the paper)."""
    use_qp: bool = True
    thrust_in_qp: bool = False
    """The planner's QP also chooses the horizontal thrust (its ``thrust_in_qp``; beyond the paper)."""
    thrust_frame: str | None = None
    """'world' or 'body' (thrusters fixed to the torso): the ``thrust_frame`` of the sim, planner and
    leg controller; None keeps the robot model's ``thrusters.frame``."""
    pushes: tuple[Push, ...] = ()
    realtime: bool = False
    realtime_factor: float = 1.0
    """Realtime mode: sim seconds per wall second."""
    gui: bool = False
    record_dir: Path | None = None
    markers: bool = True
    """Run the marker node (/robot_description, /visualization/markers); off only to measure
    the graph without it."""
    multiprocess: bool = False
    executor: str = 'events'
    """In-process: the graph's executor; multiprocess: every node process's (``HARPY_EXECUTOR``)."""
    cpu_affinity: tuple[tuple[str, str], ...] = ()
    """Multiprocess: (node name, CPUs such as '1' or '0,1') pins for the node processes."""
    progress: Callable[[float, float], None] | None = None
    """Called as progress(sim_time_s, duration_s) about once per simulated second."""
    kills: tuple[tuple[str, float], ...] = ()
    """Fault drill: (node name, sim time s) pairs; the node dies at that time (see module docstring)."""
    realtime_priority: int = 0
    """SCHED_FIFO priority 1-99 of the control path (see the module docstring); 0 = the normal
    scheduler. (``harpy run --realtime`` defaults to node_main.DEFAULT_REALTIME_PRIORITY.)"""
    respawn: bool = False
    """Start a node again when it died (the sim excepted: its death ends the run)."""
    network: bool = False
    """False: DDS discovery on this host only; True: the environment's discovery settings."""
    on_event: Callable[[str], None] | None = None
    """Called with one line for each node fault (death, respawn) as it happens."""
    blas_threads: int = 1
    """Threads of the BLAS/LAPACK libraries in each process of the graph (node_main's
    ``blas_threads``; 0 = the libraries' own default)."""
    observation_rate_hz: float | None = None
    """Every observation topic of the control node at this rate, Hz (the control rate:
    every tick, as a bag of every tick needs); None keeps config/control_node.yaml's rates."""
    effort_array_commands: bool = False
    """Joint torques travel in the ros2_control form (Float64MultiArray on
    ``contract.EFFORT_ARRAY_TOPIC``) instead of /joint_commands."""


@dataclass
class GraphResult:
    """Ground truth seen by the monitor, and its summary."""

    summary: RunSummary
    times_s: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    velocities: np.ndarray
    step_switch_times_s: np.ndarray
    bag_dir: Path | None = None
    wall_time_s: float = 0.0
    interrupted: bool = False
    """True when Ctrl-C ended the run before ``duration_s``."""
    cpu_s: dict[str, float] = field(default_factory=dict)
    """CPU seconds (user + system, every thread) spent by each node process while the graph ran
    (multiprocess; in-process: this process, as ``graph``)."""
    cpu_threads_s: dict[str, dict[str, float]] = field(default_factory=dict)
    """``cpu_s`` of each process split into :data:`THREAD_GROUPS` (main thread, DDS threads, other)."""
    timing: dict[str, float | None] = field(default_factory=dict)
    """The sim's loop timing from its last /diagnostics (keys :data:`TIMING_KEYS`; None: no data)."""
    events: list[str] = field(default_factory=list)
    """One line per node fault (death, respawn), in order."""
    sim_died: bool = False
    """True when the run ended early because the sim (process) died."""
    diagnostics: dict[str, dict[str, object]] = field(default_factory=dict)
    """The last /diagnostics status of each node by status name (level, message and its values)."""

    @property
    def time_per_tick_us(self) -> dict[str, dict[str, float]]:
        """Where each control-path node's callback time went, us per tick since its start, by node
        name and stage (:mod:`harpy_msgs_py.work_timing`), from its last /diagnostics."""
        means = {}
        for status_name, values in self.diagnostics.items():
            stages = means_from_diagnostics(values)
            if stages:
                means[status_name.split(':')[0]] = stages
        return means


@dataclass(frozen=True)
class _NodeEntry:
    node_name: str
    factory: str        # 'module:Class'
    executable: str     # console script
    params_file: str


SIM = _NodeEntry(SIM_NODE, 'harpy_sim_node.sim_node:SimNode', 'harpy-sim-node', 'sim_node.yaml')
PLANNER = _NodeEntry(PLANNER_NODE, 'harpy_cp_planner.cp_planner_node:CpPlannerNode',
                     'harpy-cp-planner', 'cp_planner_node.yaml')
RECORDER = _NodeEntry(RECORDER_NODE, 'harpy_bringup.recorder_node:RecorderNode', 'harpy-recorder',
                      'recorder_node.yaml')
MARKERS = _NodeEntry(MARKER_NODE, 'harpy_bringup.marker_node:MarkerNode', 'harpy-markers',
                     'marker_node.yaml')
"""Tool node of every graph run: /robot_description and /visualization/markers (off the control path:
created after the control nodes, so in one process its callbacks run after theirs)."""
CONTROL = _NodeEntry(CONTROL_NODE, 'harpy_control.control_node:ControlNode', 'harpy-control', 'control_node.yaml')
"""The control loop: estimator, planner and leg controller in one node."""


def _loop_overrides(options: GraphOptions) -> dict[_NodeEntry, dict[str, object]]:
    """The control node: in-process with the sim inside it; multiprocess over the sim node's topics,
    with the planner node beside it."""
    tools = int(options.record_dir is not None) + int(options.markers)
    control: dict[str, object] = {
        'mode': 'realtime' if options.realtime else 'lockstep', 'realtime_factor': float(options.realtime_factor),
        'planner.use_qp': options.use_qp, 'planner.thrust_in_qp': options.thrust_in_qp}
    if options.thrust_n is not None:
        control['leg.thrust_n'] = float(options.thrust_n)
    if options.observation_rate_hz is not None:
        control.update({spec.name: float(options.observation_rate_hz) for spec in rate_specs()})
    result: dict[_NodeEntry, dict[str, object]] = {}
    if options.multiprocess:
        sim = _sim_overrides(options, tools, controllers=1)
        control.update({'hardware': 'topics', 'planner_source': 'topic', 'use_sim_time': True,
                        'sensor_qos': 'best_effort' if options.realtime else 'reliable'})
        planner: dict[str, object] = {'use_qp': options.use_qp, 'use_sim_time': True,
                                      'lockstep': not options.realtime, 'thrust_in_qp': options.thrust_in_qp}
        if options.thrust_n is not None:
            planner.update(thrust_n=float(options.thrust_n), thrust_source='parameter')
        if options.effort_array_commands:
            sim['joint_command_input'] = 'effort_array'
            control['joint_command_output'] = 'effort_array'
        result.update({SIM: sim, CONTROL: control, PLANNER: planner})
    else:
        if options.effort_array_commands:
            raise GraphError('the effort array is a command topic between processes: with the sim inside the '
                             'control loop there is none (add --multiprocess)')
        control.update({'hardware': 'sim', 'end_time_s': float(options.duration_s), 'wait_for_cmd_vel': True,
                        'min_tool_subscribers': 1 + tools, 'sim.gui': options.gui,
                        'sim.scripted_pushes': ';'.join(push.as_text() for push in options.pushes)})
        result[CONTROL] = control
    if options.thrust_frame:
        for overrides in result.values():
            overrides['thrust_frame'] = options.thrust_frame
    return result


def _sim_overrides(options: GraphOptions, tools: int, controllers: int) -> dict[str, object]:
    """The sim node's overrides, ``controllers`` control nodes subscribing its sensors."""
    return {
        'mode': 'realtime' if options.realtime else 'lockstep',
        'realtime_factor': float(options.realtime_factor),
        'gui': options.gui,
        'end_time_s': float(options.duration_s),
        # Wait for the control nodes (and the marker node and the recorder) before tick 0, and for
        # the monitor (and the marker node and the recorder) on the ground truth, so all of them see
        # the run from tick 0.
        'min_subscribers': controllers + tools,
        'min_tool_subscribers': 1 + tools,
        # Across processes a subscription the sim already counts may still be finishing discovery
        # (a recorder then missed the first ticks): start half a second after the peers matched.
        'start_delay_s': 0.5 if options.multiprocess else 0.0,
        'scripted_pushes': ';'.join(push.as_text() for push in options.pushes),
    }


def control_path(options: GraphOptions) -> tuple[_NodeEntry, ...]:
    """The nodes whose chain answers every tick in real time (with the planner in lockstep, where
    each planning tick waits for its footstep)."""
    if not options.multiprocess:
        return (CONTROL,)
    return (SIM, CONTROL) + (() if options.realtime else (PLANNER,))


def _overrides(options: GraphOptions) -> dict[_NodeEntry, dict[str, object]]:
    """Per-node parameter overrides implied by the options (on top of each node's YAML file)."""
    result = _loop_overrides(options)
    if options.markers:
        result[MARKERS] = {'use_sim_time': True}
    if options.record_dir is not None:
        result[RECORDER] = {'output': str(options.record_dir), 'use_sim_time': True}
    pins = dict(options.cpu_affinity)
    if pins and not options.multiprocess:
        raise GraphError('cpu affinity pins node processes: it needs the multiprocess graph')
    unknown = sorted(set(pins) - {entry.node_name for entry in result})
    if unknown:
        raise GraphError(f'cpu affinity for unknown nodes {unknown}; the nodes are '
                         f'{sorted(entry.node_name for entry in result)}')
    for entry, overrides in result.items():
        if entry.node_name in pins:
            overrides['cpu_affinity'] = pins[entry.node_name]
    priority = options.realtime_priority
    if not 0 <= priority <= 99:
        raise GraphError(f'realtime priority must be 0 (the normal scheduler) to 99, got {priority}')
    if priority and options.multiprocess:
        for entry in control_path(options):
            result[entry]['realtime_priority'] = priority
    if options.blas_threads < 0:
        raise GraphError(f'blas threads must be >= 0 (0 = the libraries\' default), got {options.blas_threads}')
    if options.multiprocess:
        for overrides in result.values():
            overrides['blas_threads'] = options.blas_threads
    return result


def params_file(entry: _NodeEntry) -> Path:
    """The node's parameter file in config/."""
    return config_dir() / entry.params_file


class GraphMonitor(Node):
    """Tool node of the graph script: publishes the velocity command and records ground truth (a
    tool may read /sim/...; the control nodes never do)."""

    def __init__(self, cmd_vel: tuple[float, float], duration_s: float, yaw_rate_rad_s: float = 0.0,
                 receivers: tuple[str, ...] = (CONTROL_NODE,), timing_source: str = SIM_NODE,
                 **node_kwargs) -> None:
        super().__init__(MONITOR_NODE, **node_kwargs)
        self._receivers = set(receivers)
        self._timing_source = timing_source
        self.times_ns: list[int] = []
        self.positions: list[np.ndarray] = []
        self.orientations: list[np.ndarray] = []
        self.velocities: list[np.ndarray] = []
        self.switch_times_ns: list[int] = []
        self._last_foot: str | None = None
        self._end_ns = round((duration_s - 0.5e-3) * 1e9)
        self.finished = Future()
        """Done once the ground truth has reached ``duration_s`` (half a millisecond early, for
        float round-off)."""
        self.check_due = Future()
        """Done every CHECK_PERIOD_S of wall time and when the run has finished; the graph script
        spins until then, then calls :meth:`rearm_check`. (rclpy 7.1.6's EventsExecutor does not
        end a spin_until_future_complete at its timeout while events keep coming, and busy-loops
        without one: the timer's future ends the spin, the timeout only guards an idle graph.)"""
        self.create_timer(CHECK_PERIOD_S, self._on_check_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._cmd_vel = Twist()
        self._cmd_vel.linear.x, self._cmd_vel.linear.y = float(cmd_vel[0]), float(cmd_vel[1])
        self._cmd_vel.angular.z = float(yaw_rate_rad_s)
        self.cmd_vel_publisher = contract.CMD_VEL.publisher(self)
        # The command is re-sent on the wall clock: a planner that matched late still gets it, and
        # an unchanged command changes nothing in the planner (lockstep stays deterministic).
        self.create_timer(CMD_VEL_PERIOD_S, self.publish_cmd_vel,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.rejected = 0
        """Malformed ground truth or stance messages ignored."""
        self.sim_diagnostics: dict[str, str] = {}
        self.diagnostics: dict[str, dict[str, str]] = {}
        """The latest /diagnostics status of every node, by status name: level, message and values."""
        # Deep: the control loop in lockstep publishes a batch of ticks before the executor gets here.
        contract.GROUND_TRUTH.subscribe(self, self._on_ground_truth, raw=True, qos=MONITOR_QOS)
        contract.STANCE_FOOT.subscribe(self, self._on_stance)
        contract.DIAGNOSTICS.subscribe(self, self._on_diagnostics)

    def _on_check_timer(self) -> None:
        if not self.check_due.done():
            self.check_due.set_result(True)

    def rearm_check(self) -> None:
        """A new :attr:`check_due` (already done once the run has finished)."""
        self.check_due = Future()
        if self.finished.done():
            self.check_due.set_result(True)

    def command_receivers_matched(self) -> bool:
        """True once the nodes that take /cmd_vel all subscribe to it (and are matched)."""
        nodes = {info.node_name for info in self.get_subscriptions_info_by_topic(contract.CMD_VEL.name)}
        return (self._receivers <= nodes
                and self.cmd_vel_publisher.get_subscription_count() >= len(self._receivers))

    def publish_cmd_vel(self) -> None:
        self.cmd_vel_publisher.publish(self._cmd_vel)

    @property
    def sim_time_s(self) -> float:
        return self.times_ns[-1] * 1e-9 if self.times_ns else 0.0

    def _on_ground_truth(self, data: bytes) -> None:
        try:
            state = wire.decode_odometry(data)[0]
        except MessageValidationError:
            self.rejected += 1
            return
        self.times_ns.append(state.stamp_ns)
        self.positions.append(state.position)
        self.orientations.append(state.orientation)
        self.velocities.append(state.linear_velocity)
        if state.stamp_ns >= self._end_ns and not self.finished.done():
            self.finished.set_result(True)
            self._on_check_timer()

    def _on_stance(self, msg) -> None:
        try:
            stance = stance_foot_from_msg(msg)
        except MessageValidationError:
            self.rejected += 1
            return
        if self._last_foot is not None and stance.foot != self._last_foot:
            self.switch_times_ns.append(stance.step_start_ns)
        self._last_foot = stance.foot

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            values = {item.key: item.value for item in status.values}
            self.diagnostics[status.name] = {'level': int.from_bytes(status.level, 'little')
                                             if isinstance(status.level, bytes) else int(status.level),
                                             'message': status.message, **values}
            if status.hardware_id == self._timing_source:
                self.sim_diagnostics = values

    def timing(self) -> dict[str, float | None]:
        """The sim's latest loop timing figures (None where it has no data)."""
        return {key: _number(self.sim_diagnostics.get(key)) for key in TIMING_KEYS}

    def result(self, nominal_height: float) -> GraphResult:
        """What the monitor saw, summarised."""
        if len(self.times_ns) < 2:
            raise GraphError('the run ended before the simulation published any ground truth')
        times = np.array(self.times_ns, dtype=float) * 1e-9
        positions, orientations = np.array(self.positions), np.array(self.orientations)
        switches = np.array(self.switch_times_ns, dtype=float) * 1e-9
        return GraphResult(summarize(times, positions, orientations, nominal_height, switches),
                           times, positions, orientations, np.array(self.velocities), switches,
                           timing=self.timing(), diagnostics=dict(self.diagnostics))


def _number(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _node_kwargs(entry: _NodeEntry, context: Context, overrides: dict[str, object]) -> dict:
    return dict(context=context, use_global_arguments=False,
                cli_args=['--ros-args', '--params-file', str(params_file(entry))],
                parameter_overrides=[Parameter(name, value=value) for name, value in overrides.items()])


def _build(entry: _NodeEntry, context: Context, overrides: dict[str, object]) -> Node:
    module_name, class_name = entry.factory.split(':')
    node_class = getattr(importlib.import_module(module_name), class_name)
    return node_class(**_node_kwargs(entry, context, overrides))


def _make_executor(name: str, context: Context):
    if name not in EXECUTORS:
        raise ValueError(f'executor must be one of {EXECUTORS}, got {name!r}')
    return EventsExecutor(context=context) if name == 'events' else SingleThreadedExecutor(context=context)


def _wait_for(executor, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise GraphError(f'graph start-up: timed out after {timeout_s:.0f} s waiting for {what}')
        executor.spin_once(timeout_sec=0.05)


DISCOVERY_RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def check_no_other_clock(node: Node, own_publishers: int) -> None:
    """Raise GraphError when /clock has more publishers on ``node``'s domain than ``own_publishers``
    (the graph's own sim: 0 before it starts, 1 after)."""
    if node.count_publishers(contract.CLOCK.name) > own_publishers:
        raise GraphError(
            f'another publisher of {contract.CLOCK.name} is on ROS domain {node.context.get_domain_id()} '
            '(a second harpy run, or a bag played with its clock): its clock and sensors would reach '
            'this graph\'s nodes. Stop it, or give this run a domain of its own '
            '(ROS_DOMAIN_ID=<0-101> harpy run ...)')


def _discovery_env(options: GraphOptions, domain_id: int | None) -> dict[str, str]:
    """Environment variables the graph's DDS participants start with: localhost unless network,
    and the run's domain id when one is given (node processes must join the graph script's)."""
    env = {} if options.network else {DISCOVERY_RANGE_ENV: 'LOCALHOST'}
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


class _Members:
    """The graph's nodes by name, as processes (multiprocess) or on the executor (in-process):
    starts them, carries out scripted kills, notices deaths and respawns (see the module docstring)."""

    def __init__(self, options: GraphOptions, executor, context: Context,
                 overrides: dict[_NodeEntry, dict[str, object]], env: dict[str, str]) -> None:
        self._options = options
        self._env = env
        self._executor = executor
        self._context = context
        self._overrides = overrides
        self._entries: dict[str, _NodeEntry] = {}
        self.processes: dict[str, subprocess.Popen] = {}
        self.nodes: dict[str, Node] = {}
        self._kills = sorted(options.kills, key=lambda kill: kill[1])
        self.events: list[str] = []
        self.sim_died = False
        self.loop_thread: LoopThread | None = None
        """In-process real time: the control node's own executor and thread (:mod:`harpy_bringup.loop_thread`)."""

    def start(self, entry: _NodeEntry) -> None:
        self._entries[entry.node_name] = entry
        options = self._options
        if entry is PLANNER and CONTROL_NODE in self.nodes:
            self.nodes[CONTROL_NODE].chain.planner_enabled = True     # the planner stage, in the loop
            return
        if options.multiprocess:
            self.processes[entry.node_name] = _spawn(entry, self._overrides[entry], options.executor,
                                                     self._env)
        else:
            node = _build(entry, self._context, self._overrides[entry])
            if entry is CONTROL and options.realtime:
                self.loop_thread = LoopThread(node, self._context)
                self.loop_thread.start()
            else:
                self._executor.add_node(node)
            self.nodes[entry.node_name] = node

    def stop_loop_thread(self) -> None:
        """Hand the control node of a real-time in-process run back from its thread."""
        if self.loop_thread is not None:
            self.loop_thread.stop()
            self._executor.add_node(self.loop_thread.node)
            self.loop_thread = None

    def check(self, sim_time_s: float) -> None:
        """Carry out the kills due by ``sim_time_s`` and handle node processes that died."""
        while self._kills and self._kills[0][1] <= sim_time_s:
            name = self._kills.pop(0)[0]
            if name in self.processes:
                self.processes[name].kill()
                self.processes[name].wait()
            elif name == PLANNER_NODE and CONTROL_NODE in self.nodes:
                self._entries[name] = PLANNER
                self.nodes[CONTROL_NODE].chain.planner_enabled = False
                self._died(name, 'stopped in the control loop (fault drill)')
            elif name in self.nodes:
                node = self.nodes.pop(name)
                self._executor.remove_node(node)
                # The executor may hold events of the node taken before its removal: let them run
                # before the node's handles go (a destroyed publisher raises).
                drain_until = time.monotonic() + DRAIN_S
                while time.monotonic() < drain_until:
                    self._executor.spin_once(timeout_sec=0.01)
                node.destroy_node()
                self._died(name, 'was destroyed (fault drill)')
        for name, process in list(self.processes.items()):
            if process.poll() is not None:
                self._died(name, f'exited with code {process.returncode}')

    def _died(self, name: str, how: str) -> None:
        self.processes.pop(name, None)
        if name == SIM_NODE:
            self.sim_died = True
            self._event(f'node {name} {how}: the run ends here')
        elif self._options.respawn:
            self._event(f'node {name} {how}: respawning it')
            self.start(self._entries[name])
        else:
            self._event(f'node {name} {how}: the other nodes keep running')

    def _event(self, line: str) -> None:
        self.events.append(line)
        if self._options.on_event is not None:
            self._options.on_event(line)


def _check_kills(options: GraphOptions, names: set[str]) -> None:
    for name, at_s in options.kills:
        if name not in names:
            raise GraphError(f'cannot kill unknown node {name!r}; the nodes are {sorted(names)}')
        if not (math.isfinite(at_s) and at_s >= 0.0):
            raise GraphError(f'kill time of {name} must be a finite sim time >= 0 s, got {at_s}')


def run_graph(options: GraphOptions, domain_id: int | None = None) -> GraphResult:
    """Run the graph per ``options`` and return what the monitor saw (see module docstring)."""
    context = Context()
    # Ctrl-C only asks the spin loop to stop (no KeyboardInterrupt inside a callback), so the run
    # ends between ticks: nodes are destroyed in order and the bag is finalised.
    stop = _StopRequest()
    env = _discovery_env(options, domain_id)
    with _environment(env):
        rclpy.init(context=context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    executor = _make_executor(options.executor, context)
    model = load_model()
    monitor: GraphMonitor | None = None
    members: _Members | None = None
    start = time.monotonic()
    prioritised = False
    blas_limit = None
    try:
        overrides = _overrides(options)
        inside = not options.multiprocess
        controls = [entry for entry in (CONTROL, PLANNER) if entry in overrides]
        receivers = tuple(entry.node_name for entry in controls)
        monitor = GraphMonitor(options.cmd_vel, options.duration_s, options.yaw_rate_rad_s, receivers,
                               CONTROL_NODE if inside else SIM_NODE, context=context)
        executor.add_node(monitor)
        _check_kills(options, {entry.node_name for entry in overrides} | ({PLANNER_NODE} if inside else set()))
        members = _Members(options, executor, context, overrides, env)
        for entry in (controls + ([MARKERS] if options.markers else [])
                      + ([RECORDER] if options.record_dir is not None else [])):
            members.start(entry)
        # Deliver the velocity command before the first tick: every node that takes it must be
        # matched (the planner linear, the leg controller angular.z; the control loop both).
        _wait_for(executor, lambda: monitor.command_receivers_matched(), 60.0,
                  f'{", ".join(receivers)} to subscribe to /cmd_vel')
        monitor.publish_cmd_vel()
        check_no_other_clock(monitor, int(inside))     # in the loop the sim is already there
        if SIM in overrides:
            members.start(SIM)
        if not options.multiprocess:
            blas_limit = limit_blas_threads(options.blas_threads)
            if options.realtime_priority:
                prioritised = apply_realtime_priority(options.realtime_priority, monitor.get_logger())
                if prioritised and members.loop_thread is not None:
                    members.loop_thread.share_one_cpu()
        cpu_start = _cpu_seconds(members.processes)
        with stop:
            _spin_until_done(executor, monitor, options, members, stop)
        cpu_end = _cpu_seconds(members.processes)
        result = monitor.result(model.nominal_height)
        spent = {name: {group: seconds - cpu_start.get(name, {}).get(group, 0.0)
                        for group, seconds in split.items()} for name, split in cpu_end.items()}
        result.cpu_s = {name: split['total'] for name, split in spent.items()}
        result.cpu_threads_s = {name: {group: split[group] for group in THREAD_GROUPS}
                                for name, split in spent.items()}
        result.interrupted = stop.requested
        result.bag_dir = options.record_dir
        result.wall_time_s = time.monotonic() - start
        result.events = list(members.events)
        result.sim_died = members.sim_died
        return result
    finally:
        nodes = ([] if monitor is None else [monitor]) + ([] if members is None else list(members.nodes.values()))
        for node in reversed(nodes):
            finalize = getattr(node, 'finalize', None)
            if finalize is not None:
                finalize()
        if members is not None:
            members.stop_loop_thread()
            stop_processes(list(members.processes.values()))
        for node in reversed(nodes):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        context.try_shutdown()
        if prioritised:
            set_realtime_priority(0)
        if blas_limit is not None:
            blas_limit.restore_original_limits()


class _environment:
    """Sets environment variables for the duration of a ``with`` block, then restores them."""

    def __init__(self, variables: dict[str, str]) -> None:
        self._variables = variables
        self._saved: dict[str, str | None] = {}

    def __enter__(self) -> None:
        for name, value in self._variables.items():
            self._saved[name] = os.environ.get(name)
            os.environ[name] = value

    def __exit__(self, *exc) -> None:
        for name, value in self._saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class _StopRequest:
    """While active, SIGINT (Ctrl-C) and SIGTERM set :attr:`requested` instead of raising."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def __enter__(self) -> '_StopRequest':
        if threading.current_thread() is threading.main_thread():
            for number in self.SIGNALS:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, _number, _frame) -> None:
        self.requested = True

    def __exit__(self, *exc) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)


def _spin_until_done(executor, monitor: GraphMonitor, options: GraphOptions, members: _Members,
                     stop: _StopRequest) -> None:
    """Spin until the monitor has seen the sim reach the end time (or a stop is requested, or the
    sim died), then drain what is in flight."""
    next_report = 1.0
    last_progress = time.monotonic()
    last_time = -1.0
    # The executor spins in C++ until a check is due or the run has finished: a Python loop around
    # spin_once would add its overhead to every one of the ~12 callbacks of a tick.
    while not monitor.finished.done() and not stop.requested:
        executor.spin_until_future_complete(monitor.check_due, timeout_sec=CHECK_PERIOD_S)
        monitor.rearm_check()
        now_s = monitor.sim_time_s
        if not stop.requested:
            members.check(now_s)
        if members.sim_died:
            break
        check_no_other_clock(monitor, 1)
        if now_s != last_time:
            last_time, last_progress = now_s, time.monotonic()
        elif time.monotonic() - last_progress > STALL_S:
            raise GraphError(f'the graph stopped advancing at sim time {now_s:.3f} s')
        if options.progress is not None and now_s >= next_report:
            options.progress(now_s, options.duration_s)
            next_report = np.floor(now_s) + 1.0
    drain_until = time.monotonic() + 0.3
    while time.monotonic() < drain_until:
        executor.spin_once(timeout_sec=0.05)


THREAD_GROUPS = ('main', 'dds', 'other')
"""How a process's CPU time is split: its main thread (the executor and every callback), Fast DDS's
threads (named ``dds.*``: reception, events, discovery) and the rest (the EventsExecutor's timer
thread, rclpy's, BLAS workers, threads that ended)."""


def cpu_text(cpu: dict[str, float], by_thread: dict[str, dict[str, float]], unit: str = '') -> str:
    """'sim 606 us (main 480, dds 90, other 36), ...': each process's CPU (any unit, rounded), with
    its split by :data:`THREAD_GROUPS` where ``by_thread`` has one."""
    return ', '.join(f'{name} {value:.0f}{unit}' + (
        ' (' + ', '.join(f'{group} {by_thread[name][group]:.0f}' for group in THREAD_GROUPS) + ')'
        if by_thread.get(name) else '') for name, value in cpu.items())


def _cpu_seconds(processes: dict[str, subprocess.Popen]) -> dict[str, dict[str, float]]:
    """CPU seconds so far (user + system, from /proc) of each node process by executable name, or
    of this process as ``graph`` when the graph runs in-process: ``total`` and its split into
    :data:`THREAD_GROUPS`."""
    pids = ({Path(process.args[0]).name: process.pid for process in processes.values()} if processes
            else {'graph': os.getpid()})
    seconds = {}
    for name, pid in pids.items():
        split = _process_cpu_seconds(pid)
        if split is not None:
            seconds[name] = split
    return seconds


def _process_cpu_seconds(pid: int) -> dict[str, float] | None:
    """``total``, ``main``, ``dds`` and ``other`` CPU seconds of process ``pid`` (None once it is gone)."""
    ticks_per_s = os.sysconf('SC_CLK_TCK')

    def cpu(stat: str) -> float:
        fields = stat[stat.rindex(')') + 2:].split()
        return (int(fields[11]) + int(fields[12])) / ticks_per_s

    try:
        total = cpu(Path(f'/proc/{pid}/stat').read_text())
        tasks = list(Path(f'/proc/{pid}/task').iterdir())
    except OSError:
        return None
    main = dds = 0.0
    for task in tasks:
        try:
            stat = (task / 'stat').read_text()
        except OSError:
            continue                    # the thread ended meanwhile: its time counts as other
        if int(task.name) == pid:
            main = cpu(stat)
        elif stat[stat.index('(') + 1:stat.rindex(')')].startswith('dds.'):
            dds += cpu(stat)
    return {'total': total, 'main': main, 'dds': dds, 'other': max(total - main - dds, 0.0)}


def _spawn(entry: _NodeEntry, overrides: dict[str, object], executor: str,
           environment: dict[str, str]) -> subprocess.Popen:
    executable = Path(sys.executable).parent / entry.executable
    args = [str(executable), '--ros-args', '--params-file', str(params_file(entry))]
    for name, value in overrides.items():
        args += ['-p', f'{name}:={_param_text(value)}']
    return subprocess.Popen(args, stdin=subprocess.DEVNULL,
                            env={**os.environ, **environment, EXECUTOR_ENV: executor})


def _param_text(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"'{value}'"
    return str(value)


def stop_processes(processes: list[subprocess.Popen]) -> None:
    """SIGINT each node process (they close cleanly, the recorder finalises its bag), then wait."""
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes:
        try:
            process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
