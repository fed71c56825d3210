"""Faults in the live system (issue 7): agents that die or go silent, a lossy network, repeats.

    .venv/bin/python bench/bench_faults.py kill --scenario fig4 --plan PLAN.json \
        --seeds 0-9 --kill 2@40 [--kill 5@80] [--json OUT]
    .venv/bin/python bench/bench_faults.py silence --scenario long6 --plan PLAN.json \
        --seed 1 --silence 2@50+200 --png OUT.png --json OUT.json
    .venv/bin/python bench/bench_faults.py drop --scenario long6 --plan PLAN.json --seed 1 \
        --drop 0.2 --png OUT.png --json OUT.json
    .venv/bin/python bench/bench_faults.py repeat --scenario short6 --plan PLAN.json \
        --seed 3 --repeats 5 --json OUT.json
    .venv/bin/python bench/bench_faults.py inprocess --scenario fig4 --plan PLAN.json \
        --seeds 0-9 [--kill 2@40 ...] [--max-steps N] \
        [--spare-policy keep|retire|retire_on_stall|reserve] [--spare-turns TURNS] \
        [--replan-time-limit STEPS] [--progress-every STEPS] [--json OUT]

Every run is a real ``run_scenario`` (sim, planner, one agent process each, a bag), one after
the other, in a ROS domain of its own; a plan file fixes the plan so that only the fault
differs between runs. ``--scenario`` takes a shipped name or a path (``tests/data/*.yaml``);
``--lock FILE`` holds ``flock FILE`` during each run, so that on a shared machine live runs
take turns run by run; each run records the machine's load average when it ended.
``--json`` is written after every run of ``kill``, ``repeat`` and ``inprocess`` (the runs so
far, ``complete: false``) and, with the summary, at the end (``complete: true``).

- ``kill``: per seed, a run with the kills; reports how often the load reaches the goal,
  the steps, the take-overs, the re-plans and how the deaths were detected. A run that left
  no report counts as a miss (``reason: 'run_failed'``, with the error): e.g. one longer than
  ``run_scenario``'s ``--timeout`` (600 s; a fig4 run with a death can take longer: pass
  ``--extra --timeout 3000``).
- ``silence``: the same seed without and with the silence; plots the silent agent's
  standard deviation sqrt(trace P / 2) over time (in the window from the estimates it did not
  share, which it records) and everybody's mean estimation error, both runs.
- ``drop``: the same seed lossless and with the losses; the estimation error of both.
- ``repeat``: the same seed several times: the outcome's spread (reached, steps, final error).
- ``inprocess``: ``kill`` without ROS (:func:`swarm_sim.inprocess.run_inprocess`, no kill:
  the fault-free run): the same cores and the same re-plan policy, no wall-clock deadline
  (a death is noticed at the next step, a re-plan arrives at once), one process; its
  outcome is bit for bit reproducible, on any machine: the re-plan searches' budget counts
  the local planner's time-steps (``--replan-time-limit``, default the planner node's,
  :data:`~swarm_planner.degraded.REPLAN_TIME_LIMIT`), not seconds (docs/RESULTS.md, faults,
  "Session 13").

A machine loaded by other work slows every run (the deadlines are wall clock: a loaded
machine may turn a slow message into a lost one); the figures in docs/RESULTS.md say where
they were measured.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from swarm_agent.faults import SPARE_TURNS
from swarm_msgs_py import convert, topics
from swarm_msgs_py.bag import BagReader
from swarm_msgs_py.types import STEP_PERIOD_NS
from swarm_planner.degraded import REPLAN_TIME_LIMIT, SPARE_POLICIES, SPARE_POLICY
from swarm_sim import scenarios
from swarm_sim.run_report import read_trace

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)


#: A lock file that every live run holds while it runs (``--lock``): on a shared machine, live
#: runs of different people then take turns run by run (their deadlines are wall clock).
LOCK: Path | None = None


def live_run(scenario: Path, plan: Path, seed: int, out: Path, *extra: str) -> dict[str, Any]:
    """Run ``run_scenario`` once; return its report (a run that did not reach is no error)."""
    domain = 151 + (os.getpid() + len(str(out))) % 80
    lock = ['flock', str(LOCK)] if LOCK is not None else []
    result = subprocess.run(
        [*lock, sys.executable, '-c', 'from swarm_sim.run_scenario import main; main()',
         '--scenario', str(scenario), '--seed', str(seed), '--plan', str(plan), '--out',
         str(out), '--domain-id', str(domain), *extra],
        capture_output=True, text=True, check=False)
    report_path = out / 'report.json'
    if not report_path.is_file():
        raise RuntimeError(f'run_scenario failed ({result.returncode}): '
                           f'{result.stderr.strip().splitlines()[-1:]}')
    return json.loads(report_path.read_text())


def seeds_from(text: str) -> list[int]:
    """Parse ``0-9`` or ``1,4,7``."""
    if '-' in text:
        a, b = text.split('-')
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(',')]


def error_per_step(out: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (steps, mean over agents of |x~_i - x_i| [mm]) from a run's bag."""
    with BagReader(out / 'bag') as bag:
        trace = read_trace(bag, n)
    errors = trace.errors()
    steps = np.array(sorted(errors))
    return steps, np.array([1e3 * np.nanmean(errors[k]) for k in steps])


