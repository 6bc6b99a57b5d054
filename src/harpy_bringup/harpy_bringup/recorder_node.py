"""The MCAP recorder node ``harpy_recorder``: raw subscriptions -> :class:`BagWriter`.

Every topic is subscribed with ``raw=True`` (no deserialisation: the CDR bytes go to the bag as they
arrive) using the publishers' QoS from :mod:`harpy_msgs_py.contract` with a deep reliable history, so
lockstep runs drop nothing. A topic that is not in the contract is subscribed once it appears in the
graph, with its discovered type and a QoS adapted to its publishers' offers (as rosbag2 does).

No executor serves the subscriptions: they belong to a second node, ``harpy_recorder_inputs``, that
is never spun (it gets the recorder's arguments, so remaps apply to both), and a steady timer takes
every delivered message each ``drain_period_s`` (the take rclpy's executors do, without their
per-message dispatch), in the order they were received (the middleware's reception timestamps), and
writes them. The subscriptions' ``queue_depth`` must hold what arrives in one period.

Log and publish times are the recorder's: with ``use_sim_time``, the latest /clock received before
the message (read straight from the raw /clock bytes when /clock is recorded, else the node clock
when the message is taken; messages that arrive before the first /clock are logged at it); without,
wall time of reception.

The bag is finished on :meth:`RecorderNode.finalize` or node destruction, which first writes every
message already delivered to the subscriptions; until then, every ``flush_period_s`` (wall time)
the chunk in progress is written out, so a killed recorder loses at most that much.

Cost (bench/bench_recorder.py, 2 cores): about 4 us per message in the bag writer. Served by the
graph's EventsExecutor, one callback per message, recording every topic of the lockstep graph
(13 messages per 500 Hz tick) added about 15-28 % wall time, the same as a recorder whose callback
did nothing: the cost was DDS delivery and dispatch. Taking in batches drops the dispatch.
"""

from __future__ import annotations

import importlib
import struct
import sys
import time
from datetime import datetime, timezone
from typing import Any, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from harpy_bringup.bag_writer import (COMPRESSIONS, DEFAULT_CHUNK_SIZE, DURATION_INFINITE, BagError,
                                      BagWriter, qos_profile_dict)
from harpy_bringup.unspun_inputs import inputs_node, served_by_no_executor, take_delivered
from harpy_msgs_py.contract import ALL_TOPICS, CLOCK, TOPICS_BY_NAME, type_name_of
from harpy_msgs_py.names import RECORDER_NODE
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, ParameterConfigError, declare_parameters


def _topic_list_problem(value: Any) -> str | None:
    names = list(value)
    if not names:
        return 'topics must name at least one topic'
    bad = [name for name in names if not isinstance(name, str) or not name.startswith('/')]
    if bad:
        return f'topics must be absolute topic names, got {bad}'
    return None


PARAMS = (
    ParamSpec('output', '', 'Bag directory to create (must not exist or be empty); '
              "'' = harpy_bag_<UTC date-time> in the working directory", read_only=True),
    ParamSpec('topics', [topic.name for topic in ALL_TOPICS],
              'Topics to record (default: every topic of the contract)', check=_topic_list_problem,
              read_only=True),
    ParamSpec('compression', 'zstd', 'MCAP chunk compression', choices=tuple(COMPRESSIONS),
              read_only=True),
    ParamSpec('chunk_size', DEFAULT_CHUNK_SIZE, 'Uncompressed chunk size, bytes',
              minimum=1024, maximum=64 * 1024 * 1024, read_only=True),
    ParamSpec('flush_period_s', 1.0, 'Wall-clock period of writing out the chunk in progress, s '
              '(bounds what a crash loses); 0 = only when a chunk is full',
              minimum=0.0, maximum=3600.0, read_only=True),
    ParamSpec('queue_depth', 1000, 'History depth of every recording subscription, messages '
              '(must hold what one topic receives in drain_period_s)',
              minimum=1, maximum=100000, read_only=True),
    ParamSpec('drain_period_s', 0.01, 'Steady-clock period of taking the delivered messages and '
              'writing them, s', minimum=0.001, maximum=1.0, read_only=True),
)

_DISCOVERY_PERIOD_S = 0.2
INPUTS_NODE = f'{RECORDER_NODE}_inputs'
"""The node of the recording subscriptions (never spun)."""


