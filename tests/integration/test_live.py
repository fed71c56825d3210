"""The live system, launch-free: real sim, planner and agent processes in a domain of their own.

(a) a recorded run reaches the goal, its bag opens with rosbags, its figures exist; so does
``fig5``;
the live run equals the in-process run of the same seed, step for step;
(c) the agents publish only their estimates and commands (and, to the planner only, the
re-plan request of issue 7) and subscribe to no truth topic;
(d) replaying an agent's inputs from the bag into a fresh agent reproduces its estimates;
(e) an agent started after the plan was published still gets it (transient local).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rclpy.node
from nav_msgs.msg import Odometry
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64MultiArray

from swarm_msgs_py import convert, topics
from swarm_msgs_py.bag import BagReader
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import Configuration
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess
from swarm_sim.run_report import read_trace
from swarm_sim.run_scenario import node_command, system_commands

pytestmark = pytest.mark.integration

N = 6
DATA = Path(__file__).resolve().parent.parent / 'data'


def test_run_reaches_the_goal_and_its_bag_opens_with_rosbags(short6_run):
    report = json.loads((short6_run / 'report.json').read_text())
    assert report['reached'] is True and report['reason'] == 'goal'
    assert 0 < report['steps'] < 400
    assert report['final_load_error'] <= 0.02
    with Reader(short6_run / 'bag') as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
    for i in range(N):
        assert counts[topics.estimate_topic(i)] == report['steps'] + 1
        assert counts[topics.command_topic(i)] == report['steps']
    assert counts == {t: n for t, n in report['messages_per_topic'].items() if n or t in counts}
    assert report['turns'] == N * report['steps']
    for figure in ('frames.png', 'estimation_error.png'):
        assert (short6_run / figure).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_live_run_equals_the_in_process_run(short6_run, short6, short6_plan):
    scenario = load_scenario(short6)
    reference = run_inprocess(scenario, load_plan_file(short6_plan, N), seed=3)
    report = json.loads((short6_run / 'report.json').read_text())
    assert reference.summary['steps'] == report['steps']
    assert reference.summary['final_load_error'] == report['final_load_error']
    assert reference.summary['switches'] == report['switches']
    with BagReader(short6_run / 'bag') as bag:
        trace = read_trace(bag, N)
    assert sorted(trace.truth) == list(range(report['steps'] + 1))
    assert sorted(trace.estimates) == sorted(trace.truth)
    for k, (truth, shared) in enumerate(zip(reference.truth, reference.estimates)):
        np.testing.assert_array_equal(trace.truth[k], truth)
        np.testing.assert_array_equal(trace.estimates[k], shared)
    # Without faults every agent decided each step before its turn came (the first step's
    # perhaps at its turn, if the plan came after the first update), on the same inputs as
    # at the turn (agent_node._may_decide_early): nothing went stale.
    for result in report['agent_results'].values():
        assert result['early_decisions'] >= report['steps'] - 1
        assert result.get('early_decisions_stale', 0) == 0


def test_agents_publish_only_estimates_and_commands(short6, short6_plan, node_processes,
                                                    ros_node, wait_until):
    for name, argv in system_commands(short6, N, seed=0, plan_file=short6_plan).items():
        node_processes(argv, name=name)
    infrastructure = {'/rosout', '/parameter_events'}
    for i in range(N):
        ns = topics.agent_namespace(i)
        own = {topics.estimate_topic(i), topics.command_topic(i), topics.REPLAN_REQUEST}
        needed = ({topics.odom_step_topic(i), topics.bearings_topic(i), topics.turn_topic(i),
                   topics.WAYPOINTS, topics.REPLAN}
                  | {topics.estimate_topic(j) for j in range(N) if j != i})

        def graph(ns=ns):
            try:
                pubs = ros_node.get_publisher_names_and_types_by_node('agent', ns)
                subs = ros_node.get_subscriber_names_and_types_by_node('agent', ns)
            except rclpy.node.NodeNameNonExistentError:
                return set(), set()
            return {t for t, _ in pubs}, {t for t, _ in subs}

        # Discovery is complete once the node's own endpoints are all seen.
        assert wait_until(lambda: own <= graph()[0] and needed <= graph()[1], timeout=60.0,
                          node=ros_node), graph()
        pubs, subs = graph()
        assert pubs - infrastructure == own
        assert not any(t.startswith('/truth') for t in subs)
        assert subs - infrastructure - {topics.CLOCK} == needed


def test_replaying_an_agents_inputs_reproduces_its_estimates(
        short6_run, short6, executable, node_processes, ros_node, wait_until):
    i = 2
    received = []
    ros_node.create_subscription(Odometry, topics.estimate_topic(i), received.append,
                                 topics.ESTIMATE_QOS)
    node_processes(node_command('swarm_agent.agent_node',
                                {'scenario': str(short6), 'agent_id': i},
                                topics.agent_namespace(i)), name='fresh_agent')
    assert wait_until(lambda: ros_node.count_publishers(topics.estimate_topic(i)) == 1,
                      timeout=30.0, node=ros_node)
    inputs = [topics.odom_step_topic(i), topics.bearings_topic(i), topics.CLOCK] + [
        topics.estimate_topic(j) for j in range(N) if j != i]
    replay = node_processes([executable('replay'), str(short6_run / 'bag'), '--rate', '20',
                             '--wait-for-subscribers', '30', '--topics', *inputs],
                            name='replay')
    with BagReader(short6_run / 'bag') as bag:
        recorded = [convert.estimate_from_msg(bag.deserialize(m), N)
                    for m in bag.messages([topics.estimate_topic(i)])]
    assert wait_until(lambda: len(received) >= len(recorded), timeout=120.0, node=ros_node), (
        f'{len(received)} of {len(recorded)} estimates; replay: {replay.stderr()[-2000:]}')
    replayed = [convert.estimate_from_msg(m, N) for m in received]
    assert [e.stamp_ns for e in replayed] == [e.stamp_ns for e in recorded]
    for a, b in zip(replayed, recorded):
        np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.covariance, b.covariance, rtol=0, atol=1e-15)


def test_an_agent_started_late_gets_the_plan(short6, short6_plan, node_processes, ros_node,
                                             wait_until):
    plans = []
    ros_node.create_subscription(Float64MultiArray, topics.WAYPOINTS, plans.append,
                                 topics.LATCHED_QOS)
    node_processes(node_command('swarm_planner.planner_node',
                                {'scenario': str(short6), 'plan_file': str(short6_plan)}),
                   name='planner')
    assert wait_until(lambda: bool(plans), timeout=60.0, node=ros_node)
    agent = node_processes(node_command('swarm_agent.agent_node',
                                        {'scenario': str(short6), 'agent_id': 0},
                                        topics.agent_namespace(0)), name='late_agent')
    expected = f'plan received: {len(load_plan_file(short6_plan, N).configurations)} way-points'
    assert wait_until(lambda: expected in agent.stderr(), timeout=60.0), agent.stderr()
    assert agent.running()


def test_bad_parameters_exit_with_one_line(short6, tmp_path):
    overlap = tmp_path / 'overlap.yaml'
    overlap.write_text(short6.read_text().replace(
        'obstacles:\n', 'obstacles:\n  - {type: cylinder, center: [0.6, 1.0], radius: 0.2, '
        'height: 0.5}\n'))
    for argv, message in [
        (node_command('swarm_sim.sim_node', {'scenario': str(overlap)}),
         'sim: short6: the start configuration collides: '),
        (node_command('swarm_sim.sim_node', {'scenario': str(short6), 'turn_timeout': -1.0}),
         'sim: parameter turn_timeout: must be > 0 s'),
        (node_command('swarm_agent.agent_node', {'scenario': str(short6), 'agent_id': 1,
                                                 'silence': '5+0'}),
         'agent: parameter silence: expected STEP+STEPS'),
        (node_command('swarm_agent.agent_node', {'scenario': str(short6), 'agent_id': 1,
                                                 'liveness_timeout': 0.0}),
         'agent: parameter liveness_timeout: must be > 0'),
        (node_command('swarm_planner.planner_node', {'scenario': str(short6),
                                                     'replan_time_limit': 0.0}),
         'planner: parameter replan_time_limit: must be > 0'),
        (node_command('swarm_agent.agent_node', {'scenario': str(short6), 'agent_id': 6}),
         'agent: parameter agent_id: 6 is not an agent of short6 (0..5)'),
        (node_command('swarm_agent.agent_node', {'scenario': str(tmp_path / 'x.yaml'),
                                                 'agent_id': 0}),
         'agent: '),
        (node_command('swarm_sim.sim_node', {'scenario': str(short6), 'seed': -1}),
         'sim: parameter seed: must be >= 0, got -1'),
    ]:
        result = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
        assert result.returncode == 2, result.stderr
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith(message), lines


def run_shipped(name: str, plan: str, seed: int, domain: int, out) -> dict:
    """Run a shipped scenario live from a saved plan; return its report."""
    result = subprocess.run(
        [sys.executable, '-c', 'from swarm_sim.run_scenario import main; main()', '--scenario',
         name, '--seed', str(seed), '--plan', str(DATA / plan), '--out', str(out),
         '--domain-id', str(domain), '--timeout', '400'],
        capture_output=True, text=True, timeout=460, check=False)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    report = json.loads((out / 'report.json').read_text())
    # The run followed the plan it was given, and says so (plan.json runs it again).
    saved = json.loads((out / 'plan.json').read_text())['waypoints']
    np.testing.assert_array_equal(saved, json.loads((DATA / plan).read_text())['waypoints'])
    return report


def carriers_per_step(out, scenario) -> list[int]:
    """Count, per time-step of the bag's truth, the rods at length L (the carriers).

    The sim holds a carrier at L to 1e-12 m (1e-10 at worst, :mod:`swarm_sim.load`); a free
    rod may touch L without carrying, to within the sim's contact tolerance (1e-9 m: in fig4,
    seed 0, a free rod was 1e-8 m beyond L at step 110).
    """
    with BagReader(out / 'bag') as bag:
        trace = read_trace(bag, scenario.n_agents)
    L = scenario.platform.rod_length
    return [int(np.sum(np.abs(Configuration.from_pose(
        scenario.platform, trace.load[k], trace.truth[k]).rod_lengths() - L) <= 1e-10))
        for k in sorted(trace.truth)]


def test_fig5_run_reaches_the_goal(domain_id, tmp_path):
    """(a) The paper's Fig. 5 scenario: six agents, 20 posts and a hovering sphere."""
    report = run_shipped('fig5', 'fig5_plan.json', 0, domain_id, tmp_path / 'fig5')
    assert report['reached'] is True and report['final_load_error'] <= 0.02
    assert report['switches'] == 0 and report['blocked_steps'].get('collision', 0) == 0
    assert set(carriers_per_step(tmp_path / 'fig5', scenarios.load('fig5'))) == {6}


def test_fig4_run_reaches_the_goal_with_switches(domain_id, tmp_path):
    """(b) The paper's Fig. 4 scenario: eight agents, exactly six carry, hand-overs."""
    report = run_shipped('fig4', 'fig4_plan.json', 0, domain_id, tmp_path / 'fig4')
    assert report['reached'] is True and report['final_load_error'] <= 0.02
    assert report['switches'] >= 1
    assert set(carriers_per_step(tmp_path / 'fig4', scenarios.load('fig4'))) == {6}
    # The plan keeps the agents limits.inflation apart and the agents keep it on their
    # estimates: no step runs into anything (seed 0, live = in-process: none blocked).
    assert report['blocked_steps'].get('collision', 0) == 0, report['blocked_steps']
