"""node_main's CPU affinity and real-time priority: the ``cpu_affinity`` text parsed by parse_cpus
(pure), and a node's console script started with ``-p cpu_affinity:=...`` running with every thread
pinned, or refusing a CPU it may not use with one 'error:' line and exit code 2; started with
``-p realtime_priority:=N``, every thread under SCHED_FIFO at N, or, where the system refuses (here:
without CAP_SYS_NICE and with an rtprio limit of 0), a warning and the node running on (as a user
starts it, on the session's own ROS domain from conftest). Waits are on conditions (the node saying
what it did)."""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Callable

import pytest

from harpy_msgs_py.node_main import parse_cpus
from ros_helpers import fifo_allowed, poll_until

AVAILABLE = sorted(os.sched_getaffinity(0))
FIRST = AVAILABLE[0]
UNAVAILABLE = max(AVAILABLE) + 1
SCRIPT = Path(sys.executable).with_name('harpy-control')
two_cpus = pytest.mark.skipif(AVAILABLE[:2] != [0, 1], reason='needs CPUs 0 and 1')


# ------------------------------------------------------------------ parse_cpus

def test_empty_text_is_no_pin():
    assert parse_cpus('') == set()
    assert parse_cpus(' , ') == set()


def test_a_single_cpu():
    assert parse_cpus(str(FIRST)) == {FIRST}
    assert parse_cpus(f' {FIRST} ') == {FIRST}


@two_cpus
@pytest.mark.parametrize('text', ['0,1', '1,0', '0-1', '0 - 1', '0,0-1', '0,1,', '0-0,1-1'])
def test_lists_and_ranges(text):
    assert parse_cpus(text) == {0, 1}


@pytest.mark.parametrize('text, named', [
    (str(UNAVAILABLE), f'[{UNAVAILABLE}]'),
    (f'{FIRST},{UNAVAILABLE}', f'[{UNAVAILABLE}]'),
    (f'{FIRST}-{UNAVAILABLE + 1}', f'{UNAVAILABLE}, {UNAVAILABLE + 1}]'),
    ('99', '99'),
])
def test_a_cpu_this_process_may_not_use_is_refused_by_number(text, named):
    if 99 in AVAILABLE and text == '99':
        pytest.skip('CPU 99 is available here')
    with pytest.raises(ValueError, match='not available') as error:
        parse_cpus(text)
    assert named in str(error.value) and 'cpu_affinity' in str(error.value)


@pytest.mark.parametrize('text', ['a', 'zero', '0.5', '-1', '0-', '-', '0-1-2', '1;2', '0:1', '1-0'])
def test_garbage_is_refused(text):
    with pytest.raises(ValueError, match='cpu_affinity') as error:
        parse_cpus(text)
    assert repr(text) in str(error.value)                 # the part it could not read


# ------------------------------------------------------------------ the console script

def _cpus_allowed(pid: int) -> dict[int, str]:
    """Cpus_allowed_list of every thread of process ``pid``, by thread id."""
    allowed = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            status = (task / 'status').read_text()
        except FileNotFoundError:
            continue                    # the thread ended meanwhile
        line = next(line for line in status.splitlines() if line.startswith('Cpus_allowed_list:'))
        allowed[int(task.name)] = line.split(':', 1)[1].strip()
    return allowed


@pytest.mark.parametrize('value', [str(FIRST), f"'{FIRST}'"], ids=['integer', 'string'])
def test_console_script_runs_pinned(domain_id, value):
    # `-p cpu_affinity:=0` is typed as an integer by ROS, `'0'` as a string (how the graph passes
    # it): both pin every thread of the process, the DDS threads included, to that CPU. The node
    # joins the graph while it is still being built and pins itself after, so the threads are
    # read once it has said so.
    assert SCRIPT.is_file()
    allowed, output, code = _run_until_said([str(SCRIPT), '--ros-args', '-p', f'cpu_affinity:={value}'],
                                            'pinned to CPUs', _cpus_allowed)
    assert code == 0, output
    assert len(allowed) > 1, allowed                   # the main thread and the DDS threads
    assert set(allowed.values()) == {str(FIRST)}, allowed
    assert f'pinned to CPUs [{FIRST}]' in output


