"""The Harpy robot model: one loader for ``config/harpy.yaml`` into a frozen, validated description.

Units are SI; vectors are in ``base_link`` (x forward, y left, z up). Vectors in the file are for
the left leg; :class:`HarpyModel` gives both legs (right = left mirrored in y). No ROS imports.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from harpy_msgs_py.names import JOINT_NAMES

GRAVITY = 9.81
"""Gravitational acceleration, m/s^2 (the paper's g)."""

CONFIG_DIR_ENV = 'HARPY_CONFIG_DIR'

THRUST_FRAMES = ('world', 'body')
"""How the thrusters are mounted (``thrusters.frame`` in harpy.yaml): 'world', each force in any
direction (the combined thrust is kept vertical in the world, theta_T = 0, the paper's eqs. 11-12);
'body', fixed to the torso, each force along the torso's z axis only, pushing (theta_T = the torso
tilt, eq. 10)."""


class ModelConfigError(ValueError):
    """The robot model file is missing a key, has a wrong type or a non-physical value."""


def config_dir() -> Path:
    """Folder holding ``harpy.yaml`` and the node parameter files.

    Order: ``$HARPY_CONFIG_DIR``; the repository's ``config/`` (source or editable install);
    the ``share/harpy_msgs_py/config`` folder of an installed (colcon or pip) package.
    """
    if os.environ.get(CONFIG_DIR_ENV):
        return Path(os.environ[CONFIG_DIR_ENV])
    repo_config = Path(__file__).resolve().parents[3] / 'config'
    if (repo_config / 'harpy.yaml').is_file():
        return repo_config
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('harpy_msgs_py')) / 'config'
    except (ImportError, LookupError, ValueError):
        return repo_config


def default_model_path() -> Path:
    """Path of the robot model file ``harpy.yaml``."""
    return config_dir() / 'harpy.yaml'


@dataclass(frozen=True)
class JointLimits:
    """Limits of one actuated joint (rad, N m, rad/s)."""

    lower_rad: float
    upper_rad: float
    max_torque_nm: float
    max_velocity_rad_s: float


@dataclass(frozen=True)
class LinkMasses:
    """Link masses after scaling to the paper's total mass, kg (thruster..foot: each side)."""

    torso: float
    thruster: float
    hip: float
    femur: float
    tibia: float
    tarsus: float
    foot: float

    @property
    def total(self) -> float:
        """Whole-robot mass, kg."""
        return self.torso + 2.0 * (self.thruster + self.hip + self.femur + self.tibia
                                   + self.tarsus + self.foot)


@dataclass(frozen=True)
class HarpyModel:
    """Frozen description of Harpy. Arrays are read-only; index 0 is the left leg, 1 the right."""

    source: str
    masses: LinkMasses
    hip_frontal_offset: np.ndarray    # (2, 3) l1^B per leg, m
    hip_sagittal_offset: np.ndarray   # (2, 3) l2^P per leg, m
    femur_length: float               # l3, m
    tibia_length: float               # l4a, m
    tarsus_length: float              # l4b, m
    thruster_mount: np.ndarray        # (2, 3) l_t^B per thruster, m
    torso_box: np.ndarray             # (3,) full extents, m
    thruster_radius: float
    thruster_length: float
    hip_box: np.ndarray               # (3,)
    limb_radius: float
    foot_radius: float
    joint_limits: tuple[JointLimits, ...]   # in JOINT_NAMES order
    foot_friction: float
    ground_friction: float
    max_thrust_per_thruster: float    # N
    thrust_frame: str                 # one of THRUST_FRAMES
    thrust_slew_n_per_s: float        # largest rate of change of the commanded combined thrust, N/s (0: none)
    step_period: float                # s
    nominal_height: float             # z0, m
    footstep_rate_hz: float           # rate of footstep planning, Hz
    standing_base_height: float       # m
    standing_joint_positions: np.ndarray  # (6,) rad, JOINT_NAMES order

    @property
    def total_mass(self) -> float:
        """Whole-robot mass m, kg."""
        return self.masses.total

    @property
    def torque_limits(self) -> np.ndarray:
        """(6,) maximum joint torque magnitudes, N m."""
        return np.array([limit.max_torque_nm for limit in self.joint_limits])

    @property
    def position_lower(self) -> np.ndarray:
        """(6,) lower joint position limits, rad."""
        return np.array([limit.lower_rad for limit in self.joint_limits])

    @property
    def position_upper(self) -> np.ndarray:
        """(6,) upper joint position limits, rad."""
        return np.array([limit.upper_rad for limit in self.joint_limits])