def shared_sigma(out: Path, n: int, agent: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (steps, sqrt(trace P / 2) [mm]) of what ``agent`` shared, from the bag."""
    steps, sigma = [], []
    with BagReader(out / 'bag') as bag:
        for m in bag.messages([topics.estimate_topic(agent)]):
            e = convert.estimate_from_msg(bag.deserialize(m), n)
            steps.append(e.stamp_ns // STEP_PERIOD_NS)
            sigma.append(1e3 * np.sqrt(np.trace(e.covariance) / 2.0))
    order = np.argsort(steps)
    return np.array(steps)[order], np.array(sigma)[order]


def first_stalls(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return the first stall request of each set and round: step, set, round, requester."""
    seen: dict[tuple, dict[str, Any]] = {}
    for e in events:
        if e['event'] in ('stalled', 'spare_expired'):
            seen.setdefault((tuple(e['dead']), e['round']), {
                'step': e['step'], 'dead': e['dead'], 'round': e['round'],
                'why': e['event'], 'agent': e['agent']})
    return list(seen.values())


def checkpoint(args: argparse.Namespace, runs: list[dict[str, Any]]) -> None:
    """Write the runs so far to ``--json`` (``complete: false``): a stopped batch keeps them.

    The finished batch overwrites the file with its summary (``complete: true``).
    """
    if args.json:
        partial = {**args.header, 'complete': False, 'runs': runs}
        args.json.write_text(json.dumps(partial, indent=2, default=int) + '\n')


# --- the experiments -----------------------------------------------------------------------------

def kill(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Run each seed with the kills."""
    faults = [x for k in args.kill for x in ('--fault', f'kill:{k}')]
    runs = []
    for seed in seeds_from(args.seeds):
        try:
            r = live_run(args.scenario_path, args.plan, seed, work / f'kill-{seed}', *faults,
                         *args.extra)
        except RuntimeError as err:
            # No report (the run went past run_scenario's --timeout, say): the seed is a
            # miss with its reason, and the other seeds still run.
            runs.append({'seed': seed, 'reached': False, 'reason': 'run_failed',
                         'error': str(err), 'load_1min': os.getloadavg()[0]})
            print(json.dumps(runs[-1]), flush=True)
            checkpoint(args, runs)
            continue
        runs.append({'seed': seed, 'reached': r['reached'], 'reason': r['reason'],
                     'steps': r['steps'], 'takeovers': r['takeovers'],
                     'replans': r['replans'], 'agents_lost': r['agents_lost'],
                     'retired': r.get('retired', {}),
                     'replan_s': [d.get('planning_s') for d in r['replan_details']],
                     'replan_attempts': [
                         {k: d.get(k) for k in ('requester', 'status', 'planning_s', 'cpu_s',
                                                'waypoints', 'levelled', 'turned', 'retired',
                                                'reserve', 'error')
                          if k in d}
                         for d in r['replan_details']],
                     'final_load_error': r['final_load_error'], 'wall_s': r['wall_s'],
                     'load_1min': os.getloadavg()[0]})
        print(json.dumps(runs[-1]), flush=True)
        checkpoint(args, runs)
    reached = [r for r in runs if r['reached']]
    return {'kills': args.kill, 'runs': runs, 'reached': len(reached), 'of': len(runs),
            'steps_when_reached': [r['steps'] for r in reached],
            'load_fell': sum(r['reason'] == 'load_fell' for r in runs)}


def silence(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Run the same seed without and with the silence: the silent agent's sigma, the errors."""
    agent, rest = args.silence.split('@')
    agent, (start, length) = int(agent), map(int, rest.split('+'))
    n = scenarios.load(args.scenario_path).n_agents
    clean = live_run(args.scenario_path, args.plan, args.seed, work / 'clean', *args.extra)
    cut = live_run(args.scenario_path, args.plan, args.seed, work / 'silence', '--fault',
                   f'silence:{args.silence}', *args.extra)
    ks, sigma = shared_sigma(work / 'silence', n, agent)
    unshared = np.array(cut['agent_results'][str(agent)]['unshared_estimates'])
    uk = unshared[:, 0].astype(int)
    usigma = 1e3 * np.sqrt((unshared[:, 3] + unshared[:, 5]) / 2.0)
    ck, cerr = error_per_step(work / 'clean', n)
    sk, serr = error_per_step(work / 'silence', n)

    def mean_in(k: np.ndarray, v: np.ndarray, a: int, b: int) -> float | None:
        sel = (k >= a) & (k < b)
        return float(np.mean(v[sel])) if sel.any() else None

    end = start + length
    tail = (end + 50, end + 150)
    out = {
        'silence': args.silence, 'seed': args.seed,
        'clean': {k: clean[k] for k in ('reached', 'steps', 'mean_estimation_error_mm')},
        'silent': {k: cut[k] for k in ('reached', 'steps', 'mean_estimation_error_mm')},
        'sigma_mm': {'before': float(sigma[ks == start - 1][0]),
                     'end_of_silence': float(usigma[-1]),
                     'after_50_steps': mean_in(ks, sigma, end + 45, end + 55)},
        'sigma_growth_mm2_per_step': float(np.polyfit(uk, (usigma / 1e3) ** 2 * 1e6, 1)[0]),
        'sigma_growth_predicted_mm2_per_step': (1e3 * 0.001) ** 2,
        'error_mm': {
            'clean': {'before': mean_in(ck, cerr, start - 20, start),
                      'during': mean_in(ck, cerr, start, end),
                      f'steps {tail[0]}-{tail[1]}': mean_in(ck, cerr, *tail)},
            'silent': {'before': mean_in(sk, serr, start - 20, start),
                       'during': mean_in(sk, serr, start, end),
                       f'steps {tail[0]}-{tail[1]}': mean_in(sk, serr, *tail)}},
        'turns_held': {i: a.get('turns_held', 0) for i, a in cut['agent_results'].items()},
    }
    if args.png:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6), dpi=120, sharex=True)
        a1.plot(ks, sigma, '.', ms=2, label=f'agent {agent}: shared')
        a1.plot(uk, usigma, '.', ms=2, color='C3', label=f'agent {agent}: cut off (not shared)')
        a1.axvspan(start, end, color='0.9')
        a1.set_ylabel('sqrt(trace P / 2) [mm]')
        a1.set_title(f'silence of agent {agent}, steps {start}..{end - 1} (seed {args.seed})')
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        a2.plot(ck, cerr, lw=1, label='no fault')
        a2.plot(sk, serr, lw=1, label='with the silence')
        a2.axvspan(start, end, color='0.9')
        a2.set_xlabel('time-step k')
        a2.set_ylabel('mean |x~_i - x_i| [mm]')
        a2.legend(fontsize=8)
        a2.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.png)
        plt.close(fig)
    return out


