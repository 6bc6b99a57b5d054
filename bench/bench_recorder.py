"""Recorder cost: BagWriter per-message write time; the recorder's effect on a lockstep-style
ping-pong loop over DDS (two nodes in one process, both executors) with the recorder in the same
executor or in its own process; bag reading/plotting time for a 20 s graph-sized bag. Prints a
table and writes bench/results/recorder.json."""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from harpy_bringup.bag_tools import bag_info, plot_bag, read_bag  # noqa: E402
from harpy_bringup.bag_writer import BagWriter  # noqa: E402
from harpy_bringup.recorder_node import RecorderNode  # noqa: E402
from harpy_msgs_py import contract  # noqa: E402
from harpy_msgs_py.names import JOINT_NAMES  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'recorder.json'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types


def header(index: int, frame: str):
    sec, nanosec = divmod(index * 2_000_000, 1_000_000_000)
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                                    frame_id=frame)


def joint_state_cdr(index: int) -> bytes:
    msg = T['sensor_msgs/msg/JointState'](header=header(index, ''), name=list(JOINT_NAMES),
                                          position=np.full(6, 0.1), velocity=np.full(6, 0.2),
                                          effort=np.full(6, 0.01 * index))
    return bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def odometry_cdr(index: int, frame: str) -> bytes:
    v3, q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
    msg = T['nav_msgs/msg/Odometry'](
        header=header(index, frame), child_frame_id='base_link',
        pose=T['geometry_msgs/msg/PoseWithCovariance'](
            pose=T['geometry_msgs/msg/Pose'](position=T['geometry_msgs/msg/Point'](
                x=0.001 * index, y=0.0, z=0.5), orientation=q(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36)),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](
            twist=T['geometry_msgs/msg/Twist'](linear=v3(x=0.1, y=0.0, z=0.0),
                                               angular=v3(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))
    return bytes(TYPESTORE.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))


def bench_writer(tmp: Path) -> list[dict]:
    rows = []
    payloads = {'JointState': joint_state_cdr(1), 'Odometry': odometry_cdr(1, 'odom')}
    types = {'JointState': 'sensor_msgs/msg/JointState', 'Odometry': 'nav_msgs/msg/Odometry'}
    for compression in ('zstd', 'lz4', 'none'):
        for name, data in payloads.items():
            count = 20000
            with BagWriter(tmp / f'w_{compression}_{name}', compression=compression) as writer:
                writer.add_topic('/t', types[name])
                start = time.perf_counter()
                for i in range(count):
                    writer.write('/t', data, i)
                elapsed = time.perf_counter() - start
            size = (tmp / f'w_{compression}_{name}' / f'w_{compression}_{name}_0.mcap').stat().st_size
            rows.append({'case': f'write {name} ({len(data)} B) {compression}',
                         'us_per_msg': 1e6 * elapsed / count,
                         'compression_ratio': count * len(data) / size})
    return rows


def ping_pong(executor_class, record: str, tmp: Path, seconds: float = 3.0) -> float:
    """Round trips/s of /joint_states -> /joint_commands -> next /joint_states in one process;
    ``record``: '' (no recorder), 'in-process' (same executor) or 'subprocess' (harpy-recorder)."""
    context = Context()
    rclpy.init(context=context)
    process = None
    try:
        sim, controller = Node('bench_sim', context=context), Node('bench_ctrl', context=context)
        executor = executor_class(context=context)
        nodes = [sim, controller]
        if record == 'subprocess':
            process = subprocess.Popen(
                [str(Path(sys.executable).with_name('harpy-recorder')), '--ros-args', '-p',
                 f'output:={tmp / ("pp_sub_" + executor_class.__name__)}',
                 '-p', 'topics:=[/joint_states, /joint_commands]'],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        elif record:
            nodes.append(RecorderNode(context=context, parameter_overrides=[
                Parameter('output', value=str(tmp / f'pp_{executor_class.__name__}')),
                Parameter('topics', value=['/joint_states', '/joint_commands'])]))
        for node in nodes:
            executor.add_node(node)
        state_pub = sim.create_publisher(JointState, '/joint_states', contract.JOINT_STATES.qos)
        command_pub = controller.create_publisher(JointState, '/joint_commands',
                                                  contract.JOINT_COMMANDS.qos)
        msg = JointState()
        msg.name = list(JOINT_NAMES)
        msg.position = msg.velocity = msg.effort = [0.0] * 6
        trips = [0]
        controller.create_subscription(JointState, '/joint_states', command_pub.publish,
                                       contract.JOINT_STATES.qos)

        def next_tick(_):
            trips[0] += 1
            state_pub.publish(msg)

        sim.create_subscription(JointState, '/joint_commands', next_tick, contract.JOINT_COMMANDS.qos)
        want = 2 if record else 1
        deadline = time.monotonic() + 10
        while (state_pub.get_subscription_count() < want or command_pub.get_subscription_count() < want) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        state_pub.publish(msg)
        start = time.monotonic()
        trips[0] = 0
        while time.monotonic() - start < seconds:
            executor.spin_once(timeout_sec=0.1)
        rate = trips[0] / (time.monotonic() - start)
        for node in nodes:
            node.destroy_node()
        executor.shutdown()
        return rate
    finally:
        context.try_shutdown()
        if process is not None:
            process.send_signal(signal.SIGINT)
            process.wait(timeout=30)


def bench_reading(tmp: Path) -> list[dict]:
    """A 20 s bag at 500 Hz: joint states, joint commands, two odometries (4 x 10,000 messages)."""
    path = tmp / 'graph_sized'
    with BagWriter(path) as writer:
        for topic in ('/joint_states', '/joint_commands'):
            writer.add_topic(topic, 'sensor_msgs/msg/JointState')
        for topic in ('/state_estimate/odom', '/sim/ground_truth/odom'):
            writer.add_topic(topic, 'nav_msgs/msg/Odometry')
        for i in range(10000):
            t = i * 2_000_000
            writer.write('/joint_states', joint_state_cdr(i), t)
            writer.write('/joint_commands', joint_state_cdr(i), t)
            writer.write('/state_estimate/odom', odometry_cdr(i, 'odom'), t)
            writer.write('/sim/ground_truth/odom', odometry_cdr(i, 'world'), t)
    rows = []
    for name, call in (('bag_info (40,000 messages)', lambda: bag_info(path)),
                       ('read_bag (40,000 messages)', lambda: read_bag(path)),
                       ('plot_bag (2 of 4 figures)', lambda: plot_bag(path, tmp / 'plots', skipped=[]))):
        start = time.perf_counter()
        call()
        rows.append({'case': name, 'seconds': time.perf_counter() - start})
    return rows


def main() -> int:
    with tempfile.TemporaryDirectory() as directory:
        tmp = Path(directory)
        writer_rows = bench_writer(tmp)
        loop_rows = []
        for executor_class in (SingleThreadedExecutor, EventsExecutor):
            plain = ping_pong(executor_class, '', tmp)
            inside = ping_pong(executor_class, 'in-process', tmp)
            outside = ping_pong(executor_class, 'subprocess', tmp)
            loop_rows.append({'executor': executor_class.__name__, 'round_trips_per_s': plain,
                              'recorder_in_process': inside,
                              'slowdown_in_process_percent': 100 * (1 - inside / plain),
                              'recorder_subprocess': outside,
                              'slowdown_subprocess_percent': 100 * (1 - outside / plain)})
        reading_rows = bench_reading(tmp)
    print(f'{"case":<42} {"us/msg":>8} {"ratio":>6}')
    for row in writer_rows:
        print(f'{row["case"]:<42} {row["us_per_msg"]:8.1f} {row["compression_ratio"]:6.1f}')
    print(f'\n{"ping-pong round trips/s":<24} {"plain":>7} {"recorder in-process":>21} '
          f'{"recorder subprocess":>21}')
    for row in loop_rows:
        print(f'{row["executor"]:<24} {row["round_trips_per_s"]:7.0f} '
              f'{row["recorder_in_process"]:9.0f} ({row["slowdown_in_process_percent"]:5.1f}% slower) '
              f'{row["recorder_subprocess"]:9.0f} ({row["slowdown_subprocess_percent"]:5.1f}% slower)')
    print()
    for row in reading_rows:
        print(f'{row["case"]:<42} {row["seconds"]:8.2f} s')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({'machine': platform.platform(), 'python': sys.version.split()[0],
                                   'writer': writer_rows, 'loop': loop_rows, 'reading': reading_rows},
                                  indent=2) + '\n')
    print(f'\nwrote {RESULTS}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
