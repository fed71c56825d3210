"""Trace one in-process run: the truth step by step, against what the agents believe.

    .venv/bin/python bench/bench_trace.py --scenario fig4 --plan tests/data/fig4_plan.json \
        --seed 3 [--kill 2@40 ...] [--max-steps N] [--spare-policy POLICY] \
        [--series] [--json OUT]

A research harness (docs/RESULTS.md, faults, 1): ``bench_faults.py inprocess`` for one seed,
with every time-step looked at (:func:`swarm_sim.inprocess.run_inprocess`'s ``observe``,
which changes nothing of the run: the outcome is the one ``bench_faults.py`` gives). What it
measures, per time-step, of the truth (:class:`swarm_sim.faults.FaultWorld`) and of every
live agent's belief (:attr:`swarm_agent.core.AgentCore.belief`, its take-over's after a
death):

- ``carrying_wrong``: the share of (step, agent) pairs whose belief holds another set of
  carrying rods than the truth (at least one rod differs), and ``carrying_flags_wrong``, the
  mean number of rods it has wrong; ``carrying_changes``, the steps at which the true set
  changed;
- ``belief_node_error_mm``: the largest distance of a believed load node from the true one
  (p50, p90, max over every (step, agent));
- ``twist_deg``: each agent's side of its rod in the truth, the angle from its node's outward
  direction (seen from above) to the agent (the plans' way-points hold 20-45 deg, of either
  sign; 0 is straight outward, where the mechanism is singular): ``side_crossings`` (its
  sign changed from one step to the next) and those while the rod carried, the agent-steps
  beyond 60 deg, and those under 10 deg while carrying;
- ``tilt_deg``: the true load's tilt (max and p90), and ``free_slack_mm``, the true free rods'
  length beyond L (p10, p50).

The summary goes to stdout and ``--json``; ``--series`` adds the per-step values.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_planner.degraded import REPLAN_TIME_LIMIT, Replanner, SPARE_POLICIES, SPARE_POLICY
from swarm_planner.planner_node import load_plan_file
from swarm_sim import scenarios
from swarm_sim.inprocess import run_inprocess, StepView


def twist_deg(agents: np.ndarray, nodes: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Return each agent's signed angle [deg] from its node's outward direction, (N,).

    Positive: counter-clockwise seen from above (:func:`swarm_planner.local_planner.sides`).
    """
    out = nodes[:, :2] - centre[:2]
    off = agents - nodes[:, :2]
    cross = out[:, 0] * off[:, 1] - out[:, 1] * off[:, 0]
    return np.degrees(np.arctan2(cross, np.einsum('ij,ij->i', out, off)))


