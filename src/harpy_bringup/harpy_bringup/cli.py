"""The ``harpy`` command line: run the graph, inspect and plot bags, and the paper's two studies.

Every command has ``--help``. Errors are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from harpy_bringup.bag_writer import BagError
from harpy_bringup.errors import GraphError, StudyError
from harpy_bringup.pool import PoolError
from harpy_cp_planner import vlip
from harpy_msgs_py.contract import EFFORT_ARRAY_TOPIC
from harpy_msgs_py.model import THRUST_FRAMES, ModelConfigError, load_model
from harpy_msgs_py.names import PLANNER_NODE
from harpy_msgs_py.node_main import DEFAULT_REALTIME_PRIORITY
from harpy_msgs_py.params import ParameterConfigError
from harpy_msgs_py.tick_timing import DeadlineLimits, missed_limits

if TYPE_CHECKING:
    from harpy_bringup.studies import RunOptions

EXIT_USAGE = 2
CHECK_FAILED = 1
"""Exit code of ``harpy check-driver`` when a check failed."""
MIN_CHECK_DURATION_S = 1.0
DEFAULT_PUSH = '2:10,0:0.1'
"""The studies' push: 10 N along x for 0.1 s at t = 2 s, 1 N s (issue 4's push size)."""


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        print(f'{self.prog}: error: {message} (see --help)', file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _positive_float(text: str) -> float:
    value = _float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f'must be > 0, got {text}')
    return value


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite, got {text}')
    return value


def _pin(text: str) -> tuple[str, str]:
    from harpy_msgs_py.node_main import parse_cpus
    node, separator, cpus = text.partition('=')
    if not separator or not node:
        raise argparse.ArgumentTypeError(f'expected NODE=CPUS such as harpy_sim=0, got {text!r}')
    try:
        if not parse_cpus(cpus):
            raise ValueError('no CPU given')
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return node, cpus


def _priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer 0-99, got {text!r}') from None
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f'must be 0 (the normal scheduler) to 99, got {value}')
    return value


def _kill(text: str) -> tuple[str, float]:
    node, separator, at = text.partition('@')
    if not separator or not node:
        raise argparse.ArgumentTypeError(f'expected NODE@T such as harpy_cp_planner@5, got {text!r}')
    try:
        at_s = _float(at)
    except argparse.ArgumentTypeError as error:
        raise argparse.ArgumentTypeError(f'kill time: {error}') from None
    if at_s < 0.0:
        raise argparse.ArgumentTypeError(f'kill time must be >= 0 s, got {at}')
    return node, at_s


def _push(text: str):
    from harpy_sim_node.pushes import parse_push
    try:
        return parse_push(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _add_run_options(parser: argparse.ArgumentParser, duration: float) -> None:
    parser.add_argument('--duration', type=_positive_float, default=duration, metavar='S',
                        help=f'simulated seconds (default {duration:g})')
    parser.add_argument('--realtime', action='store_true',
                        help='pace the sim to the wall clock instead of lockstep')
    parser.add_argument('--rtf', type=_positive_float, default=1.0, metavar='F',
                        help='with --realtime: sim seconds per wall second (default 1; lower it when the '
                             'machine is too slow for the controllers to keep up)')
    parser.add_argument('--multiprocess', action='store_true',
                        help='run each node as its own process, over DDS')
    parser.add_argument('--observe-rate', type=_positive_float, default=None, metavar='HZ',
                        help="with the control loop: every observation topic at HZ (500: every tick, "
                             "e.g. to record every tick; default: config/control_node.yaml's publish rates)")
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='executor of the graph, or of each node process (default: events, '
                             'the faster one)')


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a whole number: {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {text}')
    return value


def _add_pool_options(parser: argparse.ArgumentParser) -> None:
    """Where a study's cases run: --workers local processes or a Dask --cluster."""
    parser.add_argument('--workers', type=_workers, default=None, metavar='N',
                        help='runs at once, one process each (default: the number of cores this '
                             'process may use); 1 runs them one after another')
    parser.add_argument('--cluster', default=None, metavar='ADDRESS',
                        help='run the cases on the Dask cluster whose scheduler is at ADDRESS '
                             '(e.g. tcp://10.0.0.5:8786) instead of local processes')


