"""``paper_figures``: the paper's Fig. 2-6 by one command, our numbers beside the paper's.

Usage::

    paper_figures --out runs/figures                 # all five, a few minutes
    paper_figures --out runs/figures --only fig2,fig5 --seed 1

Each figure is made by the project's own tool with the paper's settings, run as its own
process and printed before it starts, so any one can be rerun alone:

- Fig. 2, cooperative localization (Sec. III): ``localization_study`` (N = 10, 50 runs x
  1500 steps, our filter with every baseline);
- Fig. 3, the load's heading and position error (Sec. VI-A): ``heading_study`` (10,000
  configurations, the paper's 8 mm agent error);
- Fig. 4, 5, 6, the plans (Sec. V, VII): ``plan --scenario figN`` (Swarm-CPRM, its budget
  counted in CPU time so that a busy machine does not cut it short), each path checked
  configuration by configuration.

Every tool writes its JSON and PNG into ``--out``; from the JSONs this writes
``summary.md`` there, the table printed at the end: each quantity the paper reports, the
paper's value (from its text and captions) and ours. ``--quick`` shrinks the two studies (5
runs, 1000 samples) for a smoke test; its numbers are not the paper's experiment.
docs/RESULTS.md explains every row and where ours differ.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import subprocess
import sys
import time
from typing import Any, Callable, Sequence

#: A row of the summary: (quantity, the paper's value, ours).
Row = tuple[str, str, str]


@dataclass(frozen=True)
class Figure:
    """One of the paper's figures: the tool that makes it and how its JSON reads."""

    name: str
    title: str
    #: The executable that makes it (an entry point; run here as ``python -m module``).
    executable: str
    module: str
    #: (output folder, seed, quick) -> the executable's arguments.
    arguments: Callable[[Path, int, bool], list[str]]
    #: The tool's JSON document -> the summary's rows.
    rows: Callable[[dict[str, Any]], list[Row]]


def _study(name: str, quick_args: list[str]) -> Callable[[Path, int, bool], list[str]]:
    def arguments(out: Path, seed: int, quick: bool) -> list[str]:
        return ['--seed', str(seed), '--json', str(out / f'{name}.json'),
                '--plot', str(out / f'{name}.png'), *(quick_args if quick else [])]
    return arguments


def _plan(scenario: str) -> Callable[[Path, int, bool], list[str]]:
    def arguments(out: Path, seed: int, quick: bool) -> list[str]:
        return ['--scenario', scenario, '--seed', str(seed), '--clock', 'cpu',
                '--no-progress', '--json', str(out / f'{scenario}.json'),
                '--plot', str(out / f'{scenario}.png')]
    return arguments


def _mm(value: float) -> str:
    return f'{value:.1f} mm'


def fig2_rows(doc: dict[str, Any]) -> list[Row]:
    """Fig. 2: the mean error at step 1000, ours and the paper's own scheme."""
    base = doc['baselines']
    step = str(doc['paper_fig2']['step'])
    paper = f"{doc['paper_fig2']['mean_error_mm']:g} mm"
    rows = [(f'mean estimation error at step {step}, our filter (`joint`)', paper,
             _mm(doc['mean_error_mm'][step]))]
    for key, label in (('paper', "Sec. III's filter as printed (`paper`)"),
                       ('paper_sqrt', "Sec. III's filter, Eq. 4 with square roots")):
        if key in base:
            rows.append((f'the same, {label}', paper, _mm(base[key]['mean_error_mm'][step])))
    if 'centralized' in base:
        rows.append(('the same, one centralized EKF over all agents', '-',
                     _mm(base['centralized']['mean_error_mm'][step])))
    rows.append(('runs above 50 mm at the last step, our filter', '"converges properly"',
                 f"{doc['diverged_runs']} of {doc['runs']}"))
    return rows


def fig3_rows(doc: dict[str, Any]) -> list[Row]:
    """Fig. 3: the load's mean heading and position error."""
    paper = doc['paper']
    suffix = f" ({doc['agent_error']['mean_mm']:g} mm agent errors)"
    return [(f'mean heading error of the load{suffix}',
             f"{paper['heading_error_deg_mean']:g} deg",
             f"{doc['heading_error_deg']['mean']:.2f} deg"),
            (f'mean position error of the load{suffix}',
             f"{paper['position_error_mm_mean']:g} mm", _mm(doc['position_error_mm']['mean']))]


def _plan_rows(doc: dict[str, Any], paper_solution: str) -> list[Row]:
    if not doc['solved']:
        return [('solved', paper_solution, f"no: {doc['reason']}")]
    checks = doc['checks']
    violations = sum(checks[k] for k in ('carriers_not_six', 'free_rod_violations',
                                         'collisions', 'tilt_violations', 'phi_violations',
                                         'multi_agent_moves'))
    return [('solved', paper_solution,
             f"yes, {doc['cpu_s']:.0f} s of CPU, {doc['roadmap']['vertices']} road-map vertices"),
            ('way-points (start and goal included)', '-', str(doc['n_waypoints'])),
            ('constraint violations on the path (every configuration checked)', '-',
             f"{violations} of {checks['configurations']} configurations"),
            ('largest tilt of the load', '-', f"{checks['max_tilt_deg']:.1f} deg")]


