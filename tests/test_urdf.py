"""The URDF of harpy_msgs_py.urdf against PyBullet, the paper and the model file.

Expectations: the paper's total mass (4.5 kg) and joint layout (hip frontal about x, hip sagittal and
knee about y), the limits as written in config/harpy.yaml (read here with plain YAML, not the model
loader), and the robot HarpyWorld actually simulates (joint by joint, link by link).
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pybullet
import pytest
import yaml

from harpy_msgs_py.model import default_model_path
from harpy_msgs_py.names import JOINT_NAMES
from harpy_msgs_py.urdf import TARSUS_MULTIPLIER, harpy_urdf
from harpy_sim_node.world import HarpyWorld, SimConfig

PAPER_TOTAL_MASS_KG = 4.5
HARPY = str(Path(sys.executable).parent / 'harpy')


@pytest.fixture(scope='module')
def urdf_file(tmp_path_factory) -> Path:
    """The URDF as `harpy urdf -o FILE` writes it (the console script, as a user runs it)."""
    path = tmp_path_factory.mktemp('urdf') / 'harpy.urdf'
    completed = subprocess.run([HARPY, 'urdf', '-o', str(path)], capture_output=True, text=True, timeout=60)
    assert completed.returncode == 0, completed.stderr
    return path


@pytest.fixture(scope='module')
def loaded(urdf_file):
    """(client, body) of the URDF loaded into a fresh DIRECT PyBullet client."""
    client = pybullet.connect(pybullet.DIRECT)
    body = pybullet.loadURDF(str(urdf_file), flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                             physicsClientId=client)
    yield client, body
    pybullet.disconnect(physicsClientId=client)


def joints_of(client: int, body: int) -> dict[str, tuple]:
    infos = [pybullet.getJointInfo(body, index, physicsClientId=client)
             for index in range(pybullet.getNumJoints(body, physicsClientId=client))]
    return {info[1].decode(): info for info in infos}


def masses_of(client: int, body: int) -> dict[str, tuple[float, tuple]]:
    """Mass and local inertia diagonal per link name (base_link included)."""
    names = {-1: pybullet.getBodyInfo(body, physicsClientId=client)[0].decode()}
    names.update({index: info[12].decode() for index, info in
                  enumerate(joints_of(client, body).values())})
    return {name: pybullet.getDynamicsInfo(body, link, physicsClientId=client)[:3:2]
            for link, name in names.items()}


def test_pybullet_loads_it_with_the_papers_total_mass(loaded):
    client, body = loaded
    total = sum(mass for mass, _ in masses_of(client, body).values())
    # The URDF writes 9 significant digits per link mass: 15 links round to well within 1e-6 kg.
    assert total == pytest.approx(PAPER_TOTAL_MASS_KG, abs=1e-6)


def test_joint_names_axes_and_limits_are_the_papers_and_the_model_files(loaded):
    client, body = loaded
    joints = joints_of(client, body)
    file = yaml.safe_load(default_model_path().read_text())['joints']
    # The paper's layout: P about x, H and K about y (the knee's sign is the model's convention).
    paper_axes = {'hip_frontal': (1, 0, 0), 'hip_sagittal': (0, 1, 0), 'knee': (0, -1, 0)}
    for name in JOINT_NAMES:
        info = joints[name]
        assert info[2] == pybullet.JOINT_REVOLUTE, name
        np.testing.assert_allclose(info[13], paper_axes[name.split('_', 1)[1]], err_msg=name)
        assert (info[8], info[9]) == (file[name]['lower_rad'], file[name]['upper_rad'])
        assert info[10] == file[name]['max_torque_nm']
        assert info[11] == file[name]['max_velocity_rad_s']
    for side in ('left', 'right'):
        assert joints[f'{side}_tarsus'][2] == pybullet.JOINT_REVOLUTE   # passive, unlimited
        assert joints[f'{side}_thruster_mount'][2] == pybullet.JOINT_FIXED
        assert joints[f'{side}_foot_fixed'][2] == pybullet.JOINT_FIXED


def test_it_is_the_robot_harpy_world_simulates(loaded, model):
    client, body = loaded
    world = HarpyWorld(model, SimConfig())
    try:
        ours, theirs = joints_of(client, body), joints_of(world.client_id, world.robot_id)
        assert list(ours) == list(theirs)
        for name, info in ours.items():
            other = theirs[name]
            # type, limits, effort, velocity, child link, axis, parent frame, parent index
            assert info[2] == other[2] and info[8:13] == other[8:13] and info[16] == other[16], name
            np.testing.assert_allclose(info[13], other[13], err_msg=name)
            np.testing.assert_allclose(info[14], other[14], err_msg=name)
        ours_masses, their_masses = masses_of(client, body), masses_of(world.client_id, world.robot_id)
        assert list(ours_masses) == list(their_masses)
        for link, (mass, inertia) in ours_masses.items():
            assert mass == their_masses[link][0], link
            np.testing.assert_allclose(inertia, their_masses[link][1], err_msg=link)
    finally:
        world.close()


def test_the_tarsus_mimic_is_the_linkage_the_simulation_enforces(urdf_file, model):
    # The URDF says tarsus = multiplier x knee; HarpyWorld's gear constraint realises the linkage.
    # Drive the knees with torque in zero gravity and read both joint angles from PyBullet.
    root = ElementTree.parse(urdf_file).getroot()
    for side in ('left', 'right'):
        mimic = root.find(f"joint[@name='{side}_tarsus']/mimic")
        assert mimic is not None
        assert mimic.get('joint') == f'{side}_knee'
        assert float(mimic.get('multiplier')) == TARSUS_MULTIPLIER == -1.0
    world = HarpyWorld(model, SimConfig(gravity=0.0))
    try:
        world.place_base(np.array([0.0, 0.0, 2.0]))
        torques = np.zeros(6)
        torques[[2, 5]] = (0.5, -0.4)
        for _ in range(100):
            world.step(torques, np.zeros((2, 3)))
        cid, robot = world.client_id, world.robot_id
        for side in ('left', 'right'):
            knee = pybullet.getJointState(robot, world.link_index(f'{side}_tibia'), physicsClientId=cid)[0]
            tarsus = pybullet.getJointState(robot, world.link_index(f'{side}_tarsus'), physicsClientId=cid)[0]
            start = model.standing_joint_positions[2]
            assert abs(knee - start) > 0.05                      # the knee did move
            assert tarsus == pytest.approx(TARSUS_MULTIPLIER * knee, abs=1e-4)
    finally:
        world.close()


def test_harpy_urdf_prints_the_description_and_reports_a_bad_path(tmp_path):
    from harpy_msgs_py.model import load_model
    shown = subprocess.run([HARPY, 'urdf'], capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0
    assert shown.stdout == harpy_urdf(load_model())
    ElementTree.fromstring(shown.stdout)   # well-formed XML
    bad = subprocess.run([HARPY, 'urdf', '-o', str(tmp_path / 'missing' / 'harpy.urdf')],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and 'harpy: error' in bad.stderr
