"""Faults without ROS (issue 7): fault specs, seeded drops, the gate, stale estimates, the
reduced mechanism after a death, its messages, the sim's truth when agents die, the re-plan
(its goal, which request) and a death in the in-process run."""

from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path

import numpy as np
import pytest

from swarm_agent.core import AgentCore
from swarm_agent.faults import aged, Dropper, GATE_CHI2, MahalanobisGate, Takeover
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import (AgentEstimate, Box, Configuration, ContractError, Cylinder,
                                 LoadPose, STEP_PERIOD_NS, Waypoints)
from swarm_planner import degraded
from swarm_planner.cprm import (goal_state, make_planner, PlanResult, REST_FREE_EXTENSION,
                                Roadmap, RoadmapConfig, SamplerConfig, start_state,
                                verify_path)
from swarm_planner.degraded import (choose_spares, DEAD_BODY_HEIGHT, DegradedError, fit_pose,
                                    goal_keeping_retiree, held_goal, level_and_plan,
                                    live_agents,
                                    plan_from_msg, plan_to_msg, reduce, replan_planner,
                                    Replanner, ReplanRequest, request_from_msg, request_to_msg,
                                    RESERVE_SAMPLED, RESUMES, STALL_ROUNDS,
                                    retired_agents, spares, turn_sides, without_agents)
from swarm_planner.local_planner import sides
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.faults import (FaultPlan, FaultSpecError, FaultWorld, Kill, parse_fault,
                              ReplanHold, Silence)
from swarm_sim.inprocess import run_inprocess
from swarm_sim.world import SimWorld

DATA = Path(__file__).resolve().parent.parent / 'data'


@pytest.fixture(scope='module')
def oct8():
    return load_scenario(DATA / 'oct8free.yaml')


@pytest.fixture(scope='module')
def short6():
    return load_scenario(DATA / 'short6.yaml')


# --- the --fault specs --------------------------------------------------------------------------

def test_fault_specs_parse_and_are_checked_against_the_swarm():
    assert parse_fault('kill:3@120') == Kill(3, 120)
    assert parse_fault('silence:2@100+200') == Silence(2, 100, 200)
    plan = FaultPlan.from_specs(['kill:1@5', 'kill:4@9', 'silence:2@3+7', 'drop:0.2'], 8)
    assert plan.kills == {1: 5, 4: 9} and plan.silences[2].param == '3+7'
    assert plan.drop == 0.2
    for bad in ['kill:3', 'kill:-1@4', 'silence:2@1+0', 'drop:1.0', 'drop:-0.1', 'drop:x',
                'explode:1@2', 'kill:8@1', ['kill:1@2', 'kill:1@3'],
                ['drop:0.1', 'drop:0.2']]:
        with pytest.raises(FaultSpecError):
            FaultPlan.from_specs(bad if isinstance(bad, list) else [bad], 8)


def test_dropper_is_seeded_per_publisher_and_loses_about_p():
    a, b = Dropper(0.2, 7, 3), Dropper(0.2, 7, 3)
    draws = [a.drop() for _ in range(5000)]
    assert draws == [b.drop() for _ in range(5000)]
    assert draws != [Dropper(0.2, 7, 4).drop() for _ in range(5000)]
    assert 0.18 < a.dropped / 5000 < 0.22 and a.sent + a.dropped == 5000
    never = Dropper(0.0, 7, 3)
    assert not any(never.drop() for _ in range(1000))
    with pytest.raises(ValueError):
        Dropper(1.0, 0, 0)


# --- the gate and stale estimates ------------------------------------------------------------

def est(j, x, k, sigma=0.005):
    return AgentEstimate(j, np.asarray(x, float), sigma ** 2 * np.eye(2), k * STEP_PERIOD_NS)


def test_gate_passes_a_peer_that_moves_by_epsilon_and_rejects_a_far_off_one():
    starts = np.array([[0.0, 0.0], [1.0, 0.0]])
    gate = MahalanobisGate(starts, step=0.01)
    rng = np.random.default_rng(0)
    x = starts[1].copy()
    for k in range(1, 400):   # full steps of epsilon in random directions, plus noise
        phi = rng.uniform(0, 2 * np.pi)
        x = x + 0.01 * np.array([np.cos(phi), np.sin(phi)]) + rng.normal(0, 0.002, 2)
        assert gate.check(est(1, x, k)) is None, k
    far = gate.check(est(1, x + [5.0, 0.0], 400))
    assert far is not None and far > GATE_CHI2
    # An honest but silent peer: the gate widens with the time since its last estimate.
    assert gate.check(est(1, x + [0.5, 0.0], 460)) is None
    # The first estimate of a peer is gated against its start position.
    assert MahalanobisGate(starts, 0.01).check(est(0, [3.0, 3.0], 1)) is not None
    # A huge covariance carries no information: it passes, and weighs nothing.
    assert MahalanobisGate(starts, 0.01).check(est(0, [3.0, 3.0], 1, sigma=10.0)) is None


def test_gate_compares_with_the_newest_estimate_not_after_the_new_one():
    gate = MahalanobisGate(np.zeros((2, 2)), step=0.01)
    assert gate.check(est(1, [0.01, 0.0], 1)) is None
    assert gate.check(est(1, [0.02, 0.0], 2)) is None
    assert gate.check(est(1, [0.5, 0.0], 50)) is None   # 48 steps later: within reach
    # A late estimate of step 3 is judged against step 2's (one step away), not step 50's.
    assert gate.check(est(1, [0.3, 0.0], 3)) is not None
    assert gate.check(est(1, [0.03, 0.0], 3)) is None


def test_aged_inflates_a_stale_estimate_by_epsilon_per_step():
    e = est(2, [1.0, 1.0], 10)
    assert aged(e, 10 * STEP_PERIOD_NS, 0.01) is e
    old = aged(e, 30 * STEP_PERIOD_NS, 0.01)
    np.testing.assert_allclose(old.covariance, e.covariance + (20 * 0.01) ** 2 * np.eye(2))
    np.testing.assert_array_equal(old.position, e.position)


# --- the reduced mechanism and its messages ------------------------------------------------

def test_without_agents_drops_their_anchors_and_leaves_their_bodies(oct8):
    x = np.arange(16.0).reshape(8, 2)
    pose = LoadPose(np.array([1.0, 1.0, 0.2]))
    reduced = without_agents(oct8, [5, 0], x, pose)
    live = [1, 2, 3, 4, 6, 7]
    np.testing.assert_array_equal(reduced.platform.anchors, oct8.platform.anchors[live])
    np.testing.assert_array_equal(reduced.start_agents, x[live])
    bodies = reduced.obstacles[len(oct8.obstacles):]
    assert [b.center.tolist() for b in bodies] == [x[0].tolist(), x[5].tolist()]
    assert all(isinstance(b, Cylinder) and b.height == DEAD_BODY_HEIGHT for b in bodies)
    assert reduced.anchor_agent is None   # agent 0, the anchor, died
    assert without_agents(oct8, [3], x, pose).anchor_agent == 0
    with pytest.raises(DegradedError):
        without_agents(oct8, [0, 1, 2], x, pose)


def test_fit_pose_recovers_the_load_pose(oct8):
    pose = LoadPose.from_euler([1.0, 0.5, 0.21], 0.3, 0.1, -0.05)
    c = Configuration.from_pose(oct8.platform, pose, np.zeros((8, 2)))
    fitted = fit_pose(oct8.platform, c)
    np.testing.assert_allclose(fitted.position, pose.position, atol=1e-12)
    np.testing.assert_allclose(fitted.rotation, pose.rotation, atol=1e-12)