def _add_study_options(parser: argparse.ArgumentParser) -> None:
    """Options every study takes: backend, worker pool or cluster, JSON output."""
    parser.add_argument('--backend', choices=('graph', 'direct'), default='graph',
                        help='graph: each run is the ROS graph, recorded to a bag (default); direct: the '
                             'direct loop (the same cores without ROS, no bag)')
    _add_pool_options(parser)
    parser.add_argument('--json', type=Path, default=None, metavar='FILE',
                        help='also write the results (every run, where it ran, errors) as JSON')


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``harpy`` command."""
    parser = _Parser(prog='harpy', description='Harpy walking stack: run, record, inspect.')
    commands = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    _add_run_parser(commands)
    _add_bag_parser(commands)
    _add_urdf_parser(commands)
    _add_study_parsers(commands)
    _add_check_driver(commands)
    _add_robustness_parser(commands)
    return parser


def _add_run_parser(commands) -> None:
    """``harpy run``."""
    run = commands.add_parser('run', help='run the node graph and print a summary',
                              description='Run sim, estimator, planner and leg controller together.')
    _add_run_options(run, 20.0)
    run.add_argument('--thrust', type=_float, default=None, metavar='N',
                     help='combined thrust u_t in newtons (default: leg.thrust_n of config/control_node.yaml)')
    run.add_argument('--vx', type=_float, default=0.0, metavar='V', help='forward velocity command, m/s')
    run.add_argument('--vy', type=_float, default=0.0, metavar='V', help='sideways velocity command, m/s')
    run.add_argument('--wz', type=_float, default=0.0, metavar='RAD_S',
                     help='yaw-rate command (/cmd_vel angular.z), rad/s, turning with the thrusters '
                          '(beyond the paper; limited by the leg controller\'s max_yaw_rate_rad_s)')
    run.add_argument('--no-qp', action='store_true', help='plain capture point (the QP input u is zero)')
    run.add_argument('--thrust-frame', choices=THRUST_FRAMES, default=None,
                     help='world: combined thrust vertical (the paper); body: thrusters fixed to the torso '
                          '(default: the robot model\'s thrusters.frame)')
    run.add_argument('--thrust-qp', action='store_true',
                     help='the QP also chooses the horizontal thrust (planner thrust_in_qp; beyond the paper)')
    run.add_argument('--push', type=_push, action='append', default=[], metavar='T:FX,FY[:DUR]',
                     help='push the torso with FX, FY newtons at sim time T for DUR s (default 0.1); repeatable')
    run.add_argument('--effort-array', action='store_true',
                     help=f'send joint torques as the ros2_control Float64MultiArray ({EFFORT_ARRAY_TOPIC})')
    run.add_argument('--gui', action='store_true', help='open the PyBullet GUI')
    run.add_argument('--record', type=Path, default=None, metavar='DIR', help='write a rosbag2 MCAP bag to DIR')
    run.add_argument('--json', type=Path, default=None, metavar='FILE', help='also write the summary as JSON')
    run.add_argument('--no-markers', action='store_true',
                     help='leave out the marker node (no /robot_description, no /visualization/markers)')
    run.add_argument('--cpu-affinity', type=_pin, action='append', default=[], metavar='NODE=CPUS',
                     help="with --multiprocess: pin a node's process, e.g. harpy_sim=0 or "
                          'harpy_control=0,1; repeatable')
    run.add_argument('--realtime-priority', type=_priority, default=None, metavar='PRIO',
                     help='SCHED_FIFO priority 1-99 of the sim, the estimator and the leg controller '
                          '(and in lockstep the planner); 0 = the normal scheduler; default '
                          f'{DEFAULT_REALTIME_PRIORITY} with --realtime (as ros2_control), 0 in lockstep; '
                          'refused by the system: a warning, and the run goes on')
    run.add_argument('--network', action='store_true',
                     help='let DDS discovery leave this host (default: localhost only; see README)')
    run.add_argument('--respawn', action='store_true',
                     help='start a node again when it dies (as launch respawn does; not the sim)')
    run.add_argument('--kill', type=_kill, action='append', default=[], metavar='NODE@T',
                     help='fault drill: the node dies at sim time T (SIGKILL with --multiprocess); '
                          'repeatable')


def _add_bag_parser(commands) -> None:
    """``harpy bag info|plot|recover|render``."""
    bag = commands.add_parser('bag', help='inspect or plot a recorded bag')
    bag_commands = bag.add_subparsers(dest='bag_command', required=True, parser_class=_Parser)
    info = bag_commands.add_parser('info', help='topics, types, counts, rates, duration')
    info.add_argument('bag_dir', type=Path, metavar='DIR')
    plot = bag_commands.add_parser('plot', help="PNG figures like the paper's")
    plot.add_argument('bag_dir', type=Path, metavar='DIR')
    plot.add_argument('-o', '--output', type=Path, default=None, metavar='OUT',
                      help='folder for the PNGs (default DIR/plots)')
    recover = bag_commands.add_parser('recover', help="rewrite a killed recorder's bag as a complete one",
                                      description='Copy the readable part of DIR (up to its last complete '
                                                  'chunk) into a new bag OUT that any rosbag2 reader opens.')
    recover.add_argument('bag_dir', type=Path, metavar='DIR')
    recover.add_argument('output', type=Path, metavar='OUT')
    render = bag_commands.add_parser(
        'render', help='animation of the run: side and front views (GIF or MP4)',
        description='Draw the estimated robot (stick figure, feet with the stance foot marked, planned '
                    'foothold, capture point, CoM, thrust arrows; ground truth as a ghost) in side and '
                    'front views at the bag\'s sim time.')
    render.add_argument('bag_dir', type=Path, metavar='DIR')
    render.add_argument('-o', '--output', type=Path, required=True, metavar='FILE',
                        help='run.gif (pillow) or run.mp4 (ffmpeg of imageio-ffmpeg)')
    render.add_argument('--speed', type=_positive_float, default=1.0, metavar='X',
                        help='sim seconds per second of animation (default 1)')
    render.add_argument('--fps', type=_positive_float, default=20.0, metavar='F',
                        help='frames per second of the animation (default 20)')


def _add_urdf_parser(commands) -> None:
    """``harpy urdf``."""
    urdf = commands.add_parser('urdf', help='write the robot description (URDF) of config/harpy.yaml',
                               description='The URDF the simulation loads and the marker node publishes '
                                           'on /robot_description.')
    urdf.add_argument('-o', '--output', type=Path, default=None, metavar='FILE',
                      help='file to write (default: standard output)')


STUDY_RUNS = Path('runs')
"""Where a study writes by default: STUDY_RUNS/<study>/<date-time>/, one folder per invocation."""


def _out_help(study: str) -> str:
    """The --out help of a study."""
    base = STUDY_RUNS / study
    return (f'folder for the bags and the plot; must be new or empty (default: a new {base}/<date-time> '
            f'per run, {base}/latest links to the newest)')


def _add_study_parsers(commands) -> None:
    """``harpy compare-qp`` and ``harpy sweep-thrust``."""
    compare = commands.add_parser('compare-qp', help='the same push with and without the QP',
                                  description='Three recorded runs with the same push: QP on, QP off, '
                                              'and the QP with the horizontal thrust as an input.')
    _add_run_options(compare, 10.0)
    compare.add_argument('--push', type=_push, default=None, metavar='T:FX,FY[:DUR]',
                         help=f'the push of both runs (default {DEFAULT_PUSH})')
    compare.add_argument('--out', type=Path, default=None, metavar='DIR', help=_out_help('compare-qp'))
    _add_study_options(compare)

    sweep = commands.add_parser('sweep-thrust', help='capture point and omega against combined thrust',
                                description='One recorded run per combined thrust value (newtons).')
    sweep.add_argument('thrusts', type=_float, nargs='+', metavar='N')
    _add_run_options(sweep, 10.0)
    sweep.add_argument('--push', type=_push, default=None, metavar='T:FX,FY[:DUR]',
                       help=f'the push of every run (default {DEFAULT_PUSH})')
    sweep.add_argument('--out', type=Path, default=None, metavar='DIR', help=_out_help('sweep-thrust'))
    sweep.add_argument('--thrust-frame', choices=THRUST_FRAMES, default=THRUST_FRAMES[0],
                       help='body: also run every thrust with the thrusters fixed to the torso (theta_T = '
                            'torso tilt), beside the world-vertical rows')
    _add_study_options(sweep)


def _check_duration(text: str) -> float:
    value = _float(text)
    if value < MIN_CHECK_DURATION_S:
        raise argparse.ArgumentTypeError(f'must be >= {MIN_CHECK_DURATION_S:g} s (sensors, commands and the '
                                         f'watchdog each need part of it), got {text}')
    return value


def _add_check_driver(commands) -> None:
    check = commands.add_parser(
        'check-driver', help='check that a hardware driver (or the sim in realtime mode) speaks the contract',
        description='Record /joint_states, /imu/data and /diagnostics, send a small torque (zero thrust), stop, '
                    'and print one table of checks: topics and QoS, joints, IMU, timing, command path, '
                    'watchdog, diagnostics. Run it with the driver alone (no controllers) and the robot '
                    'hanging free. Exit code 0: every check passed or warned; 1: a check failed.')
    check.add_argument('--duration', type=_check_duration, default=3.0, metavar='S',
                       help='wall seconds to record from the first joint state (default 3)')
    check.add_argument('--json', type=Path, default=None, metavar='FILE', help='also write the report as JSON')
    check.add_argument('--sensor-qos', choices=('best_effort', 'reliable'), default=None,
                       help="the control nodes' sensor_qos to check QoS against (default: their parameter "
                            'files in config/; reliable is what the lockstep graph uses)')
    check.add_argument('--effort-array', nargs='?', const=EFFORT_ARRAY_TOPIC, default=None, metavar='TOPIC',
                       help='send the joint torques as the ros2_control Float64MultiArray (contract joint order) '
                            f'on TOPIC (default {EFFORT_ARRAY_TOPIC}) instead of /joint_commands')
    check.add_argument('--wait', type=_positive_float, default=10.0, metavar='S',
                       help='seconds to wait for the first joint state (default 10)')


def _add_robustness_parser(commands) -> None:
    robustness = commands.add_parser(
        'robustness', help='push limits, command latency and drops, sensor noise (direct loop)',
        description='Robustness figures of the controller in the direct loop (the cores without ROS: '
                    'deterministic, fixed seeds): push limits by bisection at several gait phases, '
                    'injected command latency and drops, MEMS-level sensor noise, and the pushes '
                    'again with the thrust in the QP. The full study takes about 14 minutes of '
                    'one core here (7 with --workers 2); --quick about a quarter of that.')
    robustness.add_argument('--json', type=Path, default=None, metavar='FILE',
                            help='also write the figures as JSON')
    _add_pool_options(robustness)
    robustness.add_argument('--quick', action='store_true',
                            help='two gait phases, forward sagittal pushes only, 0.5 N s resolution, '
                                 '10 s holds')


def _check_thrust(thrust: float) -> None:
    if thrust < 0.0:
        raise CliError(f'thrust must be >= 0 N, got {thrust:g}')
    try:
        vlip.check_thrust_below_weight(thrust, load_model().total_mass, what='thrust')
    except ValueError as error:
        raise CliError(str(error)) from None


def _progress(now_s: float, duration_s: float) -> None:
    print(f'\r  sim time {now_s:6.1f} / {duration_s:.1f} s', end='', file=sys.stderr, flush=True)
    if now_s >= duration_s - 1e-3:
        print(file=sys.stderr)


def _check_new_folder(path: Path, what: str = 'bag folder', hint: str = '') -> None:
    """The folder (``what``: a bag folder, a study's --out) must be new or empty, and writable
    (tried: permissions do not bind root); CliError naming it (and ``hint``, what else to do) if not."""
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise CliError(f'{path} exists and is not an empty folder; choose a new {what}{hint}')
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / '.harpy_write_probe'
        probe.write_bytes(b'probe')
        probe.unlink()
    except OSError as error:
        raise CliError(f'cannot write the {what} {path}: {error.strerror or error}') from None


def _run(args: argparse.Namespace) -> int:
    from harpy_bringup.graph import GraphOptions, cpu_text, run_graph
    from harpy_bringup.metrics import yaw_turned_rad
    if args.thrust is not None:
        _check_thrust(args.thrust)
    if args.thrust_qp and args.thrust_frame == 'body':
        raise CliError('--thrust-qp plans horizontal thrust, which thrusters fixed to the torso '
                       '(--thrust-frame body) cannot make')
    if args.wz != 0.0 and args.thrust_frame == 'body':
        raise CliError('--wz turns with a fore-aft thrust difference, which thrusters fixed to the torso '
                       '(--thrust-frame body) cannot make')
    if args.record is not None:
        _check_new_folder(args.record)
    priority = args.realtime_priority
    if priority is None:
        priority = DEFAULT_REALTIME_PRIORITY if args.realtime else 0
    options = GraphOptions(duration_s=args.duration, thrust_n=args.thrust, cmd_vel=(args.vx, args.vy),
                           yaw_rate_rad_s=args.wz, use_qp=not args.no_qp, thrust_in_qp=args.thrust_qp,
                           thrust_frame=args.thrust_frame,
                           pushes=tuple(args.push),
                           realtime=args.realtime,
                           realtime_factor=args.rtf,
                           realtime_priority=priority,
                           gui=args.gui, record_dir=args.record, markers=not args.no_markers,
                           multiprocess=args.multiprocess,
                           observation_rate_hz=args.observe_rate,
                           executor=args.executor, cpu_affinity=tuple(args.cpu_affinity),
                           effort_array_commands=args.effort_array,
                           progress=_progress if args.duration >= 5.0 else None,
                           kills=tuple(args.kill), respawn=args.respawn, network=args.network,
                           on_event=_event)
    result = run_graph(options)
    if result.interrupted:
        print('interrupted: summary of the run so far')
    if result.sim_died:
        print('the sim died: summary of the run so far')
    print(result.summary.table())
    yaw_turned = yaw_turned_rad(result.orientations)
    print(f'{"yaw turned":<18}{yaw_turned:+.3f} rad (commanded {args.wz:+.3f} rad/s)')
    print(f'{"wall time":<18}{result.wall_time_s:.1f} s '
          f'({result.summary.duration_s / max(result.wall_time_s, 1e-9):.2f} x real time, with start-up)')
    print(_timing_lines(result.timing, args.realtime, args.multiprocess))
    ticks = result.timing.get('ticks')
    cpu = _cpu_per_tick(result.cpu_s, ticks)
    cpu_threads = {name: _cpu_per_tick(split, ticks) for name, split in result.cpu_threads_s.items()}
    if cpu:
        print(f'{"cpu per tick":<18}' + cpu_text(cpu, cpu_threads, ' us'))
    work = result.time_per_tick_us
    for index, (node, stages) in enumerate(sorted(work.items())):
        label = 'time per tick' if index == 0 else ''
        unit = ' (per plan)' if node == PLANNER_NODE else ''
        print(f'{label:<18}{node}{unit}: ' + ', '.join(f'{stage} {us:.0f}' for stage, us in stages.items())
              + ' us')
    if args.record is not None:
        print(f'{"bag":<18}{args.record}')
    if args.json is not None:
        missed = missed_deadlines(result.timing)
        args.json.write_text(json.dumps({**result.summary.as_dict(), **result.timing,
                                         'kept_up': None if missed is None else not missed,
                                         'wall_time_s': result.wall_time_s, 'cpu_us_per_tick': cpu,
                                         'cpu_threads_us_per_tick': cpu_threads,
                                         'time_per_tick_us': work,
                                         'node_events': result.events, 'sim_died': result.sim_died,
                                         'yaw_turned_rad': yaw_turned},
                                        indent=2))
    return 0


def _event(line: str) -> None:
    print(f'\n{line}', file=sys.stderr, flush=True)


KEEP_UP_HINTS = {
    False: 'one process runs every node on one thread (cpu per tick below): --multiprocess spreads '
           'the graph over the cores; --rtf 0.5 halves the pace',
    True: 'the chain needed more CPU than the machine gave it (cpu per tick below; without an rtprio '
          'allowance it runs on the normal scheduler); --rtf 0.5 halves the pace',
}
"""What to try when a real-time run did not keep up, in one process (False) or as processes (True)."""


def missed_deadlines(timing: dict[str, float | None]) -> list[str] | None:
    """What the run's figures miss of the sim's real-time limits (``late_tick_limit``,
    ``latency_p99_limit_ms``, which it reports in realtime mode); None without them (lockstep)."""
    late_limit, latency_limit = timing.get('late_tick_limit'), timing.get('latency_p99_limit_ms')
    if late_limit is None or latency_limit is None:
        return None
    return missed_limits(timing.get('late_tick_fraction'), timing.get('command_latency_p99_ms'),
                         DeadlineLimits(late_limit, latency_limit))


def _timing_lines(timing: dict[str, float | None], realtime: bool, multiprocess: bool = False) -> str:
    """The sim's loop timing as summary lines ('n/a' where it has no figure), in real time with
    whether the run kept up with the sim's limits."""
    def text(key: str, form: str) -> str:
        value = timing.get(key)
        return 'n/a' if value is None else format(value, form)
    lines = [f'{"command latency":<18}p50 {text("command_latency_p50_ms", ".3f")} ms, '
             f'p99 {text("command_latency_p99_ms", ".3f")} ms (sensors out -> command in)',
             f'{"sim rtf":<18}{text("rtf", ".2f")} (sim s per wall s since tick 0)']
    if realtime:
        lines.append(f'{"late ticks":<18}{text("late_tick_fraction", ".4f")} of the ticks, '
                     f'{text("overruns", ".0f")} overruns')
        missed = missed_deadlines(timing)
        if missed == []:
            lines.append(f'{"real time":<18}kept up (late ticks <= {100 * timing["late_tick_limit"]:g} %, '
                         f'command latency p99 <= {timing["latency_p99_limit_ms"]:g} ms)')
        elif missed:
            lines.append(f'{"real time":<18}missed: ' + ', '.join(missed))
            lines.append(f'{"":<18}{KEEP_UP_HINTS[multiprocess]}')
    return '\n'.join(lines)


def _cpu_per_tick(cpu_s: dict[str, float], ticks: float | None) -> dict[str, float]:
    """CPU microseconds per sim tick of each entry of ``cpu_s`` (seconds: of each process of the
    graph, or of each thread group of one; empty without ticks)."""
    if not ticks:
        return {}
    return {name: seconds * 1e6 / ticks for name, seconds in cpu_s.items()}


def _bag(args: argparse.Namespace) -> int:
    from harpy_bringup import bag_tools
    if args.bag_command == 'info':
        print(bag_tools.format_bag_info(bag_tools.bag_info(args.bag_dir)))
        return 0
    if args.bag_command == 'recover':
        print(bag_tools.format_bag_info(bag_tools.recover_bag(args.bag_dir, args.output)))
        return 0
    if args.bag_command == 'render':
        from harpy_bringup import render
        path = render.render_bag(args.bag_dir, args.output, speed=args.speed, fps=args.fps,
                                 progress=_render_progress)
        print(path)
        return 0
    output = args.output if args.output is not None else args.bag_dir / 'plots'
    skipped: list[str] = []
    for path in bag_tools.plot_bag(args.bag_dir, output, skipped=skipped):
        print(path)
    for note in skipped:
        print(note, file=sys.stderr)
    return 0


def _render_progress(done: int, total: int) -> None:
    width = 30
    filled = width * done // max(total, 1)
    print(f'\r  rendering [{"#" * filled}{"." * (width - filled)}] {done}/{total} frames', end='',
          file=sys.stderr, flush=True)
    if done >= total:
        print(file=sys.stderr)


def _urdf(args: argparse.Namespace) -> int:
    from harpy_msgs_py.urdf import harpy_urdf
    text = harpy_urdf(load_model())
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
        print(args.output)
    return 0
def _study_progress(done: int, failed: int, total: int, outcome) -> None:
    state = 'ok' if outcome.ok else 'FAILED'
    print(f'  cases {done}/{total} done, {failed} failed ({outcome.label}: {state}, '
          f'{outcome.wall_time_s:.1f} s)', file=sys.stderr, flush=True)


def _study_options(args: argparse.Namespace) -> RunOptions:
    """The study's RunOptions, checked (before any output folder is made)."""
    from harpy_bringup.studies import RunOptions
    if args.cluster is not None and args.workers is not None:
        raise CliError('--workers sets local processes; with --cluster the cluster has its own workers')
    options = RunOptions(backend=args.backend, realtime=args.realtime, multiprocess=args.multiprocess,
                         executor=args.executor, workers=args.workers, cluster=args.cluster,
                         progress=_study_progress)
    options.check()
    return options


def _study_folder(out: Path | None, study: str) -> Path:
    """Where the study writes: ``--out``, refused up front when it already holds results; by
    default a new STUDY_RUNS/<study>/<date-time> folder, so that a second run overwrites nothing."""
    from harpy_bringup.studies import LATEST_LINK, new_run_folder
    if out is not None:
        _check_new_folder(out, '--out folder', hint=f' (or drop --out: each run then gets a new '
                                                    f'{STUDY_RUNS / study}/<date-time>)')
        return out
    folder = new_run_folder(STUDY_RUNS / study)
    print(f'writing to {folder} ({folder.parent / LATEST_LINK} links to it)', file=sys.stderr, flush=True)
    return folder


def _json_ready(value):
    """NaN and infinities as null: JSON has no numbers for them."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(item) for item in value]
    return value


def _finish_study(result, json_path: Path | None) -> int:
    """Print the study's table, write its JSON; exit code 1 when a case failed."""
    print(result.table())
    if json_path is not None:
        json_path.write_text(json.dumps(_json_ready(result.as_dict()), indent=2))
    return 0 if all(outcome.ok for outcome in result.outcomes) else 1


def _compare(args: argparse.Namespace) -> int:
    from harpy_bringup import studies
    push = args.push if args.push is not None else _push(DEFAULT_PUSH)
    options = _study_options(args)
    result = studies.compare_qp(_study_folder(args.out, args.command), duration_s=args.duration, push=push,
                                options=options)
    return _finish_study(result, args.json)


def _sweep(args: argparse.Namespace) -> int:
    from harpy_bringup import studies
    for thrust in args.thrusts:
        _check_thrust(thrust)
    if len(set(args.thrusts)) != len(args.thrusts):
        raise CliError(f'each thrust once, please: got {" ".join(f"{t:g}" for t in args.thrusts)}')
    push = args.push if args.push is not None else _push(DEFAULT_PUSH)
    frames = tuple(dict.fromkeys((THRUST_FRAMES[0], args.thrust_frame)))
    options = _study_options(args)
    result = studies.sweep_thrust(_study_folder(args.out, args.command), thrusts=args.thrusts,
                                  duration_s=args.duration, push=push, options=options, thrust_frames=frames)
    return _finish_study(result, args.json)


def _check_driver(args: argparse.Namespace) -> int:
    from harpy_bringup.driver_check_node import default_expectations, run_check, write_json
    try:
        expect = default_expectations(args.sensor_qos, effort_topic=args.effort_array)
    except ValueError as error:
        raise CliError(str(error)) from None
    report = run_check(args.duration, expect, wait_s=args.wait, effort_topic=args.effort_array)
    print(report.table())
    if args.json is not None:
        write_json(report, args.json)
    return 0 if report.passed else CHECK_FAILED


def _robustness(args: argparse.Namespace) -> int:
    from harpy_bringup import robustness

    def progress(done: int, total: int, what: str) -> None:
        print(f'  [{done}/{total}] {what}', file=sys.stderr, flush=True)
    if args.json is not None and not args.json.parent.is_dir():
        raise CliError(f'{args.json.parent} is not a folder; --json needs an existing folder')
    if args.cluster is not None and args.workers is not None:
        raise CliError('--workers sets local processes; with --cluster the cluster has its own workers')
    settings = robustness.QUICK if args.quick else robustness.StudySettings()
    print(f'robustness study ({"quick" if args.quick else "full"}), {robustness.LOOP_NOTE}',
          file=sys.stderr, flush=True)
    result = robustness.run_study(settings, workers=args.workers, progress=progress, cluster=args.cluster)
    print(result.table())
    if args.json is not None:
        args.json.write_text(json.dumps(result.as_json(), indent=2))
    return 0


COMMANDS = {'run': _run, 'bag': _bag, 'compare-qp': _compare, 'sweep-thrust': _sweep,
            'check-driver': _check_driver, 'urdf': _urdf, 'robustness': _robustness}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``harpy`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print('harpy: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into a command that stopped reading (e.g. `| head`): not an error.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (CliError, ModelConfigError, ParameterConfigError, BagError, GraphError, StudyError, PoolError,
            OSError) as error:
        print(f'harpy: error: {error}', file=sys.stderr)
        return EXIT_USAGE


def graph_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run harpy_bringup harpy_graph``: the same as ``harpy run``."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    if '--ros-args' in arguments:
        arguments = arguments[:arguments.index('--ros-args')]
    return main(['run', *arguments])
