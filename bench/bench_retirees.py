"""Which agent a re-plan that retires one can retire: the goals each choice leaves.

    .venv/bin/python bench/bench_retirees.py --scenario fig4 \
        --requests tests/data/fig4_spare_requests.json [--json OUT]
    .venv/bin/python bench/bench_retirees.py --scenario fig4 \
        --plan tests/data/fig4_plan.json --seed 1 --kill 2@40 --spare-turns 60 \
        [--save-requests REQUESTS.json] [--json OUT]

A research harness (docs/RESULTS.md, faults, "Session 20"). The beliefs are read from a
requests file (the format of ``tests/data/fig4_spare_requests.json``) or captured by an
in-process run (:func:`swarm_sim.inprocess.run_inprocess`, the death's re-plans planned as
the planner does) up to the first stall or ``--spare-turns`` requests of every live agent.
For each belief, settled on the agents left, and each live agent retired from it: whether
the load can settle without it, the settled start's tilt, the six's sides of their rods,
and how many of :func:`swarm_planner.degraded.held_goal`'s goals (every yaw and twist, with
the start's carriers or the weight's) are admissible and why the others are not; then the
spare that the policy proposes (the slackest) and the agent that
:func:`swarm_planner.degraded.goal_keeping_retiree` retires.
"""

from __future__ import annotations

from collections import Counter
import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from swarm_agent.faults import SPARE_TURNS
from swarm_msgs_py.types import Configuration
from swarm_planner.degraded import (choose_spares, DegradedError, fit_pose, goal_candidates,
                                    goal_keeping_retiree, held_sides, live_agents, reduce,
                                    Replanner, ReplanRequest, replan_planner)
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess


class Captured(Exception):
    """Every live agent has asked: the run stops there."""


class Recorder(Replanner):
    """The planner, which also keeps the stall requests and stops the run at the last."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.stalls: list[ReplanRequest] = []

    def request(self, request: ReplanRequest) -> None:
        if not request.stalled:
            super().request(request)
            return
        self.stalls.append(request)
        if len(self.stalls) == self.scenario.n_agents - len(request.dead):
            raise Captured


def capture(args: argparse.Namespace, scenario) -> tuple[list[int], list[ReplanRequest]]:
    """Run in-process to the first stall requests; return (dead, the requests)."""
    plan = load_plan_file(args.plan, scenario.n_agents)
    kills = {int(a): int(k) for a, k in (text.split('@') for text in args.kill)}
    recorder = Recorder(scenario, args.seed)
    try:
        run_inprocess(scenario, plan, seed=args.seed, kills=kills, replanner=recorder,
                      spare_turns=args.spare_turns)
    except Captured:
        pass
    if not recorder.stalls:
        raise SystemExit('the run ended before every live agent asked for a plan')
    return list(recorder.stalls[0].dead), recorder.stalls


def goals(scenario, dead: list[int], c: Configuration, start, j: int) -> dict[str, Any]:
    """Return what retiring ``j`` from the settled ``start`` leaves: tilt, sides, goals."""
    try:
        reduced, _, state = reduce(scenario, sorted({*dead, j}), c.agents, start.pose())
    except DegradedError as err:
        return {'retired': j, 'settles': False, 'why': str(err)}
    planner, _ = replan_planner(scenario, reduced, state)
    tally = Counter(why or 'admissible' for _, why in goal_candidates(planner, reduced, state))
    tilt = float(np.degrees(np.arccos(np.clip(state.rotation[2, 2], -1.0, 1.0))))
    return {'retired': j, 'settles': True, 'tilt_deg': tilt,
            'sides': held_sides(state).tolist(), 'goals': dict(tally)}


def main() -> None:
    """Tabulate each belief's retirements and print (and optionally write) them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', required=True)
    parser.add_argument('--requests', type=Path, default=None,
                        help='a requests file (else captured by an in-process run)')
    parser.add_argument('--plan', type=Path, default=None)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--kill', action='append', default=[], help='AGENT@STEP')
    parser.add_argument('--spare-turns', type=int, default=SPARE_TURNS, metavar='TURNS',
                        help=f'as the agents\' spare_turns (-1: never; default {SPARE_TURNS})')
    parser.add_argument('--save-requests', type=Path, default=None)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    if args.spare_turns < -1:
        parser.error(f'--spare-turns must be >= 0, or -1 for never, got {args.spare_turns}')
    args.spare_turns = None if args.spare_turns == -1 else args.spare_turns
    if (args.requests is None) == (args.plan is None):
        parser.error('give either --requests or --plan (with --kill) to capture them')
    scenario = scenarios.load(args.scenario)
    if args.requests is not None:
        recorded = json.loads(args.requests.read_text())
        dead = list(recorded['dead'])
        requests = [ReplanRequest(r['requester'], tuple(dead),
                                  Configuration.from_vector(r['configuration']), True)
                    for r in recorded['requests']]
    else:
        dead, requests = capture(args, scenario)
    if args.save_requests:
        args.save_requests.write_text(json.dumps({
            'about': f'{args.scenario}, seed {args.seed}, kill {args.kill}, spare_turns '
                     f'{args.spare_turns}: the stall requests (bench/bench_retirees.py)',
            'dead': dead, 'requests': [{'requester': r.requester,
                                        'configuration': r.configuration.as_vector().tolist()}
                                       for r in requests]}, indent=1) + '\n')
    live = tuple(live_agents(scenario.n_agents, dead))
    rows = []
    for request in requests:
        c = request.configuration
        _, _, start = reduce(scenario, dead, c.agents, fit_pose(scenario.platform, c))
        (proposed,), _ = choose_spares(start, live, 'retire', stalled=True)
        row = {'requester': request.requester, 'proposed': proposed,
               'chosen': goal_keeping_retiree(scenario, dead, c.agents, start, live,
                                              proposed)[0],
               'carrying': [j for j, k in zip(live, start.carrying) if k],
               'retirements': [goals(scenario, dead, c, start, j) for j in live]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps({
            'scenario': args.scenario, 'requests': str(args.requests or ''), 'seed': args.seed,
            'kill': args.kill, 'spare_turns': args.spare_turns, 'dead': dead, 'rows': rows},
            indent=2) + '\n')


if __name__ == '__main__':
    main()