def test_replan_messages_round_trip_and_reject_what_is_malformed(oct8):
    c = Configuration(np.arange(16.0).reshape(8, 2), np.arange(24.0).reshape(8, 3))
    request = request_from_msg(request_to_msg(ReplanRequest(2, (0, 5), c)), 8)
    assert request.requester == 2 and request.dead == (0, 5)
    np.testing.assert_array_equal(request.configuration.as_vector(), c.as_vector())
    live = [1, 2, 3, 4, 6, 7]
    wp = Waypoints.from_matrix(np.arange(2 * 30.0).reshape(2, 30))
    ids, back, reserve = plan_from_msg(plan_to_msg(live, wp), 8)
    assert ids == tuple(live) and reserve == ()
    np.testing.assert_array_equal(back.as_matrix(), wp.as_matrix())
    seven = [0, 1, 3, 4, 5, 6, 7]
    wp7 = Waypoints.from_matrix(np.arange(2 * 35.0).reshape(2, 35))
    ids, back, reserve = plan_from_msg(plan_to_msg(seven, wp7, (6,)), 8)
    assert ids == tuple(seven) and reserve == (6,)
    np.testing.assert_array_equal(back.as_matrix(), wp7.as_matrix())
    with pytest.raises(ValueError, match='not among the live agents'):
        plan_to_msg(seven, wp7, (2,))
    with pytest.raises(ValueError, match='fewer than six'):
        plan_to_msg(live, wp, (6,))

    bad = request_to_msg(ReplanRequest(2, (0, 5), c))
    bad.data[1] = 9.0   # an unknown dead agent
    with pytest.raises(ContractError):
        request_from_msg(bad, 8)
    bad = request_to_msg(ReplanRequest(2, (2,), c))   # the requester is not dead
    with pytest.raises(ContractError):
        request_from_msg(bad, 8)
    # A stall request may name no dead agent; any other request must.
    stall = request_from_msg(request_to_msg(ReplanRequest(2, (), c, stalled=1)), 8)
    assert stall.stalled == 1 and stall.dead == () and stall.key == ((), 1)
    third = request_from_msg(request_to_msg(ReplanRequest(2, (5,), c, stalled=STALL_ROUNDS)), 8)
    assert third.key == ((5,), STALL_ROUNDS)
    for flag, why in ((0.0, 'expected dead agents'), (0.5, 'expected a whole number 0..'),
                      (STALL_ROUNDS + 1.0, 'expected a whole number 0..')):
        bad = request_to_msg(ReplanRequest(2, (), c, stalled=1))
        bad.data[-1] = flag
        with pytest.raises(ContractError, match=why):
            request_from_msg(bad, 8)
    bad = plan_to_msg(live, wp)
    bad.data[0] = 0.5   # not an id
    with pytest.raises(ContractError):
        plan_from_msg(bad, 8)
    bad = plan_to_msg(live, wp)
    bad.data = bad.data[:-1]   # truncated
    with pytest.raises(ContractError):
        plan_from_msg(bad, 8)
    bad = plan_to_msg(live, wp)
    bad.data[-1] = float('nan')
    with pytest.raises(ContractError):
        plan_from_msg(bad, 8)
    bad = plan_to_msg(seven, wp7, (6,))
    bad.data[-1] = 2.0   # a reserve that is not in the plan
    with pytest.raises(ContractError, match='among the live agents'):
        plan_from_msg(bad, 8)
    bad = plan_to_msg(live, wp)
    bad.layout.dim = bad.layout.dim[:3]   # no reserve dimension
    with pytest.raises(ContractError, match='labelled'):
        plan_from_msg(bad, 8)


# --- the sim's truth when agents die -----------------------------------------------------------

def step(world, deltas):
    for i in world.turn_order():
        world.apply(i, deltas.get(i, np.zeros(2)))
    world.end_step()


def test_fault_world_without_deaths_is_the_world_bit_for_bit(oct8):
    plain = SimWorld(oct8, np.random.default_rng(5))
    wrapped = FaultWorld(SimWorld(oct8, np.random.default_rng(5)))
    move = {i: np.array([0.01, 0.0]) for i in range(8)}
    for k in range(5):
        z = plain.bearings(k)
        zw = wrapped.bearings(k)
        for i in range(8):
            np.testing.assert_array_equal(z[i].angles, zw[i].angles)
            np.testing.assert_array_equal(z[i].peer_ids, zw[i].peer_ids)
        order = plain.turn_order()
        assert wrapped.turn_order() == order
        for i in order:
            np.testing.assert_array_equal(plain.apply(i, move[i]), wrapped.apply(i, move[i]))
        plain.end_step()
        wrapped.end_step()
        np.testing.assert_array_equal(plain.configuration().as_vector(),
                                      wrapped.configuration().as_vector())


def test_a_dead_agent_stops_lets_go_and_goes_dark(oct8):
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    free = int(np.flatnonzero(~world.carrying())[0])
    where = world.agents()[free].copy()
    pose = world.load_pose()
    world.kill(free, 'test')
    assert not world.fallen and world.takeovers == 0 and free not in world.live
    assert world.dead[free]['carried'] is False and world.dead[free]['step'] == 0
    # A free rod's release does not move the load.
    np.testing.assert_allclose(world.load_pose().position, pose.position, atol=1e-9)
    z = world.bearings(0)
    assert free not in z and all(free not in b.peer_ids for b in z.values())
    assert sorted(z) == world.live and all(b.peer_ids.size == 6 for b in z.values())
    assert free not in world.turn_order()
    for _ in range(3):
        step(world, {i: np.array([0.01, 0.0]) for i in world.live})
    np.testing.assert_array_equal(world.agents()[free], where)
    assert not world.carrying()[free] and world.carrying().sum() == 6
    summary = world.summary()
    assert summary['agents_lost'][str(free)]['detected_by'] == 'test'
    # Its body is an obstacle now: nobody may step onto it.
    neighbour = min(world.live, key=lambda i: np.linalg.norm(world.agents()[i] - where))
    gap = where - world.agents()[neighbour]
    blocked = world.world.blocked.get('collision', 0)
    world.apply(neighbour, gap)
    assert world.world.blocked.get('collision', 0) == blocked + 1


def test_a_dead_carrier_is_taken_over_or_the_load_falls(oct8, short6):
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    carrier = int(np.flatnonzero(world.carrying())[0])
    before, z_before = world.agents(), world.load_pose().position[2]
    world.kill(carrier, 'test')
    if world.fallen:
        assert not world.reached() and world.summary()['reason'] == 'load_fell'
    else:
        assert world.takeovers == 1 and world.carrying().sum() == 6
        # Nobody moves; the load sinks onto the free rod that takes over.
        np.testing.assert_array_equal(world.agents(), before)
        assert world.load_pose().position[2] < z_before
        L = oct8.platform.rod_length
        lengths = world.configuration().rod_lengths()
        np.testing.assert_allclose(lengths[world.carrying()], L, atol=1e-9)
    six = FaultWorld(SimWorld(short6, np.random.default_rng(1)))
    six.kill(2, 'test')   # five cannot carry
    assert six.fallen and six.summary()['reason'] == 'load_fell' and not six.reached()


