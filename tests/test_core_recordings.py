"""The cores reproduce the recordings of the code before issue 30's speed-ups (tests/data/core_recordings.npz,
written by tests/core_recording.py): each recorded call's result and the core's counters after it,
within core_recording.TOLERANCE for floats, equal for integers, flags and texts."""

import numpy as np
import pytest

from core_recording import CORES, RECORDINGS, SCENARIOS, TOLERANCE, replay, scenario_arrays


@pytest.fixture(scope='module')
def recordings():
    with np.load(RECORDINGS) as data:
        return {key: data[key] for key in data.files}


def assert_matches(replayed: dict, recorded: dict) -> None:
    assert sorted(replayed) == sorted(recorded)
    for key, expected in recorded.items():
        actual = replayed[key]
        assert actual.shape == expected.shape, key
        if expected.dtype.kind == 'f':
            error = np.abs(actual - expected)
            worst = int(np.argmax(error / (1.0 + np.abs(expected)))) if error.size else 0
            assert np.all(error <= TOLERANCE * (1.0 + np.abs(expected))), \
                f'{key}: differs by {error.flat[worst]:.3g} at flat index {worst}'
        else:
            assert np.array_equal(actual, expected), key


@pytest.mark.parametrize('core', CORES)
@pytest.mark.parametrize('scenario', SCENARIOS)
def test_core_reproduces_recording(recordings, scenario, core):
    recorded = scenario_arrays(recordings, scenario)
    config, _ = SCENARIOS[scenario]
    expected = {key: value for key, value in recorded.items() if key.startswith(f'{core}/out/')}
    assert expected, f'no recording of {core} in {scenario}'
    assert_matches(replay(config, recorded, core), expected)


def test_recordings_cover_the_paths(recordings):
    """The scenarios reach what they are there for (core_recording's docstring): foothold limits,
    the friction cone and hastened steps in the pushed walk, QP solves with horizontal thrust and a
    moving omega, the slip gate, the leg controller's own footsteps; steps and no fall in each."""
    walk = scenario_arrays(recordings, 'walk_push')
    assert walk['planner/out/out.clipped'].sum() > 0
    assert walk['leg_controller/out/cone_clamps'][-1] > 0 and walk['leg_controller/out/hastened_steps'][-1] > 0
    thrust = scenario_arrays(recordings, 'thrust_in_qp')
    assert np.any(np.abs(thrust['planner/out/out.horizontal_thrust']) > 0.0)
    assert len(np.unique(thrust['planner/out/out.omega'])) > 2         # the slew moved omega
    body = scenario_arrays(recordings, 'body_slip_latency')
    assert body['estimator/out/slipping_foot_updates'][-1] > 0
    outage = scenario_arrays(recordings, 'planner_outage')
    assert outage['leg_controller/out/planner_fallback_ticks'][-1] > 0
    for name in SCENARIOS:
        arrays = scenario_arrays(recordings, name)
        assert arrays['leg_controller/out/steps'][-1] >= 4 and not arrays['leg_controller/out/fallen'][-1]
