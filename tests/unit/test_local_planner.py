"""Tests of the individual-decision local planner (Sec. V-C, Eq. 6-7, Algorithm 1)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_msgs_py.types import Cylinder, LoadPose
from swarm_planner.cprm import make_planner
from swarm_planner.cspace import phi as cspace_phi
from swarm_planner.local_planner import (approach, congruent_shifts, fast_phi, leash_aims,
                                         relabel, RESERVE_EXTENSION, RESERVE_MIN_EXTENSION,
                                         sides)
from swarm_planner_problems import check_path, scenario


@pytest.fixture(scope='module')
def open_planner():
    return make_planner(scenario())


def level(planner, x: float, y: float, yaw_deg: float = 0.0, z: float = 0.2,
          twist_deg: float = 30.0):
    return planner.space.initial_state(LoadPose.from_euler([x, y, z], np.deg2rad(yaw_deg)),
                                       np.deg2rad(twist_deg))


def test_fast_phi_equals_cspace_phi(open_planner) -> None:
    rng = np.random.default_rng(4)
    sp = open_planner.space
    for _ in range(20):
        pose = LoadPose.from_euler([1.5, 1.5, rng.uniform(0.14, 0.26)], rng.uniform(-3, 3),
                                   rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15))
        s = sp.initial_state(pose, rng.uniform(0.2, 0.8, 6) * (-1.0) ** np.arange(6))
        assert fast_phi(s) == pytest.approx(float(cspace_phi(sp.platform, s.c, s.carrying)),
                                            rel=1e-9)


def test_leash_aims_hand_computed() -> None:
    start = np.array([[0.0, 0.0], [1.0, 0.0]])
    goal = np.array([[1.0, 0.0], [1.0, 0.5]])
    agents = np.array([[0.5, 0.1], [1.0, 0.1]])       # progress 0.5 and 0.2
    aims = leash_aims(start, goal, agents, 0.1)       # min 0.2 + 0.1 / 1 = 0.3
    np.testing.assert_allclose(aims, [[0.3, 0.0], [1.0, 0.15]])
    np.testing.assert_allclose(leash_aims(start, goal, goal, 0.1), goal)


def test_agent_step_advances_by_epsilon_along_zeta(open_planner) -> None:
    a = level(open_planner, 1.0, 1.0)
    b = level(open_planner, 1.3, 1.1)
    step = open_planner.agent_step(a, 2, b)
    assert step.mode == 'advance'
    v = b.agents[2] - a.agents[2]
    np.testing.assert_allclose(step.delta, open_planner.eps * v / np.linalg.norm(v))
    np.testing.assert_allclose(step.state.agents[2], a.agents[2] + step.delta, atol=1e-12)
    np.testing.assert_array_equal(np.delete(step.state.agents, 2, 0), np.delete(a.agents, 2, 0))
    # On its target, an agent does not move.
    assert open_planner.agent_step(b, 2, b).mode == 'arrived'


def test_arc_in_the_open_reaches_the_target_and_keeps_every_constraint(open_planner) -> None:
    a = level(open_planner, 1.0, 1.0)
    b = level(open_planner, 1.35, 1.2, yaw_deg=25.0, z=0.22)
    arc = open_planner.arc(a, b, np.random.default_rng(0))
    assert arc.success, arc.reason
    check_path(open_planner, arc.states)
    end, goal = arc.states[-1], relabel(open_planner.space, b, arc.shift)
    np.testing.assert_allclose(end.agents, goal.agents, atol=1e-9)
    np.testing.assert_allclose(end.position, goal.position, atol=1e-6)
    np.testing.assert_allclose(end.rotation, goal.rotation, atol=1e-6)
    assert arc.moves >= 6 * int(0.3 / open_planner.eps)


def test_congruent_target_keeps_the_agents_sides(open_planner) -> None:
    a = level(open_planner, 1.5, 1.5)
    b = level(open_planner, 1.5, 1.5, yaw_deg=115.0)  # 5 deg short of a 120 deg copy
    assert list(congruent_shifts(a, b)) == [0, 2, 4]  # odd shifts are the mirror formation
    k, copy = open_planner.congruent_target(a, b)
    assert k in (2, 4)
    np.testing.assert_array_equal(sides(copy), sides(a))
    # The copy is the same physical configuration, relabelled.
    assert sorted(map(tuple, np.round(copy.agents, 9))) == \
        sorted(map(tuple, np.round(b.agents, 9)))
    np.testing.assert_allclose(copy.nodes, copy.position + open_planner.space.b @
                               copy.rotation.T, atol=1e-12)
    arc = open_planner.arc(a, b, np.random.default_rng(1))
    assert arc.success and arc.shift == k
    assert arc.moves < 6 * 40                        # a 5 deg turn, not a 115 deg one


def blocking_cylinder(planner, a, b, agent: int = 0) -> Cylinder:
    """A low cylinder (the load passes over it) on agent's straight way from a to b."""
    mid = 0.5 * (a.agents[agent] + b.agents[agent])
    return Cylinder(mid, 0.05, 0.08)