def test_takeover_holds_still_until_the_plan_for_exactly_the_live_agents(oct8):
    core = AgentCore(3, oct8, seed=0)
    take = Takeover(core, {0}, seed=0)
    assert take.live == (1, 2, 3, 4, 5, 6, 7) and take.r == 2 and not take.has_plan()
    np.testing.assert_array_equal(take.core.belief.agents, core.belief.agents[1:])
    assert take.request.requester == 3 and take.request.dead == (0,)
    np.testing.assert_array_equal(take.turn({}), np.zeros(2))
    state = take.core.belief
    plan = Waypoints((state.configuration(), state.configuration()))
    assert not take.offer((2, 3, 4, 5, 6, 7), plan)
    assert take.offer(take.live, plan) and take.has_plan()
    # Its own position is the agent's one filter's (the full core's estimate).
    own = core.estimate().position
    peers = {j: AgentEstimate(j, core.belief.agents[j], 1e-6 * np.eye(2)) for j in range(8)
             if j != 3}
    delta = take.turn(peers)
    moved = take.core.belief.agents[take.r]
    assert np.allclose(moved, own + delta) or np.allclose(moved, own)
    with pytest.raises(DegradedError):
        Takeover(core, {0, 1, 2}, seed=0)
    # A second death starts from the reduced belief, the first dead body where it was.
    second = Takeover(core, {0, 5}, seed=0, previous=take)
    assert second.live == (1, 2, 3, 4, 6, 7) and second.request.dead == (0, 5)
    np.testing.assert_array_equal(second.bodies[0], take.bodies[0])
    np.testing.assert_array_equal(second.bodies[1:], take.core.belief.agents)
    assert len(second.scenario.obstacles) == len(oct8.obstacles) + 2


def test_a_takeover_that_cannot_settle_believes_the_plan_for_its_agents(oct8):
    """After a retirement the plan is known: a belief that cannot settle takes its start."""
    gone = {1, 2}                              # a carrier and a free rod: rod 5 must carry
    requester = AgentCore(3, oct8, seed=0)
    assert not requester.belief.carrying[5]
    planned = Takeover(requester, gone, seed=0)    # from the deployment the load settles
    plan = Waypoints((planned.core.belief.configuration(),) * 2)
    # This agent believes agent 5 stands 4 cm further out: the load cannot sink onto it.
    core = AgentCore(3, oct8, seed=0)
    s = core.belief
    out = s.agents.copy()
    out[5] -= 0.04 * s.rods[5, :2] / np.linalg.norm(s.rods[5, :2])
    core.belief = core.space.state(out, s.pose(), s.carriers)
    with pytest.raises(DegradedError):
        Takeover(core, gone, seed=0)
    take = Takeover(core, gone, seed=0, plans={planned.live: plan})
    assert take.live == planned.live and take.offer(take.live, plan)
    np.testing.assert_allclose(take.core.belief.agents, planned.core.belief.agents, atol=1e-9)
    np.testing.assert_allclose(take.core.belief.position, planned.core.belief.position,
                               atol=1e-9)
    with pytest.raises(DegradedError):         # a plan for other agents does not help
        Takeover(core, gone, seed=0, plans={(0, 1, 2, 3, 4, 5): plan})


# --- the re-plan: its goal, which request, and a death in-process ------------------------------

def deployment(scenario):
    planner = make_planner(scenario)
    return planner, start_state(planner, scenario)


def test_the_goal_keeps_every_agents_side_and_the_starts_carriers(oct8):
    planner, start = deployment(oct8)
    goal = held_goal(planner, oct8, start)
    np.testing.assert_array_equal(goal.carrying, start.carrying)
    np.testing.assert_allclose(goal.position, oct8.goal_pose.position, atol=1e-9)
    # The weight's choice of carriers frees other rods here: its arc ends on a neighbouring
    # solution ('branch'); the held goal's arc arrives.
    assert not np.array_equal(goal_state(planner, oct8).carrying, start.carrying)
    assert planner.arc(start, goal, np.random.default_rng(0)).success
    # Without agent 2 the default twists alternate by the new index, flipping agents 3-7 to
    # the other side of their rods: the held goal keeps every agent's side, and is reached.
    reduced, small, settled = reduce(oct8, [2], start.agents, start.pose())
    kept = held_goal(small, reduced, settled)
    np.testing.assert_array_equal(sides(kept), sides(settled))
    assert not np.array_equal(sides(goal_state(small, reduced)), sides(settled))
    assert small.arc(settled, kept, np.random.default_rng(0)).success


def test_a_goal_whose_agent_would_stand_in_an_obstacle_takes_another_twist(oct8):
    planner, start = deployment(oct8)
    first = held_goal(planner, oct8, start)
    # A post where agent 4 stands at the goal (a dead agent's body, say).
    blocked = replace(oct8, obstacles=oct8.obstacles + (
        Cylinder(first.agents[4], 0.02, DEAD_BODY_HEIGHT),))
    small = make_planner(blocked)
    assert small.violation(first) == 'collision'
    goal = held_goal(small, blocked, start)
    assert small.violation(goal) == ''
    np.testing.assert_array_equal(sides(goal), sides(start))
    np.testing.assert_array_equal(goal.carrying, start.carrying)
    np.testing.assert_allclose(goal.position, oct8.goal_pose.position, atol=1e-9)
    assert np.linalg.norm(goal.agents[4] - first.agents[4]) > 0.02


def test_a_held_goal_that_the_sides_do_not_admit_is_a_plan_not_found(oct8, monkeypatch):
    import swarm_planner.planner_node as planner_node

    def no_goal(*_):
        raise DegradedError("no admissible goal keeps the agents' sides [1, 1] (phi 60)")

    monkeypatch.setattr(planner_node, 'held_goal', no_goal)
    with pytest.raises(RuntimeError, match=f'no plan for {oct8.name}: no admissible goal'):
        planner_node.plan_waypoints(oct8, seed=0, time_limit=1.0, held=True)


def tilted_request(scenario, requester, degrees):
    """A request whose belief holds the load tilted by ``degrees`` (agents under it at L)."""
    planner = make_planner(scenario)
    pose = LoadPose.from_euler(scenario.start_pose.position, 0.0, np.deg2rad(degrees), 0.0)
    s = planner.space.initial_state(pose, np.deg2rad(30.0))
    return ReplanRequest(requester, (3,), s.configuration())   # rod 3 is free in both


def unsettled_request(scenario, requester):
    """A request whose belief holds agent 0 20 cm out, its rod beyond L + dL: no settle."""
    c = tilted_request(scenario, requester, 2.0).configuration
    x = c.agents.copy()
    out = x[0] - scenario.start_pose.position[:2]
    x[0] += 0.2 * out / np.linalg.norm(out)
    return ReplanRequest(requester, (3,), Configuration(x, c.nodes))


