"""The harpy CLI: --help everywhere, one-line errors with exit code 2, and a real recorded run
inspected and plotted through the console script, as a user would."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harpy_bringup import cli
from ros_helpers import poll_until

HARPY = str(Path(sys.executable).parent / 'harpy')


@pytest.mark.parametrize('command', [[], ['run'], ['bag'], ['bag', 'info'], ['bag', 'plot'], ['bag', 'recover'],
                                     ['bag', 'render'], ['urdf'],
                                     ['compare-qp'], ['sweep-thrust'], ['check-driver'], ['robustness']])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*command, '--help'])
    assert exit_info.value.code == 0
    assert 'usage: harpy' in capsys.readouterr().out


@pytest.mark.parametrize('arguments, problem', [
    (['run', '--duration', '-1'], 'must be > 0'),
    (['run', '--duration', 'nan'], 'finite'),
    (['run', '--push', '1:2'], 'FX,FY'),
    (['run', '--push', 'soon:1,2'], 'numbers'),
    (['run', '--thrust', '45'], 'below the weight'),
    (['run', '--thrust', '-3'], '>= 0'),
    (['run', '--wz', 'nan'], 'finite'),
    (['run', '--wz', 'left'], 'not a number'),
    (['sweep-thrust', '0', '60'], 'below the weight'),
    (['sweep-thrust'], 'required'),
    (['frobnicate'], 'invalid choice'),
    (['bag', 'info', '/no/such/bag'], 'bag'),
    (['run', '--cpu-affinity', 'bad'], 'NODE=CPUS'),
    (['run', '--cpu-affinity', '=0'], 'NODE=CPUS'),
    (['run', '--cpu-affinity', 'harpy_sim='], 'no CPU'),
    (['run', '--cpu-affinity', 'harpy_sim=zero'], 'not a CPU number'),
    (['run', '--cpu-affinity', f'harpy_sim={max(os.sched_getaffinity(0)) + 1}'], 'not available'),
    (['run', '--kill', 'harpy_cp_planner'], 'NODE@T'),
    (['run', '--kill', 'harpy_cp_planner@-1'], '>= 0'),
    (['run', '--kill', 'harpy_cp_planner@inf'], 'finite'),
    (['run', '--record', '/proc/harpy_bag'], 'cannot write the bag folder'),
    (['check-driver', '--duration', '0.5'], 'must be >= 1'),
    (['check-driver', '--sensor-qos', 'fast'], 'invalid choice'),
    (['check-driver', '--wait', '0'], 'must be > 0'),
    (['sweep-thrust', '0', '--workers', '0'], 'must be >= 1'),
    (['sweep-thrust', '0', '10', '0'], 'each thrust once'),
    (['sweep-thrust', '0', '--backend', 'direct', '--realtime'], 'direct loop runs neither'),
    (['compare-qp', '--backend', 'direct', '--multiprocess'], 'direct loop runs neither'),
    (['run', '--thrust-frame', 'tilted'], 'invalid choice'),
    (['run', '--thrust-qp', '--thrust-frame', 'body'], 'cannot make'),
    (['run', '--wz', '0.5', '--thrust-frame', 'body'], 'cannot make'),
    (['sweep-thrust', '0', '--thrust-frame', 'sideways'], 'invalid choice'),
    (['compare-qp', '--workers', '2', '--cluster', 'tcp://127.0.0.1:9'], 'with --cluster'),
    (['run', '--realtime', '--realtime-priority', '100'], 'to 99'),
    (['run', '--realtime', '--realtime-priority', 'high'], 'integer'),
])
def test_errors_are_one_line_and_exit_2(arguments, problem, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(arguments)
    except SystemExit as exit_info:
        code = exit_info.code
    assert code == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1, error
    assert problem in error
    assert not any(tmp_path.iterdir()), 'a refused command left files behind (e.g. a study folder)'


@pytest.mark.parametrize('arguments, problem', [
    (['--cpu-affinity', 'harpy_sim=0'], 'multiprocess'),
    (['--multiprocess', '--cpu-affinity', 'harpy_nobody=0'], 'unknown nodes'),
    (['--kill', 'harpy_nobody@1'], 'cannot kill unknown node'),
])
def test_cpu_affinity_the_graph_refuses_is_one_line_and_exit_2(domain_id, arguments, problem):
    # Valid NODE=CPUS text that the graph refuses (GraphError) before any node starts: pins are for
    # node processes (the multiprocess graph only), and for the graph's own nodes. Through the
    # console script, as a user runs it (the graph runs its own rclpy context).
    done = subprocess.run([HARPY, 'run', '--duration', '1', *arguments], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2, done.stderr
    error = done.stderr.strip()
    assert len(error.splitlines()) == 1, error
    assert error.startswith('harpy: error:') and problem in error
    assert done.stdout == ''


def test_run_records_a_bag_that_info_and_plot_read(tmp_path):
    bag_dir = tmp_path / 'run'
    summary_file = tmp_path / 'summary.json'
    environment = dict(os.environ)
    run = subprocess.run([HARPY, 'run', '--duration', '3', '--record', str(bag_dir), '--json', str(summary_file)],
                         capture_output=True, text=True, env=environment, timeout=240)
    assert run.returncode == 0, run.stderr
    assert 'survived' in run.stdout and 'step frequency' in run.stdout
    summary = json.loads(summary_file.read_text())
    assert summary['survived'] and summary['duration_s'] == pytest.approx(3.0, abs=0.01)
    # Where the control nodes' callback time went: printed and in the JSON, per node and stage.
    assert 'time per tick' in run.stdout and 'harpy_control: inputs' in run.stdout
    assert set(summary['time_per_tick_us']) == {'harpy_control'}
    assert all(stages['total'] > 0.0 for stages in summary['time_per_tick_us'].values())
    # Lockstep has no wall-clock deadlines: no verdict line, and kept_up is null.
    assert not [line for line in run.stdout.splitlines() if line.startswith('real time')]
    assert summary['kept_up'] is None

    info = subprocess.run([HARPY, 'bag', 'info', str(bag_dir)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    for topic in ('/joint_states', '/planner/footstep', '/state_estimate/odom', '/thrusters/command'):
        assert topic in info.stdout

    plots = tmp_path / 'plots'
    plot = subprocess.run([HARPY, 'bag', 'plot', str(bag_dir), '-o', str(plots)], capture_output=True,
                          text=True, timeout=120)
    assert plot.returncode == 0, plot.stderr
    pngs = sorted(path.name for path in plots.glob('*.png'))
    assert len(pngs) == 4, pngs
    for path in plots.glob('*.png'):
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'

    # A bag cut off as a killed recorder leaves it (no footer, last chunk torn) is read up to its
    # last complete chunk, and `bag recover` rewrites it into a complete bag.
    cut = tmp_path / 'cut'
    cut.mkdir()
    (cut / 'metadata.yaml').write_text((bag_dir / 'metadata.yaml').read_text().replace('run_0.mcap', 'cut_0.mcap'))
    data = (bag_dir / 'run_0.mcap').read_bytes()
    (cut / 'cut_0.mcap').write_bytes(data[:len(data) * 2 // 3])
    info_cut = subprocess.run([HARPY, 'bag', 'info', str(cut)], capture_output=True, text=True, timeout=60)
    assert info_cut.returncode == 0 and 'INCOMPLETE' in info_cut.stdout
    recovered = subprocess.run([HARPY, 'bag', 'recover', str(cut), str(tmp_path / 'recovered')],
                               capture_output=True, text=True, timeout=60)
    assert recovered.returncode == 0 and 'complete' in recovered.stdout, recovered.stderr

    again = subprocess.run([HARPY, 'run', '--duration', '1', '--record', str(bag_dir)], capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1, again.stderr


def test_ctrl_c_ends_the_run_cleanly_with_a_summary_and_a_complete_bag(tmp_path):
    import signal

    from harpy_bringup import bag_tools
    bag_dir = tmp_path / 'interrupted'
    process = subprocess.Popen([HARPY, 'run', '--duration', '60', '--record', str(bag_dir)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    def recording() -> bool:
        assert process.poll() is None, 'harpy run ended before it was interrupted'
        return (bag_dir / 'metadata.yaml').is_file() and bag_tools.bag_info(bag_dir).message_count >= 2000
    try:
        poll_until(recording, '2000 recorded messages', timeout=60.0, period=0.2)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:      # a run still going would hold this ROS domain for the next test
            process.kill()
            process.communicate()
    assert process.returncode == 0, err
    assert 'interrupted' in out and 'survived' in out
    assert 'Traceback' not in err and 'FATAL' not in err
    info = bag_tools.bag_info(bag_dir)
    assert info.complete and info.message_count >= 2000


def test_a_full_disk_is_a_clear_error_and_the_run_goes_on(tmp_path):
    # A disk that fills up mid-run, made with a file size limit (RLIMIT_FSIZE, with SIGXFSZ ignored
    # so writes fail with EFBIG as they would with ENOSPC): the recorder logs the failed writes and
    # that the bag could not be finished, and the graph runs to its end and prints its summary.
    import resource
    import signal

    def limit_file_size():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    bag = tmp_path / 'run'
    # Every observation at the control rate: a bag of every tick, well past the limit.
    completed = subprocess.run([HARPY, 'run', '--duration', '3', '--record', str(bag), '--observe-rate', '500'],
                               preexec_fn=limit_file_size, capture_output=True, text=True, timeout=180)
    assert completed.returncode == 0, completed.stderr[-2000:]
    assert 'survived' in completed.stdout
    assert 'could not be finished' in completed.stderr
    assert 'could not be written' in completed.stderr


def test_a_study_writes_json_with_where_each_case_ran(tmp_path):
    report = tmp_path / 'sweep.json'
    done = subprocess.run([HARPY, 'sweep-thrust', '0', '10', '--duration', '1.5', '--backend', 'direct',
                           '--workers', '2', '--out', str(tmp_path / 'out'), '--json', str(report)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'cases 2/2 done, 0 failed' in done.stderr
    document = json.loads(report.read_text())   # strict JSON: NaN written as null
    assert document['study'] == 'sweep-thrust'
    assert [run['thrust_n'] for run in document['runs']] == [0.0, 10.0]
    assert all(run['ran_on'].startswith('direct loop (no ROS)') and run['error'] is None
               for run in document['runs'])
    assert 'thrust_10N: direct loop (no ROS)' in done.stdout


STUDIES_TWICE = [
    pytest.param(['compare-qp', '--duration', '1.5'], 'compare-qp', id='compare-qp'),
    pytest.param(['sweep-thrust', '0', '--duration', '1.5'], 'sweep-thrust', id='sweep-thrust'),
]
"""The study verbs of `harpy --help` that write files, with their defaults but the shortest run the
CLI offers, and the folder their default output goes under. (`harpy robustness` writes nothing but
its table and an optional --json, so a second run has nothing to collide with; running its --quick
study twice would cost 8-13 minutes of the suite.)"""


def _folder_of(stderr: str) -> Path:
    """The run folder a study says it writes to ('writing to DIR (...)' on stderr)."""
    line = next(line for line in stderr.splitlines() if line.startswith('writing to '))
    return Path(line.split()[2])


@pytest.mark.parametrize('arguments, study', STUDIES_TWICE)
def test_a_study_runs_twice_with_its_defaults_and_overwrites_nothing(tmp_path, arguments, study):
    # Issue 33: the second `harpy sweep-thrust ...` failed every case (the recorder refuses to
    # overwrite the first run's bags). Each invocation now writes a new folder of its own.
    runs = [subprocess.run([HARPY, *arguments], cwd=tmp_path, capture_output=True, text=True, timeout=900)
            for _ in range(2)]
    for done in runs:
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        assert 'FAILED' not in done.stdout + done.stderr and 'plot: None' not in done.stdout
    first, second = (tmp_path / _folder_of(done.stderr) for done in runs)
    base = tmp_path / cli.STUDY_RUNS / study
    assert first != second and first.parent == second.parent == base
    assert (base / 'latest').resolve() == second.resolve()
    for folder, done in zip((first, second), runs):
        bags = sorted(path.parent.name for path in folder.glob('*/metadata.yaml'))
        assert bags and all(f'{bag}: graph' in done.stdout for bag in bags), bags
        assert f'plot: {folder.relative_to(tmp_path)}/' in done.stdout


@pytest.mark.parametrize('arguments', [['compare-qp'], ['sweep-thrust', '0', '10']])
def test_a_study_refuses_an_out_that_holds_results_before_any_case_runs(tmp_path, arguments, capsys):
    out = tmp_path / 'results'
    (out / 'thrust_0N').mkdir(parents=True)
    (out / 'thrust_0N' / 'metadata.yaml').write_text('a bag of an earlier run\n')
    assert cli.main([*arguments, '--duration', '1', '--out', str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''                       # no table: nothing ran
    error = captured.err.strip()
    assert len(error.splitlines()) == 1, error
    assert error.startswith(f'harpy: error: {out} exists and is not an empty folder') and '--out' in error
    assert [path.relative_to(out) for path in out.rglob('*')] == [Path('thrust_0N'),
                                                                   Path('thrust_0N/metadata.yaml')]


def test_run_thrust_qp_sets_the_planners_thrust_in_qp():
    args = cli.build_parser().parse_args(['run', '--thrust-qp'])
    assert args.thrust_qp is True
    assert cli.build_parser().parse_args(['run']).thrust_qp is False


def test_run_wz_is_the_yaw_rate_command_and_turns_the_graph(tmp_path):
    assert cli.build_parser().parse_args(['run']).wz == 0.0
    assert cli.build_parser().parse_args(['run', '--wz', '-0.5']).wz == -0.5
    # Through the console script: 2 s at 0.5 rad/s turn the robot by 1 rad, within the issue's
    # +/- 20 % (tests/test_turning.py), and the summary says so.
    summary_file = tmp_path / 'summary.json'
    run = subprocess.run([HARPY, 'run', '--duration', '2', '--wz', '0.5', '--no-markers', '--json',
                          str(summary_file)], capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    assert 'yaw turned' in run.stdout and 'commanded +0.500 rad/s' in run.stdout
    summary = json.loads(summary_file.read_text())
    assert summary['survived']
    assert summary['yaw_turned_rad'] == pytest.approx(1.0, rel=0.2)


def test_thrust_frame_flags_reach_the_run_and_the_sweep():
    parser = cli.build_parser()
    assert parser.parse_args(['run']).thrust_frame is None          # the model's thrusters.frame
    assert parser.parse_args(['run', '--thrust-frame', 'body']).thrust_frame == 'body'
    assert parser.parse_args(['sweep-thrust', '0']).thrust_frame == 'world'


def test_sweep_thrust_body_frame_rows_stand_beside_the_world_rows(tmp_path):
    # Through the console script: --thrust-frame body runs every thrust twice, world rows first,
    # and the table and JSON say which frame each row is.
    report = tmp_path / 'sweep.json'
    done = subprocess.run([HARPY, 'sweep-thrust', '15', '--duration', '1.5', '--backend', 'direct',
                           '--thrust-frame', 'body', '--workers', '2', '--out', str(tmp_path / 'out'),
                           '--json', str(report)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    runs = json.loads(report.read_text())['runs']
    assert [(run['label'], run['thrust_frame']) for run in runs] == [('thrust_15N', 'world'),
                                                                   ('thrust_15N_body', 'body')]
    rows = [line.split()[0] for line in done.stdout.splitlines() if line.startswith(('world ', 'body '))]
    assert rows == ['world', 'body']


REALTIME_LIMITS = {'late_tick_limit': 0.005, 'latency_p99_limit_ms': 2.0}
"""The limits a realtime sim reports with its figures (config/sim_node.yaml at rtf 1)."""


def test_a_realtime_summary_says_whether_the_run_kept_up_with_the_sims_limits():
    # Within both limits (0.4 % late, p99 1.9 ms): kept up. Beyond (31 %, 7.35 ms): both misses, each
    # with its limit, and what to try next, which depends on whether the graph ran as one process.
    within = {'late_tick_fraction': 0.004, 'command_latency_p99_ms': 1.9, **REALTIME_LIMITS}
    lines = cli._timing_lines(within, realtime=True).splitlines()
    assert 'real time         kept up (late ticks <= 0.5 %, command latency p99 <= 2 ms)' in lines
    assert cli.missed_deadlines(within) == []
    beyond = {'late_tick_fraction': 0.31, 'command_latency_p99_ms': 7.35, **REALTIME_LIMITS}
    for multiprocess in (False, True):
        lines = cli._timing_lines(beyond, realtime=True, multiprocess=multiprocess).splitlines()
        verdict = lines.index('real time         missed: 31.0 % of the ticks late (limit 0.5 %), '
                              'command latency p99 7.35 ms (limit 2 ms)')
        assert lines[verdict + 1].strip() == cli.KEEP_UP_HINTS[multiprocess]
    assert ('--multiprocess' in cli.KEEP_UP_HINTS[False]) and ('--multiprocess' not in cli.KEEP_UP_HINTS[True])


def test_a_summary_without_the_sims_limits_gives_no_verdict():
    # Lockstep (the sim reports no deadlines) or a realtime run whose sim sent no report.
    figures = {'late_tick_fraction': 0.31, 'command_latency_p99_ms': 7.35}
    assert cli.missed_deadlines(figures) is None
    for lines in (cli._timing_lines(figures, realtime=True),
                  cli._timing_lines({**figures, **REALTIME_LIMITS}, realtime=False)):
        assert not [line for line in lines.splitlines() if line.startswith('real time')]
