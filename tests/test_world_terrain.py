"""HarpyWorld on sloped ground (harpy_msgs_py.terrain, harpy_sim_node.ground) against PyBullet's own
geometry and Coulomb friction; the flat settings against today's world, bit for bit. (Beside
test_world.py, which would pass 500 lines with these.)"""

import math

import numpy as np
import pybullet
import pytest

from harpy_msgs_py.model import GRAVITY
from harpy_msgs_py.names import NUM_JOINTS
from harpy_sim_node.world import HarpyWorld, SimConfig

NO_THRUST = np.zeros((2, 3))

SLOPED_TERRAINS = [dict(slope_deg=30.0), dict(slope_deg=30.0, slope_start_m=1.0),
                   dict(slope_deg=-20.0, slope_start_m=0.5), dict(slope_deg=45.0, slope_heading_deg=180.0),
                   dict(slope_deg=25.0, slope_heading_deg=40.0, slope_start_m=0.8)]


def test_flat_terrain_settings_give_todays_world_bit_for_bit(model):
    # slope 0 is the ground plane z = 0 at the identity pose whatever the heading and run-up, so
    # the same commands give exactly the same states as the default world.
    trajectories = []
    for config in (SimConfig(), SimConfig(slope_deg=0.0, slope_heading_deg=40.0, slope_start_m=2.0)):
        with HarpyWorld(model, config) as world:
            shape = pybullet.getCollisionShapeData(world.ground_id, -1, physicsClientId=world.client_id)
            assert [entry[2] for entry in shape] == [pybullet.GEOM_PLANE]
            position, orientation = pybullet.getBasePositionAndOrientation(
                world.ground_id, physicsClientId=world.client_id)
            assert position == (0.0, 0.0, 0.0) and orientation == (0.0, 0.0, 0.0, 1.0)
            rng, states = np.random.default_rng(2), [world.ground_truth().position]
            for _ in range(150):
                world.step(rng.normal(0.0, 2.0, NUM_JOINTS), np.array([[0.0, 0.0, 6.0], [1.0, 0.0, 6.0]]))
                states.append(np.concatenate([world.true_joint_positions(), world.ground_truth().position,
                                              world.contact_forces()[0].force]))
            trajectories.append(np.concatenate(states))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


def _ray_down(world, x, y):
    """PyBullet's own ground under (x, y) (the robot out of the way): hit position and normal."""
    hit = pybullet.rayTest((x, y, 20.0), (x, y, -20.0), physicsClientId=world.client_id)[0]
    assert hit[0] == world.ground_id
    return np.array(hit[3]), np.array(hit[4])


@pytest.mark.parametrize('terrain', SLOPED_TERRAINS)
def test_ground_helper_matches_the_plane_pybullet_reports(model, terrain):
    with HarpyWorld(model, SimConfig(**terrain)) as world:
        world.place_base(np.array([0.0, 0.0, -100.0]))          # out of the rays' way
        for x, y in np.random.default_rng(4).uniform(-5.0, 5.0, (60, 2)):
            position, normal = _ray_down(world, x, y)
            assert world.terrain.height(x, y) == pytest.approx(position[2], abs=1e-9)
            np.testing.assert_allclose(world.terrain.project(np.array([x, y, 7.0])), position, atol=1e-9)
            if abs(world.terrain.along(x, y) - (terrain.get('slope_start_m') or 0.0)) > 0.05:
                np.testing.assert_allclose(world.terrain.normal(x, y), normal, atol=1e-9)


@pytest.mark.parametrize('terrain', [t for t in SLOPED_TERRAINS if 'slope_heading_deg' not in t
                                     or t['slope_heading_deg'] % 180.0 == 0.0])
def test_robot_starts_with_both_feet_resting_on_the_ground(model, terrain):
    # Uphill along +-x: both foot spheres touch the ground (PyBullet's own closest distance between
    # each foot and the ground body is zero); the torso is upright at x = y = 0.
    with HarpyWorld(model, SimConfig(**terrain)) as world:
        for side in ('left', 'right'):
            closest = pybullet.getClosestPoints(world.robot_id, world.ground_id, 0.1,
                                                linkIndexA=world.link_index(f'{side}_foot'),
                                                physicsClientId=world.client_id)
            assert min(point[8] for point in closest) == pytest.approx(0.0, abs=1e-6)
        state = world.ground_truth()
        np.testing.assert_array_equal(state.position[:2], [0.0, 0.0])
        np.testing.assert_array_equal(state.orientation, [0.0, 0.0, 0.0, 1.0])


def _box_on_slope(world, x, y, half=0.05):
    """A 1 kg box resting on the slope at (x, y), faces along the slope's frame, foot friction."""
    cid, terrain = world.client_id, world.terrain
    shape = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=cid)
    centre = terrain.project(np.array([x, y, 0.0])) + half * terrain.slope_normal()
    box = pybullet.createMultiBody(1.0, shape, basePosition=centre.tolist(),
                                   baseOrientation=terrain.frame_xyzw(), physicsClientId=cid)
    pybullet.changeDynamics(box, -1, lateralFriction=world.model.foot_friction, linearDamping=0.0,
                            angularDamping=0.0, physicsClientId=cid)
    return box, centre


@pytest.mark.parametrize('start', [None, 0.5])
@pytest.mark.parametrize('slope_deg', [20.0, 24.0, 30.0, 35.0, 45.0])
def test_a_body_slides_only_on_a_slope_steeper_than_atan_mu(model, slope_deg, start):
    # Coulomb: mu = foot x ground friction (PyBullet multiplies them); a block holds while
    # tan(theta) <= mu and otherwise slides down at a = g (sin(theta) - mu cos(theta)): from 0.1 s
    # (the contact settled) to 0.5 s it covers a (0.5^2 - 0.1^2) / 2, so the friction coefficient
    # the slide implies, (sin(theta) - a / g) / cos(theta), is mu.
    mu, theta = model.foot_friction * model.ground_friction, math.radians(slope_deg)
    with HarpyWorld(model, SimConfig(slope_deg=slope_deg, slope_start_m=start)) as world:
        box, _ = _box_on_slope(world, x=3.0, y=3.0)             # on the slope, 2.5 m past any kink
        downhill = -world.terrain.uphill_tangent()
        positions = []
        for ticks in (50, 200):
            for _ in range(ticks):
                world.step(np.zeros(NUM_JOINTS), NO_THRUST)
            positions.append(np.array(pybullet.getBasePositionAndOrientation(
                box, physicsClientId=world.client_id)[0]))
        t1, t2 = (np.array([50, 250]) * world.control_period_ns / 1e9).tolist()
        slid = float((positions[1] - positions[0]) @ downhill)
        if math.tan(theta) < mu:
            assert abs(slid) < 1e-4
        else:
            acceleration = 2.0 * slid / (t2 * t2 - t1 * t1)
            assert (math.sin(theta) - acceleration / GRAVITY) / math.cos(theta) == pytest.approx(mu, rel=0.01)
