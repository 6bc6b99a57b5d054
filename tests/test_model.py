"""The robot model loader: facts from the paper and the Drake model, and clear errors for bad files."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from harpy_msgs_py.model import (ModelConfigError, box_inertia, cylinder_inertia, default_model_path,
                                 load_model, sphere_inertia)
from harpy_msgs_py.names import JOINT_NAMES


def test_masses_are_scaled_to_the_papers_total(model):
    # The paper: 4.5 kg. The Drake link masses add up to 4.9 kg and keep their proportions.
    assert model.total_mass == pytest.approx(4.5, abs=1e-12)
    assert model.masses.torso / model.masses.thruster == pytest.approx(2.3 / 0.36)


def test_right_leg_mirrors_the_left(model):
    np.testing.assert_allclose(model.hip_frontal_offset[1], model.hip_frontal_offset[0] * [1, -1, 1])
    np.testing.assert_allclose(model.thruster_mount[1], [-0.028, -0.20, 0.16])
    assert model.hip_frontal_offset[0][1] == pytest.approx(0.10)
    assert model.hip_sagittal_offset[0][0] == pytest.approx(0.0655)


def test_model_is_frozen(model):
    with pytest.raises(Exception):
        model.femur_length = 1.0
    with pytest.raises(ValueError):
        model.thruster_mount[0, 0] = 1.0


def test_limits_follow_joint_order(model):
    assert len(model.joint_limits) == len(JOINT_NAMES)
    assert np.all(model.position_lower < model.position_upper)
    assert np.all(model.torque_limits > 0)


def test_default_thrust_can_exceed_the_weight(model):
    # Design: 25 N per thruster, so the combined maximum (50 N) is above m g (44 N) and the VLIP
    # guard on thrust >= m g matters.
    assert 2 * model.max_thrust_per_thruster > model.total_mass * 9.81


def test_primitive_inertias_match_textbook_forms():
    # Solid box about its centre: m (b^2 + c^2) / 12; cylinder: m (3 r^2 + h^2) / 12 and m r^2 / 2;
    # sphere: 2 m r^2 / 5.
    np.testing.assert_allclose(box_inertia(12.0, np.array([1.0, 2.0, 3.0])), [13.0, 10.0, 5.0])
    np.testing.assert_allclose(cylinder_inertia(12.0, 1.0, 2.0), [7.0, 7.0, 6.0])
    np.testing.assert_allclose(sphere_inertia(5.0, 1.0), [2.0, 2.0, 2.0])


def _write_variant(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(default_model_path().read_text())
    edit(data)
    path = tmp_path / 'harpy.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('edit, key, problem', [
    (lambda d: d['mass'].pop('total_kg'), 'mass.total_kg', 'missing'),
    (lambda d: d['mass']['drake_link_masses_kg'].update(femur=-0.2), 'mass.drake_link_masses_kg.femur', '> 0'),
    (lambda d: d['geometry'].update(femur_length_m=0.0), 'geometry.femur_length_m', '> 0'),
    (lambda d: d['geometry'].update(femur_length_m='long'), 'geometry.femur_length_m', 'expected a number'),
    (lambda d: d['geometry'].update(thruster_mount_m=[0.0, 0.2]), 'geometry.thruster_mount_m', 'list of 3'),
    (lambda d: d['joints']['left_knee'].update(lower_rad=2.0), 'joints.left_knee.upper_rad', 'exceed'),
    (lambda d: d['joints'].pop('right_knee'), 'joints.right_knee.lower_rad', 'missing'),
    (lambda d: d['joints'].update(tail={}), 'joints', 'unknown joint names'),
    (lambda d: d['friction'].update(foot=float('nan')), 'friction.foot', 'finite'),
    (lambda d: d['standing'].update(knee_rad=3.0), 'standing', 'outside its limits'),
])
def test_bad_model_files_name_the_key_and_the_file(tmp_path, edit, key, problem):
    path = _write_variant(tmp_path, edit)
    with pytest.raises(ModelConfigError) as error:
        load_model(path)
    message = str(error.value)
    assert str(path) in message and f'"{key}"' in message and problem in message


def test_unreadable_or_non_yaml_files_are_clear_errors(tmp_path):
    with pytest.raises(ModelConfigError, match='cannot read'):
        load_model(tmp_path / 'absent.yaml')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('mass: [unclosed')
    with pytest.raises(ModelConfigError, match='not valid YAML'):
        load_model(broken)
    listing = tmp_path / 'list.yaml'
    listing.write_text('- 1\n- 2\n')
    with pytest.raises(ModelConfigError, match='mapping'):
        load_model(listing)
