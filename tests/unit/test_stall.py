"""A swarm that stalls on its plan (issue 7): the agent counts it, and asks once per plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_agent.core import AgentCore, STALL_TURNS
from swarm_agent.faults import SPARE_TURNS, StallWatch
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import AgentEstimate, Waypoints
from swarm_planner.degraded import Replanner, STALL_ROUNDS
from swarm_planner.planner_node import load_plan_file
from swarm_sim.inprocess import run_inprocess

DATA = Path(__file__).resolve().parent.parent / 'data'


@pytest.fixture(scope='module')
def oct8():
    scenario = load_scenario(DATA / 'oct8free.yaml')
    return scenario, load_plan_file(DATA / 'oct8free_plan.json', 8)


def peers_at(agents: np.ndarray, me: int) -> dict[int, AgentEstimate]:
    return {j: AgentEstimate(j, x, 1e-6 * np.eye(2), 0) for j, x in enumerate(agents)
            if j != me}


def test_a_swarm_that_does_not_get_closer_is_counted_stalled_once_per_plan(oct8):
    scenario, plan = oct8
    core = AgentCore(0, scenario)
    core.set_plan(plan)
    still = core.belief.agents.copy()   # nobody moves: the estimates stay at the start

    def stall() -> None:
        for _ in range(STALL_TURNS):
            core.turn(peers_at(still, 0))
            assert not core.stalled
        core.turn(peers_at(still, 0))
        assert core.stalled and core.idle_turns == STALL_TURNS

    stall()
    watch = StallWatch(0)
    first = watch.request(core, None)
    assert first is not None and first.stalled == 1 and first.dead == () and first.requester == 0
    np.testing.assert_array_equal(first.configuration.agents, core.belief.agents)
    assert watch.request(core, None) is None          # once on this plan
    for stall_round in range(2, STALL_ROUNDS + 1):
        core.set_plan(plan)                           # the stall's plan: counted afresh
        assert not core.stalled and watch.request(core, None) is None
        stall()                                       # and stalled on too: the next round
        again = watch.request(core, None)
        assert again is not None and again.stalled == stall_round and again.dead == ()
        assert watch.request(core, None) is None
    core.set_plan(plan)
    stall()
    assert watch.request(core, None) is None, f'at most {STALL_ROUNDS} rounds per set'


def test_a_swarm_that_gets_closer_is_not_stalled(oct8):
    scenario, plan = oct8
    core = AgentCore(0, scenario)
    core.set_plan(plan)
    start = core.belief.agents.copy()
    target = core.waypoints[core.target].agents
    # The peers walk straight to their places, 2 mm a turn each: 14 mm of the summed
    # distance a turn, a step epsilon (10 mm) every turn or two.
    direction = target - start
    unit = direction / np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    for k in range(2 * STALL_TURNS):
        walked = np.minimum(0.002 * k, np.linalg.norm(direction, axis=1))[:, None]
        if np.all(walked[1:, 0] >= np.linalg.norm(direction, axis=1)[1:]):
            break
        core.turn(peers_at(start + unit * walked, 0))
        assert core.idle_turns < 3
    assert not core.stalled


def plan_into_the_wall(plan: Waypoints, dy: float = 0.9) -> Waypoints:
    """A start and goal plan with its goal way-point moved dy in y: past the wall at y = 2 m.

    The swarm heads there, the wall stops it, and it makes no progress: a stall.
    """
    m = plan.as_matrix()[[0, -1]].copy()
    n = plan.n_agents
    m[1, 1:2 * n:2] += dy     # the agents' y
    m[1, 2 * n + 1::3] += dy  # the load nodes' y
    return Waypoints.from_matrix(m)


def test_in_process_a_stalled_swarm_retires_its_spares_and_reaches_the_goal(oct8):
    scenario, plan = oct8
    replanner = Replanner(scenario, 3, time_limit=2000.0, spare_policy='retire_on_stall')
    run = run_inprocess(scenario, plan_into_the_wall(plan), seed=3, replanner=replanner,
                        stall_turns=30, spare_turns=None)
    stalls = [e for e in run.events if e['event'] == 'stalled']
    replans = [e for e in run.events if e['event'] == 'replan']
    assert stalls and all(e['dead'] == [] for e in stalls)
    # One attempt, from where the swarm stalled, without the spare that the belief holds
    # slackest (one spare a stall); the seven then reach.
    (replan,) = replans
    assert replan['stalled'] and replan['status'] == 'published'
    assert replan['step'] == stalls[0]['step'] + 1 and len(replan['retired']) == 1
    assert sorted(map(int, run.summary['retired'])) == replan['retired']
    assert run.summary['reached'], run.summary
    # With the default spare_turns the seven, reduced by the stall's retirement, also ask
    # to retire their last spare SPARE_TURNS turns into the stall's plan; six then reach.
    run = run_inprocess(scenario, plan_into_the_wall(plan), seed=3, stall_turns=30,
                        replanner=Replanner(scenario, 3, time_limit=2000.0,
                                            spare_policy='retire_on_stall'))
    first, second = [e for e in run.events if e['event'] == 'replan']
    assert (first['step'], first['retired']) == (replan['step'], replan['retired'])
    assert second['dead'] == replan['retired'] and second['status'] == 'published'
    assert second['stalled'] and second['mode'] == 'retire' and len(second['retired']) == 1
    assert second['step'] - first['step'] >= SPARE_TURNS
    assert sorted(map(int, run.summary['retired'])) == sorted(first['retired'] +
                                                              second['retired'])
    assert run.summary['reached'], run.summary
    # Under 'keep' the same stall gets its answer, a failure, and the swarm stays stalled.
    kept = run_inprocess(scenario, plan_into_the_wall(plan), seed=3,
                         max_steps=replan['step'] + 20,
                         replanner=Replanner(scenario, 3, time_limit=2000.0, spare_policy='keep'),
                         stall_turns=30)
    failed = [e for e in kept.events if e['event'] == 'replan']
    asked = {e['agent'] for e in kept.events if e['event'] == 'stalled'}
    assert sorted(e['requester'] for e in failed) == sorted(asked)
    assert all(e['stalled'] and e['status'] == 'failed' and "'keep'" in e['error']
               for e in failed)
    assert not kept.summary['reached'] and 'retired' not in kept.summary


def test_in_process_a_stalled_swarm_with_no_spare_is_planned_from_where_it_stands():
    """Six agents, no spare: the stall's plan is for the six, from where they stand."""
    from swarm_planner.planner_node import plan_waypoints
    scenario = load_scenario(DATA / 'short6.yaml')
    wall = plan_into_the_wall(plan_waypoints(scenario, seed=0, time_limit=60.0), dy=0.5)
    run = run_inprocess(scenario, wall, seed=3, stall_turns=30,
                        replanner=Replanner(scenario, 3, time_limit=2000.0))
    stalls = [e for e in run.events if e['event'] == 'stalled']
    replans = [e for e in run.events if e['event'] == 'replan']
    assert stalls and replans and all(e['stalled'] for e in replans)
    assert [e['status'] for e in replans][-1] == 'published'
    assert all(e['mode'] == 'keep' and 'retired' not in e for e in replans)
    assert replans[-1]['step'] == stalls[0]['step'] + 1
    assert run.summary['reached'], run.summary
    # Refused (the policy 'keep'), the six stay stalled against the wall.
    kept = run_inprocess(scenario, wall, seed=3, stall_turns=30, max_steps=run.summary['steps'],
                         replanner=Replanner(scenario, 3, time_limit=2000.0, spare_policy='keep'))
    assert not kept.summary['reached']