def drop(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Run the same seed lossless and lossy: the estimation error of both."""
    n = scenarios.load(args.scenario_path).n_agents
    clean = live_run(args.scenario_path, args.plan, args.seed, work / 'lossless', *args.extra)
    lossy = live_run(args.scenario_path, args.plan, args.seed, work / 'lossy', '--fault',
                     f'drop:{args.drop}', *args.extra)
    agents = lossy['agent_results'].values()
    dropped = sum(a.get('estimates_dropped', 0) for a in agents)
    shared = sum(lossy['messages_per_topic'].get(topics.estimate_topic(i), 0)
                 for i in range(n))
    out = {'drop': args.drop, 'seed': args.seed}
    for name, r in (('lossless', clean), ('lossy', lossy)):
        out[name] = {k: r[k] for k in ('reached', 'steps', 'wall_s', 'mean_estimation_error_mm',
                                       'final_estimation_error_mm')}
    out['lossy'].update(estimates_dropped=dropped, estimates_shared=shared,
                        bearings_dropped=lossy['bearings_dropped'],
                        updates_skipped=sum(a['updates_skipped'] for a in agents),
                        peers_lost=sum(e['event'] == 'lost' for a in agents
                                       for e in a['events']))
    if args.png:
        fig, ax = plt.subplots(figsize=(7.5, 3.5), dpi=120)
        for name in ('lossless', 'lossy'):
            k, e = error_per_step(work / name, n)
            ax.plot(k, e, lw=1, label=f'{name} (mean {out[name]["mean_estimation_error_mm"]:.1f}'
                    ' mm)')
        ax.set_xlabel('time-step k')
        ax.set_ylabel('mean |x~_i - x_i| [mm]')
        ax.set_title(f'{args.drop:.0%} of estimates and bearings lost (seed {args.seed})')
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.png)
        plt.close(fig)
    return out


def repeat(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Run the same seed live several times: how much the outcome varies."""
    runs = []
    for r in range(args.repeats):
        rep = live_run(args.scenario_path, args.plan, args.seed, work / f'repeat-{r}',
                       *args.extra)
        runs.append({**{k: rep[k] for k in ('reached', 'steps', 'final_load_error',
                                            'mean_estimation_error_mm', 'wall_s')},
                     'load_1min': os.getloadavg()[0]})
        print(json.dumps(runs[-1]), flush=True)
        checkpoint(args, runs)
    steps = [r['steps'] for r in runs]
    return {'seed': args.seed, 'runs': runs, 'all_reached': all(r['reached'] for r in runs),
            'steps_min': min(steps), 'steps_max': max(steps),
            'identical': len({json.dumps({k: r[k] for k in ('steps', 'final_load_error',
                                                            'mean_estimation_error_mm')})
                              for r in runs}) == 1}


def inprocess(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Run each seed in-process, with the kills if any."""
    from swarm_planner.degraded import Replanner
    from swarm_planner.planner_node import load_plan_file
    from swarm_sim.inprocess import run_inprocess, StepView
    scenario = scenarios.load(args.scenario_path)
    plan = load_plan_file(args.plan, scenario.n_agents)
    kills = {int(a): int(k) for a, k in (text.split('@') for text in args.kill or [])}
    runs = []
    for seed in seeds_from(args.seeds):
        replanner = Replanner(scenario, seed, time_limit=args.replan_time_limit,
                              spare_policy=args.spare_policy)
        tic = time.monotonic()

        def progress(view: StepView, seed: int = seed) -> None:
            if view.k % args.progress_every == 0:
                print(f'seed {seed}: step {view.k}, the load {view.load_error:.2f} m from its '
                      f'goal, {len(replanner.records())} re-plan attempts, '
                      f'{time.monotonic() - tic:.0f} s', file=sys.stderr, flush=True)

        run = run_inprocess(scenario, plan, seed=seed, max_steps=args.max_steps, kills=kills,
                            replanner=replanner, spare_turns=args.spare_turns,
                            observe=progress)
        s = run.summary
        runs.append({'seed': seed, 'reached': s['reached'], 'reason': s['reason'],
                     'steps': s['steps'], 'final_load_error': s['final_load_error'],
                     'max_tilt_deg': s['max_tilt_deg'], 'blocked_steps': s['blocked_steps'],
                     'takeovers': s.get('takeovers'),
                     'load_fell': s.get('load_fell'), 'retired': s.get('retired'),
                     'replans': [{k: e.get(k) for k in ('step', 'dead', 'stalled', 'mode',
                                                        'requester', 'status', 'cpu_s',
                                                        'waypoints', 'margins', 'levelled',
                                                        'turned', 'retired', 'reserve', 'error',
                                                        'resumed', 'vertices', 'time_steps')
                                  if k in e} for e in run.events if e['event'] == 'replan'],
                     'stranded': [e for e in run.events if e['event'] == 'stranded'],
                     'recovered': [e for e in run.events if e['event'] == 'recovered'],
                     'stall_requests': sum(e['event'] == 'stalled' for e in run.events),
                     'stalls': first_stalls(run.events),
                     'spare_expired': [e for e in run.events
                                       if e['event'] == 'spare_expired'][:1],
                     'mean_estimation_error_mm': float(run.estimation_error_mm().mean()),
                     'wall_s': run.wall_s, 'load_1min': os.getloadavg()[0]})
        print(json.dumps(runs[-1], default=int), flush=True)
        checkpoint(args, runs)
    reached = [r for r in runs if r['reached']]
    return {'kills': args.kill or [], 'spare_policy': args.spare_policy,
            'spare_turns': args.spare_turns, 'replan_time_limit': args.replan_time_limit,
            'runs': runs,
            'reached': len(reached), 'of': len(runs),
            'steps_when_reached': [r['steps'] for r in reached],
            'load_fell': sum(r['reason'] == 'load_fell' for r in runs)}


def main() -> None:
    """Run one experiment and print (and optionally write) its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='what', required=True)
    for name in ('kill', 'silence', 'drop', 'repeat', 'inprocess'):
        p = sub.add_parser(name)
        p.add_argument('--scenario', required=True)
        p.add_argument('--plan', type=Path, required=True)
        p.add_argument('--json', type=Path, default=None)
        p.add_argument('--png', type=Path, default=None)
        p.add_argument('--lock', type=Path, default=None,
                       help='hold this lock file (flock) during each run')
        p.add_argument('--extra', nargs=argparse.REMAINDER, default=[],
                       help='further run_scenario options (last)')
        if name in ('kill', 'inprocess'):
            p.add_argument('--seeds', default='0-9')
            p.add_argument('--kill', action='append', required=name == 'kill',
                           help='AGENT@STEP')
        if name == 'inprocess':
            p.add_argument('--max-steps', type=int, default=None)
            p.add_argument('--spare-policy', choices=SPARE_POLICIES, default=SPARE_POLICY,
                           help='what a re-plan does with the spare agents (live runs: '
                           'run_scenario --spare-policy, after --extra)')
            p.add_argument('--spare-turns', type=int, default=SPARE_TURNS, metavar='TURNS',
                           help='turns a swarm reduced by a fault keeps its spares on its '
                           'plan before it asks to retire one (-1: never, only when it '
                           f'stalls; default {SPARE_TURNS})')
            p.add_argument('--progress-every', type=int, default=250, metavar='STEPS',
                           help='a progress line on stderr every STEPS time-steps')
            p.add_argument('--replan-time-limit', type=float, default=REPLAN_TIME_LIMIT,
                           metavar='STEPS', help='each re-plan search\'s budget '
                           '[local-planner time-steps]')
        else:
            p.add_argument('--seed', type=int, default=0)
        if name == 'silence':
            p.add_argument('--silence', default='2@50+200', help='AGENT@STEP+STEPS')
        if name == 'drop':
            p.add_argument('--drop', type=float, default=0.2)
        if name == 'repeat':
            p.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    if getattr(args, 'progress_every', 1) < 1:
        parser.error(f'--progress-every must be >= 1, got {args.progress_every}')
    if getattr(args, 'spare_turns', None) is not None:
        if args.spare_turns < -1:
            parser.error(f'--spare-turns must be >= 0, or -1 for never, got {args.spare_turns}')
        args.spare_turns = None if args.spare_turns == -1 else args.spare_turns
    global LOCK
    LOCK = args.lock
    args.scenario_path = scenarios.scenario_path(args.scenario).resolve()
    work = Path(tempfile.mkdtemp(prefix=f'bench_faults-{args.what}-'))
    args.header = {'experiment': args.what, 'scenario': str(args.scenario), 'work': str(work)}
    result = {**args.header, 'complete': True,
              **{'kill': kill, 'silence': silence, 'drop': drop, 'repeat': repeat,
                 'inprocess': inprocess}[args.what](args, work)}
    text = json.dumps(result, indent=2, default=int)
    print(text)
    if args.json:
        args.json.write_text(text + '\n')


if __name__ == '__main__':
    main()
