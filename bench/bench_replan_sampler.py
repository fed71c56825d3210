"""How a re-plan's sampler fares under each spare policy, on the beliefs at a death.

    .venv/bin/python bench/bench_replan_sampler.py --scenario fig4 \
        --plan tests/data/fig4_plan.json --seed 0 --kill 2@40 [--requests 3] [--draws 40] \
        [--json OUT]

A research harness (docs/RESULTS.md, faults, "Session 18"): an in-process run
(:func:`swarm_sim.inprocess.run_inprocess`) to one step after the death, with a planner that
takes the agents' re-plan requests and never answers; then, for the first ``--requests`` of
them, each requester's belief settled on the agents left and, under each spare policy
(``'keep'``: all of them, the weight choosing the six carriers of each way-point;
``'reserve'``: the slackest spare kept free, the six others carrying; ``'retire'``: the
spares retired, six agents), the re-plan's sampler
(:func:`swarm_planner.degraded.replan_roadmap`) drawing ``--draws`` way-points: how many it
found (each of at most ``SamplerConfig.max_tries`` draws) and why it rejected the others.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from swarm_planner.degraded import (choose_spares, fit_pose, live_agents, reduce, Replanner,
                                    ReplanRequest, replan_planner, replan_roadmap, spares)
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess

POLICIES = ('keep', 'reserve', 'retire')


class Listener(Replanner):
    """A planner that keeps the requests and never answers."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.heard: list[ReplanRequest] = []

    def request(self, request: ReplanRequest) -> None:
        self.heard.append(request)

    def run(self) -> list:
        return []

    def exhausted(self, dead: Any, stalled: bool = False) -> bool:
        return False


def sample(scenario, request: ReplanRequest, policy: str, draws: int, seed: int
           ) -> dict[str, Any]:
    """Draw way-points for one request under one policy; return the counts."""
    c = request.configuration
    live = tuple(live_agents(scenario.n_agents, request.dead))
    reduced, _, start = reduce(scenario, request.dead, c.agents,
                               fit_pose(scenario.platform, c))
    free = spares(start, live)
    retired, reserve = choose_spares(start, live, policy, policy=policy)
    if retired:
        out = tuple(sorted(set(request.dead) | set(retired)))
        live = tuple(live_agents(scenario.n_agents, out))
        reduced, _, start = reduce(scenario, out, c.agents, start.pose())
    planner, _ = replan_planner(scenario, reduced, start)
    planner.set_reserve([live.index(j) for j in reserve])
    roadmap = replan_roadmap(planner, reduced, start, 1.0)
    rng = np.random.default_rng(seed)
    found = sum(roadmap.sample(rng) is not None for _ in range(draws))
    return {'policy': policy, 'spares': list(free), 'reserve': list(reserve),
            'found': found, 'draws': draws, 'rejected': dict(roadmap.rejected)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', required=True)
    parser.add_argument('--plan', type=Path, required=True)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--kill', required=True, help='AGENT@STEP')
    parser.add_argument('--requests', type=int, default=3)
    parser.add_argument('--draws', type=int, default=40)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    scenario = scenarios.load(args.scenario)
    plan = load_plan_file(args.plan, scenario.n_agents)
    agent, step = (int(v) for v in args.kill.split('@'))
    listener = Listener(scenario, args.seed)
    run_inprocess(scenario, plan, seed=args.seed, kills={agent: step}, max_steps=step + 2,
                  replanner=listener)
    rows = []
    for request in listener.heard[:args.requests]:
        for policy in POLICIES:
            row = {'requester': request.requester,
                   **sample(scenario, request, policy, args.draws, args.seed + 1)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps({
            'scenario': args.scenario, 'seed': args.seed, 'kill': args.kill,
            'requests': len(listener.heard), 'rows': rows}, indent=2) + '\n')


if __name__ == '__main__':
    main()
