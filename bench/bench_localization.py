"""Time the Fig. 2 localization study: the default study and a large swarm.

Usage: ``.venv/bin/python bench/bench_localization.py [--seed 0] [--json PATH] [--quick]
[--studies default,large]``.

- ``default``: the default study (N = 10, 50 runs x 1500 steps, anchor, every estimator),
  its wall time and each estimator's own share of it (``filter_wall_s``).
- ``large``: N = 100, 10 runs x 1500 steps, our ``joint`` filter (9 peers each) beside the
  issue's baselines: ``paper`` (Sec. III, literal Eq. 4), the centralized EKF (198 states,
  9900 bearings a step) and dead reckoning.

OpenBLAS runs one thread unless ``OPENBLAS_NUM_THREADS`` says otherwise (recorded in the
JSON). The machine's load average is recorded beside each study (on a shared machine other jobs
inflate the wall times). Speeds are reported as time-steps per second of wall time (the whole
swarm of every run advanced by one step) and as agent-steps per second of an estimator's own
time (one agent's filter advanced by one step, summed over agents and runs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import sys
import time
from pathlib import Path

# One BLAS thread unless told otherwise (before numpy loads): the filters' matrices are small,
# and on the shared 2-core machine OpenBLAS's threads spin against the other jobs (an earlier
# large run took 1126 s wall and 607 s CPU with them, 375 s and 148 s with one).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from swarm_sim.localization_study import StudyConfig, run_study  # noqa: E402


def one(cfg: StudyConfig, label: str) -> dict:
    """Run one study; return its timing and its headline numbers."""
    load = os.getloadavg()[0]
    t, c = time.perf_counter(), time.process_time()
    result, _ = run_study(cfg, progress=False)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    load = max(load, os.getloadavg()[0])
    steps = cfg.steps
    agent_steps = cfg.runs * cfg.agents * cfg.steps
    rows = {result['variant']: result} | result['baselines']
    est = {name: {'filter_wall_s': r['filter_wall_s'], 'filter_cpu_s': r['filter_cpu_s'],
                  'agent_steps_per_s': agent_steps / max(r['filter_wall_s'], 1e-9),
                  'mean_error_mm': r['mean_error_mm'], 'diverged_runs': r['diverged_runs']}
           for name, r in rows.items()}
    out = {'label': label, 'agents': cfg.agents, 'runs': cfg.runs, 'steps': steps,
           'wall_s': wall, 'cpu_s': cpu, 'steps_per_s': steps / wall, 'estimators': est,
           'load_average_max': load}
    print(f"{label}: N={cfg.agents}, {cfg.runs} runs x {steps} steps: {wall:.1f} s wall "
          f"({steps / wall:.0f} steps/s), cpu {cpu:.1f} s, load average up to {load:.1f}")
    for name, e in est.items():
        last = e['mean_error_mm'].get('1000', e['mean_error_mm'][str(steps)])
        print(f"  {name:18s} {e['filter_wall_s']:7.1f} s wall {e['filter_cpu_s']:7.1f} s cpu "
              f"{e['agent_steps_per_s']:9.0f} agent-steps/s  error {last:7.1f} mm  diverged "
              f"{e['diverged_runs']}")
    return out


def main() -> int:
    """Run the benchmark; print a table, write the JSON."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--json', type=Path, default=Path('runs/bench_localization.json'))
    p.add_argument('--quick', action='store_true', help='a tenth of the steps (a smoke run)')
    p.add_argument('--studies', default='default,large',
                   help='which studies, comma-separated (default: default,large)')
    args = p.parse_args()
    studies = set(args.studies.split(','))
    if not studies or not studies <= {'default', 'large'}:
        p.error(f'--studies: default and/or large, got {args.studies!r}')
    scale = 10 if args.quick else 1
    machine = {'python': sys.version.split()[0], 'cpus': os.cpu_count(),
               'platform': host.platform(),
               'openblas_threads': os.environ.get('OPENBLAS_NUM_THREADS', 'default')}
    out = {'machine': machine, 'seed': args.seed}
    if 'default' in studies:
        out['default'] = one(StudyConfig(steps=1500 // scale, seed=args.seed), 'default')
    if 'large' in studies:
        out['large'] = one(StudyConfig(agents=100, runs=10, steps=1500 // scale, seed=args.seed,
                                       baselines=('paper', 'centralized', 'dead_reckoning')),
                           'large')
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + '\n', encoding='utf-8')
    print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