@pytest.mark.parametrize('order', ['arrival', 'tilt'])
def test_a_failed_request_is_not_final_the_next_one_is_planned(oct8, order):
    bad = unsettled_request(oct8, 0)
    good = tilted_request(oct8, 5, 2.0)
    replanner = Replanner(oct8, seed=0, time_limit=3000.0, order=order)
    replanner.request(bad)
    replanner.request(good)
    replanner.request(good)                 # a repeated request is not planned twice
    done = replanner.run()
    statuses = [(record['requester'], record['status']) for record, _, _ in done]
    if order == 'arrival':
        assert statuses == [(0, 'failed'), (5, 'published')]
        assert 'the load cannot settle' in done[0][0]['error']
    else:                                   # a start that cannot settle ranks last
        assert statuses == [(5, 'published')]
    record, live, waypoints = done[-1]
    assert live == (0, 1, 2, 4, 5, 6, 7) and waypoints.n_agents == 7
    # The set has its plan: later requests for it are not planned.
    replanner.request(tilted_request(oct8, 6, 4.0))
    assert replanner.run() == [] and len(replanner.records()) == len(done)
    # As before this policy: the first attempt is final.
    once = Replanner(oct8, seed=0, time_limit=3000.0, retry=False, order='arrival')
    once.request(bad)
    once.request(good)
    assert [r['status'] for r, _, _ in once.run()] == ['failed']


def test_a_swarm_that_loses_an_agent_in_process_still_reaches_the_goal(oct8):
    plan = load_plan_file(DATA / 'oct8free_plan.json', 8)
    run = run_inprocess(oct8, plan, seed=0, kills={2: 30})
    s = run.summary
    assert list(s['agents_lost']) == ['2'] and s['agents_lost']['2']['step'] == 30
    assert s['reached'], s
    dead = [e for e in run.events if e['event'] == 'dead']
    assert sorted(e['agent'] for e in dead) == [0, 1, 3, 4, 5, 6, 7]
    assert all(e['peers'] == [2] and e['step'] == 31 for e in dead)
    replans = [e for e in run.events if e['event'] == 'replan']
    assert [r['status'] for r in replans] == ['published']
    # Its body stood still from its death on.
    assert all(np.array_equal(x[2], run.truth[30][2]) for x in run.truth[30:])


def check_levelling(planner, leg):
    """Assert that a levelling leg is a valid path whose tilt never increases."""
    states = leg.states
    nz = np.array([s.rotation[2, 2] for s in states])
    assert np.all(np.diff(nz) > 0.0)
    for a, b in zip(states[:-1], states[1:]):
        moved = np.linalg.norm(b.agents - a.agents, axis=1)
        assert np.count_nonzero(moved > 1e-12) == 1 and moved.max() <= planner.eps + 1e-12
        assert planner.violation(b, bounds=replace(planner.relaxed_bounds(a),
                                                   cos_tilt=a.rotation[2, 2])) == ''
    v = verify_path(planner, states)
    assert v['carriers_not_six'] == 0 and v['free_rod_violations'] == 0
    assert v['rod_error_m'] < 1e-6 and v['rigidity_error_m'] < 1e-6
    assert v['collisions'] == 0 and v['phi_violations'] == 0
    assert planner.violation(states[-1]) == ''
    assert np.degrees(np.arccos(nz[-1])) <= 0.5 * np.degrees(planner.limits.max_tilt) + 1e-9


@pytest.mark.parametrize('agent', [4, 6])
def test_a_start_beyond_the_tilt_bound_is_levelled_then_planned(oct8, agent):
    # oct8free with fig4's 4 deg bound, its free rods 30 mm slack: a carrier dies at the
    # deployment and the load, settled on a free rod, tilts 11-12 deg. The road map refuses
    # such a start; it is levelled first (the tilt never rising, every configuration
    # checked), and planned from there.
    tight = replace(oct8, limits=replace(oct8.limits, max_tilt=np.deg2rad(4.0)))
    planner = make_planner(tight)
    start = planner.space.initial_state(tight.start_pose, np.deg2rad(30.0), free_extension=0.5)
    assert start.carrying[agent]
    reduced, _, settled = reduce(tight, [agent], start.agents, start.pose())
    small, _ = replan_planner(tight, reduced, settled)
    assert small.violation(settled) == 'tilt'
    assert np.degrees(np.arccos(settled.rotation[2, 2])) > 10.0
    roadmap = Roadmap(small, reduced.field, 'crawl', config=RoadmapConfig(time_limit=30.0))
    refused = roadmap.plan(settled, held_goal(small, reduced, settled),
                           np.random.default_rng(0))
    assert not refused.solved and 'not admissible (tilt)' in refused.reason
    legs, result, searched = level_and_plan(small, reduced, settled, np.random.default_rng(1),
                                            30.0, 'cpu')
    assert list(legs) == ['levelled']     # its sides admit a goal: no side turn
    leg = legs['levelled']
    check_levelling(small, leg)
    assert result.solved and result.path[0] is leg.states[-1]
    # The road map returned is the one searched, from the leg's end (a resume goes on with it).
    assert searched.vertices[searched.query[0]] is leg.states[-1] and searched.rounds > 0
    v = verify_path(small, result.path)
    assert v['tilt_violations'] == 0 and v['collisions'] == 0 and v['phi_violations'] == 0
    assert v['carriers_not_six'] == 0 and v['free_rod_violations'] == 0
    assert v['rod_error_m'] < 1e-6 and v['rigidity_error_m'] < 1e-6
    assert v['multi_agent_moves'] == 0 and v['max_step_m'] <= small.eps + 1e-12
    # Every way-point keeps each agent on its side of its rod, as at the start.
    assert all(np.array_equal(sides(w), sides(settled)) for w in result.waypoints)
    # The re-plan the agents get starts where they stand (the tilted start).
    request = ReplanRequest(0, (agent,), Configuration.from_pose(
        tight.platform, start.pose(), start.agents))
    replanner = Replanner(tight, seed=0, time_limit=3000.0)
    replanner.request(request)
    [(record, live, waypoints)] = replanner.run()
    assert record['status'] == 'published', record
    assert record['levelled']['from_deg'] > 10.0 and record['levelled']['to_deg'] <= 2.0
    first = waypoints.configurations[0]
    np.testing.assert_allclose(first.agents, settled.agents, atol=1e-9)
    np.testing.assert_allclose(first.nodes, settled.nodes, atol=1e-9)


def test_the_sampler_keeps_the_sides_it_is_given(oct8):
    planner, start = deployment(oct8)
    alternating = Roadmap(planner, oct8.field)
    drawn = [alternating.sample(np.random.default_rng(k)) for k in range(5)]
    assert all(np.array_equal(sides(s), (-1) ** np.arange(8)) for s in drawn)
    wanted = (1, -1, -1, 1, -1, 1, -1, 1)
    kept = Roadmap(planner, oct8.field, sampler=SamplerConfig(sides=wanted))
    drawn = [kept.sample(np.random.default_rng(k)) for k in range(5)]
    assert all(np.array_equal(sides(s), wanted) for s in drawn)
    with pytest.raises(ValueError):
        Roadmap(planner, oct8.field, sampler=SamplerConfig(sides=(1, 0) * 4)).sample(
            np.random.default_rng(0))


def test_the_replans_goal_has_its_free_rods_within_a_step_of_L(oct8):
    planner, start = deployment(oct8)
    goal = held_goal(planner, oct8, start)
    free = goal.rod_lengths[~goal.carrying]
    L, dL = oct8.platform.rod_length, oct8.platform.rod_slack
    np.testing.assert_allclose(free, L + REST_FREE_EXTENSION * dL, atol=1e-9)
    assert np.all(free - L <= oct8.limits.step)


class Unanswered(Replanner):
    """A planner that takes the requests and never plans (the test is about the agents)."""

    def run(self):
        return []


