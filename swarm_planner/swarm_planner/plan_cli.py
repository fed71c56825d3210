"""``plan``: plan one scenario offline with Swarm-CPRM (Fig. 4-6) and write JSON, PNG, GIF.

Usage::

    plan --scenario fig5 --seed 0 --json fig5.json --plot fig5.png --animation fig5.gif

prints a summary and writes to the JSON: ``solved``, ``reason`` (when it failed),
``waypoints`` (the way-point configurations, Eq. 5 vectors, with their carrying sets),
``path`` (every configuration), ``switches`` (load hand-overs), ``events``, ``roadmap``
(vertices, arcs), ``planning_s`` and ``cpu_s``, and ``checks`` (every configuration of the
path checked: rods, rigidity, collisions, tilt, Phi; :func:`swarm_planner.cprm.verify_path`).
The PNG is the paper-style frame sequence (isometric above, overhead below); the animation an
overhead GIF (or MP4 if the name ends in .mp4 and ffmpeg is installed).

A scenario is a shipped name (``fig4``, ``fig5``, ``fig6``: data files of swarm_sim, found
without importing it) or a path to a YAML file of the :mod:`swarm_msgs_py.scenario` schema.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path
import sys
import time
from typing import Any, Sequence

import numpy as np
from tqdm import tqdm

from swarm_msgs_py.scenario import load_scenario, ScenarioError
from swarm_msgs_py.types import Scenario
from .cprm import (CONNECTORS, make_planner, plan_scenario, PlanResult, RoadmapConfig,
                   verify_path)
from .cspace import CState


def scenario_file(name_or_path: str) -> Path:
    """Resolve a shipped scenario's name (swarm_sim's data) or a YAML path to a file.

    Raises
    ------
    ScenarioError
        If neither exists.
    """
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or candidate.parent != Path('.'):
        if not candidate.is_file():
            raise ScenarioError(f'{candidate}: no such scenario file')
        return candidate
    spec = importlib.util.find_spec('swarm_sim')
    if spec is not None and spec.submodule_search_locations:
        for root in spec.submodule_search_locations:
            # The package directory, or (run from the repository) its project directory.
            for folder in (Path(root) / 'scenarios', Path(root) / 'swarm_sim' / 'scenarios'):
                shipped = folder / f'{name_or_path}.yaml'
                if shipped.is_file():
                    return shipped
    raise ScenarioError(f'unknown scenario {name_or_path!r} (give fig4, fig5, fig6 or a path '
                        'to a .yaml file)')


def load(name_or_path: str) -> Scenario:
    """Load a scenario by name or path (see :func:`scenario_file`)."""
    return load_scenario(scenario_file(name_or_path))


def state_json(s: CState) -> dict[str, Any]:
    """Return a configuration as JSON: Eq. 5's vector c, the load pose, the carrying set."""
    return {'c': [round(float(v), 9) for v in s.c],
            'position': [round(float(v), 9) for v in s.position],
            'rotation': [[round(float(v), 12) for v in row] for row in s.rotation],
            'carrying': [int(i) for i in np.flatnonzero(s.carrying)]}


