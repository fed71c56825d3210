"""Tests of Swarm-CPRM (Algorithm 1): the sampler, the road map and the planned path."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_msgs_py.geometry import tilt
from swarm_msgs_py.types import Cylinder, LoadPose
from swarm_planner.cprm import (goal_state, make_planner, plan_scenario, Roadmap,
                                RoadmapConfig, SamplerConfig, start_state)
from swarm_planner.local_planner import Arc
from swarm_planner_problems import check_path, scenario

#: A row of low cylinders across the way (the load passes over, the agents weave through).
ROW = tuple(Cylinder(np.array([1.2, y]), 0.05, 0.08) for y in (0.35, 0.75, 1.15, 1.55))


def test_sampler_draws_admissible_way_points_at_rod_length_L() -> None:
    sc = scenario(obstacles=ROW)
    planner = make_planner(sc)
    rm = Roadmap(planner, sc.field, sampler=SamplerConfig(tilt_fraction=0.5))
    rng = np.random.default_rng(0)
    assert rm.grow(15, rng) == 15
    for s in rm.vertices:
        assert planner.violation(s) == ''
        np.testing.assert_allclose(s.rod_lengths, planner.space.L, atol=1e-12)
        assert tilt(s.rotation) <= 0.5 * sc.limits.max_tilt + 1e-12
        assert 0.14 <= s.position[2] <= 0.26
        assert np.all(s.agents >= sc.field[:, 0]) and np.all(s.agents <= sc.field[:, 1])


def test_plan_through_a_row_of_obstacles_is_admissible_everywhere() -> None:
    sc = scenario(obstacles=ROW, start=(0.6, 0.95, 0.2), goal=(1.9, 1.0, 0.2))
    planner = make_planner(sc)
    rm = Roadmap(planner, sc.field, config=RoadmapConfig(time_limit=60.0))
    c0, cf = start_state(planner, sc), goal_state(planner, sc)
    assert not planner.straight_arc(c0, cf).success          # the row blocks the line
    result = rm.plan(c0, cf, np.random.default_rng(1))
    assert result.solved, result.reason
    check_path(planner, result.path)
    np.testing.assert_allclose(result.path[0].c, c0.c)
    # The end is the goal pose (up to the hexagon's symmetry: the same node set).
    end = result.path[-1]
    np.testing.assert_allclose(end.position, cf.position, atol=1e-6)
    assert sorted(map(tuple, np.round(end.nodes, 6))) == sorted(map(tuple,
                                                                    np.round(cf.nodes, 6)))
    assert len(result.waypoints) >= 2
    assert any(e.kind == 'crawl' for e in result.events)
    assert result.vertices >= 2 and result.arcs_ok >= len(result.waypoints) - 1
    # The way-points are on the path, in order.
    idx = [next(k for k, s in enumerate(result.path) if np.allclose(s.c, w.c))
           for w in result.waypoints]
    assert idx == sorted(idx)
    # A second query reuses the cached way-points and arcs.
    tried = rm.arcs_tried
    again = rm.plan(c0, cf, np.random.default_rng(2))
    assert again.solved
    assert rm.arcs_tried - tried <= again.arcs_tried
    assert len(rm.vertices) >= result.vertices + 2


@pytest.fixture(scope='module')
def uncut():
    """The row's query searched in one budget: its planner, c_0, c_f, road map, result."""
    sc = scenario(obstacles=ROW, start=(0.6, 0.95, 0.2), goal=(1.9, 1.0, 0.2))
    planner = make_planner(sc)
    c0, cf = start_state(planner, sc), goal_state(planner, sc)
    whole = Roadmap(planner, sc.field, config=RoadmapConfig(time_limit=1e6, clock='steps'))
    return sc, planner, c0, cf, whole, whole.plan(c0, cf, np.random.default_rng(1))