def test_every_belief_of_a_dead_carrier_settles_on_a_rod_that_takes_over():
    # fig4, agent 2 dies carrying at step 40: in the beliefs of five of the seven agents
    # left, the load sank onto the shortest free rod with rod 0 shorter than L; those five
    # could not carry on ('stranded') and held still for good.
    fig4 = scenarios.load('fig4')
    plan = load_plan_file(DATA / 'fig4_plan.json', 8)
    replanner = Unanswered(fig4, 0)
    run = run_inprocess(fig4, plan, seed=0, max_steps=42, kills={2: 40}, replanner=replanner)
    assert run.summary['agents_lost']['2']['carried'] and run.summary['takeovers'] == 1
    dead = sorted(e['agent'] for e in run.events if e['event'] == 'dead')
    assert dead == [0, 1, 3, 4, 5, 6, 7]
    assert [e for e in run.events if e['event'] == 'stranded'] == []
    # The load sank onto a free rod and tilts, by 0.4-2.1 deg in the seven beliefs once
    # settled: within fig4's 4 deg bound, and every settled start is admissible. (Before the
    # anchor's position fix two of the seven were beyond it, up to 7.2 deg; levelling such a
    # start is the next test's.) The least tilted is planned first.
    first = replanner.next_request()
    tilts = []
    for request in [first] + [r for q in replanner._untried.values() for r in q]:
        c = request.configuration
        reduced, _, start = reduce(fig4, (2,), c.agents, fit_pose(fig4.platform, c))
        small, _ = replan_planner(fig4, reduced, start)
        assert small.violation(start) == '', request.requester
        tilts.append(np.degrees(np.arccos(start.rotation[2, 2])))
    assert len(tilts) == 7 and tilts[0] == min(tilts) and max(tilts) < 4.0


def test_a_start_with_a_node_below_the_floor_bound_is_levelled_too(oct8):
    # A belief tilted 14 deg with its lowest node 40 mm up, below an agent's height (the
    # floor bound): the levelling refused it ('the tilted start could not be levelled
    # (floor)', 7 of fig4's stall requests after a death, session 11). A step may now keep
    # a node below the bound if it lowers none (the tilt's rule): the descent lifts the load
    # out of both.
    tight = replace(oct8, limits=replace(oct8.limits, max_tilt=np.deg2rad(4.0)))
    planner = make_planner(tight)
    p = tight.start_pose.position.copy()
    p[2] = 0.1
    start = planner.space.initial_state(LoadPose.from_euler(p, 0.0, np.deg2rad(14.0), 0.0),
                                        np.deg2rad(30.0), free_extension=0.5)
    low = start.nodes[:, 2].min()
    assert 0.03 < low < planner.min_node_height
    tilt_only = replace(planner.relaxed_bounds(start), min_height=planner.min_node_height)
    assert planner.violation(start, bounds=tilt_only) == 'floor'
    assert planner.violation(start, bounds=planner.relaxed_bounds(start)) == ''
    leg = planner.level(start, np.random.default_rng(0))
    check_levelling(planner, leg)
    lows = np.array([s.nodes[:, 2].min() for s in leg.states])
    out = int(np.argmax(lows >= planner.min_node_height))     # the first state above it
    assert out > 0 and np.all(np.diff(lows[:out + 1]) >= 0.0)  # no lower while below it
    assert planner.violation(leg.states[-1]) == ''


def test_the_settled_starts_are_levelled_also_along_the_phi_bound():
    # fig4, seed 6, agent 2 dies carrying at step 40 (the beliefs of an earlier execution,
    # recorded: tests/data/fig4_death_requests.json): all seven settled starts tilt 9.1-11.1
    # deg (5.9-9.1 before the carrier in tension let go). Along d n_z / d x_i alone the
    # descent ran onto the Phi bound at ~4 deg in six of them ('blocked'); turned from it,
    # it goes on along the bound to 2 deg.
    fig4 = scenarios.load('fig4')
    recorded = json.loads((DATA / 'fig4_death_requests.json').read_text())
    assert recorded['dead'] == [2] and len(recorded['requests']) == 7
    for request in recorded['requests']:
        c = Configuration.from_vector(request['configuration'])
        reduced, _, start = reduce(fig4, (2,), c.agents, fit_pose(fig4.platform, c))
        assert 9.0 < np.degrees(np.arccos(start.rotation[2, 2])) < 11.2
        small, _ = replan_planner(fig4, reduced, start)
        assert small.violation(start) == 'tilt'
        leg = small.level(start, np.random.default_rng(0))
        assert leg.success, (request['requester'], leg.reason)
        check_levelling(small, leg)


def test_a_retirement_whose_six_admit_no_goal_retires_a_carrier_instead():
    # fig4, seed 0, kill 2@40, spare_turns 60: the seven beliefs at step 100 (recorded:
    # tests/data/fig4_spare_requests.json). Without the slackest spare, 6, the six stand with
    # neighbours on the same side of their rods (+ - - + - -), and no goal keeps those sides
    # (the search that the planner ran for it could not succeed); without a carrier the load
    # sinks onto rod 6, and the six left admit a goal on their sides.
    fig4 = scenarios.load('fig4')
    recorded = json.loads((DATA / 'fig4_spare_requests.json').read_text())
    dead = tuple(recorded['dead'])
    live = tuple(live_agents(fig4.n_agents, dead))
    assert dead == (2,) and len(recorded['requests']) == 7
    chosen_by = {}
    for request in recorded['requests']:
        c = Configuration.from_vector(request['configuration'])
        _, _, start = reduce(fig4, dead, c.agents, fit_pose(fig4.platform, c))
        (proposed,), _ = choose_spares(start, live, 'retire', stalled=True)
        assert proposed == 6
        reduced, _, state = reduce(fig4, (2, 6), c.agents, start.pose())
        planner, _ = replan_planner(fig4, reduced, state)
        with pytest.raises(DegradedError, match="no admissible goal keeps the agents' sides"):
            held_goal(planner, reduced, state)
        chosen, reduced, state = goal_keeping_retiree(fig4, dead, c.agents, start, live, proposed)
        chosen_by[request['requester']] = chosen
        assert chosen != proposed and start.carrying[live.index(chosen)]
        assert reduced.n_agents == 6
        np.testing.assert_allclose(
            state.agents, reduce(fig4, sorted({2, chosen}), c.agents, start.pose())[2].agents)
        planner, _ = replan_planner(fig4, reduced, state)
        goal = held_goal(planner, reduced, state)
        assert planner.violation(goal) == ''
        np.testing.assert_array_equal(sides(goal), np.where(sides(state) == 0, 1, sides(state)))
    # The planner retires it: the attempt's record says so (a budget of 1 ns of CPU: the
    # search stops before its first arc).
    replanner = Replanner(fig4, seed=0, time_limit=1e-9, clock='cpu')
    first = recorded['requests'][0]
    c = Configuration.from_vector(first['configuration'])
    replanner.request(ReplanRequest(first['requester'], dead, c, True))
    record, kept, _ = replanner.attempt(replanner.next_request())
    chosen = chosen_by[first['requester']]
    assert record['retired'] == [chosen] and chosen not in kept and 6 in kept


def fig4_without_spare_6():
    """fig4, seed 0, kill 2@40: the first recorded belief at step 100, settled without 6."""
    fig4 = scenarios.load('fig4')
    recorded = json.loads((DATA / 'fig4_spare_requests.json').read_text())
    c = Configuration.from_vector(recorded['requests'][0]['configuration'])
    _, _, start = reduce(fig4, (2,), c.agents, fit_pose(fig4.platform, c))
    reduced, _, state = reduce(fig4, (2, 6), c.agents, start.pose())
    planner, _ = replan_planner(fig4, reduced, state)
    return reduced, planner, state