def _read_only(values: Any) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


class _Reader:
    """Typed access to nested YAML keys; every error names the key and the file."""

    def __init__(self, data: dict, source: str) -> None:
        self._data = data
        self._source = source

    def fail(self, key: str, problem: str) -> ModelConfigError:
        return ModelConfigError(f'{self._source}: key "{key}": {problem}')

    def get(self, key: str) -> Any:
        node: Any = self._data
        for part in key.split('.'):
            if not isinstance(node, dict) or part not in node:
                raise self.fail(key, 'missing')
            node = node[part]
        return node

    def number(self, key: str, *, positive: bool = False, non_negative: bool = False) -> float:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f'expected a number, got {type(value).__name__} {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f'must be finite, got {value}')
        if positive and value <= 0.0:
            raise self.fail(key, f'must be > 0, got {value}')
        if non_negative and value < 0.0:
            raise self.fail(key, f'must be >= 0, got {value}')
        return value

    def vector(self, key: str, length: int, *, positive: bool = False) -> np.ndarray:
        value = self.get(key)
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(key, f'expected a list of {length} numbers, got {value!r}')
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)) \
                    or not math.isfinite(float(item)):
                raise self.fail(key, f'expected finite numbers, got {value!r}')
            if positive and float(item) <= 0.0:
                raise self.fail(key, f'every entry must be > 0, got {value!r}')
        return np.array(value, dtype=float)


def _mirror(left: np.ndarray) -> np.ndarray:
    """Stack a left-side vector with its right-side mirror image (y -> -y)."""
    right = left * np.array([1.0, -1.0, 1.0])
    return _read_only(np.vstack([left, right]))


def _read_yaml(model_path: Path) -> _Reader:
    """A reader of the model file's top-level mapping; ModelConfigError if unreadable or no mapping."""
    source = str(model_path)
    try:
        text = model_path.read_text()
    except OSError as error:
        raise ModelConfigError(f'{source}: cannot read robot model: {error.strerror}') from error
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ModelConfigError(f'{source}: not valid YAML: {error}') from error
    if not isinstance(data, dict):
        raise ModelConfigError(f'{source}: expected a mapping at the top level')
    return _Reader(data, source)


def _link_masses(reader: _Reader) -> LinkMasses:
    """Link masses, kg: the Drake model's masses scaled to the paper's total mass."""
    total = reader.number('mass.total_kg', positive=True)
    link_names = ('torso', 'thruster', 'hip', 'femur', 'tibia', 'tarsus', 'foot')
    drake = {name: reader.number(f'mass.drake_link_masses_kg.{name}', positive=True)
             for name in link_names}
    drake_total = drake['torso'] + 2.0 * sum(drake[name] for name in link_names[1:])
    scale = total / drake_total
    return LinkMasses(**{name: drake[name] * scale for name in link_names})


def _joint_limits(reader: _Reader) -> list[JointLimits]:
    """Limits of the six joints in JOINT_NAMES order; unknown joint names are an error."""
    joint_limits = []
    for name in JOINT_NAMES:
        prefix = f'joints.{name}'
        lower = reader.number(f'{prefix}.lower_rad')
        upper = reader.number(f'{prefix}.upper_rad')
        if lower >= upper:
            raise reader.fail(f'{prefix}.upper_rad', f'must exceed lower_rad ({lower}), got {upper}')
        joint_limits.append(JointLimits(
            lower_rad=lower, upper_rad=upper,
            max_torque_nm=reader.number(f'{prefix}.max_torque_nm', positive=True),
            max_velocity_rad_s=reader.number(f'{prefix}.max_velocity_rad_s', positive=True)))
    unknown = set(reader.get('joints')) - set(JOINT_NAMES)
    if unknown:
        raise reader.fail('joints', f'unknown joint names {sorted(unknown)}; expected {list(JOINT_NAMES)}')
    return joint_limits


def _standing_pose(reader: _Reader, joint_limits: list[JointLimits]) -> np.ndarray:
    """Standing joint positions (6,), rad: the left leg's from the file, the right leg mirrored
    (hip frontal angle negated); each within its joint's limits."""
    standing_leg = [reader.number('standing.hip_frontal_rad'),
                    reader.number('standing.hip_sagittal_rad'),
                    reader.number('standing.knee_rad')]
    standing = np.array(standing_leg + [-standing_leg[0]] + standing_leg[1:])
    for index, (value, limit) in enumerate(zip(standing, joint_limits)):
        if not limit.lower_rad <= value <= limit.upper_rad:
            raise reader.fail('standing', f'{JOINT_NAMES[index]} = {value} rad is outside its limits '
                                          f'[{limit.lower_rad}, {limit.upper_rad}]')
    return standing


