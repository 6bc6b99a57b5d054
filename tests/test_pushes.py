"""Scripted pushes: the text form round-trips, bad text is refused with a message naming the
problem, and the module loads without PyBullet or ROS (the CLI and the studies import it)."""

import subprocess
import sys

import pytest

from harpy_sim_node.pushes import Push, parse_push, parse_pushes


def test_push_text_round_trip_and_errors():
    assert parse_push('2:10,-5') == Push(2.0, (10.0, -5.0, 0.0), Push.DEFAULT_DURATION_S)
    assert parse_push('0.5:1,2,3:0.25') == Push(0.5, (1.0, 2.0, 3.0), 0.25)
    push = Push(1.5, (4.0, 0.0, 0.0), 0.2)
    assert parse_push(push.as_text()) == push
    assert parse_pushes('') == () and len(parse_pushes('1:1,1; 2:2,2')) == 2
    for bad, problem in [('2', 'T:FX,FY'), ('2:1', 'FX,FY'), ('x:1,2', 'numbers'),
                         ('1:1,2:0', 'DUR > 0'), ('1:inf,2', 'finite')]:
        with pytest.raises(ValueError, match=problem):
            parse_push(bad)


def test_pushes_load_without_pybullet_or_rclpy():
    loaded = subprocess.run([sys.executable, '-c', 'import sys, harpy_sim_node.pushes; '
                             'print(sorted(m for m in ("pybullet", "rclpy") if m in sys.modules))'],
                            capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == '[]'