class Tracer:
    """The ``observe`` of one run: collects the per-step values."""

    def __init__(self, rod_length: float, progress_every: int) -> None:
        self.L = rod_length
        self.progress_every = progress_every
        self.started = time.monotonic()
        self.steps: list[dict[str, Any]] = []

    def __call__(self, view: StepView) -> None:
        world = view.world
        truth = world.configuration()
        carrying = world.carrying()
        pose = world.load_pose()
        live = list(world.live)
        wrong, flags, node_err = [], [], []
        minds = view.minds()
        for i in live:
            ids, core = minds[i]
            belief = core.belief
            held = np.asarray(belief.carrying, bool)
            differ = int(np.count_nonzero(held != carrying[list(ids)]))
            wrong.append(differ > 0)
            flags.append(differ)
            node_err.append(float(np.linalg.norm(belief.nodes - truth.nodes[list(ids)],
                                                 axis=1).max()))
        rods = truth.rod_lengths()
        free = [i for i in live if not carrying[i]]
        self.steps.append({
            'k': view.k,
            'load_error_m': view.load_error,
            'tilt_deg': float(np.degrees(np.arccos(np.clip(pose.rotation[2, 2], -1.0, 1.0)))),
            'carrying': carrying.astype(int).tolist(),
            'live': live,
            'twist_deg': twist_deg(truth.agents, truth.nodes, pose.position).round(2).tolist(),
            'carrying_wrong': int(sum(wrong)),
            'carrying_flags_wrong': int(sum(flags)),
            'belief_node_error_mm': [round(1e3 * e, 2) for e in node_err],
            'free_slack_mm': [round(1e3 * (rods[i] - self.L), 2) for i in free],
        })
        if view.k % self.progress_every == 0:
            print(f'step {view.k}: the load {view.load_error:.2f} m from its goal, '
                  f'{time.monotonic() - self.started:.0f} s', file=sys.stderr, flush=True)

    def summary(self) -> dict[str, Any]:
        """Return the run's figures (the module's docstring says what each is)."""
        s = self.steps
        pairs = sum(len(x['live']) for x in s)
        node_err = np.concatenate([x['belief_node_error_mm'] for x in s])
        slack = np.concatenate([x['free_slack_mm'] for x in s] + [np.zeros(0)])
        tilt = np.array([x['tilt_deg'] for x in s])
        crossings = carrying_crossings = beyond_60 = low_carrying = 0
        changes = 0
        for a, b in zip(s, s[1:]):
            changes += a['carrying'] != b['carrying']
            for i in set(a['live']) & set(b['live']):
                if np.sign(a['twist_deg'][i]) != np.sign(b['twist_deg'][i]):
                    crossings += 1
                    carrying_crossings += bool(a['carrying'][i] and b['carrying'][i])
        for x in s:
            for i in x['live']:
                t = abs(x['twist_deg'][i])
                beyond_60 += t > 60.0
                low_carrying += bool(x['carrying'][i]) and t < 10.0
        return {
            'steps': len(s),
            'carrying_wrong': round(sum(x['carrying_wrong'] for x in s) / max(pairs, 1), 4),
            'carrying_flags_wrong': round(sum(x['carrying_flags_wrong'] for x in s)
                                          / max(pairs, 1), 3),
            'carrying_changes': int(changes),
            'belief_node_error_mm': {'p50': float(np.percentile(node_err, 50)),
                                     'p90': float(np.percentile(node_err, 90)),
                                     'max': float(node_err.max())},
            'side_crossings': crossings, 'side_crossings_carrying': carrying_crossings,
            'twist_beyond_60_agent_steps': int(beyond_60),
            'twist_under_10_carrying_agent_steps': int(low_carrying),
            'tilt_deg': {'max': float(tilt.max()), 'p90': float(np.percentile(tilt, 90))},
            'free_slack_mm': ({'p10': float(np.percentile(slack, 10)),
                               'p50': float(np.percentile(slack, 50))} if slack.size else {}),
        }


def main() -> None:
    """Run one seed with the tracer; print (and optionally write) its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--scenario', required=True)
    parser.add_argument('--plan', type=Path, required=True)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--kill', action='append', default=[], help='AGENT@STEP')
    parser.add_argument('--max-steps', type=int, default=None)
    parser.add_argument('--spare-policy', choices=SPARE_POLICIES, default=SPARE_POLICY)
    parser.add_argument('--replan-time-limit', type=float, default=REPLAN_TIME_LIMIT,
                        metavar='STEPS')
    parser.add_argument('--progress-every', type=int, default=250, metavar='STEPS')
    parser.add_argument('--series', action='store_true', help='add the per-step values')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    if args.progress_every < 1:
        parser.error(f'--progress-every must be >= 1, got {args.progress_every}')
    try:
        kills = {int(a): int(k) for a, k in (text.split('@') for text in args.kill)}
    except ValueError:
        parser.error(f'--kill takes AGENT@STEP, got {args.kill}')
    scenario = scenarios.load(scenarios.scenario_path(args.scenario))
    plan = load_plan_file(args.plan, scenario.n_agents)
    tracer = Tracer(scenario.platform.rod_length, args.progress_every)
    replanner = Replanner(scenario, args.seed, time_limit=args.replan_time_limit,
                          spare_policy=args.spare_policy)
    run = run_inprocess(scenario, plan, seed=args.seed, max_steps=args.max_steps, kills=kills,
                        replanner=replanner, observe=tracer)
    result = {'scenario': str(args.scenario), 'seed': args.seed, 'kills': args.kill,
              'spare_policy': args.spare_policy,
              **{k: run.summary.get(k) for k in ('reached', 'reason', 'final_load_error')},
              'trace': tracer.summary()}
    if args.series:
        result['series'] = tracer.steps
    text = json.dumps(result, indent=2, default=int)
    print(text if not args.series else json.dumps({k: v for k, v in result.items()
                                                   if k != 'series'}, indent=2, default=int))
    if args.json:
        args.json.write_text(text + '\n')


if __name__ == '__main__':
    main()
