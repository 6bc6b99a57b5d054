"""ROS parameters declared with descriptors and validated at start-up and on every change.

A node lists its parameters as :class:`ParamSpec` values and calls :func:`declare_parameters`.
Values come from ``--ros-args --params-file config/<node>.yaml``. A bad value in the file raises
:class:`ParameterConfigError` (the node's main prints it and exits 2); a bad ``ros2 param set`` is
refused with the reason and the node keeps its old value.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from harpy_msgs_py.model import THRUST_FRAMES, HarpyModel, with_thrust_frame
from harpy_msgs_py.tick_timing import DeadlineLimits, deadline_limits


class ParameterConfigError(ValueError):
    """A parameter's start-up value is invalid."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its default, a description with units, and the checks it must pass."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None
    check: Callable[[Any], str | None] | None = None
    """Extra check: returns a reason string when the value is bad, else None."""
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(description=self.description, read_only=self.read_only)
        bounded = self.minimum is not None and self.maximum is not None
        if bounded and isinstance(self.default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.minimum), to_value=float(self.maximum), step=0.0)]
        elif bounded and isinstance(self.default, int) and not isinstance(self.default, bool):
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.minimum), to_value=int(self.maximum), step=0)]
        if self.choices:
            descriptor.additional_constraints = f'one of {list(self.choices)}'
        return descriptor

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable, or None."""
        # Array values set through the parameter service arrive as array.array, not list.
        values = list(value) if isinstance(value, (list, tuple, array.array)) else [value]
        if self.length is not None and len(values) != self.length:
            return f'{self.name} needs {self.length} values, got {len(values)}'
        for item in values:
            if isinstance(item, float) and not math.isfinite(item):
                return f'{self.name} must be finite, got {item}'
            if isinstance(item, (int, float)) and not isinstance(item, bool):
                if self.minimum is not None and item < self.minimum:
                    return f'{self.name} must be >= {self.minimum}, got {item}'
                if self.maximum is not None and item > self.maximum:
                    return f'{self.name} must be <= {self.maximum}, got {item}'
        if self.choices is not None and value not in self.choices:
            return f'{self.name} must be one of {list(self.choices)}, got {value!r}'
        if self.check is not None:
            return self.check(value)
        return None


def declare_parameters(node: Node, specs: Sequence[ParamSpec],
                       check: Callable[[dict[str, Any]], str | None] | None = None,
                       apply: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return their validated values by name (kept current).

    A change is validated in rclpy's on-set callback, without side effects: every spec check,
    then ``check`` (optional), which receives the full set of values the change would produce and
    may refuse it with a reason (cross-parameter checks). Accepted changes are applied in the
    post-set callback: the returned dict is updated, then ``apply`` (optional) receives the new
    full set to reconfigure the node. At declaration ``check`` runs once; ``apply`` does not (the
    node builds itself from the returned values).
    """
    by_name = {spec.name: spec for spec in specs}
    values: dict[str, Any] = {}
    for spec in specs:
        try:
            parameter = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except Exception as error:  # rclpy raises several exception types for bad overrides
            raise ParameterConfigError(f'{node.get_name()}: parameter {spec.name}: {error}') from error
        value = parameter.value
        reason = spec.problem(value)
        if reason:
            raise ParameterConfigError(f'{node.get_name()}: {reason}')
        values[spec.name] = value
    if check is not None:
        reason = check(dict(values))
        if reason:
            raise ParameterConfigError(f'{node.get_name()}: {reason}')

    def validate(parameters: list[Parameter]) -> SetParametersResult:
        proposed = dict(values)
        for parameter in parameters:
            spec = by_name.get(parameter.name)
            if spec is None:
                continue
            reason = spec.problem(parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            proposed[parameter.name] = parameter.value
        if check is not None:
            reason = check(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def update(parameters: list[Parameter]) -> None:
        changed = {p.name: p.value for p in parameters if p.name in by_name}
        if not changed:
            return
        values.update(changed)
        if apply is not None:
            apply(dict(values))

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(update)
    return values


DEADLINE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('late_tick_limit', DeadlineLimits.late_tick_fraction, 'real time: /diagnostics warns when more '
              'than this fraction of the ticks since the previous report were late', minimum=0.0, maximum=1.0),
    ParamSpec('latency_p99_limit_ms', 0.0, 'real time: /diagnostics warns when the command latency p99 '
              'since the previous report is above this, wall ms (0 = one tick of wall time)',
              minimum=0.0, maximum=1000.0),
)
"""Deadline limits of a real-time loop (the sim in realtime mode, a hardware driver): read with
:func:`deadline_limits_of`."""


def deadline_limits_of(params: dict[str, Any], tick_wall_period_ms: float) -> DeadlineLimits:
    """The limits of :data:`DEADLINE_PARAMETERS` in a node's declared ``params``, one tick lasting
    ``tick_wall_period_ms`` of wall time (:func:`harpy_msgs_py.tick_timing.deadline_limits`)."""
    return deadline_limits(float(params['late_tick_limit']), float(params['latency_p99_limit_ms']),
                           tick_wall_period_ms)

THRUST_FRAME_PARAMETER = ParamSpec(
    'thrust_frame', '', "how the thrusters are mounted: '' = the robot model's thrusters.frame; 'world': "
    "force in any direction, combined thrust vertical in the world (the paper); 'body': fixed to the "
    'torso, along its z axis only (theta_T = the torso tilt)', choices=('',) + THRUST_FRAMES, read_only=True)
"""The one ``thrust_frame`` parameter of the sim, planner and leg controller nodes."""


def declare_thrust_frame(node: Node, model: HarpyModel) -> HarpyModel:
    """Declare :data:`THRUST_FRAME_PARAMETER` on ``node``; ``model`` with that thrust frame."""
    return with_thrust_frame(model, declare_parameters(node, (THRUST_FRAME_PARAMETER,))['thrust_frame'])