@pytest.mark.parametrize('fraction', [0.1, 0.6])
def test_a_query_out_of_time_goes_on_as_if_it_had_not_stopped(uncut, fraction: float) -> None:
    # The budget counts the local planner's time-steps: the cut falls at the same arc on any
    # machine.
    sc, planner, c0, cf, whole, uncut = uncut
    assert uncut.solved, uncut.reason
    cut = round(fraction * whole.rounds)
    rm = Roadmap(planner, sc.field, config=RoadmapConfig(time_limit=cut, clock='steps'))
    rng = np.random.default_rng(1)
    out = rm.plan(c0, cf, rng)
    assert not out.solved and out.reason == f'time limit ({cut:g} time-steps) reached'
    assert cut < rm.rounds < whole.rounds          # it stopped past the budget, mid-search
    query, vertices, arcs = rm.query, len(rm.vertices), dict(rm.arcs)
    assert rm.vertices[query[0]] is c0 and rm.vertices[query[1]] is cf
    result = rm.resume(rng, time_limit=1e6)
    assert result.solved, result.reason
    assert rm.query == query and len(rm.vertices) >= vertices    # no start, goal again
    assert all(rm.arcs[key] is arc for key, arc in arcs.items())  # nothing tried again
    # The search that was cut off and resumed is the uncut one, arc for arc.
    assert list(rm.arcs) == list(whole.arcs) and len(rm.vertices) == len(whole.vertices)
    assert rm.rounds == whole.rounds
    assert len(result.path) == len(uncut.path)
    assert all(np.array_equal(a.c, b.c) for a, b in zip(result.path, uncut.path))
    check_path(planner, result.path)
    with pytest.raises(ValueError, match='no query'):
        Roadmap(planner, sc.field).resume(rng)


def test_a_path_whose_last_arc_runs_past_the_budget_is_returned(uncut) -> None:
    # One time-step short of the uncut search's: the arc that completes the path ends past
    # the budget; the path is verified, so it is the answer (not a cut-off to resume).
    sc, planner, c0, cf, whole, uncut = uncut
    rm = Roadmap(planner, sc.field,
                 config=RoadmapConfig(time_limit=whole.rounds - 1, clock='steps'))
    result = rm.plan(c0, cf, np.random.default_rng(1))
    assert result.solved, result.reason
    assert rm.rounds == whole.rounds and list(rm.arcs) == list(whole.arcs)
    assert all(np.array_equal(a.c, b.c) for a, b in zip(result.path, uncut.path))


@pytest.mark.parametrize('batch', [1, 4])
def test_the_road_map_grows_by_its_batch(batch: int) -> None:
    # A blocked straight line: the PRM baseline must grow; every growth asks for one batch.
    sc = scenario(obstacles=ROW, start=(0.6, 0.95, 0.2), goal=(1.9, 1.0, 0.2))
    planner = make_planner(sc)
    rm = Roadmap(planner, sc.field, 'straight',
                 config=RoadmapConfig(time_limit=60.0, clock='cpu', batch=batch))
    asked: list[int] = []
    grow = rm.grow

    def counting(count: int, rng: np.random.Generator) -> int:
        asked.append(count)
        return grow(count, rng)

    rm.grow = counting                                   # type: ignore[method-assign]
    result = rm.plan(start_state(planner, sc), goal_state(planner, sc),
                     np.random.default_rng(1))
    assert result.solved, result.reason
    assert asked and set(asked) == {batch}
    assert result.vertices == 2 + batch * len(asked)     # no extensions in the baseline


@pytest.mark.parametrize('batch', [0, -3, 2.5, True])
def test_a_batch_that_cannot_grow_is_rejected(batch: object) -> None:
    with pytest.raises(ValueError, match='batch'):
        RoadmapConfig(batch=batch)                       # type: ignore[arg-type]


@pytest.mark.parametrize('clock', ['steps', 'cpu', 'wall'])
def test_a_clock_is_one_of_three(clock: str) -> None:
    assert RoadmapConfig(clock=clock).clock == clock
    with pytest.raises(ValueError, match="clock must be one of .*'process'"):
        RoadmapConfig(clock='process')