def test_sides_that_admit_no_goal_are_turned_by_a_checked_leg_then_planned():
    # Without agents 2 and 6 the six stand on sides + - - + - - (no goal keeps them, the
    # test above): the re-plan levels the start, then one agent swings across its rod to
    # sides that admit a goal, on a leg of the local planner's steps, every one checked.
    reduced, planner, state = fig4_without_spare_6()
    legs, result, roadmap = level_and_plan(planner, reduced, state, np.random.default_rng(0),
                                           1e-9, 'cpu')
    assert list(legs) == ['levelled', 'turned']
    level, turn = legs['levelled'], legs['turned']
    assert turn.success and turn.states[0] is level.states[-1]
    before, after = sides(turn.states[0]), sides(turn.states[-1])
    assert np.count_nonzero(before != after) == 1 and 0 not in after
    with pytest.raises(DegradedError):
        held_goal(planner, reduced, turn.states[0])
    goal = held_goal(planner, reduced, turn.states[-1])
    np.testing.assert_array_equal(sides(goal), after)
    for a, b in zip(turn.states[:-1], turn.states[1:]):
        moved = np.linalg.norm(b.agents - a.agents, axis=1)
        assert np.count_nonzero(moved > 1e-12) <= 1 and moved.max() <= planner.eps + 1e-12
        assert planner.violation(b) == ''
    v = verify_path(planner, turn.states)
    assert v['carriers_not_six'] == 0 and v['free_rod_violations'] == 0
    assert v['rod_error_m'] < 1e-6 and v['rigidity_error_m'] < 1e-6
    # The road map starts where the turn ends and keeps its sides.
    assert roadmap.vertices[roadmap.query[0]] is turn.states[-1]
    assert not result.solved and 'time limit' in result.reason


def test_a_side_turn_waits_till_every_request_has_been_tried_without_one(monkeypatch):
    # The seven recorded beliefs, each made to retire spare 6 (whose six need a turn): the
    # seven attempts fail at once, waiting; the second pass, in the same order, turns one
    # agent (its search then runs out of its 1 ns budget). The set is not exhausted while
    # the requests wait.
    fig4 = scenarios.load('fig4')
    recorded = json.loads((DATA / 'fig4_spare_requests.json').read_text())
    dead = tuple(recorded['dead'])

    def spare_6(scenario, dead, agents, start, live, proposed):
        reduced, _, state = reduce(scenario, sorted({*dead, 6}), agents, start.pose())
        return 6, reduced, state

    monkeypatch.setattr(degraded, 'goal_keeping_retiree', spare_6)
    replanner = Replanner(fig4, seed=0, time_limit=1e-9, clock='cpu')
    for request in recorded['requests']:
        replanner.request(ReplanRequest(request['requester'], dead,
                                        Configuration.from_vector(request['configuration']), True))
    first = [replanner.attempt(replanner.next_request())[0] for _ in range(7)]
    assert all(r['retired'] == [6] and r['status'] == 'failed' and 'turned' not in r
               and 'a side turn waits till every request has been tried' in r['error']
               for r in first)
    assert not replanner.exhausted(dead, stalled=1)
    second = [record for record, _, _ in replanner.run()]
    assert second[0]['requester'] == first[0]['requester']
    assert second[0]['status'] == 'failed' and 'time limit' in second[0]['error']
    turned = second[0]['turned']
    assert np.count_nonzero(np.array(turned['from']) != turned['to']) == 1
    assert len(second) == 7 and replanner.exhausted(dead, stalled=1)


def test_sides_that_no_turn_can_fix_are_a_degraded_error(monkeypatch):
    reduced, planner, state = fig4_without_spare_6()
    level = planner.level(state, np.random.default_rng(0))
    monkeypatch.setattr(degraded, 'MAX_TURNED', 0)
    with pytest.raises(DegradedError, match="and no turn of up to 0 agents"):
        turn_sides(planner, reduced, level.states[-1], np.random.default_rng(0))


def test_a_spare_whose_six_admit_a_goal_is_the_one_retired(oct8):
    planner, start = deployment(oct8)
    reduced, _, settled = reduce(oct8, [2], start.agents, start.pose())
    live = tuple(live_agents(oct8.n_agents, [2]))
    (proposed,), _ = choose_spares(settled, live, 'retire', stalled=True)
    assert not settled.carrying[live.index(proposed)]
    assert goal_keeping_retiree(oct8, (2,), start.agents, settled, live, proposed)[0] == proposed


def test_the_replan_keeps_the_widest_margins_its_start_allows(oct8):
    planner, start = deployment(oct8)
    x = start.agents.copy()
    away = (x[2] - x[3]) / np.linalg.norm(x[2] - x[3])
    x[2] = x[3] + (2 * oct8.agent_radius + 0.015) * away   # agent 2 died 15 mm from agent 3
    box = Box(np.array([1.8, 1.8]), np.array([0.1, 0.1, 0.1]))
    scenario = replace(oct8, obstacles=(box,))
    reduced, _, settled = reduce(scenario, [2], x, start.pose())
    assert make_planner(reduced, inflation=0.03).violation(settled) == 'collision'
    small, margins = replan_planner(scenario, reduced, settled)
    assert margins == {'obstacles': 0.03, 'bodies': 0.015}
    assert small.violation(settled) == ''
    # The box keeps its 3 cm; the body 15 mm (its cylinder shrunk by the difference).
    assert small.world.geometry.inflation == 0.03
    assert small.world.obstacles[-1].radius == pytest.approx(oct8.agent_radius - 0.015)
    # Agent 3 (index 2 now) may not come nearer the body; on the bare obstacles, as the
    # re-plan was made before, it may.
    closer = small.space.move_agent(settled, 2, 0.01 * away).state
    assert make_planner(reduced).violation(closer) == ''
    assert small.violation(closer) == 'collision'


def test_an_attempt_after_one_out_of_time_goes_on_with_its_search(oct8):
    # Two beliefs of the swarm after agent 3's death, the first planned on a budget too short
    # to solve: the second attempt goes on with the first's search (its start, road map and
    # randomness) instead of starting its own from nothing (fig4, kill 2@40, seed 3: seven
    # attempts of 120 s from nothing each failed, where one search solved in 426 s).
    # (1 ns of CPU: spent before the first arc, where a budget of time-steps lets it run.)
    replanner = Replanner(oct8, seed=0, time_limit=1e-9, clock='cpu', order='arrival')
    replanner.request(tilted_request(oct8, 0, 2.0))
    first, _, _ = replanner.attempt(replanner.next_request())
    assert first['status'] == 'failed' and 'time limit' in first['error']
    assert 'resumed' not in first
    (search,) = replanner._timed_out.values()
    roadmap, query, arcs = search.roadmap, search.roadmap.query, dict(search.roadmap.arcs)
    replanner.time_limit = 60.0
    replanner.request(tilted_request(oct8, 5, 2.5))
    second, live, waypoints = replanner.attempt(replanner.next_request())
    assert second['status'] == 'published' and second['resumed'] == 0
    assert roadmap.query == query and all(roadmap.arcs[k] is a for k, a in arcs.items())
    assert second['vertices'] == len(roadmap.vertices)
    # The plan starts where the first belief put the swarm.
    np.testing.assert_allclose(waypoints.configurations[0].as_vector(), search.start.c)
    assert live == (0, 1, 2, 4, 5, 6, 7) and replanner._timed_out == {}


