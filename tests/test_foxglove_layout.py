"""config/foxglove_layout.json: every panel it places exists, and every message path it plots names a
topic of the contract and a field its message type really has (resolved against the generated
message classes), so the layout keeps working as the contract changes."""

from __future__ import annotations

import json
import re

import pytest

from harpy_msgs_py import contract
from harpy_msgs_py.model import config_dir

LAYOUT = json.loads((config_dir() / 'foxglove_layout.json').read_text())
PLOT_PATHS = [path['value'] for panel_id, panel in LAYOUT['configById'].items() if panel_id.startswith('Plot!')
              for path in panel['paths']]


def panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return panel_ids(node['first']) + panel_ids(node['second'])


def test_the_layout_places_every_configured_panel_once():
    placed = panel_ids(LAYOUT['layout'])
    assert sorted(placed) == sorted(LAYOUT['configById'])
    kinds = {panel_id.split('!')[0] for panel_id in placed}
    assert kinds == {'3D', 'Plot', 'DiagnosticSummary'}


def resolve(message_type: type, fields: str) -> object:
    """The value type at ``fields`` ('pose.pose.position.x', 'data[2]') of ``message_type``."""
    current: object = message_type
    for part in fields.split('.'):
        match = re.fullmatch(r'([a-z_0-9]+)(\[\d+\])?', part)
        assert match, part
        name, index = match.groups()
        types = current.get_fields_and_field_types()
        assert name in types, f'{current.__name__} has no field {name}'
        field_type = types[name]
        if index is not None:
            assert field_type.startswith('sequence<'), f'{name} is not a sequence'
            field_type = field_type[len('sequence<'):-1]
        if '/' in field_type:
            package, type_name = field_type.split('/')
            current = getattr(__import__(f'{package}.msg', fromlist=[type_name]), type_name)
        else:
            current = field_type
    return current


@pytest.mark.parametrize('path', PLOT_PATHS)
def test_every_plotted_path_is_a_contract_topic_field(path):
    topic_name, _, fields = path.partition('.')
    topic = contract.TOPICS_BY_NAME.get(topic_name)
    assert topic is not None, f'{topic_name} is not in the topic contract'
    assert resolve(topic.msg_type, fields) in ('double', 'float')


def test_3d_panels_show_the_markers_in_odom_and_world():
    panels = [panel for panel_id, panel in LAYOUT['configById'].items() if panel_id.startswith('3D!')]
    assert {panel['followTf'] for panel in panels} == {'odom', 'world'}
    for panel in panels:
        assert panel['topics'][contract.MARKERS.name]['visible']


def test_torque_plot_spans_the_model_torque_limits(model):
    torques = LAYOUT['configById']['Plot!harpy_torques']
    limit = float(model.torque_limits.max())
    assert (torques['minYValue'], torques['maxYValue']) == (-limit, limit)
    assert len(torques['paths']) == len(model.joint_limits)


def test_the_diagnostics_panel_reads_the_contract_topic():
    assert LAYOUT['configById']['DiagnosticSummary!harpy_diagnostics']['topicToRender'] == contract.DIAGNOSTICS.name