def test_crawling_gets_round_an_obstacle_that_blocks_the_straight_line() -> None:
    base = make_planner(scenario())
    a = level(base, 1.0, 1.0)
    b = level(base, 1.4, 1.0)
    obstacle = blocking_cylinder(base, a, b)
    crawler = make_planner(scenario(obstacles=(obstacle,)))
    assert crawler.violation(a) == '' and crawler.violation(b) == ''
    straight = crawler.straight_arc(a, b)
    assert not straight.success and straight.reason == 'collision'
    arc = crawler.arc(a, b, np.random.default_rng(2))
    assert arc.success, arc.reason
    assert any(e.kind == 'crawl' and e.agent == 0 for e in arc.events)
    check_path(crawler, arc.states)
    # Without crawling the same arc does not get through.
    crawler.crawl = False
    try:
        assert not crawler.arc(a, b, np.random.default_rng(2)).success
    finally:
        crawler.crawl = True


def test_eight_agents_hand_the_load_over_and_six_always_carry() -> None:
    planner = make_planner(scenario(n=8, max_tilt_deg=6.0))
    sp = planner.space
    a = sp.initial_state(LoadPose.from_euler([1.0, 1.0, 0.2]), np.deg2rad(30.0),
                         free_extension=0.1)
    b = sp.initial_state(LoadPose.from_euler([1.4, 1.2, 0.21], np.deg2rad(10.0)),
                         np.deg2rad(30.0), free_extension=0.1)
    assert a.carrying.sum() == 6
    arc = planner.arc(a, b, np.random.default_rng(3))
    assert arc.success, arc.reason
    check_path(planner, arc.states)
    assert arc.switches >= 1
    grasped = {e.agent for e in arc.events if e.kind == 'grasp'}
    released = {e.agent for e in arc.events if e.kind == 'release'}
    assert grasped and released


def test_the_shortening_gain_turns_a_free_agents_step_toward_its_rod() -> None:
    """As printed the way-point decides a free agent's step; weighted, its slack does."""
    sc = scenario(n=8, max_tilt_deg=6.0)
    printed, weighted = make_planner(sc), make_planner(sc, shortening=20.0)
    sp = printed.space
    a = sp.initial_state(LoadPose.from_euler([1.0, 1.0, 0.2]), np.deg2rad(30.0),
                         free_extension=0.15)
    b = sp.initial_state(LoadPose.from_euler([1.4, 1.2, 0.2]), np.deg2rad(30.0),
                         free_extension=0.15)
    # The free agent whose rod shortens most nearly across its way to the way-point.
    free = np.flatnonzero(~a.carrying)
    across = [abs(float(-sp.rod_gradients(a)[k] @ (b.agents[k] - a.agents[k])))
              / np.linalg.norm(b.agents[k] - a.agents[k]) for k in free]
    k = int(free[int(np.argmin(across))])
    v = b.agents[k] - a.agents[k]
    shorten = -sp.rod_gradients(a)[k]                   # where the rod gets shorter
    steps = {}
    for name, planner in (('printed', printed), ('weighted', weighted)):
        step = planner.agent_step(a, k, b)
        assert step.mode == 'advance'
        steps[name] = step
    cos = {name: float(st.delta @ v) / (np.linalg.norm(st.delta) * np.linalg.norm(v))
           for name, st in steps.items()}
    assert cos['printed'] > 0.999                       # 9 mm of slack against 0.45 m
    assert cos['weighted'] < 0.97                       # 20 x 9 mm against 0.45 m
    assert steps['weighted'].delta @ shorten > steps['printed'].delta @ shorten
    assert (steps['weighted'].state.rod_lengths[k] < steps['printed'].state.rod_lengths[k])
    with pytest.raises(ValueError, match='shortening must be finite and >= 0, got -1.0'):
        make_planner(sc, shortening=-1.0)


def test_a_free_agent_reaches_a_way_point_that_holds_its_rod_long() -> None:
    """Shortening toward L alone, the weighted term stops a free agent short of such a
    way-point (it steps to and fro there); toward the way-point's own length, it arrives."""
    sc = scenario(n=8, max_tilt_deg=6.0)
    weighted = make_planner(sc, shortening=20.0)
    sp = weighted.space
    b = sp.initial_state(LoadPose.from_euler([1.2, 1.2, 0.2]), np.deg2rad(30.0),
                         free_extension=0.6)                  # free rods at L + 36 mm
    k = int(np.flatnonzero(~b.carrying)[0])
    shorten = -sp.rod_gradients(b)[k]
    a = sp.move_agent(b, k, 0.04 * shorten / np.linalg.norm(shorten)).state
    assert not a.carrying[k] and sp.L < a.rod_lengths[k] < b.rod_lengths[k] - 0.02
    v = b.agents[k] - a.agents[k]
    # Toward L, 20 x the rod's excess outweighs the 40 mm left: zeta points away from it.
    assert sp.zeta(a, k, v, 20.0) @ v < 0.0
    assert weighted.rest_length(a, k, b) == pytest.approx(b.rod_lengths[k])
    s = a
    for _ in range(10):
        step = weighted.agent_step(s, k, b)
        if step.mode == 'arrived':
            break
        assert step.mode == 'advance'
        assert np.linalg.norm(b.agents[k] - step.state.agents[k]) \
            < np.linalg.norm(b.agents[k] - s.agents[k])      # every step gets closer
        s = step.state
    assert step.mode == 'arrived'
    np.testing.assert_allclose(s.agents[k], b.agents[k], atol=1e-12)
    # Far from its way-point the term shortens to L, as printed.
    far = sp.move_agent(b, k, 0.1 * shorten / np.linalg.norm(shorten)).state
    assert weighted.rest_length(far, k, b) == sp.L


