"""The control chain and loop (harpy_control.chain, .loop, .hardware) against the direct loop.

The direct loop (harpy_bringup.direct_loop) is the reference composition of the same cores: the
chain stepped over the same world in lockstep must give the same commands, tick for tick, bit for
bit (the same floating-point operations in the same order)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_control.chain import ControlChain
from harpy_control.hardware import SimHardware
from harpy_control.loop import ControlLoop
from harpy_cp_planner.footstep_planner import FootstepPlanner, PlannerConfig
from harpy_leg_control.estimator import EstimatorConfig, StateEstimator
from harpy_leg_control.leg_control import LegControlConfig, LegController
from harpy_msgs_py.model import load_model
from harpy_sim_node.command_gate import DEFAULT_COMMAND_TIMEOUT_S, DEFAULT_SAFE_DAMPING, CommandGate
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import HarpyWorld, SimConfig

DURATION_S = 3.0
PUSHES = (Push(1.0, (6.0, 3.0, 0.0), 0.1),)


def _loop(model, cmd_vel=(0.0, 0.0), pushes=PUSHES) -> ControlLoop:
    chain = ControlChain(
        model, StateEstimator(model, EstimatorConfig()),
        FootstepPlanner(model, PlannerConfig.from_model(model, thrust_slew_n_per_s=model.thrust_slew_n_per_s)),
        LegController(model, replace(LegControlConfig(), thrust_slew_n_per_s=model.thrust_slew_n_per_s)),
        model.footstep_rate_hz)
    chain.cmd_vel_heading = np.array(cmd_vel, dtype=float)
    world = HarpyWorld(model, SimConfig(pushes=pushes))
    gate = CommandGate(round(DEFAULT_COMMAND_TIMEOUT_S * 1e9), DEFAULT_SAFE_DAMPING, lockstep=True)
    return ControlLoop(SimHardware(world, gate), chain)


@pytest.fixture(scope='module')
def model():
    return load_model()


@pytest.mark.parametrize('cmd_vel', [(0.0, 0.0), (0.3, 0.0)])
def test_lockstep_chain_equals_the_direct_loop_tick_for_tick(model, cmd_vel):
    reference = run_direct_loop(DirectLoopConfig(duration_s=DURATION_S, cmd_vel=cmd_vel, pushes=PUSHES), model)
    loop = _loop(model, cmd_vel)
    try:
        torques, thrusts = [], []
        for _ in range(reference.t.size):
            result = loop.tick()
            torques.append(result.output.command.joint_command.effort)
            thrusts.append(result.output.command.thrusters.forces)
    finally:
        loop.hardware.close()
    assert reference.survived
    np.testing.assert_array_equal(np.array(torques), reference.joint_torque)
    np.testing.assert_array_equal(np.array(thrusts), reference.thrust)


def test_a_raising_stage_latches_the_safe_command_until_recovered(model):
    loop = _loop(model, pushes=())
    chain = loop.chain
    try:
        for _ in range(10):
            loop.tick()
        chain.estimator.update = lambda *args: (_ for _ in ()).throw(ValueError('drill'))   # a fault drill
        result = loop.tick()
        assert chain.failure == 'estimator: ValueError: drill'
        command = result.output.command
        velocity = result.frame.joints.velocity
        # The safe command: zero thrust, joint damping tau = -kd qdot (LegControlConfig.damping_kd).
        np.testing.assert_array_equal(command.thrusters.forces, np.zeros((2, 3)))
        np.testing.assert_allclose(command.joint_command.effort, -chain.controller.config.damping_kd * velocity)
        assert loop.tick().output.command.fallback
        del chain.estimator.update
        chain.recover()
        assert not loop.tick().output.command.fallback
    finally:
        loop.hardware.close()


def test_an_outside_estimate_that_is_missing_or_stale_gives_the_safe_command(model):
    loop = _loop(model, pushes=())
    chain = loop.chain
    chain.estimator_source = 'topic'
    try:
        assert loop.tick().output.command.fallback and chain.estimate_timeouts == 1
        truth = loop.hardware.world.ground_truth()
        chain.offer_estimate(truth)
        assert not loop.tick().output.command.fallback
        for _ in range(30):                     # 60 ms later the estimate is older than 40 ms
            loop.tick()
        assert chain.estimate_timeouts > 1 and chain.failure is None
    finally:
        loop.hardware.close()


def test_planning_after_the_command_hands_the_plan_to_the_next_ticks(model):
    # plan_after_command (real time): a planning tick's command uses the footstep planned on an
    # earlier tick, the plan of this tick's CoM comes after the write, for the ticks that follow.
    loop = _loop(model, pushes=())
    chain = loop.chain
    chain.plan_after_command = True
    try:
        first = loop.tick()
        assert first.output.plan is not None and chain.footstep.stamp_ns == first.frame.stamp_ns == 0
        for _ in range(9):
            before = chain.footstep.stamp_ns
            result = loop.tick()
            if result.output.plan is not None:          # planned on this tick, after its command
                assert before < result.frame.stamp_ns == chain.footstep.stamp_ns
        assert chain.plans == 5                          # 250 Hz on 500 Hz ticks: ticks 0, 2, 4, 6, 8
    finally:
        loop.hardware.close()
