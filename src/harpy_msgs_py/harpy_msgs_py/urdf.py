"""URDF of Harpy generated from the robot model (``config/harpy.yaml``); no ROS imports.

This is the one robot description: :class:`~harpy_sim_node.world.HarpyWorld` loads it into PyBullet,
``harpy urdf`` writes it to a file, and the marker node publishes it on /robot_description.

Links (primitive shapes, inertias of those shapes with the model's masses): ``base_link`` (torso box,
origin at its centre = its CoM), per side ``<side>_thruster`` (cylinder, origin at the thruster force
point l_t^B, fixed joint ``<side>_thruster_mount``), ``<side>_hip``, ``<side>_femur``,
``<side>_tibia``, ``<side>_tarsus`` and ``<side>_foot`` (sphere, fixed joint ``<side>_foot_fixed``).
Joints: the six actuated ones of :data:`~harpy_msgs_py.names.JOINT_NAMES` (hip frontal about x, hip
sagittal about y, knee about -y, with the model's position, torque and velocity limits) and the
passive tarsus joint ``<side>_tarsus`` (about -y). The tarsus is geared to the knee (tarsus angle =
-knee angle: the paper's parallel linkage, eq. 2); URDF cannot hold that constraint, so the tarsus
joint carries ``<mimic joint="<side>_knee" multiplier="-1"/>`` for viewers and kinematics tools,
and the simulation adds the gear constraint itself. Only the torso, thrusters and feet have
collision shapes (the feet are the only intended ground contacts). Units: m, kg, kg m^2, rad, N m,
rad/s.
"""

from __future__ import annotations

import math

from harpy_msgs_py.model import HarpyModel, box_inertia, cylinder_inertia, sphere_inertia
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES, LEGS

ROBOT_NAME = 'harpy'
TARSUS_MULTIPLIER = -1.0
"""Tarsus angle per knee angle of the parallel linkage (the tarsus keeps the femur's orientation)."""

_MATERIALS = {'body': '0.55 0.6 0.65 1', 'leg': '0.85 0.45 0.1 1', 'thruster': '0.2 0.3 0.8 1',
              'foot': '0.15 0.15 0.15 1'}
"""Viewer colours (rgba) per part; physics ignores them."""


def _vec(values) -> str:
    return ' '.join(f'{float(v):.9g}' for v in values)


def _inertial(mass: float, com, inertia) -> str:
    ixx, iyy, izz = inertia
    return (f'<inertial><origin xyz="{_vec(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
            f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>'
            f'</inertial>')


def _shape(geometry: str, origin, material: str, rpy=(0.0, 0.0, 0.0), collide: bool = False) -> str:
    origin_tag = f'<origin xyz="{_vec(origin)}" rpy="{_vec(rpy)}"/>'
    text = (f'<visual>{origin_tag}<geometry>{geometry}</geometry>'
            f'<material name="{material}"/></visual>')
    if collide:
        text += f'<collision>{origin_tag}<geometry>{geometry}</geometry></collision>'
    return text


def _link(name: str, mass: float, com, inertia, shapes: str) -> str:
    return f'<link name="{name}">{_inertial(mass, com, inertia)}{shapes}</link>'


def _joint(name: str, kind: str, parent: str, child: str, origin, axis=None, limits=None,
           mimic: str | None = None) -> str:
    text = (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_vec(origin)}" rpy="0 0 0"/>')
    if axis is not None:
        text += f'<axis xyz="{_vec(axis)}"/>'
    if limits is not None:
        text += (f'<limit lower="{limits.lower_rad:.9g}" upper="{limits.upper_rad:.9g}" '
                 f'effort="{limits.max_torque_nm:.9g}" velocity="{limits.max_velocity_rad_s:.9g}"/>')
    if mimic is not None:
        text += f'<mimic joint="{mimic}" multiplier="{TARSUS_MULTIPLIER:g}" offset="0"/>'
    return text + '<dynamics damping="0" friction="0"/></joint>'


