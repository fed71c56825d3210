"""``run_scenario``: one live run of the whole system, recorded, with its report and figures.

::

    run_scenario --scenario NAME|PATH [--seed S] [--out DIR] [--max-steps K]
                 [--domain-id D] [--plan PLAN.json] [--timeout SECONDS]
                 [--fault kill:AGENT@STEP | silence:AGENT@STEP+STEPS | drop:P ...]
                 [--liveness-timeout S] [--turn-timeout S] [--replan-time-limit T]
                 [--replan-clock steps|cpu|wall]
                 [--spare-policy keep|retire|retire_on_stall|reserve] [--stall-turns N]
                 [--spare-turns N]

Starts ``sim``, ``planner`` and one ``agent`` process per robot (no ros2 launch), each in its
own session and all in one ROS domain of their own; records every topic of that domain into a
rosbag2 MCAP bag from this process; waits until the sim says the run ended (goal reached or
step limit) or a process dies; ends every process it started, by pid; then writes
``report.json`` and the figures next to the bag::

    DIR/bag/            metadata.yaml, bag_0.mcap
    DIR/report.json     reached, steps, wall_s, final_load_error, mean_estimation_error_mm,
                        switches, messages_per_topic, ...
    DIR/frames.png      the run's frames in the paper's style
    DIR/estimation_error.png
    DIR/logs/           each process's stdout and stderr, and the result file that each
                        agent and the planner write when they end (``<name>.json``)

Faults (issue 7, :mod:`swarm_sim.faults`): ``--fault kill:3@120`` SIGKILLs agent 3's process
(by pid) once ``/clock`` reads step 120; ``--fault silence:2@100+200`` cuts agent 2's radio
off for steps 100..299; ``--fault drop:0.2`` loses each estimate and bearings message with
probability 0.2 (seeded by ``--seed``). The report adds ``faults``, ``agents_lost`` (the sim's
deaths: step, how detected, whether it carried), ``takeovers``, ``replans`` (the planner's)
and ``rejected_messages`` (the agents' counts by cause, summed, and per agent).
``hung_at_exit`` names the processes that did not end within 5 s of SIGTERM and were killed
(their stacks are in their ``logs/<name>.err``, :meth:`~swarm_sim.processes.NodeProcess.stop`).

Bad input (unknown scenario, malformed file, bad option or fault, a start configuration that
collides) gives one line on stderr and exit 2, before anything starts.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import NoReturn

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from tqdm import tqdm

from swarm_agent.agent_node import LIVENESS_TIMEOUT
from swarm_agent.core import DEFAULT_ESTIMATOR, ESTIMATORS, STALL_TURNS
from swarm_agent.faults import SPARE_TURNS
from swarm_msgs_py import topics
from swarm_msgs_py.executor import DirectExecutor
from swarm_msgs_py.scenario import ScenarioError
from swarm_msgs_py.types import STEP_PERIOD_NS
from swarm_planner.cprm import CLOCKS
from swarm_planner.degraded import REPLAN_TIME_LIMIT, SPARE_POLICIES, SPARE_POLICY
from swarm_planner.planner_node import load_plan_file

from . import scenarios
from .faults import FaultPlan, FaultSpecError
from .processes import NodeProcess
from .recorder import Recorder
from .run_report import write_report
from .sim_node import TURN_TIMEOUT
from .startup import check_start


class StartupError(ValueError):
    """Bad input found before anything starts (besides scenarios and faults)."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (``prog: message``), exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: message`` and exit with status 2."""
        print(f'{self.prog}: {message}', file=sys.stderr)
        raise SystemExit(2)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse and validate the command line."""
    parser = OneLineParser(prog='run_scenario', description=__doc__.split('\n')[0])
    parser.add_argument('--scenario', default='fig5',
                        help='a shipped scenario name (%(default)s) or a path to a .yaml file')
    parser.add_argument('--seed', type=int, default=0, help='random seed (%(default)s)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: runs/<scenario>-seed<S>)')
    parser.add_argument('--estimator', choices=ESTIMATORS, default=DEFAULT_ESTIMATOR,
                        help="the agents' cooperative localization (%(default)s)")
    parser.add_argument('--max-steps', type=int, default=0,
                        help='step limit (default: the scenario\'s limits.max_steps)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID of the run (default: derived from the pid)')
    parser.add_argument('--plan', type=Path, default=None,
                        help='publish this saved plan (the JSON of `plan --json`) instead of '
                        'planning')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='wall-clock limit [s] of the whole run (%(default)s)')
    parser.add_argument('--fault', action='append', default=[], metavar='FAULT',
                        help='inject a fault (repeatable): kill:AGENT@STEP, '
                        'silence:AGENT@STEP+STEPS or drop:P')
    parser.add_argument('--silent-move', action='store_true',
                        help='a silenced agent goes on stepping on its stale belief (default: '
                        'it holds still while cut off)')
    parser.add_argument('--liveness-timeout', type=float, default=None,
                        help='the agents\' liveness deadline [s] on a step\'s estimates '
                        f'(default: the agent node\'s, {LIVENESS_TIMEOUT:g} s)')
    parser.add_argument('--turn-timeout', type=float, default=None,
                        help='the sim\'s deadline [s] on a turn\'s reply (default: the sim '
                        f'node\'s, {TURN_TIMEOUT:g} s)')
    parser.add_argument('--replan-time-limit', type=float, default=None,
                        help='the planner\'s budget for a re-plan search [local-planner '
                        f'time-steps] (default: the planner node\'s, {REPLAN_TIME_LIMIT:g})')
    parser.add_argument('--replan-clock', choices=CLOCKS, default=None,
                        help='what --replan-time-limit counts: local-planner time-steps (the '
                        'planner node\'s default, the same search on any machine), wall or '
                        'CPU seconds')
    parser.add_argument('--stall-turns', type=int, default=None,
                        help='turns without progress on the plan after which an agent asks for '
                        f'a plan from where the swarm stands (default: the agent node\'s, '
                        f'{STALL_TURNS})')
    parser.add_argument('--spare-turns', type=int, default=None,
                        help='turns on its plan after which a swarm reduced by a fault with a '
                        'spare left asks for a plan without it (-1: never; default: the agent '
                        f'node\'s, {-1 if SPARE_TURNS is None else SPARE_TURNS})')
    parser.add_argument('--spare-policy', choices=SPARE_POLICIES, default=None,
                        help='what a re-plan does with the spare agents when more than six are '
                        f'left (default: the planner node\'s, {SPARE_POLICY})')
    args = parser.parse_args(argv)
    if args.seed < 0:
        parser.error(f'--seed must be >= 0, got {args.seed}')
    if args.max_steps < 0:
        parser.error(f'--max-steps must be >= 0, got {args.max_steps}')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error(f'--domain-id must be in 0..232, got {args.domain_id}')
    if args.plan is not None and not args.plan.is_file():
        parser.error(f'--plan: no such file {args.plan}')
    if args.timeout <= 0:
        parser.error(f'--timeout must be > 0, got {args.timeout}')
    for name in ('liveness_timeout', 'turn_timeout', 'replan_time_limit'):
        value = getattr(args, name)
        if value is not None and not value > 0:
            parser.error(f'--{name.replace("_", "-")} must be > 0, got {value}')
    if args.stall_turns is not None and args.stall_turns < 1:
        parser.error(f'--stall-turns must be >= 1, got {args.stall_turns}')
    if args.spare_turns is not None and args.spare_turns < -1:
        parser.error(f'--spare-turns must be >= 0, or -1 for never, got {args.spare_turns}')
    if (args.liveness_timeout or LIVENESS_TIMEOUT) >= (args.turn_timeout or TURN_TIMEOUT):
        parser.error('--liveness-timeout must be below --turn-timeout (a turn may wait for '
                     'one expired update)')
    try:
        for text in args.fault:
            FaultPlan.from_specs([text], 10**9)
    except FaultSpecError as err:
        parser.error(f'--fault {err}')
    return args


def node_command(module: str, params: dict[str, object], namespace: str = '') -> list[str]:
    """Return the argv that runs ``python -m module`` as a node with these ROS parameters."""
    argv = [sys.executable, '-m', module, '--ros-args', '-p', 'use_sim_time:=true']
    if namespace:
        argv += ['-r', f'__ns:={namespace}']
    for name, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        argv += ['-p', f'{name}:={text}']
    return argv


def system_commands(scenario_path: Path, n_agents: int, seed: int, *, max_steps: int = 0,
                    result_path: Path | None = None, extra_subscribers: int = 0,
                    plan_file: Path | None = None, faults: FaultPlan | None = None,
                    results_dir: Path | None = None, liveness_timeout: float | None = None,
                    turn_timeout: float | None = None,
                    replan_time_limit: float | None = None,
                    replan_clock: str | None = None,
                    estimator: str = DEFAULT_ESTIMATOR,
                    spare_policy: str | None = None,
                    stall_turns: int | None = None,
                    spare_turns: int | None = None) -> dict[str, list[str]]:
    """Return the argv of every process of a live run: planner, one agent each, sim (last).

    ``extra_subscribers`` is how many more subscribers (a recorder) the sim waits for on each
    of its topics before step 0; ``plan_file`` makes the planner publish a saved plan;
    ``estimator`` is the agents' localization; ``faults`` sets the agents' ``silence`` and
    the publishers' ``drop_probability`` (the kills are the caller's); ``results_dir`` gets
    each agent's and the planner's result file (``<name>.json``); the timeouts, the agents'
    ``stall_turns`` and ``spare_turns`` and the re-plan's budget, clock and ``spare_policy``
    are the nodes' defaults unless given.
    """
    faults = faults or FaultPlan()
    common = {'scenario': str(scenario_path), 'seed': seed}
    planner = dict(common, plan_file=str(plan_file)) if plan_file else dict(common)
    if replan_time_limit is not None:
        planner['replan_time_limit'] = float(replan_time_limit)
    if replan_clock is not None:
        planner['replan_clock'] = replan_clock
    if spare_policy is not None:
        planner['spare_policy'] = spare_policy
    if results_dir is not None:
        planner['result_path'] = str(results_dir / 'planner.json')
    commands = {'planner': node_command('swarm_planner.planner_node', planner)}
    for i in range(n_agents):
        agent = {**common, 'agent_id': i, 'estimator': estimator}
        if liveness_timeout is not None:
            agent['liveness_timeout'] = float(liveness_timeout)
        if stall_turns is not None:
            agent['stall_turns'] = int(stall_turns)
        if spare_turns is not None:
            agent['spare_turns'] = int(spare_turns)
        if i in faults.silences:
            agent['silence'] = faults.silences[i].param
            agent['silent_hold'] = faults.silent_hold
        if faults.drop:
            agent['drop_probability'] = float(faults.drop)
        if results_dir is not None:
            agent['result_path'] = str(results_dir / f'agent_{i}.json')
        commands[f'agent_{i}'] = node_command('swarm_agent.agent_node', agent,
                                              topics.agent_namespace(i))
    sim = {**common, 'max_steps': max_steps, 'extra_subscribers': extra_subscribers}
    if result_path is not None:
        sim['result_path'] = str(result_path)
    if turn_timeout is not None:
        sim['turn_timeout'] = float(turn_timeout)
    if faults.drop:
        sim['drop_probability'] = float(faults.drop)
    commands['sim'] = node_command('swarm_sim.sim_node', sim)
    return commands


def collect_results(results_dir: Path, n_agents: int) -> dict:
    """Gather the agents' and the planner's result files into the report's fault fields.

    A process that was killed wrote none (``missing``).
    """
    agents, missing = {}, []
    total: Counter[str] = Counter()
    for i in range(n_agents):
        path = results_dir / f'agent_{i}.json'
        try:
            agents[str(i)] = json.loads(path.read_text())
        except (OSError, ValueError):
            missing.append(i)
            continue
        total.update(agents[str(i)].get('rejected', {}))
    try:
        planner = json.loads((results_dir / 'planner.json').read_text())
    except (OSError, ValueError):
        planner = {}
    replans = planner.get('replans', [])
    return {
        'replans': len([r for r in replans if r.get('status') == 'published']),
        'replan_details': replans,
        'rejected_messages': {'total': sum(total.values()), 'by_cause': dict(sorted(
            total.items())), 'by_agent': {i: a.get('rejected', {}) for i, a in agents.items()
                                          if a.get('rejected')}},
        'agent_results': agents,
        'agent_results_missing': missing,
    }


def run(args: argparse.Namespace) -> dict:
    """Run the scenario live; return the report (also written to ``report.json``)."""
    path = scenarios.scenario_path(args.scenario).resolve()
    scenario = scenarios.load(path)
    faults = FaultPlan.from_specs(args.fault, scenario.n_agents)
    faults.silent_hold = not args.silent_move
    check_start(scenario)
    if args.plan is not None:
        try:
            load_plan_file(args.plan, scenario.n_agents)
        except ValueError as err:
            raise StartupError(str(err).replace('parameter plan_file: ', '--plan: ')) from None
    out = (args.out or Path('runs') / f'{scenario.name}-seed{args.seed}').resolve()
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f'{out} exists and is not empty')
    out.mkdir(parents=True, exist_ok=True)
    logs = out / 'logs'
    domain = args.domain_id if args.domain_id is not None else 101 + os.getpid() % 100
    max_steps = args.max_steps or scenario.limits.max_steps
    result_path = out / 'sim_result.json'

    context = Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('run_scenario', context=context)
    executor = DirectExecutor(context=context)
    executor.add_node(node)
    recorder = Recorder(node, out / 'bag', compression='zstd')
    clock = {'ns': 0}
    node.create_subscription(Clock, topics.CLOCK, lambda m: clock.update(
        ns=m.clock.sec * 10**9 + m.clock.nanosec), topics.CLOCK_QOS)
    planned = {'yes': False}     # the bar says so while the planner plans
    node.create_subscription(Float64MultiArray, topics.WAYPOINTS,
                             lambda _: planned.update(yes=True), topics.LATCHED_QOS)

    commands = system_commands(path, scenario.n_agents, args.seed, max_steps=max_steps,
                               result_path=result_path, plan_file=args.plan,
                               extra_subscribers=1,   # this process's recorder
                               faults=faults, results_dir=logs,
                               liveness_timeout=args.liveness_timeout,
                               turn_timeout=args.turn_timeout,
                               replan_time_limit=args.replan_time_limit,
                               replan_clock=args.replan_clock,
                               spare_policy=args.spare_policy, stall_turns=args.stall_turns,
                               spare_turns=args.spare_turns, estimator=args.estimator)
    processes: dict[str, NodeProcess] = {}
    kills = dict(faults.kills)          # agent -> step, until done
    killed: dict[str, dict] = {}
    started = time.monotonic()
    try:
        for name, argv in commands.items():
            processes[name] = NodeProcess(argv, domain_id=domain, log_dir=logs, name=name)
        sim = processes['sim']
        with tqdm(total=max_steps, desc=f'{scenario.name} (domain {domain})', unit='step',
                  disable=None) as bar:
            while sim.running():
                executor.spin_once(timeout_sec=0.05)
                step = clock['ns'] // STEP_PERIOD_NS
                bar.update(max(0, step - bar.n))
                bar.set_postfix_str('' if planned['yes'] else 'planning', refresh=False)
                for i, at in sorted(kills.items()):
                    if step >= at:
                        processes[f'agent_{i}'].send_signal(signal.SIGKILL)
                        killed[str(i)] = {'at_step': at, 'clock_step': step,
                                          'pid': processes[f'agent_{i}'].pid}
                        del kills[i]
                dead = [n for n, p in processes.items() if n != 'sim' and not p.running()
                        and n.removeprefix('agent_') not in killed]
                if dead:
                    raise RuntimeError(f'{", ".join(dead)} ended during the run: see {logs}')
                if time.monotonic() - started > args.timeout:
                    raise TimeoutError(f'the run took longer than {args.timeout} s')
        if sim.returncode != 0:
            raise RuntimeError(f'sim exited with status {sim.returncode}: see {logs}/sim.err')
        # The sim published its last messages before it exited: take what is still queued.
        recorder.drain(executor)
    finally:
        for name, p in processes.items():
            p.stop()
            if p.hung:
                print(f'run_scenario: {name} did not end within 5 s of SIGTERM and was killed; '
                      f'its stacks are in {p.stderr_path}', file=sys.stderr)
        recorder.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    wall_s = time.monotonic() - started
    sim_result = json.loads(result_path.read_text())
    extra = {'estimator': args.estimator, 'seed': args.seed,
             'faults': {**faults.as_dict(), 'killed': killed}, 'agents_lost': {},
             'takeovers': 0, **collect_results(logs, scenario.n_agents),
             'hung_at_exit': sorted(n for n, p in processes.items() if p.hung)}
    return write_report(out, scenario, sim_result, wall_s, extra)


def _end_on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM: unwind, so that :func:`run`'s ``finally`` ends every process it started.

    Once: a second SIGTERM during that bounded teardown is ignored. (rclpy's own handlers are
    off in this process; without this, SIGTERM would end it at once and leave the sim, the
    planner and the agents running, each in its own session.)
    """
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point (SIGTERM ends the run and every process, exit 143)."""
    args = parse_args(argv)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _end_on_sigterm)
    try:
        report = run(args)
    except (ScenarioError, FileExistsError, FaultSpecError, StartupError) as err:
        print(f'run_scenario: {err}', file=sys.stderr)
        raise SystemExit(2) from None
    except (RuntimeError, TimeoutError) as err:
        print(f'run_scenario: {err}', file=sys.stderr)
        raise SystemExit(1) from None
    outcome = 'reached the goal' if report['reached'] else \
        f"did not reach the goal ({report['reason']})"
    print(f"{outcome} in {report['steps']} steps ({report['wall_s']:.1f} s); bag, report and "
          f"figures in {report['out']}")
    if not report['reached']:
        raise SystemExit(1)
