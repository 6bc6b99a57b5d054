"""SlopeTerrain against plane geometry: every expectation is built from points on the ground or from
trigonometry, not from the module's own formulas."""

import math

import numpy as np
import pytest

from harpy_msgs_py.spatial import rotation_matrix
from harpy_msgs_py.terrain import SlopeTerrain

POINTS = np.random.default_rng(3).uniform(-4.0, 4.0, (40, 2))


def ground_point(terrain, x, y):
    return np.array([x, y, terrain.height(x, y)])


def test_flat_terrain_is_the_plane_z_0():
    terrain = SlopeTerrain()
    assert terrain.flat
    for x, y in POINTS:
        assert terrain.height(x, y) == 0.0
        np.testing.assert_array_equal(terrain.normal(x, y), [0.0, 0.0, 1.0])


@pytest.mark.parametrize('slope, heading', [(20.0, 0.0), (35.0, 30.0), (-25.0, 135.0), (55.0, -90.0)])
def test_single_plane_rises_by_tan_theta_per_metre_uphill(slope, heading):
    terrain = SlopeTerrain(slope, heading)
    psi = math.radians(heading)
    uphill, lateral = np.array([math.cos(psi), math.sin(psi)]), np.array([-math.sin(psi), math.cos(psi)])
    for x, y in POINTS:
        base = np.array([x, y])
        # One metre uphill raises the ground by tan(theta); a step across leaves it level.
        rise = terrain.height(*(base + uphill)) - terrain.height(x, y)
        assert rise == pytest.approx(math.tan(math.radians(slope)), abs=1e-12)
        assert terrain.height(*(base + lateral)) == pytest.approx(terrain.height(x, y), abs=1e-12)
    assert terrain.height(0.0, 0.0) == 0.0                       # through the origin (start on it)


@pytest.mark.parametrize('slope, heading, start', [(20.0, 0.0, None), (35.0, 30.0, None),
                                                   (-40.0, 200.0, None), (30.0, 45.0, 1.0)])
def test_normal_is_unit_and_perpendicular_to_the_ground(slope, heading, start):
    terrain = SlopeTerrain(slope, heading, start)
    for x, y in POINTS:
        if start is not None and abs(terrain.along(x, y) - start) < 0.2:
            continue                                             # the kink: two planes meet
        n = terrain.normal(x, y)
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-14)
        assert n[2] > 0.0                                        # out of the ground, upwards
        p = ground_point(terrain, x, y)
        for dx, dy in ((0.1, 0.0), (0.0, 0.1)):
            chord = ground_point(terrain, x + dx, y + dy) - p
            assert float(n @ chord) == pytest.approx(0.0, abs=1e-12)
        # The angle between the normal and the vertical is the slope (or 0 on the run-up).
        expected = abs(slope) if terrain.on_slope(x, y) else 0.0
        assert math.degrees(math.acos(n[2])) == pytest.approx(expected, abs=1e-9)


def test_run_up_is_flat_then_continuous_at_the_kink():
    start, slope = 1.5, 30.0
    terrain = SlopeTerrain(slope, 0.0, start)
    assert terrain.height(0.0, 0.0) == 0.0 and terrain.height(start - 1e-9, 2.0) == 0.0
    assert terrain.height(start + 1e-9, -2.0) == pytest.approx(0.0, abs=1e-8)
    assert terrain.height(start + 2.0, 0.3) == pytest.approx(2.0 * math.tan(math.radians(slope)))
    np.testing.assert_array_equal(terrain.normal(start - 0.1, 0.0), [0.0, 0.0, 1.0])


def test_downhill_run_up_falls_after_the_kink():
    terrain = SlopeTerrain(-20.0, 90.0, 1.0)                     # downhill along +y after 1 m
    assert terrain.height(5.0, 0.5) == 0.0
    assert terrain.height(0.0, 3.0) == pytest.approx(-2.0 * math.tan(math.radians(20.0)))


@pytest.mark.parametrize('slope, heading', [(0.0, 0.0), (25.0, 0.0), (40.0, 60.0), (-30.0, -120.0)])
def test_frame_quaternion_maps_x_to_the_uphill_tangent_and_z_to_the_normal(slope, heading):
    terrain = SlopeTerrain(slope, heading)
    rotation = rotation_matrix(np.array(terrain.frame_xyzw()))
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(rotation[:, 2], terrain.slope_normal(), atol=1e-14)
    e = terrain.uphill_tangent()
    np.testing.assert_allclose(rotation[:, 0], e, atol=1e-14)
    # e climbs at the slope angle along the heading and is a ground chord's direction.
    assert math.degrees(math.asin(e[2])) == pytest.approx(slope, abs=1e-9)
    chord = ground_point(terrain, e[0], e[1]) - ground_point(terrain, 0.0, 0.0)
    np.testing.assert_allclose(chord, e, atol=1e-12)


def test_projection_moves_along_gravity_onto_the_ground():
    terrain = SlopeTerrain(30.0, 15.0, 0.5)
    for x, y in POINTS:
        point = np.array([x, y, 3.0])
        projected = terrain.project(point)
        np.testing.assert_array_equal(projected[:2], point[:2])          # along gravity: x, y kept
        assert projected[2] == terrain.height(x, y)


@pytest.mark.parametrize('slope, heading', [(0.0, 0.0), (30.0, 0.0), (45.0, 70.0), (-35.0, 10.0)])
def test_sphere_drop_leaves_the_sphere_one_radius_from_the_plane(slope, heading):
    terrain, radius = SlopeTerrain(slope, heading), 0.02
    for x, y in POINTS[:10]:
        centre = np.array([x, y, terrain.height(x, y) + 0.7])
        dropped = centre - np.array([0.0, 0.0, terrain.sphere_drop(centre, radius)])
        # Distance from the dropped centre to the plane through the origin along the normal.
        assert float(terrain.slope_normal() @ dropped) == pytest.approx(radius, abs=1e-12)


@pytest.mark.parametrize('kwargs', [dict(slope_deg=60.0), dict(slope_deg=-60.0), dict(slope_deg=float('nan')),
                                    dict(slope_deg=float('inf')), dict(heading_deg=float('nan')),
                                    dict(start_m=-0.1), dict(start_m=float('inf'))])
def test_out_of_range_terrain_is_refused(kwargs):
    with pytest.raises(ValueError):
        SlopeTerrain(**kwargs)