def test_approach_brings_scattered_agents_round_obstacles_to_their_grasp() -> None:
    start_agents = np.array([[0.3, 0.3], [0.6, 0.25], [0.9, 0.3], [0.3, 0.6], [0.6, 0.6],
                             [0.9, 0.65]])
    sc = scenario(obstacles=(Cylinder(np.array([1.1, 1.1]), 0.06, 0.1),),
                  start=(1.6, 1.6, 0.2), start_agents=start_agents, max_steps=800)
    planner = make_planner(sc)
    grasp = level(planner, 1.6, 1.6)
    arc = approach(planner, start_agents, grasp, np.random.default_rng(5))
    assert arc.success, arc.reason
    end = arc.states[-1]
    np.testing.assert_allclose(end.agents, relabel(planner.space, grasp, arc.shift).agents)
    assert end.carrying.sum() == 6
    for s in arc.states[:-1]:
        assert not s.carrying.any()
        for i in range(6):
            assert not planner.world.agent_collides(s.agents, i)


def test_a_reserve_keeps_its_rod_slack_and_never_takes_the_load() -> None:
    """A reserve's rod rests at L + RESERVE_EXTENSION dL, from either side; a step that
    leaves it shorter than L + RESERVE_MIN_EXTENSION dL is refused, unless it was so already
    and the step does not shorten it further."""
    sc = scenario(n=7, max_tilt_deg=6.0)
    planner = make_planner(sc, shortening=20.0)
    plain = make_planner(sc, shortening=20.0)
    sp = planner.space
    b = sp.initial_state(LoadPose.from_euler([1.2, 1.2, 0.2]), np.deg2rad(30.0),
                         free_extension=RESERVE_EXTENSION)
    [k] = np.flatnonzero(~b.carrying)
    planner.set_reserve([k])
    assert planner.reserve.tolist() == [k]
    np.testing.assert_allclose(planner.reserve_slack(b), [RESERVE_EXTENSION * sp.dL])
    inward = -sp.rod_gradients(b)[k] / np.linalg.norm(sp.rod_gradients(b)[k])
    # Toward its node, step by step: refused once the slack would fall below the bound,
    # where the same step without a reserve goes on (the rod still free, above L).
    s, refused = b, None
    for _ in range(10):
        moved, why, _, _ = planner._try_move(s, k, 0.5 * planner.eps * inward)
        if moved is None:
            refused = why
            break
        s = moved
    assert refused == 'reserve'
    assert planner.reserve_slack(s)[0] >= RESERVE_MIN_EXTENSION * sp.dL
    free, why, _, _ = plain._try_move(s, k, 0.5 * planner.eps * inward)
    assert why == '' and sp.L < free.rod_lengths[k] < rod_at(sp, RESERVE_MIN_EXTENSION)
    # Below the bound already (a settled start, a belief): a step that lengthens the rod is
    # taken, one that shortens it is not.
    assert planner._try_move(free, k, -0.5 * planner.eps * inward)[0] is not None
    assert planner._try_move(free, k, 0.2 * planner.eps * inward)[1] == 'reserve'
    # Its objective holds the rod at L + RESERVE_EXTENSION dL: with no way-point difference
    # it lengthens a short rod (where a spare's is left alone) and shortens a long one.
    grad = sp.rod_gradients(free)[k]
    rest = rod_at(sp, RESERVE_EXTENSION)
    assert sp.zeta(free, k, np.zeros(2), 20.0, rest=rest, hold=True) @ grad > 0.0
    np.testing.assert_array_equal(sp.zeta(free, k, np.zeros(2), 20.0, rest=rest), 0.0)
    far = sp.move_agent(b, k, -0.02 * inward).state
    assert sp.zeta(far, k, np.zeros(2), 20.0, rest=rest, hold=True) @ grad < 0.0
    step = planner.agent_step(free, k, b)
    assert step.mode == 'advance' and step.state.rod_lengths[k] > free.rod_lengths[k]
    with pytest.raises(ValueError, match='fewer than 6'):
        planner.set_reserve([0, k])
    with pytest.raises(ValueError, match='distinct agents'):
        planner.set_reserve([7])
    planner.set_reserve(())
    assert planner._try_move(free, k, 0.2 * planner.eps * inward)[1] == ''


def rod_at(space, e: float) -> float:
    """L + e dL [m]."""
    return space.L + e * space.dL