def test_a_search_goes_on_once_then_the_next_belief_starts_its_own(oct8, monkeypatch):
    # A search's time is long-tailed: a belief's search gets RESUMES more budgets, then the
    # next belief starts from nothing. (Every search here runs out of time at once.)
    def out_of_time(roadmap, *args, **kwargs):
        roadmap.query = roadmap.query or (0, 1)
        return PlanResult(False, 'time limit (1 s, cpu) reached')

    monkeypatch.setattr(Roadmap, 'plan', out_of_time)
    monkeypatch.setattr(Roadmap, 'resume', out_of_time)
    replanner = Replanner(oct8, seed=0, order='arrival')
    records = []
    for requester, degrees in ((0, 2.0), (5, 2.5), (6, 1.5)):
        replanner.request(tilted_request(oct8, requester, degrees))
        records.append(replanner.attempt(replanner.next_request())[0])
    assert [r['status'] for r in records] == ['failed'] * 3
    assert RESUMES == 1
    assert [r.get('resumed') for r in records] == [None, 0, None]
    (search,) = replanner._timed_out.values()
    assert search.requester == 6 and search.budgets == 1


def test_a_tilted_start_gets_the_margins_that_it_lies_outside_too(oct8):
    # oct8free with fig4's 4 deg bound: carrier 6 dies 15 mm from agent 5, and the load,
    # settled on a free rod, tilts 11 deg. The margins were chosen by the first violation,
    # which is the tilt, so the body kept its widest margin, the start collided with it, and
    # the levelling refused the start ('the tilted start could not be levelled (collision)':
    # 8 of fig4's stall requests after a death, session 11). The margins are chosen by the
    # collisions alone.
    tight = replace(oct8, limits=replace(oct8.limits, max_tilt=np.deg2rad(4.0)))
    start = make_planner(tight).space.initial_state(tight.start_pose, np.deg2rad(30.0),
                                                    free_extension=0.5)
    assert start.carrying[6]
    x = start.agents.copy()
    away = (x[6] - x[5]) / np.linalg.norm(x[6] - x[5])
    x[6] = x[5] + (2 * oct8.agent_radius + 0.015) * away
    reduced, _, settled = reduce(tight, [6], x, start.pose())
    widest = make_planner(reduced, inflation=0.03)
    assert widest.violation(settled) == 'tilt' and widest.collides(settled)
    assert widest.level(settled, np.random.default_rng(0)).reason == 'invalid_start'
    small, margins = replan_planner(tight, reduced, settled)
    assert margins == {'obstacles': 0.03, 'bodies': 0.0075}
    assert small.violation(settled) == 'tilt' and not small.collides(settled)
    assert np.degrees(np.arccos(settled.rotation[2, 2])) > 10.0
    check_levelling(small, small.level(settled, np.random.default_rng(0)))


def test_the_sim_holds_its_clock_from_the_request_until_the_plan_is_out():
    hold = ReplanHold(limit=60.0)
    live = [0, 1, 3, 4, 5, 6, 7]
    assert not hold.hold([], list(range(8)), 0.0)           # nobody died
    assert not hold.hold([2], live, 1.0)                    # died, nobody asked yet
    hold.requested.add((2,))
    assert hold.hold([2], live, 2.0) and hold.hold([2], live, 30.0)
    hold.planned.add(tuple(live))
    assert not hold.hold([2], live, 32.5)
    assert hold.as_dict() == {'holds': 1, 'held_s': 30.5, 'gave_up': 0}
    # A second death: held again, but not past the limit, and not again for that set.
    hold.requested.add((2, 5))
    rest = [0, 1, 3, 4, 6, 7]
    assert hold.hold([2, 5], rest, 100.0) and hold.hold([2, 5], rest, 160.0)
    assert not hold.hold([2, 5], rest, 160.5) and not hold.hold([2, 5], rest, 161.0)
    assert hold.as_dict() == {'holds': 2, 'held_s': 91.0, 'gave_up': 1}
    assert not ReplanHold(limit=0.0).hold([2], live, 0.0)
    with pytest.raises(ValueError):
        ReplanHold(-1.0)


def test_the_sim_holds_its_clock_for_a_stall_request_until_it_is_answered():
    hold = ReplanHold(limit=60.0)
    everybody = list(range(8))
    hold.stalled(())                                        # nobody died; the swarm stalled
    assert hold.hold([], everybody, 0.0) and hold.hold([], everybody, 5.0)
    hold.answer_stalls()                                    # a plan retiring a spare
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 6.0)
    hold.stalled(())                                        # a late request of the same set
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 7.0)
    hold.stalled((6, 7))                                    # the six stall: no spare, a failure
    assert hold.hold([], [0, 1, 2, 3, 4, 5], 8.0)
    hold.answer_stalls((6, 7))                              # their plan, for the same six
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 9.0)
    hold.stalled((6, 7))                                    # a late request of that round
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 9.5)
    hold.stalled((6, 7), 2)                                 # they stall on it: round 2
    assert hold.hold([], [0, 1, 2, 3, 4, 5], 10.0)
    hold.answer_stalls((6, 7), 2)                           # its failure
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 11.0)
    hold.stalled((6, 7), 2)
    assert not hold.hold([], [0, 1, 2, 3, 4, 5], 12.0)
    assert hold.as_dict() == {'holds': 3, 'held_s': 8.0, 'gave_up': 0}


# --- the spare policy: retire the agents whose rods are free in the re-plan's start ------------

def test_a_retired_agent_lets_go_and_parks_and_the_load_stays_on_the_six(oct8):
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    first, spare = (int(k) for k in np.flatnonzero(~world.carrying()))
    world.kill(first, 'test')
    pose, where = world.load_pose(), world.agents()[spare].copy()
    world.retire(spare)
    assert not world.fallen and world.takeovers == 0
    assert world.live == [i for i in range(8) if i not in (first, spare)]
    assert list(world.summary()['agents_lost']) == [str(first)]
    assert world.summary()['retired'][str(spare)]['carried'] is False
    # A free rod let go: the six carriers hold the load where it was; the spare goes dark.
    np.testing.assert_allclose(world.load_pose().position, pose.position, atol=1e-9)
    assert world.carrying().sum() == 6 and not world.carrying()[spare]
    assert all(spare not in b.peer_ids for b in world.bearings(0).values())
    step(world, {i: np.array([0.01, 0.0]) for i in world.live})
    np.testing.assert_array_equal(world.agents()[spare], where)
    with pytest.raises(ValueError):
        world.retire(spare)
    # With six left none is spare: a carrier's death lets the load fall.
    world.kill(world.live[0], 'test')
    assert world.fallen