def test_in_process_a_swarm_that_stalls_on_its_stalls_plan_asks_again_up_to_the_rounds():
    """The six stall on the stall's plan too: round 2 from there; at most STALL_ROUNDS."""
    from swarm_planner.planner_node import plan_waypoints
    scenario = load_scenario(DATA / 'short6.yaml')
    wall = plan_into_the_wall(plan_waypoints(scenario, seed=0, time_limit=60.0), dy=0.5)

    class Walling(Replanner):
        """Plans as usual, then leads the stall rounds up to ``walled`` into the wall again."""

        def __init__(self, walled: int) -> None:
            super().__init__(scenario, 3, time_limit=2000.0)
            self.walled = walled

        def search(self, planner, reduced, start, seed, record, turn=True):
            waypoints = super().search(planner, reduced, start, seed, record, turn)
            return plan_into_the_wall(waypoints, dy=0.5) \
                if record['stalled'] <= self.walled else waypoints

    run = run_inprocess(scenario, wall, seed=3, stall_turns=30, replanner=Walling(1))
    replans = [e for e in run.events if e['event'] == 'replan']
    stalls = {e['round']: e['step'] for e in reversed(run.events) if e['event'] == 'stalled'}
    published = [e for e in replans if e['status'] == 'published']
    assert [e['stalled'] for e in published] == [1, 2], replans
    assert {e['stalled'] for e in replans} == {1, 2} and all(e['dead'] == [] for e in replans)
    assert [e['step'] for e in published] == [stalls[1] + 1, stalls[2] + 1]
    assert stalls[2] - stalls[1] > 30                     # stalled afresh on round 1's plan
    assert run.summary['reached'], run.summary
    # Led into the wall every round: the rounds go on (here round 3's start could not be
    # levelled: no plan, the set's last), never past STALL_ROUNDS.
    stuck = run_inprocess(scenario, wall, seed=3, stall_turns=30, max_steps=stalls[2] + 90,
                          replanner=Walling(STALL_ROUNDS))
    rounds = {e['stalled'] for e in stuck.events if e['event'] == 'replan'}
    assert rounds == set(range(1, STALL_ROUNDS + 1)) and STALL_ROUNDS == 3
    assert max(e['round'] for e in stuck.events if e['event'] == 'stalled') == STALL_ROUNDS
    assert not stuck.summary['reached']