@pytest.mark.parametrize('k, radius', [(0, 3.0), (2.5, 3.0), (True, 3.0), (10, 0.0),
                                       (10, -1.0), (10, float('nan'))])
def test_candidate_edges_that_cannot_exist_are_rejected(k: object, radius: float) -> None:
    with pytest.raises(ValueError, match='k must|radius must'):
        RoadmapConfig(k=k, radius=radius)                # type: ignore[arg-type]


@pytest.mark.parametrize('k, radius', [(10, 3.0), (3, 2.0), (20, float('inf'))])
def test_the_incremental_neighbour_table_equals_the_full_rebuild(k: int,
                                                                 radius: float) -> None:
    # Way-points on both sides of their rods (the start's alternating sides and another
    # pattern): pairs with no congruent copy that keeps the sides are infinitely far.
    sc = scenario(obstacles=ROW)
    planner = make_planner(sc)
    assert planner.symmetric
    config = RoadmapConfig(k=k, radius=radius)
    rm = Roadmap(planner, sc.field, config=config)
    rm.add_vertex(start_state(planner, sc))
    rm.grow(12, np.random.default_rng(5))
    other = Roadmap(planner, sc.field, sampler=SamplerConfig(sides=(1, 1, -1, 1, -1, -1)))
    for _ in range(6):
        s = other.sample(np.random.default_rng(len(rm.vertices)))
        assert s is not None
        rm.add_vertex(s)
    # Every row recomputed from scratch; the table's columns were computed as columns.
    full = np.array([rm._distances(i, slice(None)) for i in range(len(rm.vertices))])
    assert np.isinf(full).any() and np.isfinite(full).sum() > len(full)
    np.testing.assert_array_equal(rm._d, full)
    edges = rm.candidate_edges()
    # An edge weighs the distance from either end (they differ by rounding only).
    assert edges and all(d <= radius and d in (max(full[a, b], 1e-9), max(full[b, a], 1e-9))
                         for (a, b), d in edges.items())
    rng = np.random.default_rng(6)
    for a, b in list(edges)[:4]:                         # cached arcs change the weights
        rm.connect(a, b, rng)
    assert rm.arcs
    edges = rm.candidate_edges()
    for key, arc in rm.arcs.items():
        assert (key in edges) == arc.success and (not arc.success
                                                  or edges[key] == max(arc.length, 1e-9))


def test_failed_arcs_leave_the_candidate_graph() -> None:
    sc = scenario(obstacles=ROW)
    planner = make_planner(sc)
    rm = Roadmap(planner, sc.field)
    rng = np.random.default_rng(3)
    rm.grow(8, rng)
    edges = rm.candidate_edges()
    a, b = next(iter(edges))
    rm.arcs[(a, b)] = planner.arc(rm.vertices[a], rm.vertices[a], rng)   # a stand-in
    rm.arcs[(a, b)].success = False
    assert (a, b) not in rm.candidate_edges()
    rm.arcs[(a, b)].success = True
    assert (a, b) in rm.candidate_edges()


def test_a_failed_arcs_kept_progress_rests_on_short_free_rods() -> None:
    """The kept way-point is the best one whose free rods hang as short as a sampled one's."""
    sc = scenario(n=8, max_tilt_deg=6.0)
    planner = make_planner(sc)
    sp = planner.space
    rm = Roadmap(planner, sc.field)
    at = [sp.initial_state(LoadPose.from_euler([x, 1.0, 0.2]), np.deg2rad(30.0),
                           free_extension=e)
          for x, e in ((0.8, 0.1), (1.2, 0.1), (1.3, 0.6), (1.4, 0.6))]
    rm.add_vertex(at[0])
    # The crawl came nearest its target at the last configuration, its free rods at 0.6 dL.
    rm._keep_progress(0, Arc(False, 'stalled', at, [], 0, 3, 3, best=3))
    assert len(rm.vertices) == 2 and rm.vertices[1] is at[1]
    assert rm.arcs[(0, 1)].success and rm.arcs[(0, 1)].states == at[:2]
    # None short enough: nothing is kept.
    rm._keep_progress(0, Arc(False, 'stalled', [at[0]] + at[2:], [], 0, 2, 2, best=2))
    assert len(rm.vertices) == 2


