"""HarpyWorld: the PyBullet simulation of Harpy, built from ``config/harpy.yaml`` (no ROS imports).

The model is the URDF of :mod:`harpy_msgs_py.urdf` (primitive shapes only). Frames: ``world`` (z
up, origin at the robot's start; the ground is the plane z = 0, or the slope of
:class:`harpy_msgs_py.terrain.SlopeTerrain` built by :mod:`harpy_sim_node.ground`) and ``base_link`` (torso centre, which is also the torso's centre of
mass, so PyBullet's base pose is the base_link pose). Each leg is the chain torso -P(x)- hip -H(y)-
femur -K(-y)- tibia -T(-y)- tarsus - foot; the passive tarsus joint T is geared to the knee (tarsus
angle = -knee angle), which realises the paper's parallel linkage: the tarsus keeps the femur
frame's orientation, so the foot relative to the knee is l4^K = [-l4a cos(phi_k), 0, -(l4b + l4a
sin(phi_k))] in the femur frame (eq. 2).

One :meth:`HarpyWorld.step` is one control period: the commanded joint torques and thruster forces
are clamped and re-applied on every physics substep (PyBullet clears them after each
``stepSimulation``). Sensors are read once per control period.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from harpy_msgs_py.finite import finite_array
from harpy_msgs_py.model import GRAVITY, HarpyModel
from harpy_msgs_py.names import JOINT_NAMES, LEGS, NUM_JOINTS
from harpy_msgs_py.samples import BaseState, ContactWrench, ImuSample, JointStateSample
from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.terrain import SlopeTerrain
from harpy_msgs_py.urdf import harpy_urdf

from harpy_sim_node.bullet import pybullet
from harpy_sim_node.ground import build_ground
from harpy_sim_node.pushes import Push
from harpy_sim_node.sensor_noise import SensorNoise, draw_noise

NS_PER_S = 1_000_000_000
_GEAR_MAX_FORCE = 1.0e4
"""N m; the gear constraint must never give way (joint torques are at most tens of N m)."""


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings. ``physics_rate_hz`` must be an integer multiple of ``control_rate_hz``.

    ``gravity`` (m/s^2, along -z of the world) is a parameter so that tests can suspend the robot in
    zero gravity. The ground (:class:`harpy_msgs_py.terrain.SlopeTerrain`): ``slope_deg`` deg
    (|.| < 60, 0 = flat), uphill along ``slope_heading_deg`` deg from +x about +z, and
    ``slope_start_m`` m of flat run-up before the slope (None: the robot starts on the slope).
    """

    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    gui: bool = False
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0
    pushes: tuple[Push, ...] = ()
    gravity: float = GRAVITY
    slope_deg: float = 0.0
    slope_heading_deg: float = 0.0
    slope_start_m: float | None = None

    @property
    def terrain(self) -> SlopeTerrain:
        """The ground's geometry; ValueError for an out-of-range slope."""
        return SlopeTerrain(self.slope_deg, self.slope_heading_deg, self.slope_start_m)


def _seconds_to_ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


