"""Commits of the live system run alternately on the same short run: CPU and latency.

    .venv/bin/python bench/bench_live_ab.py REV [REV ...] [--repeats 3] [--steps 200] \
        [--scenario fig5] [--plan tests/data/fig5_plan.json] [--lock FILE] \
        [--json OUT]

Each REV (a commit, ``WORKTREE`` for the working tree as it is, or the path of a tree) is
checked out into a temporary git worktree (a path is used as it is); its packages are put first
on ``PYTHONPATH``, so that ``run_scenario`` and every node it starts run that commit's code
with this machine's environment. The revisions take turns (A, B, A, B, ...), so that a change
in the machine's load hits them alike. Every run is the same run (``--plan``, seed 0,
``--steps``) and must end in the same place, which the script checks (the final load error, to
the last bit). Reported per run: the sim's stepping wall time (``sim_wall_s``: step 0 to the
end, without start-up), the CPU time of ``run_scenario`` and every process it started (user +
sys, start-up included), the turn latency the sim measured (p50, p99, and the first turn of a
step against the later ones) and the load average after the run. The medians per revision are
printed as a table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('swarm_msgs_py', 'swarm_planner', 'swarm_agent', 'swarm_sim')


def checkout(rev: str, where: Path) -> Path:
    """Return a tree of ``rev``: a new worktree under ``where``, the working tree, or a folder."""
    if rev == 'WORKTREE':
        return ROOT
    if Path(rev).is_dir():
        return Path(rev).resolve()
    tree = where / f'rev-{rev}'
    subprocess.run(['git', '-C', str(ROOT), 'worktree', 'add', '--detach', str(tree), rev],
                   check=True, capture_output=True)
    return tree


def children_cpu_s() -> float:
    """User + sys CPU time of every reaped child so far [s]."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(tree: Path, args: argparse.Namespace, out: Path, domain: int) -> dict:
    """One live run of ``tree``'s code; its figures."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(tree / p) for p in PACKAGES] + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    lock = ['flock', str(args.lock)] if args.lock is not None else []
    before = children_cpu_s()
    done = subprocess.run([*lock, sys.executable, '-c',
                           'from swarm_sim.run_scenario import main; main()',
                           '--scenario', args.scenario, '--seed', '0', '--plan', str(args.plan),
                           '--max-steps', str(args.steps), '--out', str(out),
                           '--domain-id', str(domain)],
                          capture_output=True, text=True, env=env, cwd=str(tree))
    cpu = children_cpu_s() - before
    if done.returncode not in (0, 1):   # 1: ended without reaching the goal (the step limit)
        raise SystemExit(f'run_scenario of {tree} failed ({done.returncode}):\n{done.stderr}')
    report = json.loads((out / 'report.json').read_text())
    lat = report['turn_latency_ms']
    return {'steps': report['steps'], 'sim_wall_s': round(report['sim_wall_s'], 2),
            'cpu_s_all_processes': round(cpu, 1),
            'turn_latency_ms': {'p50': round(lat['p50'], 2), 'p99': round(lat['p99'], 2),
                                'first_of_step_p50': round(lat['first_of_step']['p50'], 2),
                                'later_in_step_p50': round(lat['later_in_step']['p50'], 2)},
            'final_load_error_m': report['final_load_error'],
            'load_1min_after': round(os.getloadavg()[0], 1)}


def main() -> None:
    """Run the revisions alternately and print (and optionally write) the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('revs', nargs='+', help='commits, or WORKTREE for the working tree')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--steps', type=int, default=200)
    parser.add_argument('--scenario', default='fig5')
    parser.add_argument('--plan', type=Path, default=ROOT / 'tests/data/fig5_plan.json')
    parser.add_argument('--lock', type=Path, default=None,
                        help='hold this lock file (flock) during each run')
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    if args.repeats < 1 or args.steps < 1:
        parser.error('--repeats and --steps must be >= 1')
    args.plan = args.plan.resolve()
    work = Path(tempfile.mkdtemp(prefix='bench_live_ab-'))
    trees = {rev: checkout(rev, work) for rev in args.revs}
    runs = []
    try:
        for r in range(args.repeats):
            for k, (rev, tree) in enumerate(trees.items()):
                run = {'rev': rev, 'repeat': r + 1,
                       **run_once(tree, args, work / f'{k}-{r}', 150 + os.getpid() % 50)}
                runs.append(run)
                print(json.dumps(run), flush=True)
    finally:
        for rev, tree in trees.items():
            if tree.parent == work:   # made here
                subprocess.run(['git', '-C', str(ROOT), 'worktree', 'remove', '--force',
                                str(tree)], check=False, capture_output=True)
    ends = {run['final_load_error_m'] for run in runs}
    if len(ends) != 1:
        print(f'WARNING: the runs ended in {len(ends)} different places: {sorted(ends)}')
    print(f"\n{'rev':>12} {'stepping s':>11} {'CPU s':>7} {'lat p50':>8} {'p99':>7} "
          f"{'first':>7} {'later':>7}")
    summary = {}
    for rev in trees:
        mine = [run for run in runs if run['rev'] == rev]

        def med(get):
            return round(statistics.median(get(run) for run in mine), 2)
        summary[rev] = {'sim_wall_s': med(lambda x: x['sim_wall_s']),
                        'cpu_s_all_processes': med(lambda x: x['cpu_s_all_processes']),
                        **{f'latency_{k}_ms': med(lambda x, k=k: x['turn_latency_ms'][k])
                           for k in ('p50', 'p99', 'first_of_step_p50', 'later_in_step_p50')}}
        s = summary[rev]
        print(f"{rev:>12} {s['sim_wall_s']:>11} {s['cpu_s_all_processes']:>7} "
              f"{s['latency_p50_ms']:>8} {s['latency_p99_ms']:>7} "
              f"{s['latency_first_of_step_p50_ms']:>7} {s['latency_later_in_step_p50_ms']:>7}")
    if args.json is not None:
        args.json.write_text(json.dumps({'args': sys.argv[1:], 'runs': runs,
                                         'medians': summary, 'same_end': len(ends) == 1},
                                        indent=1) + '\n')


if __name__ == '__main__':
    main()
