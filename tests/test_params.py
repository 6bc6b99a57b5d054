"""Parameter declaration: descriptors, start-up validation and refusal of bad changes, on real nodes."""

import math

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from harpy_msgs_py.params import ParameterConfigError, ParamSpec, declare_parameters

SPECS = [
    ParamSpec('gain', 2.0, 'a gain, 1/s', minimum=0.0, maximum=10.0),
    ParamSpec('weights', [1.0, 2.0], 'two weights', minimum=0.0, length=2),
    ParamSpec('mode', 'lockstep', 'run mode', choices=('lockstep', 'realtime')),
]


def _node(context, overrides=()):
    return Node('params_under_test', context=context,
                parameter_overrides=[Parameter(name, value=value) for name, value in overrides])


def test_defaults_and_descriptors(ros_context):
    node = _node(ros_context)
    values = declare_parameters(node, SPECS)
    assert values == {'gain': 2.0, 'weights': [1.0, 2.0], 'mode': 'lockstep'}
    descriptor = node.describe_parameter('gain')
    assert descriptor.description == 'a gain, 1/s'
    assert descriptor.floating_point_range[0].to_value == 10.0
    node.destroy_node()


@pytest.mark.parametrize('overrides, problem', [
    ([('weights', [1.0])], 'needs 2 values'),
    ([('weights', [1.0, -1.0])], 'must be >= 0.0'),
    ([('mode', 'fast')], 'must be one of'),
    ([('gain', 20.0)], 'gain'),
])
def test_bad_start_up_values_stop_the_node_with_the_reason(ros_context, overrides, problem):
    node = _node(ros_context, overrides)
    with pytest.raises(ParameterConfigError, match=problem):
        declare_parameters(node, SPECS)
    node.destroy_node()


def test_bad_changes_are_refused_and_the_old_value_kept(ros_context):
    node = _node(ros_context)
    values = declare_parameters(node, SPECS, check=lambda v: 'gain and weight clash'
                                if v['gain'] > 5.0 and v['weights'][0] > 1.0 else None)
    result = node.set_parameters([Parameter('weights', value=[1.0, math.nan])])[0]
    assert not result.successful and 'finite' in result.reason
    result = node.set_parameters([Parameter('mode', value='sometimes')])[0]
    assert not result.successful and 'one of' in result.reason
    # set_parameters applies one at a time: the weight change passes, then the gain is refused by
    # the cross-parameter check and keeps its value.
    result = node.set_parameters([Parameter('weights', value=[3.0, 1.0]), Parameter('gain', value=6.0)])
    assert [r.successful for r in result] == [True, False]
    assert values['gain'] == 2.0 and node.get_parameter('gain').value == 2.0
    assert node.set_parameters([Parameter('weights', value=[1.0, 1.0])])[0].successful
    assert node.set_parameters([Parameter('gain', value=6.0)])[0].successful
    assert values['gain'] == 6.0
    node.destroy_node()


def test_changes_are_checked_in_on_set_and_applied_in_post_set(ros_context):
    """The check sees each proposal before rclpy stores it (the returned values still hold the old
    one); ``apply`` runs only for accepted changes, after rclpy stored them."""
    node = _node(ros_context)
    seen: list[tuple[str, float, float]] = []
    applied: list[dict] = []

    def check(proposed):
        seen.append(('check', proposed['gain'], values['gain'] if values else math.nan))
        return 'too high' if proposed['gain'] > 8.0 else None

    def apply(current):
        applied.append(dict(current))
        assert node.get_parameter('gain').value == current['gain']

    values: dict = {}
    values = declare_parameters(node, SPECS, check=check, apply=apply)
    assert applied == []
    assert node.set_parameters([Parameter('gain', value=9.0)])[0].reason == 'too high'
    assert applied == [] and values['gain'] == 2.0
    assert node.set_parameters([Parameter('gain', value=4.0)])[0].successful
    assert seen[-1] == ('check', 4.0, 2.0)
    assert [a['gain'] for a in applied] == [4.0] and values['gain'] == 4.0
    node.destroy_node()