def test_in_process_a_reduced_swarm_retires_its_spare_after_spare_turns(oct8):
    """Seven agents with one spare ask, after spare_turns turns on their plan, without it."""
    scenario, plan = oct8
    kept = run_inprocess(scenario, plan, seed=0, kills={2: 30}, replanner=Replanner(scenario, 0),
                         spare_turns=None)
    assert not [e for e in kept.events if e['event'] == 'spare_expired']
    assert not kept.summary['retired'] and kept.summary['reached'], kept.summary
    run = run_inprocess(scenario, plan, seed=0, kills={2: 30}, replanner=Replanner(scenario, 0),
                        spare_turns=10)
    death, retire = [e for e in run.events if e['event'] == 'replan']
    assert death['dead'] == [2] and not death['stalled'] and death['status'] == 'published'
    asked = [e for e in run.events if e['event'] == 'spare_expired']
    # Every agent left asks at its tenth turn on the death's plan (its first at the step the
    # plan came); one plan answers them all, at the next step.
    assert sorted(e['agent'] for e in asked) == [0, 1, 3, 4, 5, 6, 7]
    assert {e['step'] for e in asked} == {death['step'] + 9}
    assert all(e['dead'] == [2] for e in asked)
    assert retire['stalled'] and retire['status'] == 'published' and retire['mode'] == 'retire'
    assert retire['step'] == death['step'] + 10 and len(retire['retired']) == 1
    assert sorted(map(int, run.summary['retired'])) == retire['retired']
    assert not [e for e in run.events if e['event'] == 'stalled']
    assert run.summary['reached'], run.summary

    class Failing(Replanner):
        """Searches every request as usual, then fails the stall's."""

        def search(self, planner, reduced, start, seed, record, turn=True):
            waypoints = super().search(planner, reduced, start, seed, record, turn)
            if record['stalled']:
                raise RuntimeError('no plan (made to fail)')
            return waypoints

    # A retirement that finds no plan leaves the swarm on its plan with its spare: the run is
    # the one without spare_turns, bit for bit (a failed re-plan changes nothing).
    failed = run_inprocess(scenario, plan, seed=0, kills={2: 30},
                           replanner=Failing(scenario, 0), spare_turns=10)
    attempts = [e for e in failed.events if e['event'] == 'replan' and e['stalled']]
    assert len(attempts) == 7 and all(e['status'] == 'failed' for e in attempts)
    assert not failed.summary['retired']
    np.testing.assert_array_equal(np.stack(failed.truth), np.stack(kept.truth))
    assert failed.summary['steps'] == kept.summary['steps']


@pytest.mark.parametrize('turns', [-1, 2.5, True, '3'])
def test_spare_turns_must_be_a_whole_number(turns):
    with pytest.raises(ValueError, match='spare_turns'):
        StallWatch(0, turns)
