"""The control node's ``hardware`` parameter: which interface, built from which parameters.

``sim`` takes the sim node's own parameters under ``sim.`` (physics rate, noise, pushes, watchdog,
injected link faults, seed, GUI), with their ranges and checks; ``topics`` and ``fake_bus`` take the
node's top-level ones.
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.node import Node

from harpy_driver_template.fake_bus import FakeBus, FakeBusConfig
from harpy_msgs_py.model import HarpyModel
from harpy_msgs_py.params import ParamSpec, ParameterConfigError
from harpy_sim_node.command_gate import CommandGate
from harpy_sim_node.sim_node import PARAMETERS as SIM_NODE_PARAMETERS
from harpy_sim_node.sim_node import world_from_parameters

from harpy_control.hardware import FakeBusHardware, HardwareInterface, SimHardware
from harpy_control.stage_params import prefixed
from harpy_control.topic_hardware import TopicHardware

HARDWARE = ('topics', 'sim', 'fake_bus')
SIM_PREFIX = 'sim'
_SIM_NAMES = ('physics_rate_hz', 'command_timeout', 'safe_damping', 'push_duration', 'scripted_pushes', 'gui',
              'seed', 'command_latency_s', 'command_drop_fraction', 'gyro_std', 'gyro_bias', 'accel_std',
              'accel_bias', 'encoder_std', 'encoder_velocity_std', 'slope_deg', 'slope_heading_deg', 'slope_start_m')
"""The sim node's parameters that the simulator inside the loop has (the rest are the loop's own)."""


def sim_specs() -> tuple[ParamSpec, ...]:
    return prefixed((spec for spec in SIM_NODE_PARAMETERS if spec.name in _SIM_NAMES), SIM_PREFIX)


def build_hardware(node: Node, params: dict[str, Any], sim: dict[str, Any], model: HarpyModel,
                   on_frame: Callable[[], None], on_reject: Callable[[str, str, str], None]) -> HardwareInterface:
    """The interface ``params['hardware']`` names (``sim``: from the ``sim.`` values in ``sim``)."""
    kind = params['hardware']
    control_rate_hz = params['control_rate_hz']
    if kind == 'sim':
        return _sim_hardware(sim, model, control_rate_hz)
    if kind == 'fake_bus':
        return FakeBusHardware(FakeBus(model, FakeBusConfig(rate_hz=control_rate_hz)))
    return TopicHardware(node, round(1e9 / control_rate_hz), params['mode'] == 'lockstep', params['sensor_qos'],
                         round(params['max_imu_age_s'] * 1e9), on_frame, on_reject,
                         params['joint_command_output'], params['effort_command_topic'])


def _sim_hardware(sim: dict[str, Any], model: HarpyModel, control_rate_hz: float) -> SimHardware:
    s = {name[len(SIM_PREFIX) + 1:]: value for name, value in sim.items()}
    ratio = s['physics_rate_hz'] / control_rate_hz
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
        raise ParameterConfigError(f'sim.physics_rate_hz ({s["physics_rate_hz"]}) must be an integer multiple '
                                   f'of control_rate_hz ({control_rate_hz})')
    world = world_from_parameters({**s, 'control_rate_hz': control_rate_hz}, model)
    gate = CommandGate(round(s['command_timeout'] * 1e9), s['safe_damping'], lockstep=True,
                       latency_ns=round(s['command_latency_s'] * 1e9),
                       drop_fraction=s['command_drop_fraction'], seed=s['seed'])
    return SimHardware(world, gate)
