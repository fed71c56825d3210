"""``planning_benchmark``: Swarm-CPRM vs the straight-line PRM vs OMPL, side by side.

Usage::

    planning_benchmark --scenarios fig5 --seeds 20 --json bench.json --plot bench.png

For every scenario and seed it runs each planner once with the same time limit and records:
solved, wall-clock and CPU planning time, the road map's size (vertices, arcs / edges), the
path's length in C, the way-points and the hand-overs; every solved path is checked
configuration by configuration (:func:`swarm_planner.cprm.verify_path`, for OMPL the
re-check of :func:`swarm_planner.ompl_baseline.solve`). The summary per scenario and
planner: success rate, median and p90 planning time (over all runs, a failure counting its
full time, and over the solved ones), median road-map size and path length; it is printed as
a Markdown table and written to the JSON, with a PNG of the time distributions.

Planners: ``cprm`` (Swarm-CPRM, Algorithm 1), ``prm`` (the same road map connected by
straight lines, no crawling), ``ompl-prm`` and ``ompl-rrtconnect`` (OMPL's constrained
planning, six-agent scenarios only: OMPL takes equality constraints, and fig4's free rods are
inequalities).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np
from tqdm import tqdm

from swarm_msgs_py.scenario import ScenarioError
from .cprm import (goal_state, make_planner, plan_scenario, RoadmapConfig, start_state,
                   verify_path)
from .plan_cli import load

PLANNERS = ('cprm', 'prm', 'ompl-prm', 'ompl-rrtconnect')


def run_one(scenario_name: str, planner_name: str, seed: int, time_limit: float,
            clock: str = 'wall', ompl_time_limit: float | None = None,
            batch: int = RoadmapConfig.batch, k: int = RoadmapConfig.k,
            radius: float = RoadmapConfig.radius) -> dict[str, Any]:
    """Run one planner on one scenario with one seed; return its record.

    ``clock`` is what ``time_limit`` counts for Swarm-CPRM and the PRM ('wall' or 'cpu');
    OMPL's ``solve`` counts wall-clock time, given ``ompl_time_limit`` (default
    ``time_limit``). ``batch``, ``k`` and ``radius`` are the road map's growth step and
    candidate edges for Swarm-CPRM and the PRM (:class:`~swarm_planner.cprm.RoadmapConfig`;
    OMPL grows and connects its own); the record holds them (``radius`` None if unbounded).
    """
    scenario = load(scenario_name)
    planner = make_planner(scenario)
    rec: dict[str, Any] = {'scenario': scenario.name, 'planner': planner_name, 'seed': seed}
    if planner_name.startswith('ompl'):
        if scenario.n_agents != 6 or scenario.start_agents is not None:
            rec.update(skipped='OMPL takes equality constraints only (six carrying rods, no '
                       'pick-up)')
            return rec
        from .ompl_baseline import solve
        which = 'PRM' if planner_name == 'ompl-prm' else 'RRTConnect'
        r = solve(planner, scenario.field, start_state(planner, scenario),
                  goal_state(planner, scenario), which,
                  time_limit if ompl_time_limit is None else ompl_time_limit, seed)
        rec.update(solved=r.solved, reason=r.reason, planning_s=r.planning_s, cpu_s=r.cpu_s,
                   vertices=r.vertices, arcs=r.edges, path_length=r.length,
                   configurations=len(r.path))
        return rec
    connector = 'crawl' if planner_name == 'cprm' else 'straight'
    result, _ = plan_scenario(scenario, np.random.default_rng(seed), connector,
                              RoadmapConfig(time_limit=time_limit, clock=clock,
                                            batch=batch, k=k, radius=radius),
                              planner=planner)
    rec.update(batch=batch, k=k, radius=radius if np.isfinite(radius) else None,
               solved=result.solved, reason=result.reason,
               planning_s=result.planning_s, cpu_s=result.cpu_s, vertices=result.vertices,
               arcs=result.arcs_tried, arcs_ok=result.arcs_ok, path_length=result.length,
               waypoints=len(result.waypoints), switches=result.switches,
               configurations=len(result.path))
    if result.solved:
        rec['checks'] = verify_path(planner, result.path, result.pickup_steps)
    return rec


def summarise(records: list[dict[str, Any]], time_limit: float) -> list[dict[str, Any]]:
    """Return one summary row per (scenario, planner)."""
    rows = []
    keys = sorted({(r['scenario'], r['planner']) for r in records},
                  key=lambda k: (k[0], PLANNERS.index(k[1])))
    for scen, name in keys:
        runs = [r for r in records if r['scenario'] == scen and r['planner'] == name]
        done = [r for r in runs if 'skipped' not in r]
        if not done:
            rows.append({'scenario': scen, 'planner': name, 'runs': 0,
                         'skipped': runs[0]['skipped']})
            continue
        ok = [r for r in done if r['solved']]
        t_all = np.array([r['planning_s'] if r['solved']
                          else max(r['planning_s'], time_limit) for r in done])
        row: dict[str, Any] = {
            'scenario': scen, 'planner': name, 'runs': len(done), 'solved': len(ok),
            'success_rate': len(ok) / len(done),
            'median_s': float(np.median(t_all)), 'p90_s': float(np.percentile(t_all, 90)),
            'median_cpu_s': float(np.median([r['cpu_s'] for r in done])),
            'median_vertices': float(np.median([r['vertices'] for r in done])),
            'median_arcs': float(np.median([r['arcs'] for r in done])),
        }
        if ok:
            row.update(
                median_s_solved=float(np.median([r['planning_s'] for r in ok])),
                p90_s_solved=float(np.percentile([r['planning_s'] for r in ok], 90)),
                median_vertices_solved=float(np.median([r['vertices'] for r in ok])),
                median_path_length=float(np.median([r['path_length'] for r in ok])))
            if 'waypoints' in ok[0]:
                wp = [r['waypoints'] for r in ok]
                row.update(waypoints_median=float(np.median(wp)), waypoints_min=int(min(wp)),
                           waypoints_max=int(max(wp)),
                           switches_median=float(np.median([r['switches'] for r in ok])),
                           switches_min=int(min(r['switches'] for r in ok)))
            checks = [r['checks'] for r in ok if 'checks' in r]
            if checks:
                # The straight-line PRM moves every agent at once by design: its moves of
                # several agents are counted apart, not as violations.
                together = name == 'prm'
                row['violations'] = int(sum(c['carriers_not_six'] + c['free_rod_violations']
                                            + c['collisions'] + c['tilt_violations']
                                            + c['phi_violations']
                                            + (0 if together else c['multi_agent_moves'])
                                            for c in checks))
                row['multi_agent_moves'] = int(sum(c['multi_agent_moves'] for c in checks))
                row['max_rod_error_m'] = max(c['rod_error_m'] for c in checks)
                row['max_rigidity_error_m'] = max(c['rigidity_error_m'] for c in checks)
                row['max_tilt_deg'] = max(c['max_tilt_deg'] for c in checks)
                row['max_phi'] = max(c['max_phi'] for c in checks)
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """Return the summary as a Markdown table."""
    head = ('| scenario | planner | solved | median s (p90) | median s solved | CPU s '
            '| vertices | arcs | way-points | switches | path length [m in C] |')
    lines = [head, '|' + ' --- |' * 11]
    for r in rows:
        if 'skipped' in r:
            lines.append(f"| {r['scenario']} | {r['planner']} | skipped: {r['skipped']} "
                         '| | | | | | | | |')
            continue
        wp = (f"{r['waypoints_median']:.0f} ({r['waypoints_min']}-{r['waypoints_max']})"
              if 'waypoints_median' in r else '-')
        sw = f"{r['switches_median']:.0f} (min {r['switches_min']})" \
            if 'switches_median' in r else '-'
        solved_s = f"{r['median_s_solved']:.1f}" if 'median_s_solved' in r else '-'
        length = f"{r['median_path_length']:.1f}" if 'median_path_length' in r else '-'
        lines.append(f"| {r['scenario']} | {r['planner']} | {r['solved']}/{r['runs']} | "
                     f"{r['median_s']:.1f} ({r['p90_s']:.1f}) | {solved_s} | "
                     f"{r['median_cpu_s']:.1f} | {r['median_vertices']:.0f} | "
                     f"{r['median_arcs']:.0f} | {wp} | {sw} | {length} |")
    return '\n'.join(lines)


def plot(records: list[dict[str, Any]], out: Path, time_limit: float, clock: str = 'wall',
         ompl_time_limit: float | None = None) -> None:
    """Write the planning-time distributions per scenario and planner, wall and CPU (PNG).

    One row per scenario: wall-clock time on the left, CPU time on the right; green runs
    solved, red not; the dashed line is the limit on the clock it counts (``clock`` for
    Swarm-CPRM and the PRM, wall-clock for OMPL).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    scenarios = sorted({r['scenario'] for r in records})
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(10, 3.8 * len(scenarios)),
                             squeeze=False)
    ompl_limit = time_limit if ompl_time_limit is None else ompl_time_limit
    for row, scen in zip(axes, scenarios):
        names = [p for p in PLANNERS if any(r['planner'] == p and r['scenario'] == scen
                                            and 'skipped' not in r for r in records)]
        labels = []
        for k, name in enumerate(names):
            runs = [r for r in records if r['scenario'] == scen and r['planner'] == name
                    and 'skipped' not in r]
            solved = [r['solved'] for r in runs]
            colours = ['tab:green' if s else 'tab:red' for s in solved]
            x = k + np.random.default_rng(k).uniform(-0.15, 0.15, len(runs))
            for ax, key, which in ((row[0], 'planning_s', 'wall'), (row[1], 'cpu_s', 'cpu')):
                ax.scatter(x, [r[key] for r in runs], c=colours, s=14)
                limit = ompl_limit if name.startswith('ompl') else time_limit
                counted = 'wall' if name.startswith('ompl') else clock
                if counted == which:
                    ax.plot([k - 0.3, k + 0.3], [limit] * 2, 'k--', lw=0.7)
            labels.append(f'{name}\n{sum(solved)}/{len(runs)} solved')
        for ax, what in ((row[0], 'wall-clock'), (row[1], 'CPU')):
            ax.set_xticks(range(len(names)), labels, fontsize=8)
            ax.set_ylabel(f'{what} planning time [s]')
            ax.set_ylim(bottom=0.0)
            ax.set_title(f'{scen}: {what} time (green solved, red not; dashed: the limit)',
                         fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='planning_benchmark',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', default='fig5',
                        help='comma-separated scenario names or paths (default fig5)')
    parser.add_argument('--planners', default=','.join(PLANNERS),
                        help=f'comma-separated, of {", ".join(PLANNERS)} (default all)')
    parser.add_argument('--seeds', type=int, default=20, help='seeds per planner (default 20)')
    parser.add_argument('--baseline-seeds', type=int, default=None,
                        help='seeds for prm and the OMPL planners (default --seeds)')
    parser.add_argument('--seed', type=int, default=0, help='first seed (default 0)')
    parser.add_argument('--time-limit', type=float, default=60.0,
                        help='per run [s] (default 60)')
    parser.add_argument('--clock', choices=('wall', 'cpu'), default='wall',
                        help="what --time-limit counts for cprm and prm (default wall)")
    parser.add_argument('--batch', type=int, default=RoadmapConfig.batch,
                        help='way-points the road map of cprm and prm adds each time no '
                        f'candidate path is left (default {RoadmapConfig.batch})')
    parser.add_argument('--k', type=int, default=RoadmapConfig.k,
                        help=f'candidate edges per way-point (default {RoadmapConfig.k})')
    parser.add_argument('--radius', type=float, default=RoadmapConfig.radius,
                        help='longest candidate edge [m in C]; inf for no bound (default '
                        f'{RoadmapConfig.radius:g}; docs/RESULTS.md, the connection radius)')
    parser.add_argument('--ompl-time-limit', type=float, default=None,
                        help='wall-clock limit for the OMPL planners [s] (default '
                        '--time-limit)')
    parser.add_argument('--json', type=Path, help='write the records and summary here')
    parser.add_argument('--plot', type=Path, help='write the time distributions here (PNG)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    args.planner_list = [p.strip() for p in args.planners.split(',') if p.strip()]
    unknown = [p for p in args.planner_list if p not in PLANNERS]
    if unknown or not args.planner_list:
        parser.error(f'--planners: unknown {unknown} (choose from {", ".join(PLANNERS)})')
    args.scenario_list = [s.strip() for s in args.scenarios.split(',') if s.strip()]
    if not args.scenario_list:
        parser.error('--scenarios: give at least one')
    if args.seeds < 1 or (args.baseline_seeds is not None and args.baseline_seeds < 1):
        parser.error('--seeds and --baseline-seeds must be at least 1')
    if not args.time_limit > 0.0:
        parser.error('--time-limit must be positive')
    try:
        RoadmapConfig(batch=args.batch, k=args.k, radius=args.radius)
    except ValueError as err:
        parser.error(f'--{err}')   # the message starts with the field's name
    if args.ompl_time_limit is not None and not args.ompl_time_limit > 0.0:
        parser.error('--ompl-time-limit must be positive')
    for name in ('json', 'plot'):
        path = getattr(args, name)
        if path is not None and not path.parent.exists():
            parser.error(f'--{name}: directory {path.parent} does not exist')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; return the exit status (0, or 2 on bad input)."""
    args = parse_args(argv)
    try:
        for name in args.scenario_list:
            load(name)
    except ScenarioError as exc:
        print(f'planning_benchmark: error: {exc}', file=sys.stderr)
        return 2
    base = args.seeds if args.baseline_seeds is None else args.baseline_seeds
    jobs = [(scen, name, args.seed + k) for scen in args.scenario_list
            for name in args.planner_list
            for k in range(args.seeds if name == 'cprm' else base)]
    records = []
    for scen, name, seed in tqdm(jobs, disable=args.no_progress, desc='runs'):
        records.append(run_one(scen, name, seed, args.time_limit, args.clock,
                               args.ompl_time_limit, args.batch, args.k, args.radius))
    rows = summarise(records, args.time_limit)
    print(markdown(rows))
    if args.json is not None:
        args.json.write_text(json.dumps({'time_limit': args.time_limit, 'clock': args.clock,
                                         'batch': args.batch, 'k': args.k,
                                         'radius': args.radius if np.isfinite(args.radius)
                                         else None,
                                         'ompl_time_limit': args.ompl_time_limit,
                                         'summary': rows, 'runs': records}, indent=1)
                             + '\n', encoding='utf-8')
    if args.plot is not None:
        plot(records, args.plot, args.time_limit, args.clock, args.ompl_time_limit)
    return 0


if __name__ == '__main__':
    sys.exit(main())