def test_console_script_refuses_an_unavailable_cpu_in_one_line(domain_id):
    if 99 in AVAILABLE:
        pytest.skip('CPU 99 is available here')
    done = subprocess.run([str(SCRIPT), '--ros-args', '-p', 'cpu_affinity:=99'],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith('error:')]
    assert len(errors) == 1, done.stderr
    assert 'cpu_affinity' in errors[0] and '99' in errors[0]
    assert 'Traceback' not in done.stderr


# ------------------------------------------------------------------ real-time priority

def _scheduling(pid: int) -> dict[int, tuple[int, int]]:
    """(policy, priority) of every thread of process ``pid``, by thread id."""
    threads = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            threads[int(task.name)] = (os.sched_getscheduler(int(task.name)),
                                       os.sched_getparam(int(task.name)).sched_priority)
        except ProcessLookupError:
            continue                    # the thread ended meanwhile
    return threads


def _run_until_said(command: list[str], said: str, inspect: Callable[[int], dict]) -> tuple[dict, str, int]:
    """Start ``command``, wait until a line of its output contains ``said``, read ``inspect(pid)``,
    stop it with SIGINT; return what was read, the output and the exit code. (The node joins the
    graph while it is still being built and sets up its process after, so the threads are read once
    it has said so.)"""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
    reader.start()
    try:
        poll_until(lambda: any(said in line for line in lines) or process.poll() is not None,
                   f'the node to say {said!r}')
        assert process.poll() is None, ''.join(lines)
        inspected = inspect(process.pid)
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=15)
        reader.join(timeout=5)
    return inspected, ''.join(lines), process.returncode


@pytest.mark.skipif(not fifo_allowed(), reason='this system refuses SCHED_FIFO (see the refusal test)')
def test_console_script_runs_every_thread_under_fifo_at_its_priority(domain_id):
    threads, output, code = _run_until_said([str(SCRIPT), '--ros-args', '-p', 'realtime_priority:=7'],
                                            'real-time priority: SCHED_FIFO 7', _scheduling)
    assert code == 0, output
    assert len(threads) > 1, threads                    # the main thread and the DDS threads
    assert set(threads.values()) == {(os.SCHED_FIFO, 7)}, threads


def _refusing_system() -> list[str] | None:
    """A command prefix under which SCHED_FIFO is refused: none needed where it is refused
    already; as root, setpriv without CAP_SYS_NICE (the rtprio limit must then be 0)."""
    if not fifo_allowed():
        return []
    if os.geteuid() == 0 and shutil.which('setpriv') and resource.getrlimit(resource.RLIMIT_RTPRIO)[0] == 0:
        return ['setpriv', '--bounding-set=-sys_nice', '--inh-caps=-sys_nice']
    return None


@pytest.mark.skipif(_refusing_system() is None, reason='cannot make this system refuse SCHED_FIFO')
def test_a_refused_realtime_priority_warns_and_the_node_runs_on(domain_id):
    threads, output, code = _run_until_said(
        [*_refusing_system(), str(SCRIPT), '--ros-args', '-p', 'realtime_priority:=7'], 'refused', _scheduling)
    assert code == 0, output
    assert 'real-time priority 7 refused' in output and 'rtprio' in output
    assert 'Traceback' not in output
    assert {policy for policy, _ in threads.values()} == {os.SCHED_OTHER}, threads


@pytest.mark.parametrize('parameter, value', [('realtime_priority', '100'), ('blas_threads', '-1')])
def test_console_script_refuses_a_process_parameter_out_of_range_in_one_line(domain_id, parameter, value):
    done = subprocess.run([str(SCRIPT), '--ros-args', '-p', f'{parameter}:={value}'],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and parameter in errors[0], done.stderr
    assert 'Traceback' not in done.stderr
