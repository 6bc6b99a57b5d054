"""node_main's CPU affinity: the ``cpu_affinity`` text parsed by parse_cpus (pure), and a node's
console script started with ``-p cpu_affinity:=...`` running with every thread pinned, or refusing a
CPU it may not use with one 'error:' line and exit code 2 (as a user starts it, on the session's own
ROS domain from conftest). Waits are on conditions (the node saying it is pinned)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from harpy_msgs_py.node_main import parse_cpus
from ros_helpers import poll_until

AVAILABLE = sorted(os.sched_getaffinity(0))
FIRST = AVAILABLE[0]
UNAVAILABLE = max(AVAILABLE) + 1
SCRIPT = Path(sys.executable).with_name('harpy-leg-controller')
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
    process = subprocess.Popen([str(SCRIPT), '--ros-args', '-p', f'cpu_affinity:={value}'],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
    reader.start()
    try:
        poll_until(lambda: any('pinned to CPUs' in line for line in lines) or process.poll() is not None,
                   'the node to say it is pinned')
        assert process.poll() is None, ''.join(lines)
        allowed = _cpus_allowed(process.pid)
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=15)
        reader.join(timeout=5)
    output = ''.join(lines)
    assert process.returncode == 0, output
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
