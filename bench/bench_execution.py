"""Plan execution under noise, in-process: how often the swarm carries the load to the goal.

    .venv/bin/python bench/bench_execution.py --scenario fig5 --plan PLAN.json --seeds 0-9 \
        [--estimators paper_sqrt,joint] [--max-steps 1500] [--json OUT]

For every seed and estimator, one :func:`swarm_sim.inprocess.run_inprocess` run from the same
plan (the live system's cores and protocol without ROS; a live run of the same seed is the
same run bit for bit, tests/integration/test_live.py): reached or not, the steps, the switches,
the steps the sim blocked (by reason) and the agents' estimation error (mean over agents of
|x~_i - x_i|; mean and maximum over the run). The seed draws the noise and the turn order;
the plan is fixed, so only the execution differs.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bench_faults import seeds_from   # the same --seeds syntax (bench/ is on sys.path)
from swarm_agent.core import DEFAULT_ESTIMATOR, ESTIMATORS
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess


def main() -> None:
    """Run the seeds and print (and optionally write) the outcome."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--scenario', default='fig5')
    parser.add_argument('--plan', type=Path, required=True, help='a plan --json file')
    parser.add_argument('--seeds', type=seeds_from, default=seeds_from('0-9'))
    parser.add_argument('--estimators', default=DEFAULT_ESTIMATOR,
                        help=f'comma-separated, of {", ".join(ESTIMATORS)}')
    parser.add_argument('--max-steps', type=int, default=None)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    estimators = args.estimators.split(',')
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown:
        parser.error(f'--estimators: unknown {", ".join(unknown)}')
    scenario = scenarios.load(args.scenario)
    plan = load_plan_file(args.plan, scenario.n_agents)
    runs = []
    tic = time.perf_counter()
    for estimator in estimators:
        for seed in tqdm(args.seeds, desc=estimator, unit='run'):
            run = run_inprocess(scenario, plan, seed=seed, max_steps=args.max_steps,
                                estimator=estimator)
            error = run.estimation_error_mm()
            runs.append({'estimator': estimator, 'seed': seed, **{
                k: run.summary[k] for k in ('reached', 'steps', 'switches', 'blocked_steps')},
                'mean_estimation_error_mm': float(error.mean()),
                'max_estimation_error_mm': float(error.max()),
                # A stall's re-plan (the default spare policy retires a spare then).
                'replans': [{k: e.get(k) for k in ('requester', 'stalled', 'status', 'retired')}
                            for e in run.events if e['event'] == 'replan'],
                'retired': sorted(map(int, run.summary.get('retired', {}))),
                'wall_s': run.wall_s})
            tqdm.write(json.dumps(runs[-1]))
    summary = {}
    for estimator in estimators:
        mine = [r for r in runs if r['estimator'] == estimator]
        reached = [r for r in mine if r['reached']]
        summary[estimator] = {
            'reached': len(reached), 'runs': len(mine),
            'median_steps_reached': float(np.median([r['steps'] for r in reached]))
            if reached else None,
            'mean_estimation_error_mm_reached': float(np.mean(
                [r['mean_estimation_error_mm'] for r in reached])) if reached else None,
        }
    result = {'scenario': scenario.name, 'plan': str(args.plan),
              'waypoints': len(plan.configurations), 'seeds': args.seeds,
              'limits': {'inflation': scenario.limits.inflation,
                         'agent_inflation': scenario.limits.agent_inflation},
              'summary': summary, 'runs': runs, 'wall_s': time.perf_counter() - tic,
              'cpus': os.cpu_count(), 'load_average_end': os.getloadavg()}
    print(json.dumps(summary, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + '\n')


if __name__ == '__main__':
    main()
