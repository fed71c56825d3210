"""The road map's growth step and candidate edges: a sweep, one run per process.

Swarm-CPRM's road map adds ``batch`` way-points whenever no candidate path is left, so the
vertex count it reports has a floor of 2 + batch and moves in steps of ``batch``; with
``batch = 1`` the count is what a query needed. Its candidate edges join each way-point to
its ``k`` nearest within ``radius`` [m in C] (``--radius inf``: no bound). This runs one
(planner, batch, k, radius, seed) of :func:`swarm_planner.planning_benchmark.run_one` per
call (so that every run can be wrapped on a shared machine) and merges the records into one
JSON with a summary per (planner, batch, k, radius)::

    python bench/bench_planning_batch.py run --planner cprm --batch 1 --seed 0 --out DIR
    python bench/bench_planning_batch.py run --planner prm --batch 1 --k 20 --radius inf \
        --seed 0 --out DIR
    python bench/bench_planning_batch.py merge DIR --json docs/figures/planning_batch_fig5.json
    python bench/bench_planning_batch.py arcs --per-bin 30 --json arcs.json   # by arc length

Each record holds, beside the benchmark's own (solved, wall and CPU time, vertices, arcs,
way-points, path length, the path's checks), the commit, the load average before and after
the run and the time it started.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any, Sequence

import numpy as np

from swarm_planner.cprm import RoadmapConfig
from swarm_planner.planning_benchmark import run_one, summarise

ROOT = Path(__file__).resolve().parent.parent
#: The candidate edges of the records written before ``--k`` and ``--radius`` existed.
OLD_K, OLD_RADIUS = 10, 3.0
#: The code and data a run depends on (a colleague's edit elsewhere does not change it).
PLANNER_FILES = tuple(f'swarm_planner/swarm_planner/{m}.py' for m in (
    'collision', 'cspace', 'local_planner', 'cprm', 'inflation', 'planning_benchmark',
    'plan_cli')) + ('swarm_msgs_py', 'swarm_sim/swarm_sim/scenarios/fig5.yaml')


def commit() -> str:
    """Return HEAD (short), with "+dirty" if the planner code a run uses differs from it."""
    head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(['git', 'status', '--porcelain', '--', *PLANNER_FILES], cwd=ROOT,
                           check=True, capture_output=True, text=True).stdout.strip()
    return head + ('+dirty' if dirty else '')


def run(args: argparse.Namespace) -> int:
    """Run one (planner, batch, seed) and write its record to ``args.out``."""
    load0 = os.getloadavg()
    started = time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())
    rec = run_one(args.scenario, args.planner, args.seed, args.time_limit, args.clock,
                  batch=args.batch, k=args.k, radius=args.radius)
    rec.update(clock=args.clock, time_limit=args.time_limit, commit=commit(),
               started_utc=started, loadavg_before=list(load0),
               loadavg_after=list(os.getloadavg()))
    args.out.mkdir(parents=True, exist_ok=True)
    name = f'{args.scenario}_{args.planner}_b{args.batch}'
    if (args.k, args.radius) != (OLD_K, OLD_RADIUS):
        name += f'_k{args.k}_r{args.radius:g}'
    path = args.out / f'{name}_s{args.seed}.json'
    path.write_text(json.dumps(rec) + '\n', encoding='utf-8')
    print(f"{args.planner} batch {args.batch} k {args.k} radius {args.radius:g} seed "
          f"{args.seed}: solved {rec['solved']}, "
          f"{rec['vertices']} vertices, {rec['arcs']} arcs, {rec['cpu_s']:.1f} s CPU, "
          f"{rec['planning_s']:.1f} s wall")
    return 0


def setting(rec: dict[str, Any]) -> tuple[str, int, int, float]:
    """Return a record's (planner, batch, k, radius); radius inf where it was unbounded.

    Records written before the ``k`` and ``radius`` options ran at k = 10, radius = 3.0 m.
    """
    radius = rec.get('radius', OLD_RADIUS)
    return (rec['planner'], rec['batch'], rec.get('k', OLD_K),
            math.inf if radius is None else float(radius))


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summary(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return one row per (planner, batch, k, radius): success, medians over all and solved.

    Over all runs a failure counts its full time (it stopped on the limit or on a full road
    map); vertices, arcs and way-points are also given over the solved runs only.
    """
    rows = []
    for key in sorted({setting(r) for r in records}):
        planner, batch, k, radius = key
        runs = [r for r in records if setting(r) == key]
        ok = [r for r in runs if r['solved']]
        row: dict[str, Any] = {
            'planner': planner, 'batch': batch, 'k': k,
            'radius': radius if math.isfinite(radius) else None,
            'runs': len(runs), 'solved': len(ok), 'seeds': sorted(r['seed'] for r in runs),
            'seeds_failed': sorted(r['seed'] for r in runs if not r['solved']),
            'median_cpu_s': _median([r['cpu_s'] for r in runs]),
            'p90_cpu_s': float(np.percentile([r['cpu_s'] for r in runs], 90)),
            'p90_cpu_s_solved': (float(np.percentile([r['cpu_s'] for r in ok], 90))
                                 if ok else None),
            'median_wall_s': _median([r['planning_s'] for r in runs]),
            'median_vertices': _median([r['vertices'] for r in runs]),
            'median_arcs': _median([r['arcs'] for r in runs]),
            'median_cpu_s_solved': _median([r['cpu_s'] for r in ok]),
            'median_vertices_solved': _median([r['vertices'] for r in ok]),
            'min_vertices_solved': min((r['vertices'] for r in ok), default=None),
            'max_vertices_solved': max((r['vertices'] for r in ok), default=None),
            'median_arcs_solved': _median([r['arcs'] for r in ok]),
            'median_arcs_ok_solved': _median([r['arcs_ok'] for r in ok]),
            'median_waypoints': _median([r['waypoints'] for r in ok]),
            'median_path_length': _median([r['path_length'] for r in ok]),
            'violations': sum(c['carriers_not_six'] + c['free_rod_violations']
                              + c['collisions'] + c['tilt_violations'] + c['phi_violations']
                              + (0 if planner == 'prm' else c['multi_agent_moves'])
                              for c in (r['checks'] for r in ok)),
            'loadavg_1min': [min(r['loadavg_before'][0] for r in runs),
                             max(r['loadavg_after'][0] for r in runs)],
            'commits': sorted({r['commit'] for r in runs}),
        }
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """Return the summary as a Markdown table."""
    def f(v: float | None, fmt: str = '.1f') -> str:
        return '-' if v is None else format(v, fmt)

    lines = ['| planner | batch | k | radius [m] | solved | CPU median / p90 [s], all '
             '| CPU median, solved | wall median [s] | vertices, solved: median (range) '
             '| vertices, all | arcs tried / ok, solved | way-points | path length [m in C] |',
             '|' + ' --- |' * 13]
    for r in rows:
        radius = 'inf' if r['radius'] is None else f"{r['radius']:g}"
        lines.append(
            f"| {r['planner']} | {r['batch']} | {r['k']} | {radius} | "
            f"{r['solved']}/{r['runs']} | "
            f"{f(r['median_cpu_s'])} / {f(r['p90_cpu_s'])} | {f(r['median_cpu_s_solved'])} | "
            f"{f(r['median_wall_s'])} | {f(r['median_vertices_solved'], '.0f')} "
            f"({r['min_vertices_solved']}-{r['max_vertices_solved']}) | "
            f"{f(r['median_vertices'], '.0f')} | {f(r['median_arcs_solved'], '.0f')} / "
            f"{f(r['median_arcs_ok_solved'], '.0f')} | {f(r['median_waypoints'], '.0f')} | "
            f"{f(r['median_path_length'])} |")
    return '\n'.join(lines)


