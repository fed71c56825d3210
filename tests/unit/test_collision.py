"""Tests of the collision world (Sec. V-A's five checks) against hand-computed geometry."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from swarm_msgs_py.types import Box, Cylinder, Sphere
from swarm_planner.collision import (CollisionWorld, PLATFORM, RobotGeometry, fit_pose,
                                     segment_distances)
from swarm_planner_problems import AGENT_RADIUS, hexagon, placed

FIELD = [[0.0, 3.0], [0.0, 3.0]]
GEOMETRY = RobotGeometry(AGENT_RADIUS, agent_height=0.05, rod_radius=0.005,
                         platform_thickness=0.01)


def world(obstacles: list, n: int = 6, geometry: RobotGeometry = GEOMETRY) -> CollisionWorld:
    return CollisionWorld(hexagon(n).anchors, obstacles, FIELD, geometry)


def kinds(w: CollisionWorld, agents: np.ndarray, nodes: np.ndarray) -> set[tuple]:
    return {(c.kind, c.part, c.other) for c in w.collisions(agents, nodes)}


# -- segment distances ------------------------------------------------------------------

def test_segment_distances_hand_cases() -> None:
    P0 = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0]])
    P1 = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0]])
    Q0 = np.array([[0.5, -1, 1], [0.0, 0.3, 0], [2.0, 1, 0], [0.5, -1, 0], [0.0, 0, 2]])
    Q1 = np.array([[0.5, 1, 1], [1.0, 0.3, 0], [3.0, 1, 0], [0.5, 1, 0], [0.0, 0, 3]])
    dist, s, t = segment_distances(P0, P1, Q0, Q1)
    # skew (1 above, crossing in plan), parallel 0.3 apart, end-to-end, crossing, point.
    np.testing.assert_allclose(dist, [1.0, 0.3, np.sqrt(2.0), 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(s[[0, 2, 3]], [0.5, 1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(t[[0, 2, 3, 4]], [0.5, 0.0, 0.5, 0.0], atol=1e-12)


def test_segment_distances_match_fcl_capsules() -> None:
    rng = np.random.default_rng(3)
    P0, P1, Q0, Q1 = (rng.uniform(-1, 1, (200, 3)) for _ in range(4))
    dist, _, _ = segment_distances(P0, P1, Q0, Q1)
    request = fcl.DistanceRequest(enable_nearest_points=False)

    def capsule(a: np.ndarray, b: np.ndarray) -> fcl.CollisionObject:
        d = b - a
        length = np.linalg.norm(d)
        u = d / length
        w = 1.0 + u[2]
        q = np.array([w, -u[1], u[0], 0.0]) if w > 1e-9 else np.array([0.0, 1.0, 0.0, 0.0])
        return fcl.CollisionObject(fcl.Capsule(1e-6, length),
                                   fcl.Transform(q / np.linalg.norm(q), 0.5 * (a + b)))

    ref = np.array([fcl.distance(capsule(P0[k], P1[k]), capsule(Q0[k], Q1[k]), request)
                    for k in range(200)]) + 2e-6
    touching = ref > 1e-4                  # fcl reports 0 (not the distance) when touching
    np.testing.assert_allclose(dist[touching], ref[touching], atol=1e-6)


def test_fit_pose_recovers_a_rigid_motion() -> None:
    platform = hexagon()
    _, nodes, (p, R) = placed(platform, [1.0, 2.0, 0.2], psi=0.7, theta=0.1, phi=-0.15)
    p_fit, R_fit = fit_pose(platform.anchors, nodes)
    np.testing.assert_allclose(p_fit, p, atol=1e-12)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)


# -- the five checks and the walls ------------------------------------------------------

def test_free_configuration_has_no_collisions() -> None:
    agents, nodes, pose = placed(hexagon(), [1.5, 1.5, 0.2])
    w = world([Cylinder(np.array([0.3, 0.3]), 0.08, 0.5)])
    assert not w.collides(agents, nodes, pose)
    assert w.collisions(agents, nodes, pose) == []


def test_agent_agent_disc_distance() -> None:
    agents, nodes, pose = placed(hexagon(), [1.5, 1.5, 0.2])
    w = world([])
    for gap, hit in ((2 * AGENT_RADIUS - 0.001, True), (2 * AGENT_RADIUS + 0.001, False)):
        a = agents.copy()
        a[1] = a[0] + gap * np.array([np.cos(0.4), np.sin(0.4)])
        assert w.collides(a, nodes, pose) is hit
        assert (('agent-agent', 0, 1) in kinds(w, a, nodes)) is hit
    prox = [c for c in w.proximities(a, nodes, 0.01) if c.kind == 'agent-agent']
    assert prox[0].distance == pytest.approx(0.001, abs=1e-12)
    np.testing.assert_allclose(prox[0].normal[:2], -np.array([np.cos(0.4), np.sin(0.4)]))


def test_agents_keep_the_clearance() -> None:
    """|x_i - x_j| >= 2 r + clearance, in every check (the pick-up's included)."""
    agents, nodes, pose = placed(hexagon(), [1.5, 1.5, 0.2])
    kept = world([], geometry=RobotGeometry(AGENT_RADIUS, clearance=0.02))
    u = np.array([np.cos(0.4), np.sin(0.4)])
    for gap, hit in ((2 * AGENT_RADIUS + 0.019, True), (2 * AGENT_RADIUS + 0.021, False)):
        a = agents.copy()
        a[1] = a[0] + gap * u
        assert kept.collides(a, nodes, pose) is hit
        assert (('agent-agent', 0, 1) in kinds(kept, a, nodes)) is hit
        assert kept.agent_collides(a, 0) is hit
        assert not world([]).collides(a, nodes, pose)            # bare discs: apart
    prox = [c for c in kept.proximities(a, nodes, 0.01) if c.kind == 'agent-agent']
    assert prox[0].distance == pytest.approx(0.001, abs=1e-12)
    assert np.linalg.norm(prox[0].point - prox[0].other_point) == pytest.approx(0.001)
    alone = [c for c in kept.agent_proximities(a, 0, 0.01) if c.kind == 'agent-agent']
    assert alone[0].distance == pytest.approx(0.001, abs=1e-12)


def test_clearance_follows_the_inflation_unless_given() -> None:
    assert RobotGeometry(AGENT_RADIUS).clearance == 0.0
    assert RobotGeometry(AGENT_RADIUS, inflation=0.03).clearance == 0.03
    assert RobotGeometry(AGENT_RADIUS, inflation=0.03, clearance=0.0).clearance == 0.0
    for bad in (-0.001, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='clearance'):
            RobotGeometry(AGENT_RADIUS, clearance=bad)


@pytest.mark.parametrize('x_obstacle, radius, expected', [
    (1.0 + 0.05 + 0.08 + 0.02, 0.08, 0.02),          # 2 cm clear
    (1.0 + 0.05 + 0.08 - 0.01, 0.08, -0.01),         # 1 cm into it
])
def test_agent_cylinder_planar_distance(x_obstacle: float, radius: float,
                                        expected: float) -> None:
    platform = hexagon()
    agents, nodes, pose = placed(platform, [1.5, 1.5, 0.2])
    agents[3] = [1.0, 1.0]                         # moved away from the others' reach
    nodes = nodes.copy()
    w = world([Cylinder(np.array([x_obstacle, 1.0]), radius, 0.02)])
    prox = [c for c in w.proximities(agents, nodes, 0.05, pose)
            if c.kind == 'agent-obstacle' and c.part == 3]
    assert len(prox) == 1
    assert prox[0].distance == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(prox[0].normal, [-1.0, 0.0, 0.0], atol=1e-12)
    assert (('agent-obstacle', 3, 0) in kinds(w, agents, nodes)) is (expected < 0)


def test_agent_rotated_box_planar_distance() -> None:
    # A box turned 45 deg: its corner points along +x at distance half-diagonal.
    half = 0.1
    corner = half * np.sqrt(2.0)
    agents, nodes, pose = placed(hexagon(), [1.5, 1.5, 0.2])
    agents[3] = [1.0, 1.0]
    box = Box(np.array([1.0 - corner - AGENT_RADIUS - 0.03, 1.0]), np.array([0.2, 0.2, 0.1]),
              yaw=np.pi / 4)
    w = world([box])
    prox = [c for c in w.proximities(agents, nodes, 0.05, pose) if c.kind == 'agent-obstacle']
    assert len(prox) == 1 and prox[0].part == 3
    assert prox[0].distance == pytest.approx(0.03, abs=1e-12)
    np.testing.assert_allclose(prox[0].other_point[:2], [1.0 - AGENT_RADIUS - 0.03, 1.0])
    # Slide the agent into the box's side: the fcl check agrees with the planar geometry.
    agents[3, 0] -= 0.04
    assert ('agent-obstacle', 3, 0) in kinds(w, agents, nodes)


def test_rod_over_a_short_cylinder() -> None:
    # Rod 0 from (1, 1, 0) to (1.18, 1, 0.24): length 0.3, 53.13 deg above the floor. A
    # cylinder of radius 0.03 at x = 1.09: its rim nearest the agent is at x = 1.06, where
    # the rod's axis is at z = 0.08. Over a cylinder of height h < 0.08 the clearance is
    # (0.08 - h) cos(53.13 deg) - rod radius = 0.6 (0.08 - h) - 0.005.
    platform = hexagon()
    agents, nodes, pose = placed(platform, [1.5, 1.5, 0.2])
    agents = agents.copy()
    nodes = nodes.copy()
    agents[0] = [1.0, 1.0]
    nodes[0] = [1.18, 1.0, 0.24]
    for h, expected in ((0.05, 0.6 * 0.03 - 0.005), (0.07, 0.6 * 0.01 - 0.005)):
        w = world([Cylinder(np.array([1.09, 1.0]), 0.03, h)])
        prox = [c for c in w.proximities(agents, nodes, 0.05, pose, parts=[0])
                if c.kind == 'rod-obstacle']
        assert len(prox) == 1 and prox[0].part == 0
        assert prox[0].distance == pytest.approx(expected, abs=1e-6)
        # The foot of the rim point (0.06, 0, h) on the axis direction (0.6, 0, 0.8).
        assert prox[0].param == pytest.approx((0.06 * 0.6 + h * 0.8) / 0.3, abs=1e-3)
        np.testing.assert_allclose(prox[0].normal, [-0.8, 0.0, 0.6], atol=1e-4)
        assert not w.collides(agents, nodes, pose)
    w = world([Cylinder(np.array([1.09, 1.0]), 0.03, 0.12)])
    assert w.collides(agents, nodes, pose)
    assert kinds(w, agents, nodes) == {('rod-obstacle', 0, 0)}


def test_rods_meet_only_when_they_cross() -> None:
    platform = hexagon()
    agents, nodes, pose = placed(platform, [1.5, 1.5, 0.2])
    w = world([])
    a, xp = agents.copy(), nodes.copy()
    # Rod 1 set to cross rod 0 in an X (same vertical plane, mirrored).
    a[1] = [xp[0, 0], xp[0, 1]]
    xp_ground = np.array([a[0, 0], a[0, 1], 0.0])
    xp[1] = xp_ground + np.array([0.0, 0.0, xp[0, 2]])
    # Rod 0: (a0, 0) -> node0; rod 1: (node0 foot, 0) -> (a0, z0): they cross at mid-height.
    assert ('rod-rod', 0, 1) in kinds(w, a, xp)
    assert w.collides(a, xp)
    # Shift rod 1 sideways by 3 rod radii (perpendicular to the common plane): they pass.
    side = np.cross(xp[0] - xp_ground, [0.0, 0.0, 1.0])
    side = 0.015 * side / np.linalg.norm(side)
    a2, xp2 = a.copy(), xp.copy()
    a2[1] += side[:2]
    xp2[1] += side
    assert ('rod-rod', 0, 1) not in kinds(w, a2, xp2)
    prox = [c for c in w.proximities(a2, xp2, 0.02) if c.kind == 'rod-rod']
    assert prox[0].distance == pytest.approx(0.015 - 0.01, abs=1e-9)
    assert prox[0].param == pytest.approx(0.5) and prox[0].other_param == pytest.approx(0.5)


def test_platform_under_a_hovering_sphere() -> None:
    platform = hexagon()
    agents, nodes, pose = placed(platform, [1.5, 1.5, 0.2])
    top = 0.2 + 0.005
    for gap, hit in ((0.02, False), (-0.003, True)):
        w = world([Sphere(np.array([1.5, 1.5, top + 0.4 + gap]), 0.4)])
        assert w.collides(agents, nodes, pose) is hit
        assert (('platform-obstacle', PLATFORM, 0) in kinds(w, agents, nodes)) is hit
        prox = [c for c in w.proximities(agents, nodes, 0.05, pose)
                if c.kind == 'platform-obstacle']
        assert prox[0].distance == pytest.approx(gap, abs=1e-5)
        np.testing.assert_allclose(prox[0].normal, [0.0, 0.0, -1.0], atol=1e-3)


def test_walls_bound_agents_and_nodes() -> None:
    platform = hexagon()
    agents, nodes, pose = placed(platform, [0.5, 1.5, 0.2])
    w = world([])
    assert not w.collides(agents, nodes, pose)
    left = np.argmin(agents[:, 0])
    shift = agents[left, 0] - AGENT_RADIUS + 0.001          # pushes that disc 1 mm in
    a, xp = agents - [shift, 0.0], nodes - [shift, 0.0, 0.0]
    assert w.collides(a, xp)
    assert kinds(w, a, xp) == {('wall', int(left), 0)}
    prox = [c for c in w.proximities(a, xp, 0.002) if c.kind == 'wall']
    assert prox[0].distance == pytest.approx(-0.001, abs=1e-12)
    assert prox[0].param == 0.0


# -- broad phase, updates, inflation ----------------------------------------------------

def random_scene(seed: int) -> tuple[CollisionWorld, list]:
    rng = np.random.default_rng(seed)
    obstacles: list = [Cylinder(rng.uniform(0.2, 2.8, 2), rng.uniform(0.04, 0.1),
                                rng.uniform(0.05, 0.4)) for _ in range(12)]
    obstacles += [Box(rng.uniform(0.2, 2.8, 2), rng.uniform([0.05, 0.05, 0.05], [0.3, 0.3, 0.4]),
                      rng.uniform(-np.pi, np.pi)) for _ in range(4)]
    obstacles.append(Sphere(np.array([1.5, 1.5, 0.55]), 0.4))
    platform = hexagon()
    configs = []
    for _ in range(150):
        configs.append(placed(platform, [*rng.uniform(0.6, 2.4, 2), rng.uniform(0.12, 0.22)],
                              psi=rng.uniform(-np.pi, np.pi), theta=rng.uniform(-0.15, 0.15),
                              phi=rng.uniform(-0.15, 0.15)))
    return world(obstacles), configs


def brute_force_obstacle_hits(w: CollisionWorld, agents: np.ndarray,
                              nodes: np.ndarray) -> set[tuple]:
    """Every robot part against every obstacle with plain fcl.collide (no broad phase)."""
    w.collides(agents, nodes)            # places the parts
    parts = [('agent', i, o) for i, o in enumerate(w._agent_objects)]
    parts += [('rod', i, o) for i, o in enumerate(w._rod_objects)]
    parts.append(('platform', PLATFORM, w._platform_object))
    hits = set()
    for kind, i, obj in parts:
        for k, ob in enumerate(w._obstacle_objects):
            if fcl.collide(obj, ob, fcl.CollisionRequest(), fcl.CollisionResult()):
                hits.add((f'{kind}-obstacle', i, k))
    return hits


def test_broad_phase_matches_brute_force_and_collides() -> None:
    w, configs = random_scene(7)
    n_hit = 0
    for agents, nodes, pose in configs:
        found = kinds(w, agents, nodes)
        obstacle_hits = {f for f in found if f[0].endswith('-obstacle')}
        assert obstacle_hits == brute_force_obstacle_hits(w, agents, nodes)
        assert w.collides(agents, nodes, pose) is bool(found)
        n_hit += bool(found)
    assert 10 < n_hit < len(configs) - 10          # the scene exercises both outcomes


def test_manager_follows_the_robot_between_queries() -> None:
    platform = hexagon()
    w = world([Cylinder(np.array([1.0, 1.0]), 0.08, 0.1)])
    far = placed(platform, [2.0, 2.0, 0.2])
    near = placed(platform, [1.0, 1.0, 0.2])        # the obstacle under the load's centre
    a_near, n_near, _ = near
    a_near = a_near.copy()
    a_near[0] = [1.0, 1.0]                           # agent 0 onto the obstacle
    for _ in range(3):
        assert not w.collides(*far)
        assert w.collides(a_near, n_near)


def test_inflation_grows_the_obstacles() -> None:
    agents, nodes, pose = placed(hexagon(), [1.5, 1.5, 0.2])
    agents = agents.copy()
    agents[3] = [1.0, 1.0]
    cylinder = Cylinder(np.array([1.0 + 0.05 + 0.08 + 0.02, 1.0]), 0.08, 0.02)
    assert not world([cylinder]).collides(agents, nodes, pose)
    grown = RobotGeometry(AGENT_RADIUS, inflation=0.03)
    assert world([cylinder], geometry=grown).collides(agents, nodes, pose)


def test_inflation_moves_the_walls_in() -> None:
    """The field's walls are obstacles too: an agent's disc keeps the inflation from them."""
    agents, nodes, pose = placed(hexagon(), [0.5, 1.5, 0.2])
    left = int(np.argmin(agents[:, 0]))
    shift = agents[left, 0] - AGENT_RADIUS - 0.02          # that disc 2 cm from the wall
    a, xp = agents - [shift, 0.0], nodes - [shift, 0.0, 0.0]
    grown = world([], geometry=RobotGeometry(AGENT_RADIUS, inflation=0.03))
    assert not world([]).collides(a, xp)
    assert grown.collides(a, xp) and kinds(grown, a, xp) == {('wall', left, 0)}
    prox = [c for c in grown.proximities(a, xp, 0.02) if c.kind == 'wall']
    assert prox[0].distance == pytest.approx(-0.01, abs=1e-12)
    alone = [c for c in grown.agent_proximities(a, left, 0.0) if c.kind == 'wall']
    assert alone[0].distance == pytest.approx(-0.01, abs=1e-12)


# -- gradients --------------------------------------------------------------------------

def signed(w: CollisionWorld, c: np.ndarray, key: tuple, n: int) -> float:
    agents, nodes = c[:2 * n].reshape(n, 2), c[2 * n:].reshape(n, 3)
    match = [p for p in w.proximities(agents, nodes, 1.0)
             if (p.kind, p.part, p.other) == key]
    return match[0].distance


@pytest.mark.parametrize('key', [('agent-obstacle', 0, 0), ('agent-obstacle', 1, 1),
                                 ('rod-obstacle', 2, 2), ('agent-agent', 0, 1),
                                 ('rod-rod', 4, 5), ('wall', 3, 0)])
def test_gradient_matches_finite_differences(key: tuple) -> None:
    platform = hexagon()
    agents, nodes, pose = placed(platform, [0.9, 1.2, 0.22], psi=0.3, theta=0.05)
    n = platform.n_agents
    obstacles = [Cylinder(agents[0] + [0.09, 0.11], 0.05, 0.3),
                 Box(agents[1] + [-0.15, 0.02], np.array([0.1, 0.08, 0.3]), 0.4),
                 Cylinder(0.5 * (agents[2] + nodes[2, :2]) + [0.06, -0.05], 0.03, 0.09)]
    w = world(obstacles)
    c = np.concatenate([agents.ravel(), nodes.ravel()])
    prox = [p for p in w.proximities(agents, nodes, 1.0, pose)
            if (p.kind, p.part, p.other) == key][0]
    grad = prox.gradient(n)
    h = 1e-6
    rng = np.random.default_rng(0)
    for _ in range(4):
        dc = rng.normal(size=c.size)
        dc /= np.linalg.norm(dc)
        fd = (signed(w, c + h * dc, key, n) - signed(w, c - h * dc, key, n)) / (2 * h)
        assert fd == pytest.approx(grad @ dc, abs=2e-4)


def test_platform_gradient_under_rigid_motions() -> None:
    platform = hexagon()
    n = platform.n_agents
    p0 = np.array([1.5, 1.5, 0.2])
    w = world([Sphere(np.array([1.62, 1.45, 0.62]), 0.4)])
    agents, nodes, pose = placed(platform, p0, psi=0.2, theta=0.1)
    key = ('platform-obstacle', PLATFORM, 0)
    prox = [p for p in w.proximities(agents, nodes, 1.0, pose)
            if (p.kind, p.part, p.other) == key][0]
    grad = prox.gradient(n, w.platform_weights(prox.point, pose))
    h = 1e-5
    for d_pose in ([0.01, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.01, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0, 0.0, 0.03, 0.0], [0.0, 0.0, 0.0, 0.02, 0.0, -0.03]):
        d_pose = np.array(d_pose)

        def config(s: float) -> np.ndarray:
            _, xp, _ = placed(platform, p0 + s * d_pose[:3], psi=0.2 + s * d_pose[3],
                              theta=0.1 + s * d_pose[4], phi=s * d_pose[5])
            return np.concatenate([agents.ravel(), xp.ravel()])

        fd = (signed(w, config(h), key, n) - signed(w, config(-h), key, n)) / (2 * h)
        dc = (config(h) - config(-h)) / (2 * h)
        assert fd == pytest.approx(grad @ dc, abs=2e-3 * max(1.0, abs(fd)))