def fig4_rows(doc: dict[str, Any]) -> list[Row]:
    """Fig. 4: eight agents, exactly six carry, hand-overs."""
    rows = _plan_rows(doc, 'a solution (frames)')
    if doc['solved']:
        six = doc['checks']['carriers_not_six'] == 0
        rows.insert(1, ('exactly six agents carry at every step', 'yes',
                        'yes' if six else f"no ({doc['checks']['carriers_not_six']} steps)"))
        rows.insert(2, ('hand-overs (an agent withdraws, another attaches)',
                        'at least one (k = 100)', str(doc['switches'])))
    return rows


def fig5_rows(doc: dict[str, Any]) -> list[Row]:
    """Fig. 5: six agents, a hovering sphere, 4 way-points in the paper."""
    rows = _plan_rows(doc, 'a solution')
    if doc['solved']:
        rows[1] = (rows[1][0], '4', rows[1][2])
        rows[3] = (rows[3][0], 'up to 12 deg', rows[3][2])
    return rows


def fig6_rows(doc: dict[str, Any]) -> list[Row]:
    """Fig. 6: the swarm picks the load up and carries it through clutter."""
    rows = _plan_rows(doc, 'a solution (frames)')
    if doc['solved']:
        rows.insert(1, ('pick-up: steps before the load is taken', '-',
                        str(doc['pickup_steps'])))
    return rows


FIGURES = {f.name: f for f in (
    Figure('fig2', 'Fig. 2: cooperative localization, N = 10 (Sec. III)',
           'localization_study', 'swarm_sim.localization_study',
           _study('fig2', ['--runs', '5', '--steps', '1000']), fig2_rows),
    Figure('fig3', "Fig. 3: the load's heading and position error (Sec. VI-A)",
           'heading_study', 'swarm_sim.heading_study', _study('fig3', ['--samples', '1000']),
           fig3_rows),
    Figure('fig4', 'Fig. 4: eight agents, 15 ground obstacles, hand-overs (Sec. VII)',
           'plan', 'swarm_planner.plan_cli', _plan('fig4'), fig4_rows),
    Figure('fig5', 'Fig. 5: six agents, 20 ground obstacles and a hovering sphere (Sec. VII)',
           'plan', 'swarm_planner.plan_cli', _plan('fig5'), fig5_rows),
    Figure('fig6', 'Fig. 6: the swarm picks a load up and carries it (Sec. VII)',
           'plan', 'swarm_planner.plan_cli', _plan('fig6'), fig6_rows),
)}


def summary_markdown(results: Sequence[tuple[Figure, dict[str, Any] | None, str]], seed: int,
                     quick: bool) -> str:
    """Return the summary table: per figure, the paper's values beside ours.

    ``results`` holds (figure, its JSON document or None if it made none, its command line).
    """
    lines = [f"# The paper's figures, reproduced (seed {seed})", '']
    if quick:
        lines += ["`--quick`: small studies (5 runs, 1000 samples), not the paper's "
                  'experiment.', '']
    lines += ['| figure | quantity | paper | ours |', '| --- | --- | --- | --- |']
    for figure, doc, _ in results:
        rows = figure.rows(doc) if doc is not None else [('(no result)', '-', 'failed')]
        for quantity, paper, ours in rows:
            lines.append(f'| {figure.name} | {quantity} | {paper} | {ours} |')
    lines.append('')
    lines += ['Commands:', '']
    lines += [f'- {figure.name}: `{command}`' for figure, _, command in results]
    return '\n'.join(lines) + '\n'


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='paper_figures', description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, required=True,
                        help='folder for the JSONs, PNGs and summary.md (created)')
    parser.add_argument('--only', default=','.join(FIGURES),
                        help=f"comma-separated figures (default all: {','.join(FIGURES)})")
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--quick', action='store_true',
                        help='small studies (5 runs, 1000 samples): a smoke test, not the '
                             "paper's experiment")
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.only.split(',') if n.strip()]
    unknown = [n for n in names if n not in FIGURES]
    if unknown or not names:
        parser.error(f"--only: unknown figure(s) {', '.join(unknown) or '(none given)'}; "
                     f"choose from {', '.join(FIGURES)}")
    args.figures = [FIGURES[n] for n in dict.fromkeys(names)]
    if args.seed < 0:
        parser.error('--seed must be >= 0')
    if args.out.exists() and not args.out.is_dir():
        parser.error(f'--out: {args.out} exists and is not a folder')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Make the figures; return 0 if every tool ran, 1 if one failed or a plan was not found."""
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results, status = [], 0
    for i, figure in enumerate(args.figures, 1):
        arguments = figure.arguments(args.out, args.seed, args.quick)
        shown = ' '.join([figure.executable, *arguments])
        print(f'[{i}/{len(args.figures)}] {figure.title}\n    {shown}', flush=True)
        json_path = args.out / f'{figure.name}.json'
        json_path.unlink(missing_ok=True)   # never summarise an earlier run's result
        tic = time.perf_counter()
        done = subprocess.run([sys.executable, '-m', figure.module, *arguments])
        doc = json.loads(json_path.read_text()) if json_path.is_file() else None
        # plan exits 1 when it finds no solution: a result, reported in the table.
        if done.returncode != 0 or doc is None:
            status = 1
        print(f'    exit {done.returncode}, {time.perf_counter() - tic:.0f} s', flush=True)
        results.append((figure, doc, shown))
    table = summary_markdown(results, args.seed, args.quick)
    (args.out / 'summary.md').write_text(table, encoding='utf-8')
    print('\n' + table + f'\nWritten to {args.out}/ (summary.md, the JSONs and PNGs).')
    return status


if __name__ == '__main__':
    sys.exit(main())