def test_straight_line_arc_collides_where_the_crawl_gets_through() -> None:
    """The row blocks the straight line in C; crawling on the posts gets through (Sec. V-C).

    Whether the straight-line PRM then needs more way-points is a statistical question of
    the planning benchmark, not of one seed.
    """
    sc = scenario(obstacles=ROW, start=(0.6, 0.95, 0.2), goal=(1.9, 1.0, 0.2))
    planner = make_planner(sc)
    c0, cf = start_state(planner, sc), goal_state(planner, sc)
    straight = planner.straight_arc(c0, cf)
    assert not straight.success and straight.reason == 'collision'
    crawl = planner.arc(c0, cf, np.random.default_rng(4))
    assert crawl.success, crawl.reason
    assert any(e.kind == 'crawl' for e in crawl.events)
    assert np.linalg.norm(crawl.states[-1].position - cf.position) < sc.limits.goal_tolerance
    check_path(planner, crawl.states)


def test_plan_scenario_picks_the_load_up_first() -> None:
    start_agents = np.array([[0.3, 0.3], [0.6, 0.25], [0.9, 0.3], [0.3, 0.6], [0.6, 0.6],
                             [0.9, 0.65]])
    sc = scenario(start=(1.5, 1.5, 0.2), goal=(1.9, 1.6, 0.2), start_agents=start_agents)
    result, _ = plan_scenario(sc, np.random.default_rng(5),
                              config=RoadmapConfig(time_limit=40.0))
    assert result.solved, result.reason
    assert result.pickup_steps > 0
    np.testing.assert_allclose(result.path[0].agents, start_agents)
    assert not result.path[0].carrying.any()
    carry = result.path[result.pickup_steps:]
    planner = make_planner(sc)
    check_path(planner, carry)
    # The agents keep their identity across the pick-up and the carry.
    for s0, s1 in zip(result.path[:-1], result.path[1:]):
        assert np.max(np.linalg.norm(s1.agents - s0.agents, axis=1)) <= planner.eps + 1e-9
    assert result.switches == 0


@pytest.mark.parametrize('bad', ['start', 'goal'])
def test_inadmissible_start_or_goal_is_reported(bad: str) -> None:
    sc = scenario()
    planner = make_planner(sc)
    c0, cf = start_state(planner, sc), goal_state(planner, sc)
    blocker = Cylinder((c0 if bad == 'start' else cf).agents[0], 0.03, 0.1)
    sc2 = scenario(obstacles=(blocker,))
    planner2 = make_planner(sc2)
    result = Roadmap(planner2, sc2.field).plan(c0, cf, np.random.default_rng(0))
    assert not result.solved and result.reason.startswith(bad)


def test_a_sampler_that_finds_nothing_says_why() -> None:
    """Way-points drawn above the rods' reach: every draw fails, and the failure counts why."""
    sc = scenario()
    planner = make_planner(sc)
    c0, cf = start_state(planner, sc), goal_state(planner, sc)
    sampler = SamplerConfig(height=(0.5, 0.6), max_tries=20)
    rm = Roadmap(planner, sc.field, sampler=sampler, config=RoadmapConfig(batch=3))
    result = rm.plan(c0, cf, np.random.default_rng(0))
    assert not result.solved   # the arc from start to goal alone does not get there
    assert result.reason.startswith('the sampler finds no admissible way-points')
    assert sum(rm.rejected.values()) == 3 * 20
    for why, n in rm.rejected.items():
        assert f'{why} {n}' in result.reason
