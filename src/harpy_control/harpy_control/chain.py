"""The control chain: estimator -> planner -> leg controller, in memory, once per tick (no ROS).

This is the update of ros2_control's chained controllers, or legged_control's one controller: the
stages hand each other plain values, never messages. Per tick k, with the sensors of t_k::

    estimate(k):  StateEstimator.update(IMU, joints, stance foot of k-1)   -> base, CoM (odom)
                  or, with estimator_source 'topic', the newest outside estimate (base) and the
                  whole-body CoM computed from it and the joints (WholeBodyCom.com_state)
    plan(k):      on the ticks the planner's rate gate passes (footstep_rate_hz, every 2nd tick at
                  250 Hz): FootstepPlanner.plan(CoM, stance of k-1, cmd_vel in odom, u_t of k-1)
                  or, with planner_source 'topic', the newest footstep from outside
    control(k):   LegController.update(joints, base, None, newest footstep [, horizontal thrust])

which is the order of :mod:`harpy_bringup.direct_loop`, so a chain stepped with the same world in
lockstep gives the same commands, tick for tick. Before the first command there is no stance foot:
the estimator decides contact from the kinematics and the planner assumes
:func:`~harpy_cp_planner.footstep_planner.default_stance` with no gait running.

Faults, as ros2_control deactivates a failed chain: a stage that raises, or a command that is not
finite, latches :attr:`ControlChain.failure` (the stage and the error, reported once by the shell)
and every tick from then on gets the safe command (zero thrust, joint damping) until
:meth:`ControlChain.recover`. An outside estimate older than ``max_estimate_age_ns`` (or none yet)
gets the safe command for that tick only (counted in :attr:`ControlChain.estimate_timeouts`). With
:attr:`ControlChain.planner_enabled` false (a killed planner) no footstep comes, and the leg
controller places the swing foot itself once the last one is stale (its planner-loss fallback).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from harpy_msgs_py.model import HarpyModel
from harpy_msgs_py.rates import RateGate
from harpy_msgs_py.samples import BaseState, Footstep, HorizontalThrust, ImuSample, JointStateSample, StanceFoot
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.work_timing import WorkTiming

from harpy_cp_planner.footstep_planner import FootstepPlanner, PlanResult, cmd_vel_to_odom, default_stance
from harpy_leg_control.estimator import StateEstimator
from harpy_leg_control.kinematics import WholeBodyCom
from harpy_leg_control.leg_control import LegCommand, LegController

SOURCES = ('loop', 'topic')
"""Where a stage's output comes from: computed in the loop, or the newest message from outside."""
ESTIMATOR, PLANNER, LEG_CONTROLLER = 'estimator', 'planner', 'leg_controller'
STAGES = (ESTIMATOR, PLANNER, LEG_CONTROLLER)


@dataclass(frozen=True)
class Estimate:
    """The estimator stage's output (odom): base, whole-body CoM and the filter covariance (None from
    an outside estimate)."""

    base: BaseState
    com: BaseState
    covariance: np.ndarray | None
    outside_plan_due: bool = False
    """The tick is one the outside planner plans on (``planner_source`` 'topic', its rate gate)."""


@dataclass
class ChainOutput:
    """One tick's result: the command and what the stages computed on the way (odom frame)."""

    command: LegCommand
    base: BaseState | None
    """The base estimate the leg controller used (None on a safe command without one)."""
    com: BaseState | None
    """The whole-body CoM the planner used."""
    plan: PlanResult | None
    """The plan made this tick (None on the other ticks, or with the planner from a topic)."""
    covariance: np.ndarray | None
    """(6, 6) filter covariance of this tick's estimate (None unless estimated in the loop)."""
    new_stance: bool
    """The command begins a step (or is the first): /gait/stance_foot has news."""
    outside_plan_due: bool
    """The outside planner plans on this tick's CoM (it goes out for it)."""


def _check_source(name: str, value: str) -> str:
    if value not in SOURCES:
        raise ValueError(f'{name} must be one of {list(SOURCES)}, got {value!r}')
    return value