def merge(args: argparse.Namespace) -> int:
    """Merge the records of ``args.dir`` into one JSON; print the summary table."""
    records = [json.loads(p.read_text(encoding='utf-8'))
               for p in sorted(args.dir.glob('*.json'))]
    if not records:
        print(f'bench_planning_batch: no records in {args.dir}', file=sys.stderr)
        return 2
    records.sort(key=lambda r: (setting(r), r['seed']))
    rows = summary(records)
    print(markdown(rows))
    # The benchmark's own summary too (a failure counted at least at its limit), per
    # (batch, k, radius).
    bench_rows = []
    for batch, k, radius in sorted({setting(r)[1:] for r in records}):
        runs = [r for r in records if setting(r)[1:] == (batch, k, radius)]
        for row in summarise(runs, max(r['time_limit'] for r in runs)):
            bench_rows.append({'batch': batch, 'k': k,
                               'radius': radius if math.isfinite(radius) else None, **row})
    if args.json is not None:
        args.json.write_text(json.dumps({'summary': rows, 'benchmark_summary': bench_rows,
                                         'runs': records}, indent=1) + '\n',
                             encoding='utf-8')
    return 0


#: The arc-length bins [m in C] of ``arcs``.
ARC_BINS = (0.0, 1.5, 3.0, 4.5, 6.0, 9.0, 12.0)


