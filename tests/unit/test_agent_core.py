"""The agent's core (issue 6): its choice of estimator, both carrying the load in-process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_agent.core import AgentCore, ESTIMATORS
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import LoadPose
from swarm_planner.planner_node import plan_waypoints
from swarm_sim.inprocess import run_inprocess
from swarm_sim.localization_study import DIVERGED

DATA = Path(__file__).resolve().parent.parent / 'data'


@pytest.fixture(scope='module')
def short6():
    scenario = load_scenario(DATA / 'short6.yaml')
    return scenario, plan_waypoints(scenario, seed=0, time_limit=60.0)


def test_an_unknown_estimator_is_refused_by_name(short6) -> None:
    with pytest.raises(ValueError,
                       match="estimator must be one of paper, paper_sqrt, joint, got 'ukf'"):
        AgentCore(0, short6[0], estimator='ukf')


@pytest.mark.parametrize('estimator', ESTIMATORS)
def test_each_estimator_carries_the_load_and_localizes(short6, estimator: str) -> None:
    scenario, plan = short6
    run = run_inprocess(scenario, plan, seed=3, estimator=estimator)
    assert run.summary['reached'], run.summary
    error = run.estimation_error_mm()
    # Not diverged, by the Fig. 2 study's criterion (50 mm), at any step of the run.
    assert error.max() < 1e3 * DIVERGED, error.max()
    assert np.all(np.isfinite(error))


def test_the_belief_and_the_planner_let_a_rod_in_tension_go_as_the_sim_does() -> None:
    """Rule 6 of swarm_sim.load (eta > 6): the truth, an agent's belief and its step agree."""
    from dataclasses import replace

    from swarm_sim.load import LoadSim
    scenario = load_scenario(DATA / 'oct8free.yaml')
    scenario = replace(scenario, limits=replace(scenario.limits, release_in_tension=True))
    core = AgentCore(0, scenario)
    assert core.space.tension_release
    start = core.belief
    sim, held = LoadSim(scenario.platform, tension_release=True), LoadSim(scenario.platform)
    s = sim.state(start.agents, start.pose(), start.carriers)
    let_go = 0
    for i in s.carriers:
        # Carrier i steps 1 cm away from its node: some carrier's rod goes slack.
        out = s.agents[i] - s.nodes(scenario.platform)[i, :2]
        d = np.zeros((scenario.n_agents, 2))
        d[i] = 0.01 * out / np.linalg.norm(out)
        truth, rigid = sim.step(s, d), held.step(s, d)
        assert rigid.carriers == s.carriers               # without rule 6 the rods hold
        let_go += truth.carriers != s.carriers
        # The belief re-solved on the estimates, then the rule (AgentCore._believe) ...
        belief = core.space.state(rigid.agents, rigid.pose(), rigid.carriers)
        settled = core.space.let_go_in_tension(belief)
        # ... and the step as the agent plans it (the planner's model applies the rule).
        start_b = core.space.state(s.agents, s.pose(), s.carriers)
        stepped = core.space.move_agent(start_b, i, d[i]).state
        for model in (settled, stepped):
            assert model.carriers == truth.carriers
            np.testing.assert_allclose(model.position, truth.position, atol=1e-9)
    assert let_go >= 2


def tilted_oct8free():
    """oct8free with a 1 deg tilt bound, and its start tilted beyond it (3 cm of a carrier)."""
    from dataclasses import replace

    from swarm_planner.cprm import make_planner, start_state
    scenario = load_scenario(DATA / 'oct8free.yaml')
    scenario = replace(scenario, limits=replace(scenario.limits, max_tilt=np.deg2rad(1.0)))
    planner = make_planner(scenario)
    s0 = start_state(planner, scenario)
    i = int(np.flatnonzero(s0.carrying)[0])
    out = s0.agents[i] - s0.nodes[i, :2]
    return scenario, planner, planner.space.move_agent(s0, i, 0.03 * out
                                                       / np.linalg.norm(out)).state


def test_a_belief_tilted_beyond_the_bound_takes_the_steps_that_do_not_tilt_it_further(
        ) -> None:
    """Outside the tilt bound every step is refused; recovering, the level-keeping ones not."""
    scenario, planner, tilted = tilted_oct8free()
    assert tilted.rotation[2, 2] < planner.cos_max_tilt            # beyond 1 deg
    goal = planner.space.state(tilted.agents + [0.01, 0.0], tilted.pose(), tilted.carriers)
    free = int(np.flatnonzero(~tilted.carrying)[0])
    stuck = planner.agent_step(tilted, free, goal)
    assert stuck.mode == 'wait' and stuck.reason == 'tilt'
    for j in range(scenario.n_agents):
        step = planner.agent_step(tilted, j, goal, recover=True)
        if step.state is not None:
            assert step.state.rotation[2, 2] >= tilted.rotation[2, 2] - 1e-12
    moved = planner.agent_step(tilted, free, goal, recover=True)
    assert moved.mode == 'advance'
    assert planner.agent_step(tilted, free, goal).mode == 'wait'    # the bound is back


