"""End to end, issue 9: node faults on the running graph (real rclpy/DDS, in-process and as
processes), and a simulator that stays physical after a fall.

Limits: stepping as issue 4 (tilt < 15 deg, |height - z0| < 5 cm, about one stance switch per step
period). A fallen robot under zero thrust and joint damping gains no energy: its base stays below
0.65 m (standing height is about 0.5 m) and its speed decays to rest.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from harpy_bringup import bag_tools
from harpy_bringup.graph import GraphOptions, run_graph
from harpy_msgs_py import contract
from harpy_msgs_py.model import config_dir
from harpy_msgs_py.names import CONTROL_NODE, PLANNER_NODE, SIM_NODE
from harpy_sim_node.pushes import Push

MAX_TILT_DEG = 15.0
MAX_HEIGHT_ERROR_M = 0.05
CONTROL_STATUS = f'{CONTROL_NODE}: loop'
SIM_STATUS = f'{SIM_NODE}: commands'


def check_stepping(result, model):
    summary = result.summary
    assert summary.survived
    assert summary.max_tilt_deg < MAX_TILT_DEG
    assert summary.height_error_max_m < MAX_HEIGHT_ERROR_M
    assert summary.step_frequency_hz == pytest.approx(1.0 / model.step_period, rel=0.2)


def test_lockstep_graph_keeps_stepping_for_ten_seconds_after_its_planner_died(domain_id, model):
    # The planner stage stops at 1 s. The leg controller places the feet from its own capture point
    # once the last footstep is stale (footstep_timeout_s), and the loop says so on /diagnostics;
    # the run goes on to the end, reported as one event line.
    result = run_graph(GraphOptions(duration_s=12.0, kills=((PLANNER_NODE, 1.0),)), domain_id=domain_id)
    check_stepping(result, model)
    assert result.summary.duration_s == pytest.approx(12.0, abs=0.01)
    assert len(result.events) == 1 and PLANNER_NODE in result.events[0]
    leg = result.diagnostics[CONTROL_STATUS]
    assert leg['planner_stale'] == 'True' and leg['planner_present'] == 'False'
    # The own placement runs from the kill plus footstep_timeout_s (0.1 s) to the end, 10.9 s of
    # ticks; the last report counted them up to one diagnostics period (steady time) before the end,
    # which is rtf times that in sim seconds of this run.
    parameters = yaml.safe_load((config_dir() / 'control_node.yaml').read_text())
    period_s = parameters[CONTROL_NODE]['ros__parameters']['diagnostics_period_s']
    report_age_s = float(result.timing['rtf']) * period_s
    assert int(leg['planner_fallback_ticks']) > 0.95 * (12.0 - 1.1 - report_age_s) * 500


def test_a_respawned_planner_takes_over_again(domain_id, model):
    result = run_graph(GraphOptions(duration_s=4.0, kills=((PLANNER_NODE, 1.0),), respawn=True),
                       domain_id=domain_id)
    check_stepping(result, model)
    assert len(result.events) == 1 and 'respawning' in result.events[0]
    leg = result.diagnostics[CONTROL_STATUS]
    assert leg['planner_stale'] == 'False' and leg['planner_present'] == 'True'


@pytest.mark.serial
def test_realtime_graph_goes_to_zero_thrust_and_damping_when_the_control_node_dies(domain_id):
    # Real time at half the wall clock (margin for a loaded machine), 15 N of thrust, the sim node
    # and the control node as processes: once the control node's process is killed the sim's
    # watchdog applies zero thrust and joint damping, as a driver's must.
    result = run_graph(GraphOptions(duration_s=3.0, thrust_n=15.0, realtime=True, realtime_factor=0.5,
                                    multiprocess=True, kills=((CONTROL_NODE, 1.5),)), domain_id=domain_id)
    sim = result.diagnostics[SIM_STATUS]
    assert float(sim['applied_thrust_n']) == 0.0
    assert sim['watchdog_joint'] == 'True' and sim['watchdog_thrust'] == 'True'


@pytest.mark.serial
def test_a_dead_node_process_leaves_the_run_going_and_is_respawned(domain_id, model, tmp_path):
    # Multiprocess: the planner's process gets SIGKILL at 2 s. One event line names it and its exit
    # code, --respawn starts it again, and the run ends normally with a complete bag.
    bag_dir = tmp_path / 'run'
    result = run_graph(GraphOptions(duration_s=5.0, multiprocess=True, record_dir=bag_dir,
                                    kills=((PLANNER_NODE, 2.0),), respawn=True), domain_id=domain_id)
    # The robot keeps stepping through the fault: no fall, tilt within the acceptance limit. (How
    # long the tick of the kill waits and when the new process answers depend on wall time, so this
    # run is not deterministic; the height band of the steady runs is not asked of it.)
    summary = result.summary
    assert summary.survived and summary.max_tilt_deg < MAX_TILT_DEG
    assert summary.step_frequency_hz == pytest.approx(1.0 / model.step_period, rel=0.2)
    assert result.events == [f'node {PLANNER_NODE} exited with code -9: respawning it']
    bag = bag_tools.read_bag(bag_dir)
    assert bag.complete
    # The bag spans the run, the fault included (loss-free recording is test_graph's concern).
    assert bag.count(contract.JOINT_STATES.name) >= 0.9 * 5.0 * 500


@pytest.mark.parametrize('realtime', [False, pytest.param(True, marks=pytest.mark.serial)])
def test_a_fallen_robot_gains_no_energy(domain_id, realtime):
    # A 15 N s push at 1 s (3.3 m/s to the 4.5 kg robot, three times the robustness study's
    # sagittal push limit; a 10 N s push was once recovered in real time) knocks the robot over
    # (while it tumbles, the push's 25 J may lift the torso higher than it stands); once down, the leg controller commands zero thrust and joint
    # damping. From a second after the fall on, to the end of the run (at least 3 s), the base stays
    # below 0.65 m, and from 3 s after the fall on it is at rest (in real time the commands arrive
    # one or more ticks late, and the driver holds the last one up to its watchdog: the damping must
    # stay stable under that latency).
    push = Push(1.0, (150.0, 0.0, 0.0), 0.1)
    result = run_graph(GraphOptions(duration_s=7.5, pushes=(push,), realtime=realtime,
                                    realtime_factor=0.5),
                       domain_id=domain_id)
    fell_at_s = result.summary.fell_at_s
    assert not result.summary.survived and fell_at_s < 3.5
    assert result.diagnostics[CONTROL_STATUS]['fallen'] == 'True'
    assert result.positions[result.times_s > fell_at_s + 1.0, 2].max() < 0.65
    speed = np.linalg.norm(result.velocities, axis=1)
    assert speed[result.times_s > fell_at_s + 3.0].max() < 0.05
