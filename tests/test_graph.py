"""End to end: the whole node graph over real rclpy/DDS, in lockstep, against the direct loop.

Thresholds are issue 4's (tilt < 15 deg, |height - z0| < 5 cm, drift < 0.10 m over 20 s with the
QP on); "reproduces the direct loop" means the lockstep graph computes the same tick sequence as
the ROS-free loop, so the base positions agree to 1 mm at 5 s (float64 messages carry the values
exactly; any gap comes from a difference in data flow).
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from harpy_bringup import bag_tools, graph
from harpy_bringup.direct_loop import DirectLoopConfig, run_direct_loop
from harpy_bringup.errors import GraphError
from harpy_bringup.graph import GraphOptions, run_graph
from harpy_msgs_py import contract
from harpy_msgs_py.names import CONTROL_NODE, PLANNER_NODE, SIM_NODE
from harpy_msgs_py.node_main import DEFAULT_REALTIME_PRIORITY
from harpy_sim_node.pushes import Push
from ros_helpers import blas_thread_counts, fifo_allowed

DURATION_S = 20.0
MAX_TILT_DEG = 15.0
MAX_HEIGHT_ERROR_M = 0.05
MAX_DRIFT_M = 0.10


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory, domain_id):
    bag_dir = tmp_path_factory.mktemp('graph') / 'run'
    # Every observation topic at the control rate: the bag then holds every tick.
    result = run_graph(GraphOptions(duration_s=DURATION_S, record_dir=bag_dir, observation_rate_hz=500.0),
                       domain_id=domain_id)
    return result, bag_dir


@pytest.fixture(scope='module')
def direct_reference():
    return run_direct_loop(DirectLoopConfig(duration_s=5.1, thrust_n=0.0))


def test_lockstep_graph_steps_in_place(recorded_run, model):
    result, _ = recorded_run
    summary = result.summary
    assert summary.survived
    assert summary.duration_s == pytest.approx(DURATION_S, abs=0.01)
    assert summary.max_tilt_deg < MAX_TILT_DEG
    assert summary.height_error_max_m < MAX_HEIGHT_ERROR_M
    assert summary.drift_m < MAX_DRIFT_M
    # Stepping in place with a 0.25 s step period: about 4 stance switches per second.
    assert summary.step_frequency_hz == pytest.approx(1.0 / model.step_period, rel=0.2)


def test_lockstep_graph_reproduces_the_direct_loop(recorded_run, direct_reference):
    result, _ = recorded_run
    at = 5.0
    graph_index = int(np.argmin(np.abs(result.times_s - at)))
    direct_index = int(np.argmin(np.abs(direct_reference.t - at)))
    assert result.times_s[graph_index] == pytest.approx(direct_reference.t[direct_index], abs=1e-9)
    gap = np.linalg.norm(result.positions[graph_index] - direct_reference.base_position[direct_index])
    assert gap < 1e-3
    # Stronger: over the whole first 5 s the two agree to float round-off (the odometry twist is
    # rotated into base_link and back on the wire, REP 105), i.e. the same computation tick by tick.
    # The graph's ground truth comes at the sim's tool rate (100 Hz): compare at its ticks.
    samples = graph_index + 1
    ticks = np.round(result.times_s[:samples] * 500.0).astype(int)
    np.testing.assert_array_equal(result.times_s[:samples], direct_reference.t[ticks])
    assert np.abs(result.positions[:samples] - direct_reference.base_position[ticks]).max() < 1e-9


def test_each_control_node_reports_where_its_callback_time_goes(recorded_run):
    # The control loop reports its time per tick, split into stages that add up to the total. In
    # one process every callback runs on the executor's thread, so the loop's time (mean per tick
    # times its ticks, from the same report) cannot exceed the wall time of the run.
    result, _ = recorded_run
    work = result.time_per_tick_us
    stages = {CONTROL_NODE: ['inputs', 'read', 'estimator', 'planner', 'leg_controller', 'write', 'observe',
                             'total']}
    assert {node: list(means) for node, means in work.items()} == stages
    ticks_key = {CONTROL_NODE: 'ticks'}
    busy_s = 0.0
    for status, values in result.diagnostics.items():
        node = status.split(':')[0]
        if node not in work:
            continue
        means = work[node]
        assert all(us >= 0.0 for us in means.values()), node
        assert sum(us for stage, us in means.items() if stage != 'total') == pytest.approx(
            means['total'], abs=0.2), node           # each stage rounded to 0.1 us
        assert means['total'] > 0.0, node
        busy_s += means['total'] * 1e-6 * float(values[ticks_key[node]])
    assert busy_s <= result.wall_time_s


def test_bag_has_every_tick_of_the_lockstep_run(recorded_run, model):
    result, bag_dir = recorded_run
    info = bag_tools.bag_info(bag_dir)
    assert info.complete
    ticks = round(DURATION_S * 500.0)
    # At the control rate the loop publishes the sensors and ground truth of tick 0 at the start and,
    # after each tick's step, of the tick the world stepped to (ticks 0 .. the end tick), and the
    # command of each tick (0 .. the one before the end): none may be dropped in lockstep.
    for topic in (contract.JOINT_STATES.name, contract.IMU.name, contract.GROUND_TRUTH.name):
        assert info.topic(topic).count == ticks + 1, topic
    for topic in (contract.JOINT_COMMANDS.name, contract.THRUSTER_COMMAND.name):
        assert info.topic(topic).count == ticks, topic
    assert int(result.diagnostics[f'{CONTROL_NODE}: loop']['ticks']) == ticks


def test_graph_bag_passes_an_independent_reader(recorded_run):
    # rosbags (not the project's reader) opens the bag, sees the contract's types, and decodes every
    # message of the per-tick topics; its counts agree with the project's bag info.
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    _, bag_dir = recorded_run
    typestore = get_typestore(Stores.ROS2_JAZZY)
    info = bag_tools.bag_info(bag_dir)
    with Reader(bag_dir) as reader:
        connections = {c.topic: c for c in reader.connections}
        for topic in (contract.JOINT_STATES, contract.IMU, contract.JOINT_COMMANDS, contract.FOOTSTEP,
                      contract.STATE_ESTIMATE, contract.THRUSTER_COMMAND):
            connection = connections[topic.name]
            expected_type = topic.msg_type.__module__.split('.')[0] + '/msg/' + topic.msg_type.__name__
            assert connection.msgtype == expected_type
            decoded = [typestore.deserialize_cdr(raw, connection.msgtype)
                       for _, _, raw in reader.messages(connections=[connection])]
            assert len(decoded) == info.topic(topic.name).count > 0
        joints = next(typestore.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
                      for _, _, raw in reader.messages(connections=[connections[contract.JOINT_STATES.name]]))
        assert list(joints.name)[0] == 'left_hip_frontal'


def test_two_lockstep_runs_record_identical_data(tmp_path, domain_id, recorded_run, model):
    # Determinism: a second run of the first 3 s gives bit-identical messages on every topic but
    # /diagnostics (which carries wall-clock solve times).
    _, first_dir = recorded_run
    second_dir = tmp_path / 'again'
    run_graph(GraphOptions(duration_s=3.0, record_dir=second_dir, observation_rate_hz=500.0), domain_id=domain_id)
    first = bag_tools.read_bag(first_dir)
    second = bag_tools.read_bag(second_dir)
    # The second run covers 3 s: 1,500 ticks; footsteps at gait.footstep_rate_hz, the others once
    # per tick.
    rates_hz = {contract.JOINT_STATES.name: 500.0, contract.JOINT_COMMANDS.name: 500.0,
                contract.THRUSTER_COMMAND.name: 500.0, contract.STATE_ESTIMATE.name: 500.0,
                contract.FOOTSTEP.name: model.footstep_rate_hz, contract.GROUND_TRUTH.name: 500.0}
    for topic, rate_hz in rates_hz.items():
        a = [m.data for m in first.messages[topic]]
        b = [m.data for m in second.messages[topic]]
        assert len(b) >= 3.0 * rate_hz - 2, topic
        assert a[:len(b)] == b, topic


def test_control_nodes_use_no_simulation_topics(domain_id):
    # Graph introspection during a multiprocess run: the control node (over the sim node's topics)
    # and the planner subscribe to and publish nothing under /sim/ (so the sim node can be swapped
    # for hardware drivers).
    seen: dict[str, set[str]] = {}
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    observer = Node('graph_observer', context=context)

    def inspect(now_s, _duration):
        if now_s >= 1.0 and not seen:
            for name in (CONTROL_NODE, PLANNER_NODE):
                subscriptions = observer.get_subscriber_names_and_types_by_node(name, '/')
                publications = observer.get_publisher_names_and_types_by_node(name, '/')
                seen[name] = {topic for topic, _ in subscriptions + publications}

    try:
        run_graph(GraphOptions(duration_s=2.0, multiprocess=True, progress=inspect), domain_id=domain_id)
    finally:
        observer.destroy_node()
        context.try_shutdown()
    assert set(seen) == {CONTROL_NODE, PLANNER_NODE}
    for name, topics in seen.items():
        assert topics, name
        assert not [topic for topic in topics if topic.startswith('/sim/')], (name, topics)
    assert contract.JOINT_STATES.name in seen[CONTROL_NODE]
    assert contract.FOOTSTEP.name in seen[CONTROL_NODE]


def test_a_graph_refuses_to_run_beside_another_clock_on_its_domain(domain_id):
    # Another /clock publisher on the run's domain (a second harpy run, a bag played with its clock)
    # would drive this graph's node clocks: the run stops (before its sim starts, once discovery has
    # seen the other publisher; else in the run, so it lasts long enough for up to ~3 s of
    # discovery) with an error that names the topic and the domain.
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    other = Node('other_sim', context=context)
    contract.CLOCK.publisher(other)
    try:
        with pytest.raises(GraphError, match=f'another publisher of /clock is on ROS domain {domain_id}'):
            run_graph(GraphOptions(duration_s=6.0, markers=False), domain_id=domain_id)
    finally:
        other.destroy_node()
        context.try_shutdown()


def test_a_graph_stops_when_another_clock_joins_its_domain(domain_id):
    # A second /clock publisher appearing at 1 s of a 10 s run: the run stops with the error
    # well before its end (the check runs every CHECK_PERIOD_S of wall time; DDS discovery between
    # busy participants took up to about 3 s here).
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    other = Node('other_sim', context=context)
    reached: list[float] = []

    def join(now_s, _duration):
        reached.append(now_s)
        if now_s >= 1.0 and len(reached) == 1:
            contract.CLOCK.publisher(other)

    try:
        with pytest.raises(GraphError, match=f'another publisher of /clock is on ROS domain {domain_id}'):
            run_graph(GraphOptions(duration_s=10.0, markers=False, progress=join), domain_id=domain_id)
    finally:
        other.destroy_node()
        context.try_shutdown()
    assert reached and max(reached) < 9.0


@pytest.mark.serial
def test_realtime_graph_steps_in_place_when_paced_within_the_machine(domain_id):
    # Realtime mode: the sim steps on the wall clock with the latest command, the controllers pair
    # the latest inputs over best-effort sensor topics. Paced at a quarter of the wall clock (a wide
    # margin: the in-process lockstep graph runs 1-2 x real time here, bench/bench.py, depending on
    # how fast the machine is that day) the chain
    # answers most ticks within their period and the robot steps in place like the lockstep
    # graph. The loop's timing is reported: latencies are positive and below the 8 ms wall
    # period of a tick at rtf 0.25 for most ticks. With a real-time priority the loop's thread runs
    # under SCHED_FIFO during the run (where the system allows it), the tools' (this, the main)
    # thread on the normal scheduler, both on one CPU (harpy_bringup/loop_thread.py), and afterwards
    # everything as before; the BLAS libraries run on one thread during the run and as before after.
    loop_policies: set[int] = set()
    main_policies: set[int] = set()
    cpus: set[int] = set()
    blas_threads: set[tuple[int, ...]] = set()
    blas_before = blas_thread_counts()
    affinity_before = os.sched_getaffinity(0)

    def progress(*_) -> None:
        loop = next(thread for thread in threading.enumerate() if thread.name == 'harpy_control_loop')
        loop_policies.add(os.sched_getscheduler(loop.native_id))
        main_policies.add(os.sched_getscheduler(0))
        cpus.add(len(os.sched_getaffinity(loop.native_id)))
        blas_threads.add(blas_thread_counts())

    result = run_graph(GraphOptions(duration_s=2.5, realtime=True, realtime_factor=0.25,
                                    realtime_priority=DEFAULT_REALTIME_PRIORITY, progress=progress),
                       domain_id=domain_id)
    fifo = fifo_allowed()
    assert loop_policies == {os.SCHED_FIFO if fifo else os.SCHED_OTHER}
    assert main_policies == {os.SCHED_OTHER}
    assert cpus == ({1} if fifo else {len(affinity_before)})
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and os.sched_getaffinity(0) == affinity_before
    assert blas_threads == {(1,) * len(blas_before)}
    assert blas_thread_counts() == blas_before
    assert result.summary.survived
    assert result.summary.max_tilt_deg < MAX_TILT_DEG
    assert result.summary.height_error_max_m < MAX_HEIGHT_ERROR_M
    timing = result.timing
    assert 0.0 < timing['command_latency_p50_ms'] < 8.0
    # Late ticks: 0-2 % in 38 runs here, once 6.6 % (a burst of overruns: the virtual machine stalled
    # for a few ticks' wall time); 20 % still tells this pacing apart from rtf 1 in one process
    # (31-89 % late, README Speed).
    assert timing['late_tick_fraction'] < 0.2
    assert timing['rtf'] == pytest.approx(0.25, rel=0.05)
    # The sim's deadlines come with the figures: config/sim_node.yaml's 0.5 % late, and one tick of
    # wall time for the latency (2 ms of sim time at rtf 0.25).
    assert timing['late_tick_limit'] == 0.005
    assert timing['latency_p99_limit_ms'] == pytest.approx(8.0)
    # The loop ticks from its timer: that callback's time is counted. A step of the physics (two
    # 1 ms PyBullet steps) is inside the tick's write, which is inside the tick.
    loop = result.time_per_tick_us[CONTROL_NODE]
    assert 0.0 < loop['write'] < loop['total']


@pytest.mark.parametrize('realtime, chain', [
    (True, {SIM_NODE, CONTROL_NODE}),
    (False, {SIM_NODE, CONTROL_NODE, PLANNER_NODE}),
])
def test_realtime_priority_is_a_parameter_of_the_chain_processes_only(realtime, chain):
    # What each tick waits for gets it: in real time sim -> control loop, in lockstep also the
    # planner (each planning tick waits on its work); the tools stay on the normal scheduler; in one
    # process it is the process's, not a node parameter.
    options = dict(duration_s=1.0, realtime=realtime, realtime_priority=DEFAULT_REALTIME_PRIORITY)
    multiprocess = graph._overrides(GraphOptions(**options, multiprocess=True, record_dir=Path('unused')))
    assert {entry.node_name: values['realtime_priority'] for entry, values in multiprocess.items()
            if 'realtime_priority' in values} == dict.fromkeys(chain, DEFAULT_REALTIME_PRIORITY)
    assert not any('realtime_priority' in values for values in graph._overrides(GraphOptions(**options)).values())
    with pytest.raises(GraphError, match='to 99'):
        graph._overrides(GraphOptions(duration_s=1.0, realtime=realtime, realtime_priority=100))


def test_every_node_process_gets_the_blas_thread_count():
    # Multiprocess, each node process's blas_threads parameter; in one process, not a node parameter.
    multiprocess = graph._overrides(GraphOptions(duration_s=1.0, multiprocess=True, blas_threads=2))
    assert {values['blas_threads'] for values in multiprocess.values()} == {2}
    assert len(multiprocess) == 4                       # sim, control loop, planner, markers
    assert not any('blas_threads' in values for values in graph._overrides(GraphOptions(duration_s=1.0)).values())
    with pytest.raises(GraphError, match='blas threads'):
        graph._overrides(GraphOptions(duration_s=1.0, blas_threads=-1))


def _burn(seconds: float) -> float:
    """Spin this thread for ``seconds`` of its own CPU time; return the CPU time it used."""
    start = time.thread_time()
    while time.thread_time() - start < seconds:
        pass
    return time.thread_time() - start


def test_a_process_cpu_time_splits_into_main_dds_and_other_threads():
    # The kernel's per-thread clocks are the reference: a thread named like a Fast DDS thread
    # (dds.*) counts as dds, any other as other, the main thread as main; each group gets what its
    # threads burned, to within the /proc clock tick (10 ms) per thread.
    used: dict[str, float] = {}
    burned = threading.Barrier(3)
    sampled = threading.Event()

    def worker(name: str, seconds: float) -> None:
        Path(f'/proc/self/task/{threading.get_native_id()}/comm').write_text(name)
        used[name] = _burn(seconds)
        burned.wait()
        sampled.wait()                  # alive until read: an ended thread's time is only in the total

    before = graph._process_cpu_seconds(os.getpid())
    threads = [threading.Thread(target=worker, args=('dds.test', 0.3)),
               threading.Thread(target=worker, args=('worker', 0.2))]
    for thread in threads:
        thread.start()
    used['main'] = _burn(0.2)
    burned.wait()
    after = graph._process_cpu_seconds(os.getpid())
    sampled.set()
    for thread in threads:
        thread.join()
    spent = {group: after[group] - before[group] for group in ('total', 'main', 'dds', 'other')}
    tick = 1.0 / os.sysconf('SC_CLK_TCK')
    assert spent['dds'] == pytest.approx(used['dds.test'], abs=2 * tick)
    assert spent['other'] >= used['worker'] - 2 * tick     # and the threads pytest runs, if any
    assert spent['main'] >= used['main'] - 2 * tick
    assert spent['total'] >= sum(used.values()) - 3 * tick
    assert graph._process_cpu_seconds(2 ** 22 + 1) is None  # above Linux's largest pid: no such process


def test_graph_walks_on_a_velocity_command(domain_id):
    # /cmd_vel (published by the graph's monitor) makes the graph walk: issue 4's 0.2 m/s forward
    # tracked within 0.05 m/s.
    result = run_graph(GraphOptions(duration_s=6.0, cmd_vel=(0.2, 0.0)), domain_id=domain_id)
    assert result.summary.survived
    assert np.linalg.norm(np.array(result.summary.mean_velocity) - [0.2, 0.0]) < 0.05


@pytest.mark.serial
def test_multiprocess_graph_walks_and_records(domain_id, tmp_path, monkeypatch):
    # Every node (and the recorder) its own process, over DDS, on the domain given to run_graph
    # (not in the environment here: the node processes must get it from the graph script).
    # The thresholds over 20 s are the in-process run's concern; 8 s show the processes keep stepping.
    # The lockstep chain (sim, estimator, planner, leg controller) runs under SCHED_FIFO where the
    # system allows it, ahead of the recorder on the normal scheduler: the bag still holds every tick.
    monkeypatch.delenv('ROS_DOMAIN_ID')
    bag_dir = tmp_path / 'multiprocess'
    duration_s = 8.0
    result = run_graph(GraphOptions(duration_s=duration_s, multiprocess=True, record_dir=bag_dir,
                                    realtime_priority=DEFAULT_REALTIME_PRIORITY), domain_id=domain_id)
    assert result.summary.survived
    assert result.times_s[0] == 0.0 and result.summary.duration_s == pytest.approx(duration_s, abs=0.01)
    info = bag_tools.bag_info(bag_dir)
    assert info.complete
    # One joint state per tick, plus tick 0 sent again for each second without an answer at start-up
    # (a message lost between two node processes that had not matched yet).
    ticks = round(duration_s * 500.0) + int(result.diagnostics[f'{SIM_NODE}: commands']['repeated_ticks'])
    assert info.topic(contract.JOINT_STATES.name).count in (ticks, ticks + 1)
    assert result.summary.max_tilt_deg < MAX_TILT_DEG
    assert result.summary.height_error_max_m < MAX_HEIGHT_ERROR_M


@pytest.mark.serial
def test_ros2_control_effort_array_commands_step_in_place_as_before(recorded_run, domain_id):
    # The control node sends its joint torques as the ros2_control Float64MultiArray (contract
    # joint order, /effort_controller/commands) and the sim node takes that form instead of
    # /joint_commands: lockstep pairs the array with the tick it arrives in as it pairs the stamped
    # command, so the robot follows the in-process run's trajectory (its first 3 s), but for the CoM
    # estimate's trip to the planner node through an Odometry message (REP 105's twist rotation
    # changes its last bits), held to 1 um.
    reference, _ = recorded_run
    duration_s = 3.0
    result = run_graph(GraphOptions(duration_s=duration_s, effort_array_commands=True, multiprocess=True,
                                    markers=False), domain_id=domain_id)
    assert result.summary.survived and result.summary.duration_s == pytest.approx(duration_s, abs=0.01)
    common, ours, theirs = np.intersect1d(np.round(result.times_s * 500.0).astype(int),
                                          np.round(reference.times_s * 500.0).astype(int), return_indices=True)
    assert common.size == result.times_s.size
    assert np.abs(result.positions[ours] - reference.positions[theirs]).max() < 1e-6


def test_graph_with_thrust_in_the_qp_survives_a_push_the_papers_form_does_not(domain_id):
    # The planned horizontal thrust travels planner -> /planner/horizontal_thrust -> leg controller:
    # the 6 N s forward push of tests/test_direct_loop.py, which the paper's form does not survive
    # (there, in the direct loop the lockstep graph reproduces), is survived upright.
    result = run_graph(GraphOptions(duration_s=5.6, thrust_in_qp=True, pushes=(Push(2.5, (60.0, 0.0, 0.0), 0.1),)),
                       domain_id=domain_id)
    assert result.summary.survived
    assert result.summary.max_tilt_deg < MAX_TILT_DEG


@pytest.mark.parametrize('thrust_frame, thrust', [('world', 30.0), ('body', 15.0)])
def test_lockstep_graph_with_thrust_reproduces_the_direct_loop(domain_id, thrust_frame, thrust):
    # 30 N world-vertical (issue 12 item 5) and 15 N fixed to the torso (item 2; at 25 N and more the
    # body-fixed thrusters, which have no yaw moment, let the heading run away and the robot falls):
    # the sim, planner and leg controller get the thrust frame as parameters, the leg controller
    # slews the thrust from 0 and the planner (thrust_n as a parameter) slews it the same way, so
    # the graph computes the direct loop's ticks exactly, here over the first 3 s (the whole ramp).
    duration_s = 3.0
    result = run_graph(GraphOptions(duration_s=duration_s, thrust_n=thrust, thrust_frame=thrust_frame,
                                    markers=False), domain_id=domain_id)
    direct = run_direct_loop(DirectLoopConfig(duration_s=duration_s + 0.1, thrust_n=thrust,
                                              thrust_frame=thrust_frame))
    assert result.summary.survived and direct.survived
    samples = int(np.searchsorted(result.times_s, duration_s - 0.01))
    ticks = np.round(result.times_s[:samples] * 500.0).astype(int)
    np.testing.assert_array_equal(result.times_s[:samples], direct.t[ticks])
    assert np.abs(result.positions[:samples] - direct.base_position[ticks]).max() < 1e-9


def test_lockstep_graph_reproduces_the_direct_loop_through_hastened_steps(domain_id):
    # A 3 N s sideways push at 1.2 s drives the capture point past the stance foot: the leg
    # controller's step timing adaptation hastens steps (in the node as in the direct loop), and the
    # graph still computes the direct loop's ticks exactly.
    duration_s = 2.0
    pushes = (Push(1.2, (0.0, 30.0, 0.0), 0.1),)
    result = run_graph(GraphOptions(duration_s=duration_s, pushes=pushes, markers=False), domain_id=domain_id)
    direct = run_direct_loop(DirectLoopConfig(duration_s=duration_s + 0.1, pushes=pushes))
    assert direct.hastened_steps >= 1
    samples = int(np.searchsorted(result.times_s, duration_s - 0.01))
    ticks = np.round(result.times_s[:samples] * 500.0).astype(int)
    np.testing.assert_array_equal(result.times_s[:samples], direct.t[ticks])
    assert np.abs(result.positions[:samples] - direct.base_position[ticks]).max() < 1e-9
