"""Recorded inputs and outputs of the three control cores, and their replay (issue 30: the reference of every
speed-up is the code before it).

A recording is a direct loop run (:mod:`harpy_bringup.direct_loop`) of a few hundred ticks whose
:class:`StateEstimator`, :class:`FootstepPlanner` and :class:`LegController` calls are logged: every
call's arguments, its returned dataclass (flattened to named arrays) and the core's public counters
after it. Replaying feeds the same arguments, in the same order, to freshly built cores with the
same settings and collects the same named arrays, so an unchanged core reproduces the recording bit
for bit and a faster one must stay within :data:`TOLERANCE` of it.

The scenarios cover the paths the loop takes: walking with a speed change, a yaw-rate command,
sensor noise and a 3 N s lateral push (foothold limits, friction cone, hastened steps); thrust
inside the QP (the thrust slew moving omega, the thrust budget, the hip's hold of the thrust
moment) with a sagittal push; thrusters fixed to the torso with a forward push, the slip gate and
a command latency (the Smith predictor); a planner outage (the leg controller's own footsteps)
without the QP.

``python tests/core_recording.py`` writes :data:`RECORDINGS` (run it only on the reference code).
Units and frames are those of the cores' own interfaces (SI, odom, base_link; stamps in ns).
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from harpy_bringup.direct_loop import DirectLoopConfig, _Loop
from harpy_cp_planner.footstep_planner import FootstepPlanner, PlannerConfig
from harpy_leg_control.estimator import EstimatorConfig, StateEstimator
from harpy_leg_control.leg_control import LegControlConfig, LegController
from harpy_msgs_py.model import HarpyModel, load_model, with_thrust_frame
from harpy_msgs_py.names import FOOT_FRAMES
from harpy_msgs_py.samples import (BaseState, Footstep, HorizontalThrust, ImuSample, JointStateSample,
                                   StanceFoot)
from harpy_sim_node.pushes import Push
from harpy_sim_node.world import HarpyWorld, SensorNoise, SimConfig

RECORDINGS = Path(__file__).resolve().parent / 'data' / 'core_recordings.npz'
TOLERANCE = 1e-12
"""|replayed - recorded| <= TOLERANCE (1 + |recorded|) for every float; integers, flags and texts equal."""
CORES = ('estimator', 'planner', 'leg_controller')
NOISE = SensorNoise(gyro_std=0.005, accel_std=0.05, encoder_std=0.0005, encoder_velocity_std=0.02)

SCENARIOS: dict[str, tuple[DirectLoopConfig, int]] = {
    'walk_push': (DirectLoopConfig(duration_s=1.4, cmd_vel=(0.3, 0.0), cmd_vel_changes=((0.5, 0.6, 0.0),),
                                   yaw_rate_rad_s=0.3, noise=NOISE, seed=3,
                                   pushes=(Push(0.96, (0.0, 30.0, 0.0), 0.1),)), 700),
    'thrust_in_qp': (DirectLoopConfig(duration_s=1.0, thrust_n=15.0, thrust_in_qp=True,
                                      pushes=(Push(0.6, (20.0, 0.0, 0.0), 0.1),)), 500),
    'body_slip_latency': (DirectLoopConfig(duration_s=1.0, thrust_n=15.0, thrust_frame='body',
                                           pushes=(Push(0.5, (30.0, 0.0, 0.0), 0.1),),
                                           estimator=EstimatorConfig(slip_gate=True), command_latency_s=0.002,
                                           leg_control=LegControlConfig(command_latency_s=0.002)), 500),
    'planner_outage': (DirectLoopConfig(duration_s=0.8, use_qp=False, cmd_vel=(0.0, 0.1),
                                        planner_outage_s=(0.3, 0.7)), 400),
}
"""name: (direct loop configuration, ticks recorded)."""


def build_cores(config: DirectLoopConfig, model: HarpyModel) -> dict[str, object]:
    """The three cores as :class:`harpy_bringup.direct_loop._Loop` builds them for ``config``
    (``model`` with the configuration's thrust frame already applied)."""
    planner_config = PlannerConfig.from_model(model, **{
        'use_qp': config.use_qp, 'thrust_in_qp': config.thrust_in_qp,
        'thrust_slew_n_per_s': model.thrust_slew_n_per_s, **dict(config.planner_overrides)})
    leg_config = replace(config.leg_control, thrust_n=config.thrust_n, yaw_rate_rad_s=config.yaw_rate_rad_s,
                         thrust_slew_n_per_s=model.thrust_slew_n_per_s)
    return {'estimator': StateEstimator(model, config.estimator),
            'planner': FootstepPlanner(model, planner_config),
            'leg_controller': LegController(model, leg_config)}


# ---------------------------------------------------------------- flattening to named arrays

def _flatten(prefix: str, value, row: dict[str, object]) -> None:
    """``value`` (a dataclass, array, number, text or tuple) as named leaves of ``row``; private
    fields and wall-clock times are left out."""
    if dataclasses.is_dataclass(value):
        for item in dataclasses.fields(value):
            if not item.name.startswith('_') and item.name != 'qp_solve_time_s':
                _flatten(f'{prefix}.{item.name}', getattr(value, item.name), row)
    elif isinstance(value, str):
        row[prefix] = value
    else:
        row[prefix] = np.array(value)


def _state(state: BaseState | None, prefix: str, row: dict[str, object]) -> None:
    row[f'{prefix}?'] = state is not None
    _flatten(prefix, state if state is not None else BaseState(0, *([np.zeros(3)] * 4)), row)
    if state is None:
        row[f'{prefix}.orientation'] = np.array([0.0, 0.0, 0.0, 1.0])


def _base_state(row: dict[str, np.ndarray], prefix: str) -> BaseState | None:
    if f'{prefix}?' in row and not row[f'{prefix}?']:
        return None
    return BaseState(int(row[f'{prefix}.stamp_ns']), *(np.array(row[f'{prefix}.{name}'], dtype=float) for name in
                                                       ('position', 'orientation', 'linear_velocity',
                                                        'angular_velocity')))


def _joints(row: dict[str, np.ndarray]) -> JointStateSample:
    return JointStateSample(int(row['joints.stamp_ns']), *(np.array(row[f'joints.{name}'], dtype=float)
                                                           for name in ('position', 'velocity', 'effort')))


def _estimator_inputs(args: tuple, kwargs: dict) -> dict[str, object]:
    imu, joints, stance = args[:3]
    row: dict[str, object] = {}
    _flatten('imu', imu, row)
    _flatten('joints', joints, row)
    row['stance'] = -1 if stance is None else FOOT_FRAMES.index(stance)
    return row


def _estimator_call(core: StateEstimator, row: dict[str, np.ndarray]):
    imu = ImuSample(int(row['imu.stamp_ns']), *(np.array(row[f'imu.{name}'], dtype=float) for name in
                                                ('orientation', 'angular_velocity', 'linear_acceleration')))
    stance = int(row['stance'])
    return core.update(imu, _joints(row), None if stance < 0 else FOOT_FRAMES[stance])


def _estimator_outputs(core: StateEstimator, output) -> dict[str, object]:
    row: dict[str, object] = {}
    _flatten('out', output, row)
    _flatten('out.com', output.com, row)
    row['slipping_foot_updates'] = core.slipping_foot_updates
    row['gyro_bias_samples'] = core.gyro_bias.samples
    return row


def _planner_inputs(args: tuple, kwargs: dict) -> dict[str, object]:
    com, stance, cmd_vel, thrust_n = args[:4]
    row: dict[str, object] = {}
    _flatten('com', com, row)
    _flatten('stance', stance, row)
    row['cmd_vel'] = np.array(cmd_vel, dtype=float)
    row['thrust_n'] = float(thrust_n)
    row['stepping'] = bool(kwargs.get('stepping', True))
    return row


def _planner_call(core: FootstepPlanner, row: dict[str, np.ndarray]):
    stance = StanceFoot(int(row['stance.step_start_ns']), str(row['stance.foot']),
                        np.array(row['stance.position'], dtype=float))
    return core.plan(_base_state(row, 'com'), stance, np.array(row['cmd_vel'], dtype=float),
                     float(row['thrust_n']), stepping=bool(row['stepping']))


def _planner_outputs(core: FootstepPlanner, output) -> dict[str, object]:
    row: dict[str, object] = {}
    _flatten('out', output, row)
    row['ramped_cmd_vel'] = core.ramped_cmd_vel
    row['reference'] = core.reference
    return row


def _leg_inputs(args: tuple, kwargs: dict) -> dict[str, object]:
    joints, base, com, footstep = args[:4]
    horizontal = args[4] if len(args) > 4 else kwargs.get('horizontal_thrust')
    row: dict[str, object] = {}
    _flatten('joints', joints, row)
    _state(base, 'base', row)
    _state(com, 'com', row)
    row['footstep?'] = footstep is not None
    _flatten('footstep', footstep or Footstep(0, np.zeros(3)), row)
    row['horizontal?'] = horizontal is not None
    _flatten('horizontal', horizontal or HorizontalThrust(0, np.zeros(2)), row)
    return row


def _leg_call(core: LegController, row: dict[str, np.ndarray]):
    footstep = (Footstep(int(row['footstep.stamp_ns']), np.array(row['footstep.position'], dtype=float))
                if row['footstep?'] else None)
    horizontal = (HorizontalThrust(int(row['horizontal.stamp_ns']), np.array(row['horizontal.force'], dtype=float))
                  if row['horizontal?'] else None)
    return core.update(_joints(row), _base_state(row, 'base'), _base_state(row, 'com'), footstep, horizontal)


def _leg_outputs(core: LegController, output) -> dict[str, object]:
    row: dict[str, object] = {}
    _flatten('out', output, row)
    gait = core.gait
    for name, value in (('fallbacks', core.fallbacks), ('planner_fallback_ticks', core.planner_fallback_ticks),
                        ('ik_clips', core.ik_clips), ('thrust_clamps', core.thrust_clamps),
                        ('cone_clamps', core.cone_clamps), ('fallen', core.fallen),
                        ('planner_stale', core.planner_stale), ('applied_thrust_n', core.applied_thrust_n),
                        ('thrust_bias_offset_m', core.thrust_bias_offset_m), ('steps', gait.steps),
                        ('missed_touchdowns', gait.missed_touchdowns), ('hastened_steps', gait.hastened_steps)):
        row[name] = np.array(value)
    return row


_CALLS: dict[str, tuple[str, Callable, Callable, Callable]] = {
    'estimator': ('update', _estimator_inputs, _estimator_call, _estimator_outputs),
    'planner': ('plan', _planner_inputs, _planner_call, _planner_outputs),
    'leg_controller': ('update', _leg_inputs, _leg_call, _leg_outputs),
}
"""core: (method, its arguments as named arrays, a call from named arrays, its results as named arrays)."""


def _stacked(rows: list[dict[str, object]], prefix: str) -> dict[str, np.ndarray]:
    return {f'{prefix}/{key}': np.stack([np.asarray(row[key]) for row in rows]) for key in rows[0]}


# ---------------------------------------------------------------- recording and replay

def record(config: DirectLoopConfig, ticks: int) -> dict[str, np.ndarray]:
    """Run the direct loop for ``ticks`` ticks (or until a fall) and log its cores' calls: for each
    core 'in/<argument>' and 'out/<result>' arrays, one row per call."""
    model = with_thrust_frame(load_model(), config.thrust_frame)
    world = HarpyWorld(model, SimConfig(physics_rate_hz=config.physics_rate_hz,
                                        control_rate_hz=config.control_rate_hz, gui=False,
                                        noise=config.noise, seed=config.seed, pushes=config.pushes))
    try:
        loop = _Loop(config, model, world)
        replica = build_cores(config, model)
        logs = {}
        for core, (method, inputs, _, outputs) in _CALLS.items():
            instance = {'estimator': loop.estimator, 'planner': loop.planner, 'leg_controller': loop.controller}[core]
            assert instance.config == replica[core].config, f'build_cores no longer builds the loop\'s {core}'
            logs[core] = _logged(instance, method, inputs, outputs)
        for _ in range(ticks):
            loop.tick()
    finally:
        world.close()
    arrays = {}
    for core, (calls_in, calls_out) in logs.items():
        arrays.update(_stacked(calls_in, f'{core}/in'))
        arrays.update(_stacked(calls_out, f'{core}/out'))
    return arrays


def _logged(instance, method: str, inputs: Callable, outputs: Callable) -> tuple[list, list]:
    """Replace ``instance.method`` by one that logs its arguments and results (as named arrays)."""
    original = getattr(instance, method)
    calls_in: list[dict[str, object]] = []
    calls_out: list[dict[str, object]] = []

    def logged(*args, **kwargs):
        calls_in.append(inputs(args, kwargs))
        result = original(*args, **kwargs)
        calls_out.append(outputs(instance, result))
        return result
    setattr(instance, method, logged)
    return calls_in, calls_out


def replay(config: DirectLoopConfig, recording: dict[str, np.ndarray], core: str) -> dict[str, np.ndarray]:
    """Feed the recorded arguments of ``core`` to a freshly built one; its results as 'out/...' arrays
    of the recording's layout."""
    model = with_thrust_frame(load_model(), config.thrust_frame)
    instance = build_cores(config, model)[core]
    _, _, call, outputs = _CALLS[core]
    prefix = f'{core}/in/'
    inputs = {key[len(prefix):]: value for key, value in recording.items() if key.startswith(prefix)}
    calls = len(next(iter(inputs.values())))
    rows = []
    for index in range(calls):
        row = {key: value[index] for key, value in inputs.items()}
        rows.append(outputs(instance, call(instance, row)))
    return _stacked(rows, f'{core}/out')


def scenario_arrays(recordings: dict[str, np.ndarray], name: str) -> dict[str, np.ndarray]:
    """One scenario's arrays of the recordings file, without the scenario prefix."""
    prefix = f'{name}/'
    return {key[len(prefix):]: value for key, value in recordings.items() if key.startswith(prefix)}


def main() -> int:
    """Record every scenario and write :data:`RECORDINGS`."""
    arrays = {}
    for name, (config, ticks) in SCENARIOS.items():
        arrays.update({f'{name}/{key}': value for key, value in record(config, ticks).items()})
    RECORDINGS.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(RECORDINGS, **arrays)
    print(f'written {RECORDINGS} ({RECORDINGS.stat().st_size / 1e6:.2f} MB, {len(arrays)} arrays)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