class HarpyWorld:
    """PyBullet world with Harpy standing on the ground of ``config.terrain`` (module docstring)."""

    def __init__(self, model: HarpyModel, config: SimConfig = SimConfig()) -> None:
        self.model = model
        self.config = config
        self.terrain = config.terrain
        self._set_rates(config)
        self._gravity_world = (0.0, 0.0, -config.gravity)
        self._torque_limits = model.torque_limits.tolist()
        self._max_thrust = model.max_thrust_per_thruster
        self._mounts = [tuple(mount) for mount in model.thruster_mount.tolist()]
        self._body_fixed_thrust = model.thrust_frame == 'body'
        self._set_noise(config.noise)
        self._pb = pybullet
        self.client_id = pybullet.connect(pybullet.GUI if config.gui else pybullet.DIRECT)
        self._closed = False
        self._build_ground()
        self._load_robot()
        self._configure_joints()
        self.reset()

    def _set_rates(self, config: SimConfig) -> None:
        """Control and physics periods (ns): the physics rate must be an integer multiple of the
        control rate."""
        ratio = config.physics_rate_hz / config.control_rate_hz
        if config.control_rate_hz <= 0 or ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f'physics_rate_hz ({config.physics_rate_hz}) must be a positive integer '
                             f'multiple of control_rate_hz ({config.control_rate_hz})')
        self.substeps = int(round(ratio))
        self.control_period_ns = _seconds_to_ns(1.0 / config.control_rate_hz)
        self.physics_period_ns = self.control_period_ns // self.substeps
        if self.physics_period_ns * self.substeps != self.control_period_ns:
            raise ValueError(f'control period {self.control_period_ns} ns is not an integer number of '
                             f'{self.substeps} physics steps')
        self._dt_control = self.control_period_ns / NS_PER_S

    def _set_noise(self, noise: SensorNoise) -> None:
        self._gyro_bias = np.array(noise.gyro_bias, dtype=float)
        self._accel_bias = np.array(noise.accel_bias, dtype=float)
        if self._gyro_bias.shape != (3,) or self._accel_bias.shape != (3,):
            raise ValueError('gyro_bias and accel_bias need 3 values each')
        self._noisy = any((noise.gyro_std, noise.accel_std, noise.encoder_std,
                           noise.encoder_velocity_std, *noise.gyro_bias, *noise.accel_bias))
        self._gyro_noise = np.zeros(3)
        self._accel_noise = np.zeros(3)

    def _build_ground(self) -> None:
        """Gravity, time step and the ground body of the terrain."""
        cid = self.client_id
        pybullet.setGravity(0.0, 0.0, -self.config.gravity, physicsClientId=cid)
        pybullet.setTimeStep(self.physics_period_ns / NS_PER_S, physicsClientId=cid)
        pybullet.setPhysicsEngineParameter(numSubSteps=0, physicsClientId=cid)
        self.ground_id = build_ground(pybullet, cid, self.terrain, self.model.ground_friction)

    def _load_robot(self) -> None:
        """Load the URDF; look up joint and link indices and the link masses."""
        cid = self.client_id
        with tempfile.NamedTemporaryFile('w', suffix='.urdf', prefix='harpy_', delete=False) as file:
            file.write(harpy_urdf(self.model))
            urdf_path = file.name
        try:
            self.robot_id = pybullet.loadURDF(urdf_path, basePosition=(0, 0, 1),
                                              flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                                              physicsClientId=cid)
        finally:
            os.unlink(urdf_path)

        self._link_by_name: dict[str, int] = {'base_link': -1}
        joint_by_name: dict[str, int] = {}
        self.num_links = pybullet.getNumJoints(self.robot_id, physicsClientId=cid)
        for index in range(self.num_links):
            info = pybullet.getJointInfo(self.robot_id, index, physicsClientId=cid)
            joint_by_name[info[1].decode()] = index
            self._link_by_name[info[12].decode()] = index
        self._joint_indices = [joint_by_name[name] for name in JOINT_NAMES]
        self._knee_indices = [joint_by_name[f'{side}_knee'] for side in LEGS]
        self._tarsus_indices = [joint_by_name[f'{side}_tarsus'] for side in LEGS]
        self._foot_links = [self._link_by_name[f'{side}_foot'] for side in LEGS]
        self._link_masses = np.array(
            [pybullet.getDynamicsInfo(self.robot_id, link, physicsClientId=cid)[0]
             for link in range(-1, self.num_links)])
        weights = self._link_masses / self._link_masses.sum()
        self._mass_weights = (float(weights[0]), weights[1:])

    def _configure_joints(self) -> None:
        """No damping, foot friction, default motors off, and the knee-tarsus gear of the parallel
        linkage."""
        cid = self.client_id
        for link in range(-1, self.num_links):
            pybullet.changeDynamics(self.robot_id, link, linearDamping=0.0, angularDamping=0.0,
                                    jointDamping=0.0, physicsClientId=cid)
        for link in self._foot_links:
            pybullet.changeDynamics(self.robot_id, link, lateralFriction=self.model.foot_friction,
                                    physicsClientId=cid)
        # Default velocity motors act on every joint, passive ones included: switch them all off.
        movable = [i for i in range(self.num_links)
                   if pybullet.getJointInfo(self.robot_id, i, physicsClientId=cid)[2]
                   != pybullet.JOINT_FIXED]
        pybullet.setJointMotorControlArray(self.robot_id, movable, pybullet.VELOCITY_CONTROL,
                                           forces=[0.0] * len(movable), physicsClientId=cid)
        # Parallel linkage: velocity(knee) + ratio * velocity(tarsus) = 0 with ratio 1, i.e. the
        # tarsus turns back by the knee angle and keeps the femur frame's orientation.
        for knee, tarsus in zip(self._knee_indices, self._tarsus_indices):
            gear = pybullet.createConstraint(self.robot_id, knee, self.robot_id, tarsus,
                                             pybullet.JOINT_GEAR, (0, 1, 0), (0, 0, 0), (0, 0, 0),
                                             physicsClientId=cid)
            pybullet.changeConstraint(gear, gearRatio=1.0, maxForce=_GEAR_MAX_FORCE, erp=0.2,
                                      physicsClientId=cid)

    # ------------------------------------------------------------------------------------------
    # life cycle

    def reset(self) -> None:
        """Standing pose from the model (``standing.*``), torso upright at x = y = 0, at rest, moved
        vertically until the first foot sphere touches the ground under it (the other one touches
        too when the uphill direction is +x or -x, the feet then being at one height); sim time 0;
        pushes, commands and the noise generator restart."""
        pb, cid, robot = self._pb, self.client_id, self.robot_id
        pb.resetBasePositionAndOrientation(robot, (0, 0, self.model.standing_base_height),
                                           (0, 0, 0, 1), physicsClientId=cid)
        pb.resetBaseVelocity(robot, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
        for index, angle in zip(self._joint_indices, self.model.standing_joint_positions):
            pb.resetJointState(robot, index, float(angle), 0.0, physicsClientId=cid)
        for leg, tarsus in enumerate(self._tarsus_indices):
            knee_angle = self.model.standing_joint_positions[3 * leg + 2]
            pb.resetJointState(robot, tarsus, -float(knee_angle), 0.0, physicsClientId=cid)
        drop = min(self.terrain.sphere_drop(state[0], self.model.foot_radius) for state in pb.getLinkStates(
            robot, self._foot_links, computeForwardKinematics=1, physicsClientId=cid))
        height = self.model.standing_base_height - drop
        pb.resetBasePositionAndOrientation(robot, (0, 0, height), (0, 0, 0, 1), physicsClientId=cid)

        self._step_count = 0
        self._rng = np.random.default_rng(self.config.seed)
        self._pushes = [(_seconds_to_ns(p.start_s), _seconds_to_ns(p.duration_s),
                         tuple(float(f) for f in p.force_world)) for p in self.config.pushes]
        self._applied_torques = np.zeros(NUM_JOINTS)
        self._applied_thrust_rows = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        self._contacts_solved = False
        self._read_state(previous_velocity=np.zeros(3))

    def place_base(self, position: np.ndarray, orientation_xyzw: np.ndarray = (0, 0, 0, 1)) -> None:
        """Move the base to ``position`` (world, m) and ``orientation`` keeping the joint angles; all
        velocities become zero (the IMU then reads a body at rest). For tests and scenarios."""
        pb, cid, robot = self._pb, self.client_id, self.robot_id
        pb.resetBasePositionAndOrientation(robot, tuple(map(float, position)),
                                           tuple(map(float, orientation_xyzw)), physicsClientId=cid)
        pb.resetBaseVelocity(robot, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
        for index in list(self._joint_indices) + list(self._tarsus_indices):
            angle = pb.getJointState(robot, index, physicsClientId=cid)[0]
            pb.resetJointState(robot, index, angle, 0.0, physicsClientId=cid)
        self._contacts_solved = False
        self._read_state(previous_velocity=np.zeros(3))

    def set_joint_positions(self, joint_positions: np.ndarray) -> None:
        """Set the six joint angles (rad, JOINT_NAMES order; the tarsi follow as the linkage demands)
        with all joint velocities zero; the base stays where it is. For tests and scenarios."""
        q = np.asarray(joint_positions, dtype=float)
        if q.shape != (NUM_JOINTS,):
            raise ValueError(f'joint_positions must have shape ({NUM_JOINTS},), got {q.shape}')
        finite_array('joint_positions', q)
        pb, cid, robot = self._pb, self.client_id, self.robot_id
        for index, angle in zip(self._joint_indices, q.tolist()):
            pb.resetJointState(robot, index, angle, 0.0, physicsClientId=cid)
        for leg, tarsus in enumerate(self._tarsus_indices):
            pb.resetJointState(robot, tarsus, -float(q[3 * leg + 2]), 0.0, physicsClientId=cid)
        self._contacts_solved = False
        self._read_state(previous_velocity=self._linear_velocity)

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if not self._closed:
            self._pb.disconnect(physicsClientId=self.client_id)
            self._closed = True

    def __enter__(self) -> HarpyWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------
    # stepping

    def step(self, joint_torques: np.ndarray, thruster_forces: np.ndarray) -> None:
        """Advance one control period.

        ``joint_torques`` (6,) N m in JOINT_NAMES order, clamped to the model's torque limits;
        ``thruster_forces`` (2, 3) N in base_link (rows left, right), applied at the thruster mounts,
        each clamped to ``max_thrust_per_thruster`` in norm. With the model's ``thrust_frame`` 'body'
        (thrusters fixed to the torso) only each row's base_link z part acts, and only pushing:
        [0, 0, min(max(f_z, 0), limit)]. Both are re-applied on every physics substep. Non-finite or wrongly shaped input raises ValueError and is never applied.
        """
        torques = np.asarray(joint_torques, dtype=float)
        thrust = np.asarray(thruster_forces, dtype=float)
        if torques.shape != (NUM_JOINTS,):
            raise ValueError(f'joint_torques must have shape ({NUM_JOINTS},), got {torques.shape}')
        if thrust.shape != (2, 3):
            raise ValueError(f'thruster_forces must have shape (2, 3), got {thrust.shape}')
        finite_array('joint_torques', torques)
        finite_array('thruster_forces', thrust)
        torque_list = [min(max(torque, -limit), limit)
                       for torque, limit in zip(torques.tolist(), self._torque_limits)]
        thrust_rows = thrust.tolist()
        if self._body_fixed_thrust:
            thrust_rows = [[0.0, 0.0, max(row[2], 0.0)] for row in thrust_rows]
        for row_index, row in enumerate(thrust_rows):
            norm = math.sqrt(row[0] * row[0] + row[1] * row[1] + row[2] * row[2])
            if norm > self._max_thrust:
                thrust_rows[row_index] = [value * self._max_thrust / norm for value in row]
        self._applied_torques = np.array(torque_list)
        self._applied_thrust_rows = thrust_rows

        pb, cid, robot = self._pb, self.client_id, self.robot_id
        thrusting = [(row, mount) for row, mount in zip(thrust_rows, self._mounts) if any(row)]
        previous_velocity = self._linear_velocity
        start_ns = self.time_ns
        joints, torque_mode, link_frame = self._joint_indices, pb.TORQUE_CONTROL, pb.LINK_FRAME
        for sub in range(self.substeps):
            pb.setJointMotorControlArray(robot, joints, torque_mode, forces=torque_list,
                                         physicsClientId=cid)
            for row, mount in thrusting:
                # Base link, LINK_FRAME: force and point in base_link (relative to its CoM = origin).
                pb.applyExternalForce(robot, -1, row, mount, link_frame, physicsClientId=cid)
            if self._pushes:
                push = self._push_force(start_ns + sub * self.physics_period_ns)
                if push is not None:
                    centre = pb.getBasePositionAndOrientation(robot, physicsClientId=cid)[0]
                    pb.applyExternalForce(robot, -1, push, centre, pb.WORLD_FRAME,
                                          physicsClientId=cid)
            pb.stepSimulation(physicsClientId=cid)
        self._step_count += 1
        self._contacts_solved = True
        self._read_state(previous_velocity=previous_velocity)

    def push(self, force_world: np.ndarray, duration_s: float) -> None:
        """Push the torso centre with ``force_world`` (N, world frame) for ``duration_s`` seconds of sim
        time, starting with the next step."""
        force = np.asarray(force_world, dtype=float)
        if force.shape != (3,):
            raise ValueError(f'push force must have shape (3,), got {force.shape}')
        finite_array('push force', force)
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f'push duration must be a positive number of seconds, got {duration_s}')
        self._pushes.append((self.time_ns, _seconds_to_ns(duration_s), tuple(force.tolist())))

    @property
    def pushes(self) -> tuple[Push, ...]:
        """Every push of this run, scripted and one-off (start and duration in sim seconds)."""
        return tuple(Push(start / NS_PER_S, force, duration / NS_PER_S)
                     for start, duration, force in self._pushes)

    def _push_force(self, t_ns: int) -> tuple[float, float, float] | None:
        total = None
        for start, duration, force in self._pushes:
            if start <= t_ns < start + duration:
                total = force if total is None else tuple(a + b for a, b in zip(total, force))
        return total

    # ------------------------------------------------------------------------------------------
    # sensors (read once per control period)

    def _read_state(self, previous_velocity: np.ndarray) -> None:
        """Read the base and joint state after a step or pose change (``previous_velocity``: the base
        velocity one control period earlier, world, m/s) and draw the sensor noise of this tick.
        The 3-vector arithmetic runs on floats (a numpy call per 3-vector costs more than the sum)."""
        pb, cid, robot = self._pb, self.client_id, self.robot_id
        position, orientation = pb.getBasePositionAndOrientation(robot, physicsClientId=cid)
        linear, angular = pb.getBaseVelocity(robot, physicsClientId=cid)
        self._position = np.array(position)
        self._orientation = np.array(orientation)
        self._linear_velocity = np.array(linear)
        rotation = pb.getMatrixFromQuaternion(orientation)              # R row by row
        self._angular_velocity_body = np.array(_rotate_back(rotation, angular))
        dt = self._dt_control
        acceleration = [(now - before) / dt for now, before in zip(linear, previous_velocity.tolist())]
        self._proper_acceleration = np.array(_rotate_back(
            rotation, [a - g for a, g in zip(acceleration, self._gravity_world)]))
        states = pb.getJointStates(robot, self._joint_indices, physicsClientId=cid)
        self._joint_position = np.array([s[0] for s in states])
        self._joint_velocity = np.array([s[1] for s in states])
        self._cache: dict[str, object] = {}
        if self._noisy:
            noise, rng = self.config.noise, self._rng
            self._noisy_position = self._joint_position + draw_noise(rng, noise.encoder_std, NUM_JOINTS)
            self._noisy_velocity = (self._joint_velocity
                                    + draw_noise(rng, noise.encoder_velocity_std, NUM_JOINTS))
            self._gyro_noise = self._gyro_bias + draw_noise(rng, noise.gyro_std, 3)
            self._accel_noise = self._accel_bias + draw_noise(rng, noise.accel_std, 3)
        else:
            self._noisy_position = self._joint_position
            self._noisy_velocity = self._joint_velocity

    @property
    def time_ns(self) -> int:
        """Sim time of the current state, integer ns."""
        return self._step_count * self.control_period_ns

    @property
    def applied_torques(self) -> np.ndarray:
        """(6,) joint torques of the last step after clamping, N m."""
        return self._applied_torques.copy()

    @property
    def applied_thrust(self) -> np.ndarray:
        """(2, 3) thruster forces of the last step after clamping, N in base_link."""
        return np.array(self._applied_thrust_rows)

    def joint_states(self) -> JointStateSample:
        """Encoders (with noise if configured): position rad, velocity rad/s; effort = applied torque."""
        return JointStateSample(stamp_ns=self.time_ns, position=self._noisy_position.copy(),
                                velocity=self._noisy_velocity.copy(),
                                effort=self._applied_torques.copy())

    def imu(self) -> ImuSample:
        """Torso IMU at the base_link origin: orientation (world), angular velocity in base_link,
        proper linear acceleration R^T (a - g) in base_link (+g along body z at rest), where a is
        the base velocity change over the last control period."""
        return ImuSample(stamp_ns=self.time_ns, orientation=self._orientation.copy(),
                         angular_velocity=self._angular_velocity_body + self._gyro_noise,
                         linear_acceleration=self._proper_acceleration + self._accel_noise)

    def ground_truth(self) -> BaseState:
        """True base_link pose and twist: position, orientation, linear velocity in world; angular
        velocity in base_link."""
        return BaseState(stamp_ns=self.time_ns, position=self._position.copy(),
                         orientation=self._orientation.copy(),
                         linear_velocity=self._linear_velocity.copy(),
                         angular_velocity=self._angular_velocity_body.copy())

    def true_joint_positions(self) -> np.ndarray:
        """(6,) joint angles without sensor noise, rad."""
        return self._joint_position.copy()

    def _link_states(self) -> list:
        if 'links' not in self._cache:
            self._cache['links'] = self._pb.getLinkStates(
                self.robot_id, list(range(self.num_links)), computeLinkVelocity=1,
                computeForwardKinematics=1, physicsClientId=self.client_id)
        return self._cache['links']

    def whole_body_com(self) -> tuple[np.ndarray, np.ndarray]:
        """Whole-body centre of mass position m and velocity m/s, world frame (ground truth)."""
        if 'com' not in self._cache:
            states = self._link_states()
            positions = np.array([s[0] for s in states])
            velocities = np.array([s[6] for s in states])
            base_weight, weights = self._mass_weights
            self._cache['com'] = (base_weight * self._position + weights @ positions,
                                  base_weight * self._linear_velocity + weights @ velocities)
        com, velocity = self._cache['com']
        return com.copy(), velocity.copy()

    def angular_momentum(self) -> np.ndarray:
        """Whole-body angular momentum about the whole-body CoM, world frame, kg m^2/s."""
        pb, cid, robot = self._pb, self.client_id, self.robot_id
        com, com_velocity = self.whole_body_com()
        states = self._link_states()
        _, angular = pb.getBaseVelocity(robot, physicsClientId=cid)
        rows = [(self._position, self._orientation, self._linear_velocity, np.array(angular))]
        rows += [(np.array(s[0]), np.array(s[1]), np.array(s[6]), np.array(s[7])) for s in states]
        total = np.zeros(3)
        for link, (position, orientation, velocity, omega) in zip(range(-1, self.num_links), rows):
            info = pb.getDynamicsInfo(robot, link, physicsClientId=cid)
            rotation = rotation_matrix(orientation)
            inertia_world = rotation @ np.diag(info[2]) @ rotation.T
            total += info[0] * np.cross(position - com, velocity - com_velocity) + inertia_world @ omega
        return total

    def contact_forces(self) -> tuple[ContactWrench, ContactWrench]:
        """Ground contact force on the left and right foot, N, world frame (zero in the air).

        Zero also right after :meth:`reset` or a pose change, until the first step solves the
        contacts of the new pose."""
        if 'contacts' not in self._cache and not self._contacts_solved:
            self._cache['contacts'] = [np.zeros(3), np.zeros(3)]
        if 'contacts' not in self._cache:
            totals = {link: [0.0, 0.0, 0.0] for link in self._foot_links}
            for point in self._pb.getContactPoints(self.robot_id, self.ground_id,
                                                   physicsClientId=self.client_id):
                total = totals.get(point[3])
                if total is None:
                    continue   # torso or thruster touching the ground: not a foot contact
                # Normal on B (the ground) points towards A (the foot); the two friction forces
                # act on A along the reported friction directions.
                normal, f1, d1, f2, d2 = point[9], point[10], point[11], point[12], point[13]
                for axis in range(3):
                    total[axis] += normal * point[7][axis] + f1 * d1[axis] + f2 * d2[axis]
            self._cache['contacts'] = [np.array(totals[link]) for link in self._foot_links]
        left, right = self._cache['contacts']
        return (ContactWrench(self.time_ns, left.copy()), ContactWrench(self.time_ns, right.copy()))

    def foot_positions(self) -> np.ndarray:
        """(2, 3) centres of the foot spheres (end of each tarsus), world frame, m."""
        if 'links' in self._cache:
            states = self._cache['links']
            return np.array([states[link][4] for link in self._foot_links])
        if 'feet' not in self._cache:
            self._cache['feet'] = np.array([state[4] for state in self._pb.getLinkStates(
                self.robot_id, self._foot_links, computeForwardKinematics=1,
                physicsClientId=self.client_id)])
        return self._cache['feet'].copy()

    def link_index(self, name: str) -> int:
        """PyBullet link index of a URDF link (``base_link`` is -1), e.g. ``left_tibia``."""
        try:
            return self._link_by_name[name]
        except KeyError:
            raise KeyError(f'no link {name!r}; links are {sorted(self._link_by_name)}') from None


def _rotate_back(rotation_rows: Sequence[float], vector: Sequence[float]) -> list[float]:
    """R^T v for R given row by row (9 floats, as ``getMatrixFromQuaternion`` returns it) and a
    3-vector v: a world vector in base_link."""
    r, (x, y, z) = rotation_rows, vector
    return [x * r[0] + y * r[3] + z * r[6], x * r[1] + y * r[4] + z * r[7], x * r[2] + y * r[5] + z * r[8]]