def result_json(scenario: Scenario, seed: int, result: PlanResult, checks: dict[str, Any],
                connector: str) -> dict[str, Any]:
    """Return the ``plan`` JSON document."""
    return {
        'scenario': scenario.name, 'seed': seed, 'connector': connector,
        'solved': result.solved, 'reason': result.reason,
        'n_agents': scenario.n_agents,
        'waypoints': [state_json(w) for w in result.waypoints],
        'n_waypoints': len(result.waypoints),
        'path': [[round(float(v), 7) for v in s.c] for s in result.path],
        'path_carrying': [[int(i) for i in np.flatnonzero(s.carrying)] for s in result.path],
        'pickup_steps': result.pickup_steps,
        'switches': result.switches,
        'events': [{'index': e.index, 'kind': e.kind, 'agent': e.agent}
                   for e in result.events if e.kind != 'crawl'],
        'crawl_steps': sum(1 for e in result.events if e.kind == 'crawl'),
        'roadmap': {'vertices': result.vertices, 'arcs': result.arcs_tried,
                    'arcs_ok': result.arcs_ok, 'candidate_edges': result.candidate_edges},
        'path_length_c': result.length,
        'planning_s': result.planning_s, 'cpu_s': result.cpu_s,
        'checks': checks,
    }


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='plan', description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', required=True, help='fig4, fig5, fig6 or a YAML path')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--json', type=Path, help='write the result here')
    parser.add_argument('--plot', type=Path, help='write the frame sequence (PNG) here')
    parser.add_argument('--animation', type=Path, help='write an animation (GIF/MP4) here')
    parser.add_argument('--time-limit', type=float, default=120.0,
                        help='planning budget [s] (default 120)')
    parser.add_argument('--clock', choices=('wall', 'cpu'), default='wall',
                        help='what --time-limit counts: wall-clock or CPU time (default wall)')
    parser.add_argument('--batch', type=int, default=RoadmapConfig.batch,
                        help='way-points the road map adds each time no candidate path is '
                        f'left (default {RoadmapConfig.batch})')
    parser.add_argument('--k', type=int, default=RoadmapConfig.k,
                        help=f'candidate edges per way-point (default {RoadmapConfig.k})')
    parser.add_argument('--radius', type=float, default=RoadmapConfig.radius,
                        help='longest candidate edge [m in C]; inf for no bound (default '
                        f'{RoadmapConfig.radius:g}; docs/RESULTS.md, the connection radius)')
    parser.add_argument('--connector', choices=CONNECTORS, default='crawl',
                        help="'crawl' (Swarm-CPRM) or 'straight' (the PRM baseline)")
    parser.add_argument('--frames', type=int, default=6, help='frames in the PNG (default 6)')
    parser.add_argument('--inflation', type=float, default=0.0, metavar='M',
                        help="inflate the obstacles, move the walls in and keep the agents "
                             "apart by M metres (default 0: the paper's problem; a plan for "
                             "run_scenario --plan keeps the scenario's limits.inflation, as "
                             "the planner node does)")
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    if not args.time_limit > 0.0:
        parser.error('--time-limit must be positive')
    try:
        args.roadmap = RoadmapConfig(time_limit=args.time_limit, clock=args.clock,
                                     batch=args.batch, k=args.k, radius=args.radius)
    except ValueError as err:
        parser.error(f'--{err}')   # the message starts with the field's name
    if args.frames < 1:
        parser.error('--frames must be at least 1')
    if not args.inflation >= 0.0:
        parser.error('--inflation must be >= 0')
    for name in ('json', 'plot', 'animation'):
        path = getattr(args, name)
        if path is not None and not path.parent.exists():
            parser.error(f'--{name}: directory {path.parent} does not exist')
    if args.plot is not None and args.plot.suffix.lower() != '.png':
        parser.error('--plot must end in .png')
    if args.animation is not None and args.animation.suffix.lower() not in ('.gif', '.mp4'):
        parser.error('--animation must end in .gif or .mp4')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``plan``; return the exit status (0 solved, 1 not solved, 2 bad input)."""
    args = parse_args(argv)
    try:
        scenario = load(args.scenario)
    except ScenarioError as exc:
        print(f'plan: error: {exc}', file=sys.stderr)
        return 2
    planner = make_planner(scenario, inflation=args.inflation)
    config = args.roadmap
    t0 = time.perf_counter()
    with tqdm(total=round(args.time_limit), unit='s', disable=args.no_progress,
              desc=f'{scenario.name} seed {args.seed}', leave=False) as bar:
        def progress(vertices: int, arcs: int) -> None:
            bar.n = min(round(time.perf_counter() - t0), bar.total)
            bar.set_postfix(vertices=vertices, arcs=arcs, refresh=False)
            bar.refresh()

        result, _ = plan_scenario(scenario, np.random.default_rng(args.seed), args.connector,
                                  config, planner=planner, progress=progress)
    checks = verify_path(planner, result.path, result.pickup_steps) if result.solved else {}
    doc = result_json(scenario, args.seed, result, checks, args.connector)
    doc['inflation'] = args.inflation
    doc.update(batch=args.batch, k=args.k,
               radius=args.radius if np.isfinite(args.radius) else None)   # None: no bound
    status = 'solved' if result.solved else f'not solved: {result.reason}'
    print(f'{scenario.name} (seed {args.seed}, {args.connector}): {status}; '
          f'{len(result.waypoints)} way-points, {len(result.path)} configurations, '
          f'{result.switches} switches; road map {result.vertices} vertices, '
          f'{result.arcs_tried} arcs ({result.arcs_ok} ok); {result.planning_s:.1f} s '
          f'({result.cpu_s:.1f} s CPU)')
    if checks:
        print('checks: ' + ', '.join(f'{k} {v:.3g}' if isinstance(v, float) else f'{k} {v}'
                                     for k, v in checks.items()))
    if args.json is not None:
        args.json.write_text(json.dumps(doc) + '\n', encoding='utf-8')
    if args.plot is not None or args.animation is not None:
        from .figures import animate, frame_indices, plot_frames
        title = (f'{scenario.name} (seed {args.seed}): {status}, {len(result.waypoints)} '
                 f'way-points, {result.switches} switches; solid rods carry, dashed are free')
        carrying = [s.carrying for s in result.path]
        waypoints = [w.position for w in result.waypoints]
        if args.plot is not None:
            plot_frames(args.plot, scenario, result.path, carrying,
                        frame_indices(len(result.path), args.frames), title, waypoints)
        if args.animation is not None and result.path:
            animate(args.animation, scenario, result.path, carrying, waypoints=waypoints)
    return 0 if result.solved else 1


if __name__ == '__main__':
    sys.exit(main())