def _thrust_frame(reader: _Reader) -> str:
    """``thrusters.frame``, one of THRUST_FRAMES; 'world' when the file has no such key."""
    try:
        frame = reader.get('thrusters.frame')
    except ModelConfigError:
        return THRUST_FRAMES[0]
    if frame not in THRUST_FRAMES:
        raise reader.fail('thrusters.frame', f'must be one of {list(THRUST_FRAMES)}, got {frame!r}')
    return frame


def _optional_number(reader: _Reader, key: str, default: float) -> float:
    """A non-negative number at ``key``, ``default`` when the file has no such key."""
    try:
        reader.get(key)
    except ModelConfigError:
        return default
    return reader.number(key, non_negative=True)


def with_thrust_frame(model: HarpyModel, frame: str | None) -> HarpyModel:
    """``model`` with its thrusters mounted per ``frame`` (one of THRUST_FRAMES; None or '' keeps the
    model's); ValueError for any other name."""
    if not frame:
        return model
    if frame not in THRUST_FRAMES:
        raise ValueError(f'thrust frame must be one of {list(THRUST_FRAMES)}, got {frame!r}')
    return replace(model, thrust_frame=frame)


def load_model(path: str | os.PathLike | None = None) -> HarpyModel:
    """Load and validate the robot model; raises :class:`ModelConfigError` naming key and file."""
    model_path = Path(path) if path is not None else default_model_path()
    source = str(model_path)
    reader = _read_yaml(model_path)
    masses = _link_masses(reader)
    joint_limits = _joint_limits(reader)
    standing = _standing_pose(reader, joint_limits)
    nominal_height = reader.number('gait.nominal_height_m', positive=True)
    return HarpyModel(
        source=source,
        masses=masses,
        hip_frontal_offset=_mirror(reader.vector('geometry.hip_frontal_offset_m', 3)),
        hip_sagittal_offset=_mirror(reader.vector('geometry.hip_sagittal_offset_m', 3)),
        femur_length=reader.number('geometry.femur_length_m', positive=True),
        tibia_length=reader.number('geometry.tibia_length_m', positive=True),
        tarsus_length=reader.number('geometry.tarsus_length_m', positive=True),
        thruster_mount=_mirror(reader.vector('geometry.thruster_mount_m', 3)),
        torso_box=_read_only(reader.vector('shapes.torso_box_m', 3, positive=True)),
        thruster_radius=reader.number('shapes.thruster_cylinder_m.radius', positive=True),
        thruster_length=reader.number('shapes.thruster_cylinder_m.length', positive=True),
        hip_box=_read_only(reader.vector('shapes.hip_box_m', 3, positive=True)),
        limb_radius=reader.number('shapes.limb_radius_m', positive=True),
        foot_radius=reader.number('shapes.foot_radius_m', positive=True),
        joint_limits=tuple(joint_limits),
        foot_friction=reader.number('friction.foot', positive=True),
        ground_friction=reader.number('friction.ground', positive=True),
        max_thrust_per_thruster=reader.number('thrusters.max_force_per_thruster_n', non_negative=True),
        thrust_frame=_thrust_frame(reader),
        thrust_slew_n_per_s=_optional_number(reader, 'thrusters.slew_rate_n_per_s', 0.0),
        step_period=reader.number('gait.step_period_s', positive=True),
        nominal_height=nominal_height,
        footstep_rate_hz=reader.number('gait.footstep_rate_hz', positive=True),
        standing_base_height=reader.number('standing.base_height_m', positive=True),
        standing_joint_positions=_read_only(standing),
    )


def box_inertia(mass: float, extents: np.ndarray) -> np.ndarray:
    """Principal inertia (3,) of a solid box about its centre, kg m^2."""
    x, y, z = extents
    return mass / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def cylinder_inertia(mass: float, radius: float, length: float) -> np.ndarray:
    """Principal inertia (3,) of a solid cylinder along z about its centre, kg m^2."""
    transverse = mass * (3.0 * radius * radius + length * length) / 12.0
    return np.array([transverse, transverse, 0.5 * mass * radius * radius])


def sphere_inertia(mass: float, radius: float) -> np.ndarray:
    """Principal inertia (3,) of a solid sphere about its centre, kg m^2."""
    return np.full(3, 0.4 * mass * radius * radius)
