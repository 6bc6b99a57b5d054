"""What the control loop publishes for people, bags and tools, after each tick's write.

Every topic keeps its contract name and type, so bags, plots, markers, ``harpy check-driver`` and the
ros2 CLI work as before. Each goes out at its ``publish.<name>_hz`` rate (0: never) through a
:class:`harpy_control.observation.TryPublish`, skipped and counted when it would end past the tick's
deadline; on a run's last tick every group goes out. /gait/stance_foot (latched) goes out whenever a step begins, /thrusters/combined_setpoint
(latched) whenever the thrust setpoint changes; both are small and not rate-gated. The sensors,
/clock, ground truth and contacts are published only with the simulator inside (``sim``).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from rclpy.node import Node

from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import stance_foot_to_msg, vector_to_msg
from harpy_msgs_py.names import BASE_FRAME, COM_FRAME, ODOM_FRAME, WORLD_FRAME
from harpy_msgs_py.params import ParamSpec
from harpy_msgs_py.spatial import rotation_matrix

from harpy_control.loop import TickResult
from harpy_control.observation import NO_DEADLINE, TryPublish

OBSERVATION_RATES: dict[str, tuple[float, str]] = {
    'clock': (100.0, '/clock (sim inside only); node clocks on sim time step at this rate'),
    'sensors': (100.0, '/joint_states and /imu/data (sim inside only)'),
    'estimate': (100.0, '/state_estimate/odom and /state_estimate/com'),
    'footstep': (250.0, '/planner/footstep (at most once per plan)'),
    'planner_tools': (100.0, '/planner/capture_point and /planner/control_effort'),
    'commands': (100.0, '/joint_commands and /thrusters/command as observation (sim or fake bus inside)'),
    'ground_truth': (100.0, '/sim/ground_truth/odom and /sim/contacts/* (sim inside only)'),
}
"""Default rate of each observation group, Hz, and what it covers."""


def rate_specs() -> tuple[ParamSpec, ...]:
    return tuple(ParamSpec(f'publish.{name}_hz', rate, f'{what}, Hz (0 = not published; at or above '
                           'the control rate: every tick)', minimum=0.0, maximum=100_000.0, read_only=True)
                 for name, (rate, what) in OBSERVATION_RATES.items())


def odometry_covariances(covariance: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose and twist covariances (36,) of the Odometry message from the filter's (6, 6): position
    (odom) and linear velocity (base_link, as the twist is, so rotated by R^T . R); orientation and
    angular rates are the IMU's and stay 0 (not estimated)."""
    pose = np.zeros((6, 6))
    pose[:3, :3] = covariance[:3, :3]
    twist = np.zeros((6, 6))
    twist[:3, :3] = rotation.T @ covariance[3:6, 3:6] @ rotation
    return pose.reshape(-1), twist.reshape(-1)