class ControlChain:
    """The three stages of one control tick (see the module docstring). The cores are built by the
    caller and stay reachable (:attr:`estimator`, :attr:`planner`, :attr:`controller`) for their
    parameters and counters."""

    def __init__(self, model: HarpyModel, estimator: StateEstimator, planner: FootstepPlanner,
                 controller: LegController, footstep_rate_hz: float, estimator_source: str = 'loop',
                 planner_source: str = 'loop', max_estimate_age_ns: int = 40_000_000) -> None:
        self.estimator, self.planner, self.controller = estimator, planner, controller
        self.estimator_source = _check_source('estimator_source', estimator_source)
        self.planner_source = _check_source('planner_source', planner_source)
        self.max_estimate_age_ns = max_estimate_age_ns
        self._whole_body_com = WholeBodyCom(model)
        self.plan_gate = RateGate(footstep_rate_hz)
        self.cmd_vel_heading = np.zeros(2)
        """/cmd_vel linear x, y in the robot's heading frame, m/s (the planner turns it into odom)."""
        self.planner_enabled = True
        """The planner stage in the loop runs (False: a killed planner; the leg controller's own
        foot placement takes over once the last footstep is stale)."""
        self.plan_after_command = False
        """Plan after the tick's command is out (the leg controller takes the newest plan, one
        planning period older; real time: the plan is off the command's path), instead of before
        the leg controller (lockstep: the direct loop's order, tick for tick)."""
        self.outside_planner_present = True
        """``planner_source`` 'topic': footsteps are expected on planning ticks (False after a lockstep
        wait for one ran out, until the next arrives)."""
        self.timing = WorkTiming(STAGES)
        """Wall time of each stage (the loop that runs the chain counts the ticks)."""
        self.failure: str | None = None
        self.estimate_timeouts = 0
        self.planner_rejections = 0
        self.plans = 0
        self.restart()

    def restart(self) -> None:
        """Forget what passed between ticks (a new run from its first tick; the cores keep theirs)."""
        self.stance: StanceFoot | None = None
        self.thrust_setpoint_n = self.controller.thrust_n
        self.footstep: Footstep | None = None
        self.horizontal_thrust: HorizontalThrust | None = None
        self.last_plan: PlanResult | None = None
        self.outside_estimate: BaseState | None = None
        self.plan_gate.reset()
        self.outside_planner_present = True

    def recover(self) -> None:
        """Clear a latched failure: the chain runs its stages again from the next tick."""
        self.failure = None

    # ------------------------------------------------------------ stages from topics

    def offer_estimate(self, base: BaseState) -> None:
        """The newest outside base estimate (odom -> base_link), for ``estimator_source`` 'topic'."""
        self.outside_estimate = base

    def offer_footstep(self, footstep: Footstep) -> None:
        """The newest outside footstep (odom), for ``planner_source`` 'topic'."""
        self.footstep = footstep

    def offer_horizontal_thrust(self, thrust: HorizontalThrust) -> None:
        """The newest outside planned horizontal thrust (odom, N), for ``planner_source`` 'topic'."""
        self.horizontal_thrust = thrust

    # ------------------------------------------------------------ the tick

    def update(self, joints: JointStateSample, imu: ImuSample,
               imu_reading_stamp_ns: int | None = None) -> ChainOutput:
        """One tick: the command answering the sensors of ``joints.stamp_ns`` (``imu_reading_stamp_ns``:
        see :meth:`harpy_leg_control.estimator.StateEstimator.update`)."""
        return self.control(joints, self.estimate(joints, imu, imu_reading_stamp_ns))

    def estimate(self, joints: JointStateSample, imu: ImuSample,
                 imu_reading_stamp_ns: int | None = None) -> Estimate | None:
        """The tick's first stage: base and CoM, or None when the tick gets the safe command (a latched
        failure, or no fresh outside estimate)."""
        if self.failure is not None:
            return None
        start = time.perf_counter()
        try:
            estimated = self._estimate(joints, imu, imu_reading_stamp_ns)
        except Exception as error:  # noqa: BLE001 -- any stage error deactivates the chain
            self.failure = f'{ESTIMATOR}: {type(error).__name__}: {error}'
            return None
        self.timing.add(ESTIMATOR, time.perf_counter() - start)
        if estimated is None:
            self.estimate_timeouts += 1
            return None
        plan_due = (self.planner_source == 'topic' and self.outside_planner_present
                    and self.plan_gate.take(estimated.com.stamp_ns))
        return replace(estimated, outside_plan_due=plan_due)

    def control(self, joints: JointStateSample, estimate: Estimate | None) -> ChainOutput:
        """The tick's other stages on ``estimate``: the plan (in the loop, on its ticks) and the leg
        controller's command; the safe command without an estimate."""
        if estimate is None or self.failure is not None:
            return self._safe(joints)
        clock = time.perf_counter
        stage = PLANNER
        try:
            start = clock()
            plan = None if self.plan_after_command else self._plan(estimate.com)
            controlled = clock()
            stage = LEG_CONTROLLER
            had_stance = self.controller.gait.started
            command = self.controller.update(joints, estimate.base, None, self.footstep, self.horizontal_thrust)
            if not _finite_command(command):
                raise FloatingPointError(f'command at {joints.stamp_ns} ns is not finite')
        except Exception as error:  # noqa: BLE001 -- any stage error deactivates the chain
            self.failure = f'{stage}: {type(error).__name__}: {error}'
            return self._safe(joints)
        self.timing.add(PLANNER, controlled - start)
        self.timing.add(LEG_CONTROLLER, clock() - controlled)
        self.stance = command.stance
        self.thrust_setpoint_n = command.thrust_setpoint_n
        return ChainOutput(command, estimate.base, estimate.com, plan, estimate.covariance,
                           command.new_step or not had_stance, estimate.outside_plan_due)

    def _estimate(self, joints: JointStateSample, imu: ImuSample,
                  imu_reading_stamp_ns: int | None) -> Estimate | None:
        """Base and whole-body CoM in odom (and the filter covariance), or None without a fresh
        outside estimate."""
        if self.estimator_source == 'loop':
            stance = self.stance
            output = self.estimator.update(imu, joints, None if stance is None else stance.foot,
                                           imu_reading_stamp_ns)
            return Estimate(output.base, output.com, output.covariance)
        base = self.outside_estimate
        if base is None or joints.stamp_ns - base.stamp_ns > self.max_estimate_age_ns:
            return None
        com = self._whole_body_com.com_state(base, rotation_matrix(base.orientation), joints.position,
                                             joints.velocity)
        return Estimate(base, com, None)

    def plan_after(self, output: ChainOutput) -> None:
        """With :attr:`plan_after_command`, after the tick's command is written: plan on its CoM (on
        the planner's ticks) for the ticks that follow, and put the plan in ``output``."""
        if not self.plan_after_command or output.com is None or self.failure is not None:
            return
        start = time.perf_counter()
        try:
            output.plan = self._plan(output.com)
        except Exception as error:  # noqa: BLE001 -- any stage error deactivates the chain
            self.failure = f'{PLANNER}: {type(error).__name__}: {error}'
        self.timing.add(PLANNER, time.perf_counter() - start)

    def _plan(self, com: BaseState) -> PlanResult | None:
        """Plan on the ticks the rate gate passes (planner in the loop and enabled)."""
        if self.planner_source != 'loop' or not self.planner_enabled or not self.plan_gate.take(com.stamp_ns):
            return None
        stance = self.stance
        planner = self.planner
        plan_stance = stance if stance is not None else default_stance(com, planner.config.stance_half_width)
        plan = planner.plan(com, plan_stance, cmd_vel_to_odom(self.cmd_vel_heading, com.orientation),
                            self.thrust_setpoint_n, stepping=stance is not None)
        self.plans += 1
        self.last_plan = plan
        self.footstep = plan.footstep
        if planner.config.thrust_in_qp:
            self.horizontal_thrust = HorizontalThrust(plan.footstep.stamp_ns, plan.horizontal_thrust)
        return plan

    def _safe(self, joints: JointStateSample) -> ChainOutput:
        command = self.controller.safe_command(joints)
        return ChainOutput(command, None, None, None, None, False, False)


def _finite_command(command: LegCommand) -> bool:
    """Every joint torque and thruster force is a finite number."""
    values = np.concatenate((np.asarray(command.joint_command.effort, dtype=float).ravel(),
                             np.asarray(command.thrusters.forces, dtype=float).ravel()))
    return bool(np.all(np.isfinite(values))) and math.isfinite(command.thrust_setpoint_n)
