"""Faults in the live system (issue 7), launch-free: real processes, each test in its own domain.

- an agent process SIGKILLed mid-run: the sim declares it dead by the turn deadline, the
  others see it vanish from their bearings, carry on without it and ask for a re-plan; with
  six agents the load falls and the run ends at once, saying so; when every re-plan fails,
  the planner says so and the run ends there (``no_plan``);
- a silenced agent: its peers mark it lost, then alive; the lockstep never hangs;
- a lossy network (``drop``): the run completes, the losses are counted;
- a foreign node publishing malformed, unknown, far-off estimates at a high rate on the
  agents' topics: no agent crashes or diverges, each cause is logged once, with a count;
- bad parameters and files: one line on stderr and a non-zero exit, before anything moves;
- ``run_scenario`` itself ended by SIGTERM: it ends every process it started, by pid.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nav_msgs.msg import Odometry

from swarm_msgs_py import convert, topics
from swarm_msgs_py.bag import BagReader
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import AgentEstimate, ContractError, STEP_PERIOD_NS
from swarm_planner.planner_node import load_plan_file
from swarm_sim.inprocess import run_inprocess
from swarm_sim.run_report import read_trace

pytestmark = pytest.mark.integration

DATA = Path(__file__).resolve().parent.parent / 'data'


@pytest.fixture(scope='session')
def oct8() -> Path:
    """Return the 8-agent scenario file (octagonal load, six of eight rods carry)."""
    return DATA / 'oct8free.yaml'


@pytest.fixture(scope='session')
def oct8_plan() -> Path:
    """A Swarm-CPRM plan of the 8-agent scenario (seed 0), as ``plan --json`` writes it.

    ``plan_waypoints(oct8free, seed=0, time_limit=60, held=True)``: to the goal held by the
    start's carriers (:func:`swarm_planner.degraded.held_goal`), two way-points. Saved with
    the test data rather than planned per session: the fault tests are about the live
    system, not about the planner (in-process with seed 3 it reaches the goal in 59 steps).
    """
    return DATA / 'oct8free_plan.json'


def run_scenario(out: Path, domain: int, *args: str, timeout: float = 240.0
                 ) -> subprocess.CompletedProcess:
    """Run ``run_scenario`` in a child process (it ends every process it starts)."""
    return subprocess.run(
        [sys.executable, '-c', 'from swarm_sim.run_scenario import main; main()',
         '--out', str(out), '--domain-id', str(domain), '--timeout', str(timeout - 30), *args],
        capture_output=True, text=True, timeout=timeout, check=False)


def read_report(out: Path, result: subprocess.CompletedProcess) -> dict:
    path = out / 'report.json'
    assert path.is_file(), result.stdout[-2000:] + result.stderr[-4000:]
    return json.loads(path.read_text())


# --- an agent dies ---------------------------------------------------------------------------

@pytest.mark.parametrize('policy, spare_turns', [('retire_on_stall', -1), ('reserve', -1),
                                                 ('retire_on_stall', 5)])
def test_a_killed_agent_is_dead_to_the_sim_and_the_others_carry_on(
        oct8, oct8_plan, domain_id, tmp_path, policy, spare_turns):
    dead, at, limit = 2, 12, 35
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(oct8), '--seed', '3', '--plan',
                          str(oct8_plan), '--max-steps', str(limit), '--fault',
                          f'kill:{dead}@{at}', '--liveness-timeout', '1', '--turn-timeout',
                          '3', '--replan-time-limit', '2000', '--spare-policy', policy,
                          '--spare-turns', str(spare_turns))
    report = read_report(out, result)
    # The sim: the agent died once, by the turn deadline, at the step it was killed in.
    lost = report['agents_lost']
    assert list(lost) == [str(dead)] and lost[str(dead)]['detected_by'] == 'turn_timeout'
    killed = report['faults']['killed'][str(dead)]
    assert at <= killed['clock_step'] <= lost[str(dead)]['step'] <= killed['clock_step'] + 1
    # A rod took the load over where the dead agent carried (and where a retired spare's rod
    # carried when it was taken out of the mechanism).
    carried = 1 if lost[str(dead)]['carried'] else 0
    assert carried <= report['takeovers'] <= carried + len(report['retired'])
    # The run went on without it (or the load fell, if no rod could take over: said so).
    if report['reason'] == 'load_fell':
        assert report['steps'] == lost[str(dead)]['step'] and lost[str(dead)]['carried']
    else:
        assert report['reason'] in ('goal', 'step_limit') and report['steps'] > at + 5
    # Every other agent saw it vanish from its bearings the next step and asked for a plan.
    # (A spare retired vanishes likewise to the others.)
    assert report['agent_results_missing'] == [dead]
    retired = {int(j) for j in report['retired']}
    for i, agent in report['agent_results'].items():
        events = {(e['event'], e['peer']) for e in agent['events']}
        assert ('dead', dead) in events and ('replan_requested', None) in events, (i, agent)
        assert agent['dead'] == sorted({dead} | retired - {int(i)}) and not agent['stranded']
    replans = report['replan_details']   # one attempt per request tried, all for this death
    assert replans and all(r['dead'] == [dead] for r in replans)
    if spare_turns >= 0:
        # spare_turns after the death's plan came, each agent asked for one without a spare;
        # the plan that answered retired the slackest, and the sim took it out.
        for i, agent in report['agent_results'].items():
            asked = [e for e in agent['events'] if e['event'] == 'stall_requested']
            assert [(e['why'], e['dead']) for e in asked] == [('spare_expired', [dead])], i
        [retire] = [r for r in replans if r['stalled'] and r['status'] == 'published']
        assert retire['mode'] == 'retire' and len(retire['retired']) == 1, retire
        assert list(report['retired']) == [str(retire['retired'][0])]
    else:
        assert not report['retired']
    if policy == 'reserve':
        # The plan names its reserve, the spare, and every agent's planner took it.
        [plan] = [r for r in replans if r['status'] == 'published']
        assert plan['mode'] == 'reserve' and len(plan['reserve']) == 1, plan
        for i, agent in report['agent_results'].items():
            got = [e for e in agent['events'] if e['event'] == 'replan_received']
            assert [e['reserve'] for e in got] == [plan['reserve']], (i, got)
    # The bag: its estimates stop, its body stands still; the others (but a retired spare)
    # share to the end.
    with BagReader(out / 'bag') as bag:
        trace = read_trace(bag, 8)
    steps = sorted(trace.estimates)
    died = lost[str(dead)]['step']
    assert all(np.isnan(trace.estimates[k][dead]).all() for k in steps if k > died)
    assert all(not np.isnan(np.delete(trace.estimates[k], [dead, *retired], axis=0)).any()
               for k in steps)
    body = [trace.truth[k][dead] for k in sorted(trace.truth) if k >= died]
    assert len(body) > 5 and np.all(np.stack(body) == body[0])


def test_with_six_agents_a_death_drops_the_load_and_ends_the_run(
        short6, short6_plan, domain_id, tmp_path):
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(short6), '--seed', '3', '--plan',
                          str(short6_plan), '--fault', 'kill:4@10', '--liveness-timeout', '1',
                          '--turn-timeout', '3')
    assert result.returncode == 1, result.stderr[-3000:]
    report = read_report(out, result)
    assert report['reached'] is False and report['reason'] == 'load_fell'
    assert '5 agents left' in report['load_fell']
    # It fell at the death: the step the kill landed in (run_scenario kills on the clock it
    # sees, which may be a few steps past 10 on a loaded machine) or the next.
    killed = report['faults']['killed']['4']['clock_step']
    assert list(report['agents_lost']) == ['4'] and 10 <= killed <= report['steps'] <= killed + 1
    assert report['agents_lost']['4']['step'] == report['steps']
    assert 'did not reach the goal' in result.stdout


def test_when_every_replan_fails_the_run_ends_saying_so(oct8, oct8_plan, domain_id, tmp_path):
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(oct8), '--seed', '3', '--plan',
                          str(oct8_plan), '--max-steps', '200', '--fault', 'kill:2@12',
                          '--liveness-timeout', '1', '--turn-timeout', '3',
                          '--replan-time-limit', '1e-9', '--replan-clock', 'cpu')
    # (every search has spent 1 ns of CPU before its first arc; a budget of time-steps lets
    # the first arc run, and it may give a plan)
    assert result.returncode == 1, result.stderr[-3000:]
    report = read_report(out, result)
    assert report['reached'] is False and report['reason'] == 'no_plan'
    assert report['no_plan'] == [2] and list(report['agents_lost']) == ['2']
    # Every agent left asked and every attempt failed; the planner said so and the sim ended
    # the run between two steps, not at the step limit nor after its longest hold.
    replans = report['replan_details']
    assert sorted(r['requester'] for r in replans) == [0, 1, 3, 4, 5, 6, 7]
    assert all(r['status'] == 'failed' for r in replans)
    assert report['steps'] <= report['agents_lost']['2']['step'] + 2
    assert report['replan_hold']['gave_up'] == 0
    assert 'did not reach the goal (no_plan)' in result.stdout


def plan_into_the_wall(plan_file: Path, n: int, dy: float, out: Path) -> Path:
    """Write the start and goal of a plan with the goal moved dy in y, past the wall at y = 2.

    ``tests/unit/test_stall.py``'s ``plan_into_the_wall``, as a plan file for ``--plan``.
    """
    plan = load_plan_file(plan_file, n).as_matrix()[[0, -1]]
    plan[1, 1:2 * n:2] += dy      # the agents' y
    plan[1, 2 * n + 1::3] += dy   # the load nodes' y
    out.write_text(json.dumps({'waypoints': plan.tolist()}))
    return out


def test_a_stalled_swarm_asks_and_a_spare_is_retired(oct8, oct8_plan, domain_id, tmp_path):
    """The stall's wiring live: the request, the sim's hold, the plan without a spare.

    The plan's goal is past the wall (``test_stall.plan_into_the_wall``): the swarm stalls
    there and asks; the plan from where it stands leaves out the spare that the requester's
    belief holds slackest. Whether the seven then reach depends on which agent's request
    the planner took first (in-process, all of them are queued at once and the least tilted
    is planned); what is asserted is the protocol, and that every request was answered.
    """
    walled = plan_into_the_wall(oct8_plan, 8, 0.9, tmp_path / 'plan.json')
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(oct8), '--seed', '3', '--plan',
                          str(walled), '--spare-policy', 'retire_on_stall', '--stall-turns',
                          '30', '--replan-time-limit', '2000', timeout=300.0)
    report = read_report(out, result)
    replans = report['replan_details']
    # Every attempt was a stall's; the eight's stall was planned from one belief after
    # another until one gave a plan, and that plan left out one spare.
    assert replans and all(r['stalled'] for r in replans)
    eight = [r for r in replans if r['dead'] == []]
    assert [r['status'] for r in eight] == ['failed'] * (len(eight) - 1) + ['published']
    assert len(eight[-1]['retired']) == 1        # one spare a stall
    # Further stalls of the seven (or the six) are answered too: a plan or a failure.
    assert all(r['status'] in ('published', 'failed') for r in replans)
    retired = sorted(j for r in replans if r['status'] == 'published' for j in r['retired'])
    assert sorted(map(int, report['retired'])) == retired
    for i, agent in report['agent_results'].items():
        events = [e['event'] for e in agent['events']]
        assert events[0] == 'stall_requested', (i, events)
        if int(i) not in retired:   # it saw the spare vanish and took the seven's plan
            assert 'replan_received' in events, (i, events)
    assert report['replan_hold']['holds'] >= 1 and report['replan_hold']['gave_up'] == 0
    assert report['reason'] in ('goal', 'step_limit')


def test_a_stalled_swarm_with_no_spare_gets_a_plan_from_where_it_stands(
        short6, short6_plan, domain_id, tmp_path):
    """Six agents, no spare: the stall's plan is for the six, and it replaces theirs live.

    ``test_stall.test_in_process_a_stalled_swarm_with_no_spare_is_planned_from_where_it_stands``
    live: the request, the sim's hold until the plan, every agent taking the new plan for the
    agents it carries with already (the protocol; reaching depends on the belief planned).
    """
    walled = plan_into_the_wall(short6_plan, 6, 0.5, tmp_path / 'plan.json')
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(short6), '--seed', '3', '--plan',
                          str(walled), '--stall-turns', '30', '--replan-time-limit', '2000',
                          timeout=300.0)
    report = read_report(out, result)
    replans = report['replan_details']
    assert replans and all(r['stalled'] and r['dead'] == [] for r in replans)
    assert all(r['mode'] == 'keep' and 'retired' not in r for r in replans)
    published = [r for r in replans if r['status'] == 'published']
    assert len(published) == 1 and replans[-1] is published[0]
    assert report['retired'] == {} and report['agents_lost'] == {}
    for i, agent in report['agent_results'].items():
        events = [e['event'] for e in agent['events']]
        assert events[:2] == ['stall_requested', 'replan_received'], (i, events)
    assert report['replan_hold']['holds'] >= 1 and report['replan_hold']['gave_up'] == 0
    assert report['reason'] in ('goal', 'step_limit')


# --- an agent goes silent; a lossy network -------------------------------------------------------

def test_a_silent_agent_is_lost_then_found_and_its_covariance_grows(
        short6, short6_plan, domain_id, tmp_path):
    silent, start, steps = 2, 6, 16
    # A lost peer is waited for once, so the deadline costs the run about one second; a
    # shorter one (0.3 s) expired genuine estimates on a loaded machine.
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(short6), '--seed', '3', '--plan',
                          str(short6_plan), '--fault', f'silence:{silent}@{start}+{steps}',
                          '--liveness-timeout', '1', '--max-steps', '30')
    report = read_report(out, result)
    assert report['reason'] in ('goal', 'step_limit') and report['steps'] > start + steps
    assert report['agents_lost'] == {} and report['agent_results_missing'] == []
    agents = report['agent_results']
    # The silent agent sent nothing in its window and heard nobody.
    assert agents[str(silent)]['estimates_silenced'] == steps
    assert agents[str(silent)]['estimates_cut_off'] > 0
    # Every peer lost it when it went quiet and found it when it spoke again.
    for i, agent in agents.items():
        if int(i) == silent:
            continue
        mine = [(e['event'], e['step']) for e in agent['events'] if e['peer'] == silent]
        assert mine == [('lost', start), ('found', start + steps)], (i, agent['events'])
        assert agent['lost_now'] == []
    with BagReader(out / 'bag') as bag:
        shared = {convert.stamp_to_ns(m.header.stamp) // STEP_PERIOD_NS: m for m in (
            bag.deserialize(r) for r in bag.messages([topics.estimate_topic(silent)]))}
    assert not set(shared) & set(range(start, start + steps))
    assert start + steps in shared and start - 1 in shared

    def variance(k):
        return convert.estimate_from_msg(shared[k], 6).covariance.trace()

    # Cut off, it predicts (+2 sigma_v^2 per step in trace P) and its updates against the
    # peers' ever older estimates weigh less and less: its variance grows.
    growth = variance(start + steps) - variance(start - 1)
    assert growth > 0.5 * steps * 2 * 0.001 ** 2
    unshared = np.array(agents[str(silent)]['unshared_estimates'])
    assert unshared[:, 0].tolist() == list(range(start, start + steps))
    trace_p = unshared[:, 3] + unshared[:, 5]
    assert trace_p[-1] > trace_p[0] and np.all(np.diff(trace_p[steps // 2:]) > 0)


def test_a_lossy_network_loses_messages_and_the_run_completes(
        short6, short6_plan, domain_id, tmp_path):
    out = tmp_path / 'run'
    result = run_scenario(out, domain_id, '--scenario', str(short6), '--seed', '3', '--plan',
                          str(short6_plan), '--fault', 'drop:0.2', '--liveness-timeout', '0.1',
                          '--max-steps', '25')
    report = read_report(out, result)
    assert report['reason'] == 'step_limit' and report['steps'] == 25
    assert report['agents_lost'] == {}
    agents = report['agent_results'].values()
    dropped = sum(a.get('estimates_dropped', 0) for a in agents)
    sent = report['messages_per_topic']
    shared = sum(sent.get(topics.estimate_topic(i), 0) for i in range(6))
    # About a fifth of the estimates were lost (at their publishers), and of the bearings.
    assert 0.1 < dropped / (dropped + shared) < 0.3
    assert 0.1 < report['bearings_dropped'] / (6 * report['steps']) < 0.3
    assert sum(a['updates_skipped'] for a in agents) > 0
    assert report['mean_estimation_error_mm'] < 100.0


# --- bad publishers ------------------------------------------------------------------------------

#: The flooded run's length (time-steps; short6 seed 3 reaches its goal at step 58).
FLOOD_STEPS = 50
#: The wall time between two bursts of bad estimates [s].
FLOOD_PERIOD_S = 0.2
#: What the foreign node publishes, and the cause each is counted under by every agent.
BAD = {
    'nan': 'estimate: pose.pose.position: contains a non-finite value',
    'inf': 'estimate: pose.covariance: contains a non-finite value',
    'negative': 'estimate: pose.covariance: not positive semi-definite',
    'unknown': 'estimate: child_frame_id: unknown agent id #',
    'wrong_topic': 'estimate: child_frame_id: agent # on the topic of agent #',
    'far_off': 'estimate: pose.pose.position: outside the Mahalanobis gate',
}


def bad_estimate(kind: str, j: int, stamp_ns: int, near: np.ndarray) -> Odometry:
    """A lying or broken estimate of agent j (well formed but for the one fault)."""
    position, P = near, 1e-4 * np.eye(2)
    agent = j
    if kind == 'far_off':
        position, stamp_ns = near + np.array([5.0, -3.0]), stamp_ns + 1   # no step's stamp
    elif kind == 'wrong_topic':
        agent = (j + 1) % 6
    msg = convert.estimate_to_msg(AgentEstimate(agent, position, P, stamp_ns))
    cov = np.array(msg.pose.covariance).reshape(6, 6)
    if kind == 'nan':
        msg.pose.pose.position.x = float('nan')
    elif kind == 'inf':
        cov[1, 1] = float('inf')
    elif kind == 'negative':
        cov[:2, :2] = -np.eye(2)
    elif kind == 'unknown':
        msg.child_frame_id = f'{topics.AGENT_PREFIX}9'
    msg.pose.covariance = cov.ravel().tolist()
    return msg


def test_bad_publishers_are_rejected_by_cause_and_nobody_diverges(
        short6, short6_plan, domain_id, node_processes, ros_node, wait_until, tmp_path):
    out = tmp_path / 'run'
    run = node_processes([sys.executable, '-c', 'from swarm_sim.run_scenario import main; '
                          'main()', '--scenario', str(short6), '--seed', '3', '--plan',
                          str(short6_plan), '--out', str(out), '--domain-id', str(domain_id),
                          '--timeout', '200', '--max-steps', str(FLOOD_STEPS)],
                         name='run_scenario')
    # The foreign node: on every agent's estimate topic, every kind of bad estimate, near
    # where the agent's genuine estimates are (so that only the one fault is wrong); until
    # an agent's first estimate is heard, where the plan starts it. (Waiting for all six
    # first let a fast run end before the first burst: 40 steps in 2.6 s at load 11.)
    start = load_plan_file(short6_plan, 6).configurations[0].agents
    newest = {j: AgentEstimate(j, start[j], 1e-4 * np.eye(2), 0) for j in range(6)}
    pubs = []

    def genuine(msg: Odometry, j: int) -> None:
        """Keep agent j's newest genuine estimate (this node hears its own floods too)."""
        try:
            e = convert.estimate_from_msg(msg, 6)
        except ContractError:
            return
        if e.agent_id == j and e.stamp_ns % STEP_PERIOD_NS == 0:
            newest[j] = e

    for j in range(6):
        ros_node.create_subscription(Odometry, topics.estimate_topic(j),
                                     lambda m, j=j: genuine(m, j), topics.ESTIMATE_QOS)
        pubs.append(ros_node.create_publisher(Odometry, topics.estimate_topic(j),
                                              topics.ESTIMATE_DURABLE_QOS))
    sent = {'bursts': 0, 'messages': 0, 'next': 0.0}

    def flood() -> bool:
        """Every FLOOD_PERIOD_S of wall time, a burst: every bad kind on every topic.

        It starts once every agent (5 per topic), the recorder and this node's own reader
        have matched every one of its writers, so that every agent gets every burst. Each
        burst is 36 messages within a millisecond; the mean rate, ~180 messages/s, is
        several times the swarm's own traffic. (Paced by the clock, not by polls: this
        node hears its own bursts, and each message it hears ends a poll early, so a pace
        of every 10th poll fed itself to ~1000 messages/s and slowed the run to a crawl.)
        """
        matched = min(p.get_subscription_count() for p in pubs) >= 7
        now = time.monotonic()
        if matched and now >= sent['next']:
            for j, e in newest.items():
                for kind in BAD:
                    pubs[j].publish(bad_estimate(kind, j, e.stamp_ns, e.position))
                    sent['messages'] += 1
            sent['bursts'] += 1
            sent['next'] = now + FLOOD_PERIOD_S
        return not run.running()

    assert wait_until(flood, timeout=200.0, node=ros_node), run.stderr()[-3000:]
    report = json.loads((out / 'report.json').read_text())
    assert report['steps'] == FLOOD_STEPS, run.stderr()[-3000:]
    assert report['agent_results_missing'] == []
    assert sent['bursts'] > 5 and report['foreign_estimates_in_bag'] > 0, sent
    # Every agent rejected every kind, many times, and logged each cause once.
    logs = out / 'logs'
    lost = []
    for i, agent in report['agent_results'].items():
        rejected = agent['rejected']
        assert set(rejected) == set(BAD.values()), (i, rejected)
        assert all(n >= 10 for n in rejected.values()), (i, rejected)
        err = (logs / f'agent_{i}.err').read_text()
        for cause in BAD.values():
            assert err.count(f'rejected a message on {cause} (') == 1, (i, cause)
        assert err.count('rejected a message on') == len(BAD)
        lost += [e for e in agent['events'] if e['event'] == 'lost']
    totals = report['rejected_messages']['by_cause']
    assert sum(totals.values()) == report['rejected_messages']['total'] > 60 * len(BAD)
    # Nobody diverged: the agents shared what they share without the flood, bit for bit
    # (unless the flood delayed a genuine estimate past the liveness deadline).
    reference = run_inprocess(load_scenario(short6), load_plan_file(short6_plan, 6), seed=3,
                              max_steps=FLOOD_STEPS)
    with BagReader(out / 'bag') as bag:
        trace = read_trace(bag, 6)
    if not lost:
        assert report['steps'] == reference.summary['steps']
        for k, shared in enumerate(reference.estimates):
            np.testing.assert_array_equal(trace.estimates[k], shared)
    assert report['mean_estimation_error_mm'] < 2.0 * reference.estimation_error_mm().mean()