def arcs(args: argparse.Namespace) -> int:
    """Connect random way-point pairs by both local planners; success against arc length.

    ``args.vertices`` way-points are sampled (sampler seed ``args.seed``) as the road map
    samples them; pairs (i, j) are drawn in a random order (seed ``args.seed + 1``) until
    every length bin (:data:`ARC_BINS`, the road map's distance in C) holds ``args.per_bin``
    arcs of each connector. Each arc is tried once, the crawl with its own seed.
    """
    from swarm_planner.cprm import make_planner, Roadmap
    from swarm_planner.plan_cli import load

    load0 = os.getloadavg()
    scenario = load(args.scenario)
    planner = make_planner(scenario)
    rm = Roadmap(planner, scenario.field)
    rm.grow(args.vertices, np.random.default_rng(args.seed))
    v = len(rm.vertices)
    pairs = [(i, j) for i in range(v) for j in range(v) if i != j]
    order = np.random.default_rng(args.seed + 1).permutation(len(pairs))
    out: list[dict[str, Any]] = []
    rows = []
    for connector in ('straight', 'crawl'):
        count = [0] * (len(ARC_BINS) - 1)
        for idx in order:
            i, j = pairs[idx]
            b = int(np.searchsorted(ARC_BINS, rm._d[i, j], side='right')) - 1
            if not 0 <= b < len(count) or count[b] >= args.per_bin:
                continue
            count[b] += 1
            t = time.process_time()
            arc = (planner.arc(rm.vertices[i], rm.vertices[j], np.random.default_rng(int(idx)))
                   if connector == 'crawl' else
                   planner.straight_arc(rm.vertices[i], rm.vertices[j]))
            out.append({'connector': connector, 'pair': [i, j], 'd': float(rm._d[i, j]),
                        'success': bool(arc.success), 'reason': arc.reason,
                        'rounds': int(arc.rounds), 'cpu_s': time.process_time() - t})
            if min(count) >= args.per_bin:
                break
        for lo, hi in zip(ARC_BINS[:-1], ARC_BINS[1:]):
            got = [r for r in out if r['connector'] == connector and lo <= r['d'] < hi]
            if not got:
                continue
            reasons: dict[str, int] = {}
            for r in got:
                if not r['success']:
                    reasons[r['reason']] = reasons.get(r['reason'], 0) + 1
            rows.append({'connector': connector, 'bin_m': [lo, hi], 'arcs': len(got),
                         'ok': sum(r['success'] for r in got),
                         'median_cpu_s': float(np.median([r['cpu_s'] for r in got])),
                         'max_rounds': max(r['rounds'] for r in got), 'failures': reasons})
            print(f"{connector} {lo:g}-{hi:g} m: {rows[-1]['ok']}/{len(got)} succeeded, "
                  f"CPU median {rows[-1]['median_cpu_s']:.3f} s, at most "
                  f"{rows[-1]['max_rounds']} rounds, failures {reasons}")
    if args.json is not None:
        args.json.write_text(json.dumps({
            'scenario': args.scenario, 'vertices': v, 'seed': args.seed,
            'per_bin': args.per_bin, 'max_steps': planner.limits.max_steps,
            'commit': commit(), 'loadavg_before': list(load0),
            'loadavg_after': list(os.getloadavg()), 'bins': rows, 'arcs': out},
            indent=1) + '\n', encoding='utf-8')
    return 0


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    one = sub.add_parser('run', help='one (planner, batch, k, radius, seed)')
    one.add_argument('--scenario', default='fig5')
    one.add_argument('--planner', choices=('cprm', 'prm'), required=True)
    one.add_argument('--batch', type=int, required=True)
    one.add_argument('--k', type=int, default=RoadmapConfig.k,
                     help='candidate edges per way-point (default %(default)s)')
    one.add_argument('--radius', type=float, default=RoadmapConfig.radius,
                     help='longest candidate edge [m in C]; inf: no bound '
                     '(default %(default)s)')
    one.add_argument('--seed', type=int, required=True)
    one.add_argument('--time-limit', type=float, default=60.0)
    one.add_argument('--clock', choices=('wall', 'cpu'), default='cpu')
    one.add_argument('--out', type=Path, required=True, help='directory of the records')
    both = sub.add_parser('merge', help='merge the records of a directory')
    both.add_argument('dir', type=Path)
    both.add_argument('--json', type=Path)
    pairs = sub.add_parser('arcs', help='arc success against arc length, both planners')
    pairs.add_argument('--scenario', default='fig5')
    pairs.add_argument('--vertices', type=int, default=80)
    pairs.add_argument('--seed', type=int, default=100)
    pairs.add_argument('--per-bin', type=int, default=30)
    pairs.add_argument('--json', type=Path)
    args = parser.parse_args(argv)
    if args.command == 'arcs' and (args.vertices < 2 or args.per_bin < 1):
        parser.error('--vertices must be at least 2 and --per-bin at least 1')
    if args.command == 'run' and (args.batch < 1 or args.k < 1 or not args.radius > 0.0
                                  or not args.time_limit > 0.0):
        parser.error('--batch and --k must be at least 1, --radius and --time-limit '
                     'positive')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run one record or merge them."""
    args = parse_args(argv)
    return {'run': run, 'merge': merge, 'arcs': arcs}[args.command](args)


if __name__ == '__main__':
    sys.exit(main())