class Observers:
    """The observation publishers of a control node (see the module docstring)."""

    def __init__(self, node: Node, rates: dict[str, float], sim_inside: bool, commands_observed: bool) -> None:
        self.gates = {name: TryPublish(rate) for name, rate in rates.items() if rate > 0.0}
        pub = {topic.name: topic.publisher(node) for topic in (
            contract.STATE_ESTIMATE, contract.COM_ESTIMATE, contract.FOOTSTEP, contract.CAPTURE_POINT,
            contract.CONTROL_EFFORT, contract.HORIZONTAL_THRUST, contract.STANCE_FOOT, contract.THRUST_SETPOINT)}
        if sim_inside:
            pub.update({topic.name: topic.publisher(node) for topic in (
                contract.CLOCK, contract.JOINT_STATES, contract.IMU, contract.GROUND_TRUTH,
                contract.CONTACT_LEFT, contract.CONTACT_RIGHT)})
        if commands_observed:
            pub.update({topic.name: topic.publisher(node) for topic in (
                contract.JOINT_COMMANDS, contract.THRUSTER_COMMAND)})
        self._pub = pub
        self._sim_inside, self._commands_observed = sim_inside, commands_observed
        self._setpoint: float | None = None
        self._clock = node.get_clock

    @property
    def skipped(self) -> dict[str, int]:
        return {name: gate.skipped for name, gate in self.gates.items()}

    def publish_setpoint(self, thrust_n: float) -> None:
        """Latch the combined thrust setpoint (z, world, N) when it changed."""
        if thrust_n == self._setpoint:
            return
        self._setpoint = thrust_n
        stamp = self._clock().now().nanoseconds
        self._pub[contract.THRUST_SETPOINT.name].publish(vector_to_msg(stamp, WORLD_FRAME,
                                                                       np.array([0.0, 0.0, thrust_n])))

    def publish_world(self, world: Any) -> None:
        """The world's observations now (its start, before the first tick)."""
        self._publish_world(world, self._sender(world.time_ns, NO_DEADLINE))

    def publish_com(self, com) -> None:
        """The whole-body CoM estimate now, for an outside planner that plans on it."""
        self._pub[contract.COM_ESTIMATE.name].publish(wire.encode_odometry(com, ODOM_FRAME, COM_FRAME))

    def publish_tick(self, tick: TickResult, world: Any = None, deadline_s: float = NO_DEADLINE,
                     com_sent: bool = False, final: bool = False) -> None:
        """The observations of one tick; ``world`` is the HarpyWorld inside (after its step), or None;
        ``com_sent``: the CoM estimate already went out for an outside planner; ``final``: the run's
        last tick, on which every group goes out whatever its rate (a bag then ends at the end)."""
        output, stamp = tick.output, tick.frame.stamp_ns
        send = self._sender(stamp, deadline_s, final)
        pub = self._pub
        if output.new_stance:
            pub[contract.STANCE_FOOT.name].publish(stance_foot_to_msg(output.command.stance))
        self.publish_setpoint(output.command.thrust_setpoint_n)
        if self._sim_inside and world is not None:
            self._publish_world(world, self._sender(world.time_ns, deadline_s, final))
        if output.base is not None:
            send('estimate', lambda: self._publish_estimate(output, with_com=not com_sent))
            if output.outside_plan_due and not com_sent:
                self.publish_com(output.com)
        plan = output.plan
        if plan is not None:
            send('footstep', lambda: pub[contract.FOOTSTEP.name].publish(wire.encode_footstep(plan.footstep)))
            send('planner_tools', lambda: self._publish_plan_tools(plan, stamp))
        if self._commands_observed:
            send('commands', lambda: self._publish_commands(output.command))

    def _sender(self, stamp_ns: int, deadline_s: float,
                final: bool = False) -> Callable[[str, Callable[[], None]], None]:
        gates = self.gates

        def send(group: str, action: Callable[[], None]) -> None:
            gate = gates.get(group)
            if gate is not None and (gate.due(stamp_ns) or final):
                gate.publish(action, deadline_s)
        return send

    def _publish_world(self, world: Any, send: Callable[[str, Callable[[], None]], None]) -> None:
        """Sensors, clock and tool-only ground truth of the tick the world stepped to."""
        pub = self._pub
        stamp = world.time_ns
        send('clock', lambda: pub[contract.CLOCK.name].publish(wire.encode_clock(stamp)))
        send('sensors', lambda: (pub[contract.IMU.name].publish(wire.encode_imu(world.imu())),
                                 pub[contract.JOINT_STATES.name].publish(wire.encode_joint_state(world.joint_states()))))
        send('ground_truth', lambda: self._publish_truth(world))

    def _publish_truth(self, world: Any) -> None:
        pub = self._pub
        pub[contract.GROUND_TRUTH.name].publish(wire.encode_odometry(world.ground_truth(), WORLD_FRAME, BASE_FRAME))
        for topic, contact in zip((contract.CONTACT_LEFT, contract.CONTACT_RIGHT), world.contact_forces()):
            pub[topic.name].publish(wire.encode_contact(contact, WORLD_FRAME))

    def _publish_estimate(self, output, with_com: bool) -> None:
        pub = self._pub
        covariance = output.covariance
        if covariance is not None:
            pose, twist = odometry_covariances(covariance, rotation_matrix(output.base.orientation))
            odom = wire.encode_odometry(output.base, ODOM_FRAME, BASE_FRAME, pose, twist)
        else:
            odom = wire.encode_odometry(output.base, ODOM_FRAME, BASE_FRAME)
        pub[contract.STATE_ESTIMATE.name].publish(odom)
        if with_com and not output.outside_plan_due:
            self.publish_com(output.com)

    def _publish_plan_tools(self, plan, stamp_ns: int) -> None:
        pub = self._pub
        pub[contract.CAPTURE_POINT.name].publish(wire.encode_point_stamped(stamp_ns, ODOM_FRAME, plan.capture_point))
        effort = (plan.control_effort[0], plan.control_effort[1], 0.0)
        pub[contract.CONTROL_EFFORT.name].publish(wire.encode_vector3_stamped(stamp_ns, ODOM_FRAME, effort))

    def _publish_commands(self, command) -> None:
        pub = self._pub
        pub[contract.JOINT_COMMANDS.name].publish(wire.encode_joint_command(command.joint_command))
        pub[contract.THRUSTER_COMMAND.name].publish(wire.encode_thruster_command(command.thrusters))
