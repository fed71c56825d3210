"""The anchor's position fix (Sec. II-A: one robot's position is known): message, sim, agent."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarm_agent.core import AgentCore
from swarm_msgs_py import convert
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import ContractError, PlanarStep, PositionFix
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess
from swarm_sim.world import SimWorld

DATA = Path(__file__).resolve().parent.parent / 'data'
SIGMA = 0.002


@pytest.fixture(scope='module')
def fixed6():
    """short6 with a fix of SIGMA for its anchor, agent 0."""
    scenario = load_scenario(DATA / 'short6.yaml')
    assert scenario.anchor_agent == 0 and scenario.noise.sigma_fix is None
    return replace(scenario, noise=replace(scenario.noise, sigma_fix=SIGMA))


def test_a_fix_round_trips_and_a_bad_one_is_refused_by_field():
    fix = PositionFix(0, np.array([1.25, -0.5]), 7_000_000)
    back = convert.fix_from_msg(convert.fix_to_msg(fix), 0)
    assert back.agent_id == 0 and back.stamp_ns == fix.stamp_ns
    np.testing.assert_array_equal(back.position, fix.position)
    for field, value, message in (('z', 0.1, 'point.z'), ('x', float('nan'), 'point')):
        msg = convert.fix_to_msg(fix)
        setattr(msg.point, field, value)
        with pytest.raises(ContractError, match=message):
            convert.fix_from_msg(msg, 0)
    msg = convert.fix_to_msg(fix)
    msg.header.frame_id = 'map'
    with pytest.raises(ContractError, match='frame_id'):
        convert.fix_from_msg(msg, 0)


def test_the_sim_fixes_the_anchor_alone_and_leaves_the_other_noises_as_they_were(fixed6):
    plain = replace(fixed6, noise=replace(fixed6.noise, sigma_fix=None))
    a, b = SimWorld(fixed6, np.random.default_rng(3)), SimWorld(plain, np.random.default_rng(3))
    for k in range(20):
        t = k * 1000
        for za, zb in zip(a.bearings(t), b.bearings(t)):
            np.testing.assert_array_equal(za.angles, zb.angles)
        order = a.turn_order()
        assert order == b.turn_order()
        for i in order:
            np.testing.assert_array_equal(a.apply(i, np.array([0.004, 0.0])),
                                          b.apply(i, np.array([0.004, 0.0])))
            fix = a.fix(i, t)
            assert b.fix(i, t) is None and (fix is None) == (i != 0)
        np.testing.assert_array_equal(a.state.agents, b.state.agents)
    # The fix is the anchor's true position with N(0, SIGMA^2) per axis.
    errors = np.array([a.fix(0, 0).position - a.state.agents[0] for _ in range(2000)])
    assert np.all(np.abs(errors.mean(axis=0)) < 4 * SIGMA / np.sqrt(2000))
    np.testing.assert_allclose(errors.std(axis=0), SIGMA, rtol=0.1)


def test_the_anchor_takes_its_fix_as_its_position_and_no_other_agent_takes_one(fixed6):
    anchor, other = AgentCore(0, fixed6), AgentCore(1, fixed6)
    assert anchor.receives_fix and not other.receives_fix
    assert not AgentCore(0, replace(fixed6, noise=replace(fixed6.noise, sigma_fix=None))
                         ).receives_fix
    where = anchor.belief.agents[0] + np.array([0.003, -0.002])
    shared = anchor.predict(PlanarStep(0, np.array([0.01, 0.0]), 5), PositionFix(0, where, 5))
    np.testing.assert_array_equal(shared.position, where)
    np.testing.assert_allclose(shared.covariance, SIGMA ** 2 * np.eye(2))
    with pytest.raises(ValueError, match='gets no position fix'):
        other.predict(PlanarStep(1, np.zeros(2), 5), PositionFix(1, where, 5))


def test_in_fig4_the_anchor_knows_its_position_to_its_fix_all_run():
    fig4 = scenarios.load('fig4')
    assert fig4.anchor_agent == 0 and fig4.noise.sigma_fix == pytest.approx(0.001)
    run = run_inprocess(fig4, load_plan_file(DATA / 'fig4_plan.json', 8), seed=0,
                        max_steps=100)
    error = np.linalg.norm(np.array(run.estimates) - np.array(run.truth), axis=-1)
    # The anchor shares its fix: within 5 sigma (per axis) at every step ...
    assert error[:, 0].max() < 5 * np.sqrt(2) * fig4.noise.sigma_fix
    # ... and the others localize against it.
    assert error[1:, 1:].mean() < 0.02