def _duration_dict(duration: Duration) -> dict[str, int]:
    """rclpy Duration -> rosbag2 {sec, nsec}; zero (unset) and infinite map to infinite."""
    nanoseconds = duration.nanoseconds
    if nanoseconds <= 0 or nanoseconds >= 2 ** 63 - 1:
        return dict(DURATION_INFINITE)
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def _policy_name(policy: Any) -> str:
    return policy.name.lower()


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile in rosbag2's (version 9) metadata form."""
    return qos_profile_dict(
        history=_policy_name(qos.history), depth=qos.depth,
        reliability=_policy_name(qos.reliability), durability=_policy_name(qos.durability),
        deadline=_duration_dict(qos.deadline), lifespan=_duration_dict(qos.lifespan),
        liveliness=_policy_name(qos.liveliness),
        liveliness_lease_duration=_duration_dict(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


CLOCK_TOPIC = CLOCK.name


def clock_message_ns(data: bytes) -> int:
    """Time in a raw CDR rosgraph_msgs/Clock message, ns (4-byte encapsulation header, then
    int32 sec and uint32 nanosec in the byte order the header names)."""
    little_endian = data[1] & 1
    sec, nanosec = struct.unpack_from('<iI' if little_endian else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def message_class(type_name: str) -> type:
    """The generated message class of ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class RecorderNode(Node):
    """Records topics into a rosbag2 MCAP bag. ``node_kwargs`` go to :class:`rclpy.node.Node`
    (e.g. ``context``, ``parameter_overrides``)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(RECORDER_NODE, **node_kwargs)
        self._params = declare_parameters(self, PARAMS)
        output = self._params['output'] or datetime.now(timezone.utc).strftime(
            'harpy_bag_%Y_%m_%d-%H_%M_%S')
        try:
            self._writer: BagWriter | None = BagWriter(
                output, compression=self._params['compression'],
                chunk_size=self._params['chunk_size'],
                custom_data={'recorder': RECORDER_NODE})
        except BagError as error:
            raise ParameterConfigError(f'{RECORDER_NODE}: output: {error}') from error
        self.bag_path = self._writer.path
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._pending: list[str] = []
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._clock_in_bag = CLOCK_TOPIC in self._params['topics']
        self._sim_now_ns = 0
        self._held: list[tuple[str, bytes]] = []  # arrived before sim time started
        self._inputs_node = inputs_node(self, INPUTS_NODE, node_kwargs.get('cli_args'))
        self.write_errors = 0  # messages that could not be written (e.g. disk full): logged, not raised
        for name in dict.fromkeys(self._params['topics']):
            topic = TOPICS_BY_NAME.get(name)
            if topic is None:
                self._pending.append(name)
            else:
                self._record(name, topic.msg_type, topic.subscription_qos, [qos_to_dict(topic.qos)])
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = (self.create_timer(_DISCOVERY_PERIOD_S, self._discover, clock=steady)
                                 if self._pending else None)
        period = self._params['flush_period_s']
        self._flush_timer = self.create_timer(period, self._flush, clock=steady) if period > 0 else None
        self._drain_timer = self.create_timer(self._params['drain_period_s'], self.drain, clock=steady)
        self.get_logger().info(
            f'recording {len(self._subscriptions_by_topic)} topics to {self.bag_path}'
            + (f', waiting for {self._pending}' if self._pending else ''))

    @property
    def recording(self) -> bool:
        """True until the bag has been finalised."""
        return self._writer is not None

    @property
    def recorded_topics(self) -> tuple[str, ...]:
        """Topics subscribed so far."""
        return tuple(self._subscriptions_by_topic)

    def matched_publishers(self) -> dict[str, int]:
        """Publishers matched per recorded topic: in lockstep, wait until every topic that will be
        published shows at least one before the first tick, so nothing is missed at the start."""
        return {name: subscription.get_publisher_count()
                for name, subscription in self._subscriptions_by_topic.items()}

    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        if self._writer is None:
            return {}
        return {name: self._writer.count(name) for name in self._writer.topics}

    def _record(self, name: str, msg_type: type, qos: QoSProfile,
                offered: Sequence[dict[str, Any]]) -> None:
        assert self._writer is not None
        self._writer.add_topic(name, type_name_of(msg_type), offered)
        request = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=max(qos.depth, self._params['queue_depth']),
                             reliability=qos.reliability, durability=qos.durability)
        self._subscriptions_by_topic[name] = self._inputs_node.create_subscription(
            msg_type, name, served_by_no_executor, request, raw=True)

    def _log_time_ns(self, received_ns: int) -> int | None:
        """Log time of a message received at wall time ``received_ns`` (0: unknown, now); None
        while sim time has not started."""
        if not self._sim_time:
            return received_ns or time.time_ns()
        now = self._sim_now_ns if self._clock_in_bag else self.get_clock().now().nanoseconds
        return now if now > 0 else None

    def _on_clock(self, data: bytes, received_ns: int) -> None:
        try:
            self._sim_now_ns = clock_message_ns(data)
        except (struct.error, IndexError):
            self.get_logger().warning(f'ignoring a malformed /clock message ({len(data)} bytes)')
        self._on_message(CLOCK_TOPIC, data, received_ns)

    def _on_message(self, topic: str, data: bytes, received_ns: int) -> None:
        now = self._log_time_ns(received_ns)
        if now is None:
            self._held.append((topic, data))
            return
        if self._held:
            self._release_held(now)
        self._write(topic, data, now)

    def _release_held(self, log_time_ns: int) -> None:
        """Write the messages that arrived before the first /clock, at ``log_time_ns``."""
        held, self._held = self._held, []
        for topic, data in held:
            self._write(topic, data, log_time_ns)

    def _write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        assert self._writer is not None
        try:
            self._writer.write(topic, data, log_time_ns)
        except (OSError, BagError) as error:
            self.write_errors += 1
            if self.write_errors == 1 or self.write_errors % 1000 == 0:
                self.get_logger().error(f'{self.write_errors} message(s) not written to '
                                        f'{self.bag_path}: {error}')

    def drain(self) -> int:
        """Take every message delivered to the subscriptions and write it, in the order received;
        return how many. (Run by the drain timer and by :meth:`finalize`.)"""
        if self._writer is None:
            return 0
        arrived = take_delivered(self._subscriptions_by_topic.items())
        for received_ns, name, data in arrived:
            if name == CLOCK_TOPIC:
                self._on_clock(data, received_ns)
            else:
                self._on_message(name, data, received_ns)
        return len(arrived)

    def _discover(self) -> None:
        """Subscribe pending (non-contract) topics once a publisher shows up."""
        if self._writer is None or not self._pending:
            return
        types = dict(self.get_topic_names_and_types())
        for name in list(self._pending):
            publishers = self.get_publishers_info_by_topic(name)
            if name not in types or not publishers:
                continue
            type_name = types[name][0]
            try:
                msg_type = message_class(type_name)
            except (ImportError, AttributeError, ValueError) as error:
                self.get_logger().error(f'cannot record {name}: type {type_name}: {error}')
                self._pending.remove(name)
                continue
            offers = [info.qos_profile for info in publishers]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
            request = QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE if reliable
                else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                else DurabilityPolicy.VOLATILE, liveliness=LivelinessPolicy.AUTOMATIC)
            self._record(name, msg_type, request, [qos_to_dict(q) for q in offers])
            self._pending.remove(name)
            self.get_logger().info(f'recording {name} ({type_name})')
        if not self._pending and self._discovery_timer is not None:
            self._discovery_timer.cancel()

    def _flush(self) -> None:
        if self._writer is None:
            return
        try:
            self._writer.flush()
        except (OSError, BagError) as error:
            self.get_logger().error(f'cannot write out {self.bag_path}: {error}')

    def finalize(self) -> None:
        """Write what has been delivered (:meth:`drain`), then stop recording and finish the bag
        (summary, footer, final metadata.yaml). Idempotent."""
        if self._writer is None:
            return
        drained = self.drain()
        if self._held:
            self._release_held(self._log_time_ns(0) or 0)
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except (OSError, BagError) as error:
            self._report(f'bag {writer.path} could not be finished ({error}); `harpy bag recover` '
                         'rebuilds what was written', error=True)
        for subscription in self._subscriptions_by_topic.values():
            self._inputs_node.destroy_subscription(subscription)
        for timer in (self._flush_timer, self._discovery_timer, self._drain_timer):
            if timer is not None:
                self.destroy_timer(timer)
        message = (f'bag {writer.path}: {writer.message_count} messages on {len(writer.topics)} '
                   f'topics ({drained} taken at shutdown)')
        if self.write_errors:
            message += f'; {self.write_errors} messages could not be written'
        self._report(message, error=bool(self.write_errors))

    def _report(self, message: str, error: bool = False) -> None:
        """Log ``message``, or print it once the context is shut down (at exit)."""
        # Two call sites: rclpy refuses one call site logging at two severities.
        if self.context.ok() and error:
            self.get_logger().error(message)
        elif self.context.ok():
            self.get_logger().info(message)
        else:
            print(f'[{RECORDER_NODE}] {message}', file=sys.stderr)

    def destroy_node(self) -> None:
        self.finalize()
        self._inputs_node.destroy_node()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point: ``harpy-recorder --ros-args -p output:=DIR``."""
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