# --- the runner itself ended -------------------------------------------------------------------

def processes_of(out: Path, exclude: int) -> dict[int, str]:
    """Return {pid: command line} of the live processes whose command line names ``out``."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == exclude:
            continue
        try:
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
            state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        if str(out) in cmdline and state != 'Z':
            found[int(entry.name)] = cmdline
    return found


def test_sigterm_of_run_scenario_ends_every_process_it_started(
        short6, short6_plan, domain_id, wait_until, tmp_path):
    out = tmp_path / 'run'
    with open(tmp_path / 'run_scenario.err', 'w') as err:
        runner = subprocess.Popen(
            [sys.executable, '-c', 'from swarm_sim.run_scenario import main; main()',
             '--scenario', str(short6), '--seed', '3', '--plan', str(short6_plan), '--out',
             str(out), '--domain-id', str(domain_id), '--timeout', '120'],
            stdout=subprocess.DEVNULL, stderr=err)
    started: dict[int, str] = {}
    try:
        sim_log = out / 'logs' / 'sim.err'
        assert wait_until(lambda: sim_log.is_file()
                          and 'every agent is connected' in sim_log.read_text(), timeout=90.0)
        started = processes_of(out, exclude=runner.pid)
        # The planner, six agents and the sim (each names its result file under ``out``).
        assert len(started) == 8, started
        runner.send_signal(signal.SIGTERM)
        assert runner.wait(timeout=60) == 128 + signal.SIGTERM
        left = processes_of(out, exclude=runner.pid)
        assert not left, left
        assert (out / 'bag' / 'metadata.yaml').is_file()
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait(timeout=10)
        for pid in processes_of(out, exclude=runner.pid):
            os.kill(pid, signal.SIGKILL)