def harpy_urdf(model: HarpyModel) -> str:
    """URDF text of Harpy from the robot model (see the module docstring)."""
    m = model.masses
    r = model.limb_radius
    parts = ['<?xml version="1.0"?>', f'<robot name="{ROBOT_NAME}">']
    parts += [f'<material name="{name}"><color rgba="{rgba}"/></material>'
              for name, rgba in _MATERIALS.items()]
    parts.append(_link(BASE_FRAME, m.torso, (0, 0, 0), box_inertia(m.torso, model.torso_box),
                       _shape(f'<box size="{_vec(model.torso_box)}"/>', (0, 0, 0), 'body',
                              collide=True)))
    cylinder_along_x = (0.0, math.pi / 2.0, 0.0)
    for i, side in enumerate(LEGS):
        thruster = f'{side}_thruster'
        parts.append(_link(thruster, m.thruster, (0, 0, 0),
                           cylinder_inertia(m.thruster, model.thruster_radius, model.thruster_length),
                           _shape(f'<cylinder radius="{model.thruster_radius:.9g}" '
                                  f'length="{model.thruster_length:.9g}"/>', (0, 0, 0), 'thruster',
                                  collide=True)))
        parts.append(_joint(f'{thruster}_mount', 'fixed', BASE_FRAME, thruster,
                            model.thruster_mount[i]))

        l2 = model.hip_sagittal_offset[i]
        l3, l4a, l4b = model.femur_length, model.tibia_length, model.tarsus_length
        limits = model.joint_limits[3 * i:3 * i + 3]
        hip_com = 0.5 * l2
        parts.append(_link(f'{side}_hip', m.hip, hip_com, box_inertia(m.hip, model.hip_box),
                           _shape(f'<box size="{_vec(model.hip_box)}"/>', hip_com, 'leg')))
        parts.append(_joint(JOINT_NAMES[3 * i], 'revolute', BASE_FRAME, f'{side}_hip',
                            model.hip_frontal_offset[i], (1, 0, 0), limits[0]))

        femur_inertia = cylinder_inertia(m.femur, r, l3)
        parts.append(_link(f'{side}_femur', m.femur, (0, 0, -l3 / 2), femur_inertia,
                           _shape(f'<cylinder radius="{r:.9g}" length="{l3:.9g}"/>', (0, 0, -l3 / 2),
                                  'leg')))
        parts.append(_joint(JOINT_NAMES[3 * i + 1], 'revolute', f'{side}_hip', f'{side}_femur',
                            l2, (0, 1, 0), limits[1]))

        # The tibia points along -x in its zero configuration: cylinder inertia with the axis along x.
        transverse, _, axial = cylinder_inertia(m.tibia, r, l4a)
        parts.append(_link(f'{side}_tibia', m.tibia, (-l4a / 2, 0, 0), (axial, transverse, transverse),
                           _shape(f'<cylinder radius="{r:.9g}" length="{l4a:.9g}"/>',
                                  (-l4a / 2, 0, 0), 'leg', cylinder_along_x)))
        parts.append(_joint(JOINT_NAMES[3 * i + 2], 'revolute', f'{side}_femur', f'{side}_tibia',
                            (0, 0, -l3), (0, -1, 0), limits[2]))

        parts.append(_link(f'{side}_tarsus', m.tarsus, (0, 0, -l4b / 2),
                           cylinder_inertia(m.tarsus, r, l4b),
                           _shape(f'<cylinder radius="{r:.9g}" length="{l4b:.9g}"/>',
                                  (0, 0, -l4b / 2), 'leg')))
        parts.append(_joint(f'{side}_tarsus', 'continuous', f'{side}_tibia', f'{side}_tarsus',
                            (-l4a, 0, 0), (0, -1, 0), mimic=JOINT_NAMES[3 * i + 2]))

        parts.append(_link(f'{side}_foot', m.foot, (0, 0, 0), sphere_inertia(m.foot, model.foot_radius),
                           _shape(f'<sphere radius="{model.foot_radius:.9g}"/>', (0, 0, 0), 'foot',
                                  collide=True)))
        parts.append(_joint(f'{side}_foot_fixed', 'fixed', f'{side}_tarsus', f'{side}_foot',
                            (0, 0, -l4b)))
    parts.append('</robot>')
    return '\n'.join(parts) + '\n'
