"""The control node's parameters per stage, under a prefix, and the cores built from them.

Each stage keeps the names, ranges and checks its own node had (``ros2 param set`` refuses a bad
value with the same reason), under a prefix: ``estimator.``, ``planner.`` and ``leg.`` (for example
``leg.swing_frequency_rad_s``). In a parameter file they nest::

    harpy_control:
      ros__parameters:
        leg:
          swing_frequency_rad_s: 40.0
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Iterable

from harpy_msgs_py.model import HarpyModel
from harpy_msgs_py.params import ParamSpec

from harpy_control import estimator_params, leg_params
from harpy_cp_planner import vlip
from harpy_cp_planner.cp_planner_node import config_from_parameters as planner_config_from
from harpy_cp_planner.cp_planner_node import parameter_specs as planner_node_specs
from harpy_cp_planner.footstep_planner import PlannerConfig
from harpy_leg_control.estimator import EstimatorConfig
from harpy_leg_control.gait import GaitConfig
from harpy_leg_control.leg_control import LegControlConfig, LegController

ESTIMATOR_PREFIX, PLANNER_PREFIX, LEG_PREFIX = 'estimator', 'planner', 'leg'
_PLANNER_NODE_ONLY = ('rate_hz', 'lockstep', 'tool_rate_hz', 'diagnostics_period_s', 'thrust_source',
                      'thrust_n')
"""The planner node's parameters that the loop does not have: it plans at the footstep rate on the
tick's estimate, takes u_t from the leg stage and reports on its own timers."""


def prefixed(specs: Iterable[ParamSpec], prefix: str) -> tuple[ParamSpec, ...]:
    """``specs`` named ``<prefix>.<name>``."""
    return tuple(replace(spec, name=f'{prefix}.{spec.name}') for spec in specs)


def unprefixed(values: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The values named ``<prefix>.<name>``, by ``name``."""
    head = prefix + '.'
    return {name[len(head):]: value for name, value in values.items() if name.startswith(head)}


def estimator_specs() -> tuple[ParamSpec, ...]:
    return prefixed(estimator_params.PARAMETERS, ESTIMATOR_PREFIX)


def estimator_config(values: dict[str, Any]) -> EstimatorConfig:
    """EstimatorConfig from the ``estimator.`` values (ValueError with the reason when refused)."""
    return estimator_params.config_from(unprefixed(values, ESTIMATOR_PREFIX))


def planner_specs(model: HarpyModel) -> tuple[ParamSpec, ...]:
    return prefixed((spec for spec in planner_node_specs(model) if spec.name not in _PLANNER_NODE_ONLY),
                    PLANNER_PREFIX)


def planner_config(values: dict[str, Any], model: HarpyModel) -> PlannerConfig:
    """PlannerConfig from the ``planner.`` values (ValueError with the reason when inconsistent)."""
    return planner_config_from(unprefixed(values, PLANNER_PREFIX), model)


def leg_specs() -> tuple[ParamSpec, ...]:
    return prefixed(leg_params.PARAMETERS, LEG_PREFIX)


def leg_config(values: dict[str, Any], model: HarpyModel, base: LegControlConfig | None = None) -> LegControlConfig:
    """LegControlConfig from the ``leg.`` values: at start-up with the gait settings (``base`` None),
    on a change on top of the running ``base`` (ValueError with the reason when refused)."""
    own = unprefixed(values, LEG_PREFIX)
    vlip.check_thrust_below_weight(float(own['thrust_n']), model.total_mass, what='leg.thrust_n')
    if base is not None:
        return leg_params.config_from(own, base)
    gait = GaitConfig(step_period_s=model.step_period, **{name: own[name] for name in leg_params.GAIT_PARAMETERS})
    return replace(leg_params.config_from(own), gait=gait, thrust_slew_n_per_s=model.thrust_slew_n_per_s)


def check_leg(values: dict[str, Any], model: HarpyModel, running: LegController | None) -> str | None:
    """Why the leg stage would refuse ``values``, or None (builds a throwaway controller)."""
    try:
        LegController(model, leg_config(values, model, running.config if running is not None else None))
    except ValueError as error:
        return str(error)
    return None
