"""The direct loop: HarpyWorld -> StateEstimator -> FootstepPlanner -> LegController, no ROS.

It is the reference the ROS graph must reproduce, so each tick follows the lockstep cycle of
:mod:`harpy_msgs_py.contract` exactly and passes between the cores only what crosses a topic:

    tick k (sim time t_k):
      sensors(k):      joint states and IMU of t_k                      (/joint_states, /imu/data)
      estimate(k):     estimator(IMU, joints, stance foot of k-1)       (/state_estimate/odom, /com)
      plan(k):         planner(CoM estimate, stance of k-1, cmd_vel, thrust setpoint of k-1)
                       on the ticks its rate gate passes (footstep_rate_hz)  (/planner/footstep, ...)
      control(k):      leg controller(joints, odom, latest footstep         (/gait/stance_foot,
                       [, latest horizontal thrust with thrust_in_qp])
                                                                         /thrusters/*, /joint_commands)
      command gate:    the sim's CommandGate pairs the commands of t_k      (as the sim node does)
      world.step(joint torques, thruster forces)

Before the first leg-controller tick there is no stance foot: the estimator then decides contact
from the kinematics (stance None) and the planner assumes
:func:`harpy_cp_planner.footstep_planner.default_stance` with no gait running (``stepping=False``).
The thrust setpoint of "k = -1" is the leg controller's configured u_t (the node publishes its
latched setpoint at start-up). ``cmd_vel`` is in
the robot's heading frame, as /cmd_vel gives it, and is turned into odom with the CoM estimate's
orientation (``cmd_vel_to_odom``) as the planner node does.

The commands reach the world through :class:`harpy_sim_node.command_gate.CommandGate` in lockstep, as
in the sim node: without injected faults it applies exactly the commands of tick k;
``command_latency_s`` and ``command_drop_fraction`` inject the sim node's link faults (same gate, seeded
from ``seed``), with its watchdog (``command_timeout_s``, ``safe_damping``).

The leg controller computes the whole-body CoM from the odometry and the joints, as its node does
(it does not subscribe /state_estimate/com, which the planner uses). With ``use_ground_truth`` the
estimator is bypassed (base and whole-body CoM from the simulation, for the planner and the leg
controller alike; world = odom), for tests of the control alone.

With ``via_messages`` every value that crosses a topic is passed through its message converter of
:mod:`harpy_msgs_py.convert` and back (message types only, no rclpy, no DDS). The values a node
graph sees then match bit for bit: the Odometry twist is carried in the child frame (REP 105) and
quaternions are renormalised, which changes the last bits of a float64 and could grow over a long
run. Off by default (it costs about 0.1 ms per tick).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from harpy_msgs_py.model import HarpyModel, load_model, with_thrust_frame
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, FOOT_FRAMES, ODOM_FRAME, WORLD_FRAME
from harpy_msgs_py.rates import RateGate
from harpy_msgs_py.samples import BaseState, HorizontalThrust, JointStateSample, StanceFoot
from harpy_msgs_py.spatial import tilt_angle

from harpy_bringup.metrics import RunSummary, has_fallen, summarize
from harpy_cp_planner.footstep_planner import (FootstepPlanner, PlanResult, PlannerConfig, cmd_vel_to_odom,
                                               default_stance)
from harpy_leg_control.estimator import EstimatorConfig, StateEstimator
from harpy_leg_control.leg_control import LegCommand, LegControlConfig, LegController
from harpy_sim_node.command_gate import (DEFAULT_COMMAND_TIMEOUT_S, DEFAULT_SAFE_DAMPING, AppliedCommand,
                                         CommandGate)
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

STAGES = ('physics', 'estimator', 'planner', 'leg_controller')


@dataclass(frozen=True)
class DirectLoopConfig:
    """One run. Times in s of sim time, thrust N, velocities m/s (heading frame)."""

    duration_s: float
    thrust_n: float = 0.0
    cmd_vel: tuple[float, float] = (0.0, 0.0)
    yaw_rate_rad_s: float = 0.0
    """Yaw-rate command, rad/s (/cmd_vel angular.z): the leg controller's ``yaw_rate_rad_s``, which
    its core limits to ``max_yaw_rate_rad_s`` as in the graph (beyond the paper)."""
    cmd_vel_changes: tuple[tuple[float, float, float], ...] = ()
    """Speed changes while walking: (sim time s, vx, vy) steps of the command, in time order; from
    each time on its (vx, vy) replaces :attr:`cmd_vel` (as a new /cmd_vel message would)."""
    use_qp: bool = True
    thrust_in_qp: bool = False
    """The planner's QP also chooses the horizontal thrust (/planner/horizontal_thrust), applied by the
    leg controller (beyond the paper)."""
    thrust_frame: str | None = None
    """'world' or 'body' (thrusters fixed to the torso, for the sim, the planner and the leg
    controller alike); None keeps the model's ``thrusters.frame``."""
    pushes: tuple[Push, ...] = ()
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0
    use_ground_truth: bool = False
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    leg_control: LegControlConfig = field(default_factory=LegControlConfig)
    """Its ``thrust_n`` is replaced by :attr:`thrust_n`, its ``thrust_slew_n_per_s`` by the model's
    ``thrusters.slew_rate_n_per_s`` (as the nodes do; the planner slews the same way)."""
    planner_overrides: tuple[tuple[str, object], ...] = ()
    """Extra PlannerConfig.from_model keywords (``use_qp`` comes from :attr:`use_qp`)."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    footstep_rate_hz: float | None = None
    """Planning rate, Hz (None: ``gait.footstep_rate_hz`` of the model), as the planner node runs."""
    via_messages: bool = False
    """Round-trip every topic crossing through the message converters (see the module docstring)."""
    planner_outage_s: tuple[float, float] | None = None
    """(start, end) sim seconds during which the planner plans nothing (a dead planner: the leg
    controller's own foot placement takes over once its footsteps go stale)."""
    command_latency_s: float = 0.0
    """Injected command latency, sim seconds (the sim node's ``command_latency_s``)."""
    command_drop_fraction: float = 0.0
    """Injected loss, fraction of commands dropped (the sim node's ``command_drop_fraction``)."""
    command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S
    safe_damping: float = DEFAULT_SAFE_DAMPING
    """The sim's watchdog: commands older than this (s) are replaced by zero thrust and this joint
    damping (N m s/rad)."""


@dataclass
class DirectLoopResult:
    """Per-tick time series (index = tick; positions in world for ground truth, odom for estimates)
    and a summary."""

    t: np.ndarray                    # (n,) s
    base_position: np.ndarray        # (n, 3) ground truth
    base_orientation: np.ndarray     # (n, 4) ground truth, xyzw
    base_velocity: np.ndarray        # (n, 3) ground truth
    base_angular_velocity: np.ndarray  # (n, 3) ground truth, base_link
    com_position: np.ndarray         # (n, 3) ground truth whole-body CoM
    com_velocity: np.ndarray         # (n, 3)
    estimate_position: np.ndarray    # (n, 3) estimated base (odom)
    estimate_velocity: np.ndarray    # (n, 3)
    estimate_orientation: np.ndarray  # (n, 4)
    estimate_com_position: np.ndarray  # (n, 3)
    estimate_com_velocity: np.ndarray  # (n, 3)
    estimate_gyro_bias: np.ndarray   # (n, 3) rad/s, base_link (zero with use_ground_truth)
    footstep: np.ndarray             # (n, 3) planner foothold (odom)
    capture_point: np.ndarray        # (n, 3)
    control_effort: np.ndarray       # (n, 2) QP u_0, m/s
    horizontal_thrust: np.ndarray    # (n, 2) QP f_0 (odom, N; zero with thrust_in_qp off)
    omega: np.ndarray                # (n,) rad/s
    joint_torque: np.ndarray         # (n, 6) N m, as commanded
    applied_joint_torque: np.ndarray  # (n, 6) N m, as the command gate let it through (before clamping)
    thrust: np.ndarray               # (n, 2, 3) N, base_link, as commanded
    thrust_setpoint: np.ndarray      # (n,) N
    stance: np.ndarray               # (n,) 0 left, 1 right
    stance_position: np.ndarray      # (n, 3) stance foot (odom), as /gait/stance_foot gives it
    stance_start_s: np.ndarray       # (n,) s, start of the current step
    tilt_deg: np.ndarray             # (n,) ground truth
    survived: bool
    max_tilt_deg: float
    height_error_max_m: float        # max |base z - z0|
    drift_m: float                   # max horizontal distance of the base from its start (metrics)
    final_offset_m: float            # horizontal distance of the base from its start at the end
    mean_velocity: np.ndarray        # (2,) world x, y, after the first second (metrics.summarize)
    step_frequency_hz: float
    steps: int
    missed_touchdowns: int
    hastened_steps: int
    """Steps the leg controller's step timing adaptation ended sooner."""
    cone_clamps: int
    """Ticks on which the leg controller held the stance foot's force on the friction cone."""
    slipping_foot_updates: int
    """Estimator updates whose contact foot the slip gate released (0 with ``use_ground_truth``)."""
    leg_fallbacks: int
    planner_fallback_ticks: int
    """Ticks on which the leg controller placed the swing foot itself (stale footstep)."""
    planner_clips: int
    wall_time_s: float
    stage_time_s: dict[str, float]
    dropped_commands: dict[str, int]  # per kind, by the injected loss
    watchdog_ticks: int              # ticks stepped with a safe (watchdog) joint or thrust command
    run_summary: RunSummary          # metrics.summarize of the ground truth (the fall thresholds)

    @property
    def rtf(self) -> float:
        """Simulated seconds per wall-clock second."""
        return float(self.t[-1] + (self.t[1] - self.t[0] if self.t.size > 1 else 0.0)) / self.wall_time_s

    def summary(self) -> dict[str, object]:
        """Scalars for reports and JSON."""
        total = self.wall_time_s or 1.0
        other = max(total - sum(self.stage_time_s.values()), 0.0)
        return {
            'sim_time_s': float(self.t[-1]) if self.t.size else 0.0,
            'rtf': self.rtf, 'survived': self.survived, 'max_tilt_deg': self.max_tilt_deg,
            'height_error_max_m': self.height_error_max_m, 'drift_m': self.drift_m,
            'final_offset_m': self.final_offset_m, 'mean_velocity_m_s': self.mean_velocity.tolist(),
            'step_frequency_hz': self.step_frequency_hz, 'steps': self.steps,
            'missed_touchdowns': self.missed_touchdowns, 'hastened_steps': self.hastened_steps,
            'cone_clamps': self.cone_clamps,
            'slipping_foot_updates': self.slipping_foot_updates,
            'leg_fallbacks': self.leg_fallbacks,
            'planner_fallback_ticks': self.planner_fallback_ticks,
            'planner_clips': self.planner_clips, 'dropped_commands': dict(self.dropped_commands),
            'watchdog_ticks': self.watchdog_ticks,
            'time_share': {**{stage: self.stage_time_s[stage] / total for stage in STAGES},
                           'other': other / total},
        }


def _com_state(world: HarpyWorld, base: BaseState) -> BaseState:
    position, velocity = world.whole_body_com()
    return BaseState(base.stamp_ns, position, base.orientation.copy(), velocity,
                     base.angular_velocity.copy())


class _Wire:
    """What a topic does to a value: nothing (direct) or its message round trip (``via_messages``)."""

    def __init__(self, via_messages: bool) -> None:
        self.enabled = via_messages
        if via_messages:
            from harpy_msgs_py import convert
            self._convert = convert

    def joints(self, sample):
        c = self._convert if self.enabled else None
        return c.joint_state_from_msg(c.joint_state_to_msg(sample)) if c else sample

    def imu(self, sample):
        c = self._convert if self.enabled else None
        return c.imu_from_msg(c.imu_to_msg(sample)) if c else sample

    def odometry(self, state: BaseState, child_frame: str) -> BaseState:
        c = self._convert if self.enabled else None
        return c.odometry_from_msg(c.odometry_to_msg(state, ODOM_FRAME, child_frame)) if c else state

    def footstep(self, footstep):
        c = self._convert if self.enabled else None
        return c.footstep_from_msg(c.footstep_to_msg(footstep)) if c else footstep

    def horizontal_thrust(self, thrust: HorizontalThrust) -> HorizontalThrust:
        c = self._convert if self.enabled else None
        if not c:
            return thrust
        force = c.vector_from_msg(c.vector_to_msg(thrust.stamp_ns, ODOM_FRAME,
                                                  np.array([thrust.force[0], thrust.force[1], 0.0])))
        return HorizontalThrust(thrust.stamp_ns, force[:2])

    def stance(self, stance):
        c = self._convert if self.enabled else None
        return c.stance_foot_from_msg(c.stance_foot_to_msg(stance)) if c else stance

    def thrust_setpoint(self, thrust_n: float) -> float:
        c = self._convert if self.enabled else None
        if not c:
            return thrust_n
        return float(c.vector_from_msg(c.vector_to_msg(0, WORLD_FRAME, np.array([0.0, 0.0, thrust_n])))[2])


def run_direct_loop(config: DirectLoopConfig, model: HarpyModel | None = None) -> DirectLoopResult:
    """Run the composed cores for ``config.duration_s`` of sim time (or until a fall)."""
    model = with_thrust_frame(model or load_model(), config.thrust_frame)
    world = HarpyWorld(model, SimConfig(physics_rate_hz=config.physics_rate_hz,
                                        control_rate_hz=config.control_rate_hz, gui=False,
                                        noise=config.noise, seed=config.seed, pushes=config.pushes))
    try:
        return _run(config, model, world)
    finally:
        world.close()


@dataclass
class _Tick:
    """What one tick measured and commanded: the values the time series record."""

    truth: BaseState
    true_com: np.ndarray
    true_com_velocity: np.ndarray
    base: BaseState                   # base and CoM as the leg controller got them (odom)
    com: BaseState
    gyro_bias: np.ndarray
    plan: PlanResult                  # the latest plan
    command: LegCommand
    stance: StanceFoot                # as /gait/stance_foot gives it
    applied_torques: np.ndarray
    tilt_rad: float


_SERIES: tuple[tuple[str, tuple[int, ...], Callable[[_Tick], object]], ...] = (
    ('t', (), lambda tick: tick.truth.stamp_ns * 1e-9),
    ('base_position', (3,), lambda tick: tick.truth.position),
    ('base_orientation', (4,), lambda tick: tick.truth.orientation),
    ('base_velocity', (3,), lambda tick: tick.truth.linear_velocity),
    ('base_angular_velocity', (3,), lambda tick: tick.truth.angular_velocity),
    ('com_position', (3,), lambda tick: tick.true_com),
    ('com_velocity', (3,), lambda tick: tick.true_com_velocity),
    ('estimate_position', (3,), lambda tick: tick.base.position),
    ('estimate_velocity', (3,), lambda tick: tick.base.linear_velocity),
    ('estimate_orientation', (4,), lambda tick: tick.base.orientation),
    ('estimate_com_position', (3,), lambda tick: tick.com.position),
    ('estimate_com_velocity', (3,), lambda tick: tick.com.linear_velocity),
    ('estimate_gyro_bias', (3,), lambda tick: tick.gyro_bias),
    ('footstep', (3,), lambda tick: tick.plan.footstep.position),
    ('capture_point', (3,), lambda tick: tick.plan.capture_point),
    ('control_effort', (2,), lambda tick: tick.plan.control_effort),
    ('horizontal_thrust', (2,), lambda tick: tick.plan.horizontal_thrust),
    ('omega', (), lambda tick: tick.plan.omega),
    ('joint_torque', (6,), lambda tick: tick.command.joint_command.effort),
    ('applied_joint_torque', (6,), lambda tick: tick.applied_torques),
    ('thrust', (2, 3), lambda tick: tick.command.thrusters.forces),
    ('thrust_setpoint', (), lambda tick: tick.command.thrust_setpoint_n),
    ('stance', (), lambda tick: FOOT_FRAMES.index(tick.command.stance.foot)),
    ('stance_position', (3,), lambda tick: tick.stance.position),
    ('stance_start_s', (), lambda tick: tick.stance.step_start_ns * 1e-9),
    ('tilt_deg', (), lambda tick: math.degrees(tick.tilt_rad)),
)
"""The per-tick time series of :class:`DirectLoopResult`: name, shape of one row, value of a tick."""


class _Loop:
    """The composed cores and what passes between them from one tick to the next."""

    def __init__(self, config: DirectLoopConfig, model: HarpyModel, world: HarpyWorld) -> None:
        self.config, self.world = config, world
        self.estimator = StateEstimator(model, config.estimator)
        self.planner_config = PlannerConfig.from_model(model, **{
            'use_qp': config.use_qp, 'thrust_in_qp': config.thrust_in_qp,
            'thrust_slew_n_per_s': model.thrust_slew_n_per_s, **dict(config.planner_overrides)})
        self.planner = FootstepPlanner(model, self.planner_config)
        self.controller = LegController(model, replace(config.leg_control, thrust_n=config.thrust_n,
                                                       yaw_rate_rad_s=config.yaw_rate_rad_s,
                                                       thrust_slew_n_per_s=model.thrust_slew_n_per_s))
        self.cmd_vel = np.array(config.cmd_vel, dtype=float)
        starts = [change[0] for change in config.cmd_vel_changes]
        if not all(math.isfinite(value) for change in config.cmd_vel_changes for value in change) \
                or starts != sorted(starts):
            raise ValueError(f'cmd_vel_changes must be finite (time s, vx, vy) in time order, got '
                             f'{list(config.cmd_vel_changes)}')
        self.cmd_vel_changes = [(round(start * 1e9), np.array([vx, vy], dtype=float))
                                for start, vx, vy in config.cmd_vel_changes]
        self.wire = _Wire(config.via_messages)
        self.plan_gate = RateGate(config.footstep_rate_hz or model.footstep_rate_hz)
        self.gate = CommandGate(round(config.command_timeout_s * 1e9), config.safe_damping, lockstep=True,
                                latency_ns=round(config.command_latency_s * 1e9),
                                drop_fraction=config.command_drop_fraction, seed=config.seed)
        self.outage_ns = (None if config.planner_outage_s is None
                          else tuple(round(value * 1e9) for value in config.planner_outage_s))
        self.plan = self.footstep = None
        self.horizontal_thrust: HorizontalThrust | None = None      # /planner/horizontal_thrust
        self.stance = None                                       # /gait/stance_foot as of tick k-1
        self.thrust_setpoint = self.wire.thrust_setpoint(self.controller.thrust_n)   # setpoint of k-1
        self.watchdog_ticks = 0
        self.planner_clips = 0
        self.stage_time = dict.fromkeys(STAGES, 0.0)

    def tick(self) -> _Tick:
        """One lockstep tick (see the module docstring)."""
        config, world, wire, stance = self.config, self.world, self.wire, self.stance
        clock = time.perf_counter
        t0 = clock()
        joints = wire.joints(world.joint_states())
        imu = wire.imu(world.imu())
        truth = world.ground_truth()
        t1 = clock()
        gyro_bias = np.zeros(3)
        if config.use_ground_truth:
            base, com = truth, _com_state(world, truth)
        else:
            estimate = self.estimator.update(imu, joints, None if stance is None else stance.foot)
            base, com, gyro_bias = estimate.base, estimate.com, estimate.gyro_bias
        base, com = wire.odometry(base, BASE_FRAME), wire.odometry(com, COM_FRAME)
        t2 = clock()
        self._plan(com)
        t3 = clock()
        # The leg controller node takes the CoM from the base estimate and the joints itself (not
        # from /state_estimate/com); with ground truth it gets the simulation's.
        command = self.controller.update(joints, base, com if config.use_ground_truth else None,
                                         self.footstep, self.horizontal_thrust)
        t4 = clock()
        applied = self._apply(joints, command)
        t5 = clock()
        self.stage_time['physics'] += (t1 - t0) + (t5 - t4)
        self.stage_time['estimator'] += t2 - t1
        self.stage_time['planner'] += t3 - t2
        self.stage_time['leg_controller'] += t4 - t3
        self.stance = wire.stance(command.stance)
        self.thrust_setpoint = wire.thrust_setpoint(command.thrust_setpoint_n)
        self.planner_clips += int(self.plan.clipped)
        true_com, true_com_velocity = world.whole_body_com() if not config.use_ground_truth \
            else (com.position, com.linear_velocity)
        return _Tick(truth, true_com, true_com_velocity, base, com, gyro_bias, self.plan, command,
                     self.stance, applied.torques, tilt_angle(truth.orientation))

    def _command_at(self, stamp_ns: int) -> np.ndarray:
        """The /cmd_vel in force at ``stamp_ns`` (heading frame, m/s): the last change due by then."""
        changes = self.cmd_vel_changes
        while changes and changes[0][0] <= stamp_ns:
            self.cmd_vel = changes.pop(0)[1]
        return self.cmd_vel

    def _plan(self, com: BaseState) -> None:
        """Plan on the ticks the rate gate passes, unless in an injected planner outage."""
        stance, outage_ns = self.stance, self.outage_ns
        planner_alive = outage_ns is None or not outage_ns[0] <= com.stamp_ns < outage_ns[1]
        if planner_alive and self.plan_gate.take(com.stamp_ns):
            plan_stance = (stance if stance is not None
                           else default_stance(com, self.planner_config.stance_half_width))
            self.plan = self.planner.plan(com, plan_stance, cmd_vel_to_odom(self._command_at(com.stamp_ns), com.orientation),
                                          self.thrust_setpoint, stepping=stance is not None)
            self.footstep = self.wire.footstep(self.plan.footstep)
            if self.planner_config.thrust_in_qp:
                self.horizontal_thrust = self.wire.horizontal_thrust(
                    HorizontalThrust(self.plan.footstep.stamp_ns, self.plan.horizontal_thrust))

    def _apply(self, joints: JointStateSample, command: LegCommand) -> AppliedCommand:
        """Pass the commands through the sim's command gate and step the world with what it lets
        through; return the gate's applied command."""
        gate = self.gate
        gate.new_tick(joints.stamp_ns)
        gate.offer_joint(command.joint_command)
        gate.offer_thrust(command.thrusters.forces)
        applied = gate.lockstep_command(joints.velocity)
        self.watchdog_ticks += int(applied.joint_watchdog or applied.thrust_watchdog)
        self.world.step(applied.torques, applied.thrust)
        return applied


def _run(config: DirectLoopConfig, model: HarpyModel, world: HarpyWorld) -> DirectLoopResult:
    loop = _Loop(config, model, world)
    controller = loop.controller
    ticks = int(round(config.duration_s * config.control_rate_hz))
    series = {name: np.zeros((ticks,) + shape) for name, shape, _ in _SERIES}
    survived = True
    count = 0
    wall_start = time.perf_counter()
    for k in range(ticks):
        tick = loop.tick()
        for name, _, value in _SERIES:
            series[name][k] = value(tick)
        count = k + 1
        if has_fallen(math.degrees(tick.tilt_rad), tick.truth.position[2], controller.height):
            survived = False
            break
    wall = time.perf_counter() - wall_start

    series = {name: values[:count] for name, values in series.items()}
    switches = series['t'][np.flatnonzero(np.diff(series['stance'])) + 1]
    run = summarize(series['t'], series['base_position'], series['base_orientation'], controller.height,
                    switches)
    return DirectLoopResult(
        **series, survived=survived, max_tilt_deg=run.max_tilt_deg,
        height_error_max_m=run.height_error_max_m, drift_m=run.drift_m, final_offset_m=run.final_offset_m,
        mean_velocity=np.array(run.mean_velocity), step_frequency_hz=run.step_frequency_hz,
        steps=controller.gait.steps,
        missed_touchdowns=controller.gait.missed_touchdowns, hastened_steps=controller.gait.hastened_steps,
        cone_clamps=controller.cone_clamps,
        slipping_foot_updates=loop.estimator.slipping_foot_updates,
        leg_fallbacks=controller.fallbacks,
        planner_fallback_ticks=controller.planner_fallback_ticks, planner_clips=loop.planner_clips,
        wall_time_s=wall, stage_time_s=loop.stage_time,
        dropped_commands={kind: loop.gate.dropped[kind] for kind in CommandGate.KINDS},
        watchdog_ticks=loop.watchdog_ticks, run_summary=run)
