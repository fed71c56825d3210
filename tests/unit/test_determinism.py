"""Determinism (issue 7): the same seed gives the same in-process run, bit for bit.

The live run is checked against the in-process run of its seed in
``tests/integration/test_live.py``; its stability over repeats is ``bench/bench_faults.py
repeat`` (figures in docs/RESULTS.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_msgs_py.scenario import load_scenario
from swarm_planner.planner_node import plan_waypoints
from swarm_sim.inprocess import run_inprocess

DATA = Path(__file__).resolve().parent.parent / 'data'


@pytest.fixture(scope='module')
def short6():
    scenario = load_scenario(DATA / 'short6.yaml')
    return scenario, plan_waypoints(scenario, seed=0, time_limit=60.0)


def test_the_same_seed_gives_the_same_plan_and_run_bit_for_bit(short6):
    scenario, plan = short6
    again = plan_waypoints(scenario, seed=0, time_limit=60.0)
    np.testing.assert_array_equal(again.as_matrix(), plan.as_matrix())
    a = run_inprocess(scenario, plan, seed=3, max_steps=40)
    seen = []
    b = run_inprocess(scenario, plan, seed=3, max_steps=40,
                      observe=lambda view: seen.append((view.k, view.load_error)))
    assert a.summary == b.summary
    # Watching the run's progress does not change it; it sees every step, the last as is.
    assert [k for k, _ in seen] == list(range(1, b.summary['steps'] + 1))
    assert seen[-1][1] == b.summary['final_load_error']
    assert len(a.truth) == len(b.truth) == len(a.estimates)
    for x, y in zip(a.truth + a.estimates, b.truth + b.estimates):
        np.testing.assert_array_equal(x, y)


def test_another_seed_gives_another_run(short6):
    scenario, plan = short6
    a = run_inprocess(scenario, plan, seed=3, max_steps=20)
    c = run_inprocess(scenario, plan, seed=4, max_steps=20)
    assert not np.array_equal(np.stack(a.estimates), np.stack(c.estimates))