def test_a_belief_below_the_floor_bound_takes_the_steps_that_lower_no_node() -> None:
    """A belief with its nodes 45 mm up (an agent's height is 50): the free agents step."""
    from swarm_planner.cprm import make_planner
    scenario = load_scenario(DATA / 'oct8free.yaml')
    planner = make_planner(scenario)
    p = scenario.start_pose.position.copy()
    p[2] = 0.045
    low = planner.space.initial_state(LoadPose(p, np.eye(3)), np.deg2rad(30.0),
                                      free_extension=0.5)
    assert planner.violation(low) == 'floor'
    goal = planner.space.state(low.agents + [0.01, 0.0], low.pose(), low.carriers)
    free = np.flatnonzero(~low.carrying)
    for j in range(scenario.n_agents):
        waits = planner.agent_step(low, j, goal)
        assert waits.mode == 'wait' and waits.reason == 'floor'
        step = planner.agent_step(low, j, goal, recover=True)
        if j in free:
            assert step.mode == 'advance'
        if step.state is not None:
            assert step.state.nodes[:, 2].min() >= low.nodes[:, 2].min() - 1e-12
            assert planner.violation(step.state, bounds=planner.relaxed_bounds(low)) == ''


def test_a_recovering_carrier_that_would_wait_on_the_tilt_levels_the_load() -> None:
    """Beyond the bound, a carrier with no level-keeping step toward its aim levels instead."""
    scenario, planner, tilted = tilted_oct8free()
    levelled = 0
    for j in np.flatnonzero(tilted.carrying):
        aim = tilted.agents[j] + [0.05, 0.0]
        waits = planner.agent_step(tilted, int(j), tilted, aim=aim)
        step = planner.agent_step(tilted, int(j), tilted, aim=aim, recover=True)
        if step.mode != 'level':
            continue
        levelled += 1
        assert waits.mode == 'wait' and waits.reason == 'tilt'
        assert step.state.rotation[2, 2] > tilted.rotation[2, 2]
        assert 0.0 < np.linalg.norm(step.delta) <= scenario.limits.step + 1e-12
        np.testing.assert_allclose(step.state.agents[j], tilted.agents[j] + step.delta)
        assert planner.violation(step.state, bounds=planner.relaxed_bounds(tilted)) == ''
    assert levelled >= 1


def test_every_agent_judges_the_swarms_arrival_on_the_same_shared_estimates(short6) -> None:
    """An agent's own arrival test takes the estimate it shared, not its updated one.

    Its peers know it only by what it shared; judged on its updated position, it could
    count the swarm on the way-point while they wait for it, and head for the next one
    alone (the way-point deadlock of fig4 after a death, docs/RESULTS.md).
    """
    from swarm_msgs_py.types import AgentEstimate, PlanarStep, Waypoints
    scenario, plan = short6
    start = plan.configurations[0]
    # Way-point 1 is the start itself: the swarm stands on it, unless agent 0 does not.
    plan3 = Waypoints((start, start, plan.configurations[-1]))
    off = np.array([3.0 * scenario.limits.step, 0.0])     # beyond ARRIVAL_STEPS epsilon

    def turn_all(own_updated, own_shared):
        cores = [AgentCore(i, scenario) for i in range(2)]
        for core in cores:
            core.set_plan(plan3)
        me, peer = cores
        me.predict(PlanarStep(0, own_updated - start.agents[0], 1))   # the posterior
        me.shared = AgentEstimate(0, own_shared, 1e-6 * np.eye(2), 1)  # what went out
        view = {j: AgentEstimate(j, start.agents[j], 1e-6 * np.eye(2), 1)
                for j in range(scenario.n_agents)}
        view[0] = me.shared
        me.turn({j: e for j, e in view.items() if j != 0})
        peer.turn({j: e for j, e in view.items() if j != 1})
        return me.target, peer.target

    # Updated onto the way-point, shared off it: nobody moves on (before: agent 0 alone did).
    assert turn_all(start.agents[0], start.agents[0] + off) == (1, 1)
    # Shared on it, updated off it: both move on together.
    assert turn_all(start.agents[0] + off, start.agents[0]) == (2, 2)


def test_a_command_that_lets_go_hands_the_load_over_in_the_sim_before_the_step() -> None:
    """SimWorld.apply(..., release=True): the carrier lets go, the load settles, it steps."""
    from swarm_sim.world import SimWorld
    scenario = load_scenario(DATA / 'oct8free.yaml')
    world = SimWorld(scenario, np.random.default_rng(0))
    before = world.carrying()
    released = None
    for i in np.flatnonzero(before):
        if not world.release(int(i)):
            released = int(i)
            break
    assert released is not None and world.switches == 1
    after = world.carrying()
    assert not after[released] and after.sum() == 6 and (after & ~before).sum() == 1
    # Letting go of a rod that carries nothing changes nothing; the step is applied.
    x = world.configuration().agents[released].copy()
    odometry = world.apply(released, np.array([0.0, 0.005]), release=True)
    np.testing.assert_array_equal(odometry, [0.0, 0.005])
    assert world.switches == 1 and np.array_equal(world.carrying(), after)
    assert np.linalg.norm(world.configuration().agents[released] - x) > 0.004


def test_an_agent_keeps_the_whole_margin_from_the_others_and_half_from_obstacles() -> None:
    """Both of a pair step on estimates: between agents the planner's whole clearance."""
    from swarm_sim import scenarios
    fig4 = scenarios.load('fig4')
    world = AgentCore(0, fig4).planner.world
    assert world.geometry.clearance == fig4.limits.inflation == 0.03
    assert world.geometry.inflation == fig4.limits.agent_inflation == 0.015
    x = np.array([[1.0, 1.0], [1.0 + 2 * fig4.agent_radius + 0.025, 1.0]]
                 + [[1.6 + 0.2 * k, 2.0] for k in range(6)])
    assert world.agent_collides(x, 0)                    # 25 mm apart: closer than 3 cm
    x[1, 0] += 0.01
    assert not world.agent_collides(x, 0)
