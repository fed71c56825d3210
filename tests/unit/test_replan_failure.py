"""A re-plan that cannot succeed (issue 7): the planner says so, and the run ends there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import ContractError, LoadPose
from swarm_planner.cprm import make_planner
from swarm_planner.degraded import (failure_from_msg, failure_to_msg, live_agents, Replanner,
                                    ReplanRequest, STALL_ROUNDS)
from swarm_planner.planner_node import load_plan_file
from swarm_sim.faults import FaultWorld
from swarm_sim.inprocess import run_inprocess
from swarm_sim.world import SimWorld

DATA = Path(__file__).resolve().parent.parent / 'data'
DEAD = (3,)
#: A budget that every search has spent before its first arc (1 ns of CPU: a budget of
#: time-steps, the default, lets the first arc run, and it may give a plan).
SPENT = {'time_limit': 1e-9, 'clock': 'cpu'}


@pytest.fixture(scope='module')
def oct8():
    return load_scenario(DATA / 'oct8free.yaml')


def request(scenario, requester: int, degrees: float = 2.0) -> ReplanRequest:
    """A request without agent 3 whose belief holds the load tilted by ``degrees``."""
    planner = make_planner(scenario)
    pose = LoadPose.from_euler(scenario.start_pose.position, 0.0, np.deg2rad(degrees), 0.0)
    s = planner.space.initial_state(pose, np.deg2rad(30.0))
    return ReplanRequest(requester, DEAD, s.configuration())   # rod 3 is free


def test_a_set_is_given_up_only_once_every_agent_left_has_failed(oct8):
    replanner = Replanner(oct8, seed=0, **SPENT, spare_policy='keep')
    assert not replanner.exhausted(DEAD)                  # nothing asked yet
    live = live_agents(oct8.n_agents, DEAD)
    replanner.request(request(oct8, live[0]))
    assert [r['status'] for r, _, _ in replanner.run()] == ['failed']
    assert not replanner.exhausted(DEAD)                  # six more may still ask
    for i in live[1:]:
        replanner.request(request(oct8, i))
    assert not replanner.exhausted(DEAD)                  # asked, not yet tried
    done = replanner.run()
    assert len(done) == 6 and all(r['status'] == 'failed' for r, _, _ in done)
    assert replanner.exhausted(DEAD) and replanner.exhausted([3])
    assert not replanner.exhausted((2,))                  # another set: never asked


def test_a_set_with_a_plan_or_an_attempt_left_is_not_given_up(oct8):
    replanner = Replanner(oct8, seed=0, time_limit=3000.0)
    live = live_agents(oct8.n_agents, DEAD)
    replanner.request(request(oct8, live[0]))
    assert [r['status'] for r, _, _ in replanner.run()] == ['published']
    for i in live[1:]:
        replanner.request(request(oct8, i))              # answered by that plan
    assert replanner.run() == [] and not replanner.exhausted(DEAD)
    # Without retry the first attempt is final, so its failure gives the set up at once.
    once = Replanner(oct8, seed=0, **SPENT, retry=False)
    once.request(request(oct8, live[0]))
    once.request(request(oct8, live[1]))
    assert [r['status'] for r, _, _ in once.run()] == ['failed'] and once.exhausted(DEAD)


def test_the_failure_message_round_trips_and_rejects_what_is_malformed():
    assert failure_from_msg(failure_to_msg([5, 2]), 8) == ((2, 5), 0)
    assert failure_from_msg(failure_to_msg([], stalled=1), 8) == ((), 1)
    assert failure_from_msg(failure_to_msg([3], stalled=STALL_ROUNDS), 8) == ((3,), STALL_ROUNDS)
    for data, why in (([0.0], 'at least one'), ([8.0, 0.0], 'agent ids in 0..7'),
                      ([2.0, 2.0, 0.0], 'repeated'), ([1.5, 0.0], 'agent ids'),
                      ([2.0, 0.5], 'stall round'), ([2.0, STALL_ROUNDS + 1.0], 'stall round')):
        msg = failure_to_msg([2])
        msg.data = data
        msg.layout.dim[0].size = len(data) - 1
        with pytest.raises(ContractError, match=why):
            failure_from_msg(msg, 8)
    good = failure_to_msg([2])
    good.layout.dim[0].label = 'live'
    with pytest.raises(ContractError, match='labelled'):
        failure_from_msg(good, 8)


def test_a_stall_request_is_answered_apart_from_the_deaths(oct8):
    """Only 'retire_on_stall' plans a stall; under 'keep' it fails at once, as its own set."""
    live = live_agents(oct8.n_agents, DEAD)
    keep = Replanner(oct8, seed=0, time_limit=3000.0, spare_policy='keep')
    stall = ReplanRequest(live[0], DEAD, request(oct8, live[0]).configuration, stalled=1)
    keep.request(stall)
    (record, _, plan), = keep.run()
    assert plan is None and record['stalled'] and 'spare policy' in record['error']
    # Refused, but not given up while the other agents left may still ask.
    assert not keep.exhausted(DEAD, stalled=1) and not keep.exhausted(DEAD)
    keep.request(request(oct8, live[0]))                 # the death's request: its own key
    assert [r['status'] for r, _, _ in keep.run()] == ['published']

    adaptive = Replanner(oct8, seed=0, time_limit=3000.0, spare_policy='retire_on_stall')
    adaptive.request(stall)
    (record, planned, plan), = adaptive.run()
    # The spares of the stalled start are retired: the plan is for its six carriers.
    assert record['status'] == 'published' and len(record['retired']) == 1
    assert len(planned) == 6 and set(planned) | set(record['retired']) == set(live)
    assert not adaptive.exhausted(DEAD, stalled=1)
    adaptive.request(stall)                               # answered: not planned again
    assert adaptive.run() == []


def test_a_stall_retires_one_spare_or_every_spare_by_the_policy(oct8):
    """'retire_on_stall' retires the slackest spare at a stall, 'retire' all of them."""
    planner = make_planner(oct8)
    s = planner.space.initial_state(oct8.start_pose, np.deg2rad(30.0))
    free = {int(i) for i in np.flatnonzero(~np.asarray(s.carrying, bool))}
    assert len(free) == oct8.n_agents - 6
    stall = ReplanRequest(0, (), s.configuration(), stalled=1)
    retired = {}
    for policy in ('retire_on_stall', 'retire'):
        replanner = Replanner(oct8, seed=0, **SPENT, spare_policy=policy)
        replanner.request(stall)
        (record, _, _), = replanner.run()
        assert record['mode'] == 'retire' and record['stalled'], record
        retired[policy] = set(record['retired'])
    assert len(retired['retire_on_stall']) == 1 and retired['retire_on_stall'] < free
    assert retired['retire'] == free


def test_retire_on_stall_keeps_the_spares_after_a_death(oct8):
    live = live_agents(oct8.n_agents, DEAD)
    adaptive = Replanner(oct8, seed=0, **SPENT,
                         spare_policy='retire_on_stall')
    for i in live:
        adaptive.request(request(oct8, i))
    done = [r for r, _, _ in adaptive.run()]
    assert [r['mode'] for r in done] == ['keep'] * 7 and all('retired' not in r for r in done)
    assert all(r['status'] == 'failed' for r in done) and adaptive.exhausted(DEAD)
    # A stall is given up, as a death, once every agent left has asked and failed.
    for i in live:
        adaptive.request(ReplanRequest(i, DEAD, request(oct8, i).configuration, stalled=1))
        (stall,) = [r for r, _, _ in adaptive.run()]
        assert stall['mode'] == 'retire' and stall['status'] == 'failed'
        assert adaptive.exhausted(DEAD, stalled=1) == (i == live[-1])


def test_only_the_failure_for_the_swarms_own_set_ends_the_run(oct8):
    world = FaultWorld(SimWorld(oct8, np.random.default_rng(1)))
    free = [int(i) for i in np.flatnonzero(~world.carrying())]
    assert world.replan_sets() == set() and not world.give_up([free[0]])
    world.kill(free[0], 'test')
    world.retire(free[1])
    assert world.replan_sets() == {(free[0],), tuple(sorted(free))}
    assert not world.give_up([5 if free[0] != 5 else 6])   # not this swarm's set
    assert world.summary()['reason'] == 'step_limit' and world.no_plan == []
    assert world.give_up(reversed(free))                   # the dead with the retired
    summary = world.summary()
    assert summary['reason'] == 'no_plan' and summary['no_plan'] == sorted(free)
    assert summary['reached'] is False


def test_in_process_a_swarm_that_gets_no_plan_ends_the_run_at_once(oct8):
    plan = load_plan_file(DATA / 'oct8free_plan.json', 8)
    run = run_inprocess(oct8, plan, seed=3, kills={2: 12}, max_steps=200,
                        replanner=Replanner(oct8, 3, **SPENT))
    assert run.summary['reached'] is False and run.summary['reason'] == 'no_plan'
    assert run.summary['no_plan'] == [2]
    replans = [e for e in run.events if e['event'] == 'replan']
    assert sorted(e['requester'] for e in replans) == live_agents(8, (2,))
    assert all(e['status'] == 'failed' for e in replans)
    # The death is noticed at the next step, every request is tried there, and it ends:
    # not at the step limit, as when the swarm held still for want of a plan.
    ended = [e for e in run.events if e['event'] == 'no_plan']
    assert ended == [{'event': 'no_plan', 'step': 13, 'dead': [2]}]
    assert run.summary['steps'] == 13