def test_a_retired_carrier_holds_its_rod_till_a_free_rod_takes_the_load_over(oct8):
    # The re-plan's retiree is a guess on the estimates, and may carry in the truth: its rod
    # is let go of only when that leaves the load held (fig4, kill 2@40, seed 0: the load
    # fell there). Agent 0 carries, and agent 5's free rod cannot take over from it here.
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    world.kill(2, 'test')
    carrying, pose, where = world.carrying(), world.load_pose(), world.agents()[0].copy()
    assert carrying[0] and not carrying[5]
    world.retire(0)
    assert not world.fallen and world.holding == [0] and world.takeovers == 0
    assert world.live == [1, 3, 4, 5, 6, 7] and world.summary()['retired']['0']['let_go'] is None
    np.testing.assert_array_equal(world.carrying(), carrying)
    np.testing.assert_allclose(world.load_pose().position, pose.position, atol=1e-12)
    with pytest.raises(ValueError):
        world.retire(0)
    # It takes no turns and goes dark; the others move the load off its rod (along +y).
    while world.holding and world.k < 30:
        z = world.bearings(world.k)
        assert sorted(z) == world.live and all(0 not in b.peer_ids for b in z.values())
        assert 0 not in world.turn_order()
        step(world, {i: np.array([0.0, 0.01]) for i in world.live})
    assert world.holding == [] and not world.fallen
    assert world.summary()['retired']['0']['let_go'] == world.k > 0
    assert not world.carrying()[0] and world.carrying().sum() == 6
    np.testing.assert_array_equal(world.agents()[0], where)


def test_a_retired_carrier_with_no_free_rod_left_holds_it_and_the_load_stays_up(oct8):
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    world.kill(2, 'test')
    world.kill(5, 'test')                       # six left, all carry
    world.retire(0)
    assert not world.fallen and world.holding == [0] and world.carrying().sum() == 6
    step(world, {i: np.array([0.0, 0.01]) for i in world.live})
    assert world.holding == [0] and world.carrying()[0] and not world.fallen


def test_which_agents_a_replan_retires():
    live = [0, 1, 3, 4, 5, 6, 7]
    assert retired_agents(live, (0, 1, 3, 4, 6, 7)) == (5,)
    assert retired_agents(live, live) == ()
    # A plan with an agent dead since (made before a later death) retires nobody.
    assert retired_agents([0, 1, 3, 4, 6, 7], (0, 1, 3, 4, 5, 6, 7)) == ()


def test_a_retiring_replan_is_for_the_six_carriers_of_its_start(oct8):
    request = tilted_request(oct8, 5, 2.0)        # agent 3 dead, its rod free
    live = tuple(i for i in range(8) if i != 3)
    reduced, _, start = reduce(oct8, (3,), request.configuration.agents,
                               fit_pose(oct8.platform, request.configuration))
    spare = spares(start, live)
    assert len(spare) == 1 and not start.carrying[live.index(spare[0])]
    keep = Replanner(oct8, seed=0, time_limit=3000.0, spare_policy='keep')
    keep.request(request)
    assert keep.run()[0][1] == live
    # The default keeps the spares while a plan with them is found.
    default = Replanner(oct8, seed=0, time_limit=3000.0)
    default.request(request)
    assert default.spare_policy == 'retire_on_stall' and default.run()[0][1] == live
    retire = Replanner(oct8, seed=0, time_limit=3000.0, spare_policy='retire')
    retire.request(request)
    [(record, six, waypoints)] = retire.run()
    assert record['status'] == 'published' and record['retired'] == list(spare)
    assert six == tuple(i for i in live if i != spare[0]) and waypoints.n_agents == 6
    # It starts where the seven stood, the load held by the same six rods.
    first = waypoints.configurations[0]
    np.testing.assert_allclose(first.agents, start.agents[start.carrying], atol=1e-9)
    np.testing.assert_allclose(first.nodes, start.nodes[start.carrying], atol=1e-9)
    # Once the spare is gone the agents ask for the set with it: that is planned already.
    retire.request(ReplanRequest(0, tuple(sorted((3, *spare))), request.configuration))
    assert retire.run() == []
    with pytest.raises(ValueError):
        Replanner(oct8, seed=0, spare_policy='drop')
    with pytest.raises(ValueError, match='clock'):
        Replanner(oct8, seed=0, clock='cycles')
    with pytest.raises(ValueError, match='time_limit'):
        Replanner(oct8, seed=0, time_limit=0.0)
    assert Replanner(oct8, seed=0).clock == 'steps'   # the same search on any machine


def test_a_reserve_replan_keeps_the_spare_free_and_slack_along_its_way_points(oct8):
    request = tilted_request(oct8, 5, 2.0)        # agent 3 dead, its rod free
    live = tuple(i for i in range(8) if i != 3)
    _, _, start = reduce(oct8, (3,), request.configuration.agents,
                         fit_pose(oct8.platform, request.configuration))
    [spare] = spares(start, live)
    replanner = Replanner(oct8, seed=0, time_limit=3000.0, spare_policy='reserve')
    replanner.request(request)
    [(record, planned, waypoints)] = replanner.run()
    assert record['status'] == 'published' and record['mode'] == 'reserve', record
    assert record['reserve'] == [spare] and 'retired' not in record and planned == live
    r = live.index(spare)
    L, dL = oct8.platform.rod_length, oct8.platform.rod_slack
    lo, hi = RESERVE_SAMPLED
    for c in waypoints.configurations[1:]:
        ell = np.linalg.norm(c.nodes - np.column_stack([c.agents, np.zeros(len(live))]), axis=1)
        np.testing.assert_allclose(np.delete(ell, r), L, atol=1e-9)   # the six others carry
        assert lo * dL - 1e-9 <= ell[r] - L <= hi * dL + 1e-9


def test_in_process_the_reserve_catches_the_load_when_a_second_carrier_dies(oct8):
    plan = load_plan_file(DATA / 'oct8free_plan.json', 8)
    carrying = {}

    def watch(view):
        carrying[view.world.world.k] = view.world.carrying().copy()

    run = run_inprocess(oct8, plan, seed=0, kills={2: 30, 4: 45}, observe=watch,
                        replanner=Replanner(oct8, 0, spare_policy='reserve'))
    first, second = [e for e in run.events if e['event'] == 'replan']
    assert first['mode'] == 'reserve' and first['status'] == 'published'
    [reserve] = first['reserve']
    assert second['dead'] == [2, 4] and second['status'] == 'published'
    assert 'reserve' not in second                # six left: no spare
    # Free in the truth from its plan on, till the carrier's death; then it carries.
    assert not any(carrying[k][reserve] for k in range(first['step'] + 1, 45))
    assert all(carrying[k][reserve] for k in carrying if k > 45)
    # Agents whose beliefs could not settle the load believe the re-plan's start.
    stranded = {e['agent'] for e in run.events if e['event'] == 'stranded'}
    assert stranded and stranded == {e['agent'] for e in run.events
                                     if e['event'] == 'recovered'}
    assert run.summary['reached'], run.summary


def test_in_process_the_spare_retires_and_the_six_carry_the_load_to_the_goal(oct8):
    plan = load_plan_file(DATA / 'oct8free_plan.json', 8)
    run = run_inprocess(oct8, plan, seed=0, kills={2: 30},
                        replanner=Replanner(oct8, 0, spare_policy='retire'))
    s = run.summary
    [replan] = [e for e in run.events if e['event'] == 'replan']
    [spare] = replan['retired']
    assert replan['status'] == 'published' and list(s['retired']) == [str(spare)]
    assert [(e['agent'], e['step']) for e in run.events if e['event'] == 'retired'] == \
        [(spare, 31)]
    # The others see it gone at the next step and carry on with the plan they have.
    gone = [e for e in run.events if e['event'] == 'dead' and e['peers'] == [spare]]
    assert sorted(e['agent'] for e in gone) == [i for i in range(8) if i not in (2, spare)]
    assert all(e['step'] == 32 for e in gone)
    assert s['reached'], s
    assert all(np.array_equal(x[spare], run.truth[31][spare]) for x in run.truth[31:])
