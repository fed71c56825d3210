"""Tests of the ``plan`` and ``planning_benchmark`` tools and of the OMPL baseline's model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarm_msgs_py.types import LoadPose
from swarm_planner import plan_cli, planning_benchmark
from swarm_planner.cprm import make_planner
from swarm_planner.ompl_baseline import (from_ambient, rod_jacobian, rod_residuals, solve,
                                         to_ambient)
from swarm_planner.planner_node import load_plan_file
from swarm_planner_problems import scenario

SMALL = {
    'name': 'small', 'field': [[0.0, 2.8], [0.0, 2.0]],
    'platform': {'regular_polygon': {'sides': 6, 'radius': 0.25}, 'rod_length': 0.3},
    'agents': {'radius': 0.05},
    'obstacles': [{'type': 'cylinder', 'center': [1.2, 1.0], 'radius': 0.05, 'height': 0.08}],
    'start': {'position': [0.7, 1.0, 0.2], 'euler_deg': [0, 0, 0]},
    'goal': {'position': [1.9, 1.0, 0.2], 'euler_deg': [10, 0, 0]},
    'limits': {'max_tilt_deg': 12, 'cond_bound': 157.0, 'max_steps': 600},
}


@pytest.fixture()
def small(tmp_path: Path) -> Path:
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump(SMALL), encoding='utf-8')
    return path


def test_plan_writes_the_json_the_issue_names(small: Path, tmp_path: Path) -> None:
    out = tmp_path / 'plan.json'
    png = tmp_path / 'plan.png'
    status = plan_cli.main(['--scenario', str(small), '--seed', '1', '--json', str(out),
                            '--plot', str(png), '--time-limit', '40', '--no-progress'])
    doc = json.loads(out.read_text())
    assert status == 0 and doc['solved'] is True
    for key in ('waypoints', 'path', 'switches', 'roadmap', 'planning_s', 'reason'):
        assert key in doc
    assert doc['roadmap']['vertices'] >= 2 and doc['roadmap']['arcs'] >= 1
    assert len(doc['path'][0]) == 30 and len(doc['waypoints']) >= 2
    np.testing.assert_allclose(doc['path'][-1][12:], doc['waypoints'][-1]['c'][12:],
                               atol=1e-6)
    assert doc['checks']['collisions'] == 0 and doc['checks']['multi_agent_moves'] == 0
    assert png.stat().st_size > 10_000
    # The file is a plan that run_scenario --plan (the planner node) reads.
    plan = load_plan_file(out, 6)
    np.testing.assert_array_equal(plan.as_matrix(), [w['c'] for w in doc['waypoints']])


@pytest.mark.parametrize('argv, message', [
    (['--scenario', 'no-such-scenario'], 'unknown scenario'),
    (['--scenario', 'missing.yaml'], 'no such scenario file'),
])
def test_plan_rejects_bad_input_with_one_line(argv: list[str], message: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert plan_cli.main(argv + ['--no-progress']) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and '\n' not in err and 'Traceback' not in err


@pytest.mark.parametrize('argv', [['--scenario', 'fig5', '--time-limit', '0'],
                                  ['--scenario', 'fig5', '--plot', 'x.jpg'],
                                  ['--scenario', 'fig5', '--json', '/no/such/dir/x.json'],
                                  ['--scenario', 'fig5', '--inflation', '-0.01'],
                                  ['--scenario', 'fig5', '--batch', '0'],
                                  ['--scenario', 'fig5', '--k', '0'],
                                  ['--scenario', 'fig5', '--radius', '0'],
                                  ['--scenario', 'fig5', '--radius', 'nan']])
def test_plan_validates_options(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        plan_cli.main(argv)
    assert exc.value.code == 2


def test_benchmark_summary_and_table(small: Path, tmp_path: Path) -> None:
    out = tmp_path / 'bench.json'
    assert planning_benchmark.main(['--scenarios', str(small), '--planners', 'prm',
                                    '--seeds', '2', '--time-limit', '10', '--no-progress',
                                    '--batch', '3', '--k', '5', '--radius', 'inf', '--json',
                                    str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc['batch'] == 3 and all(r['batch'] == 3 for r in doc['runs'])
    assert doc['k'] == 5 and doc['radius'] is None     # None: no bound
    assert all(r['k'] == 5 and r['radius'] is None for r in doc['runs'])
    rows = {r['planner']: r for r in doc['summary']}
    assert set(rows) == {'prm'}
    assert rows['prm']['runs'] == 2 and rows['prm']['solved'] == sum(
        r['solved'] for r in doc['runs'])
    assert len(doc['runs']) == 2 and all('planning_s' in r for r in doc['runs'])
    # OMPL takes equality constraints only: fig4's eight agents are skipped, with the reason.
    skipped = planning_benchmark.run_one('fig4', 'ompl-prm', 0, 1.0)
    assert 'equality constraints' in skipped['skipped']
    rows = planning_benchmark.summarise(doc['runs'] + [skipped], 10.0)
    table = planning_benchmark.markdown(rows)
    assert table.count('\n') == 3 and '| small | prm |' in table and 'skipped' in table


def _record(planner: str, seed: int, multi: int, collisions: int = 0) -> dict:
    checks = {'carriers_not_six': 0, 'free_rod_violations': 0, 'collisions': collisions,
              'tilt_violations': 0, 'phi_violations': 0, 'multi_agent_moves': multi,
              'rod_error_m': 1e-12, 'rigidity_error_m': 1e-15, 'max_tilt_deg': 3.0,
              'max_phi': 40.0}
    return {'scenario': 'fig5', 'planner': planner, 'seed': seed, 'solved': True,
            'reason': '', 'planning_s': 2.0 + seed, 'cpu_s': 1.0 + seed, 'vertices': 17,
            'arcs': 5, 'path_length': 10.0, 'waypoints': 4, 'switches': 0, 'checks': checks}


def test_benchmark_counts_the_straight_lines_joint_moves_apart(tmp_path: Path) -> None:
    # The straight-line PRM moves every agent at once by design: not a violation there,
    # but one in Swarm-CPRM's individual-decision paths; collisions count for both.
    records = [_record('cprm', 0, 3), _record('prm', 0, 500), _record('prm', 1, 200, 1)]
    rows = {r['planner']: r for r in planning_benchmark.summarise(records, 10.0)}
    assert rows['cprm']['violations'] == 3 and rows['cprm']['multi_agent_moves'] == 3
    assert rows['prm']['violations'] == 1 and rows['prm']['multi_agent_moves'] == 700
    png = tmp_path / 'b.png'
    planning_benchmark.plot(records, png, 10.0, 'cpu')
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize('argv', [['--planners', 'astar'], ['--batch', '0'], ['--k', '0'],
                                  ['--radius', '-1']])
def test_benchmark_rejects_bad_options(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        planning_benchmark.main(argv)
    assert exc.value.code == 2


def test_ompl_constraint_jacobian_matches_finite_differences() -> None:
    planner = make_planner(scenario())
    s = planner.space.initial_state(LoadPose.from_euler([1.2, 1.1, 0.21], 0.4, 0.05, -0.08),
                                    np.deg2rad(30.0))
    x = to_ambient(s)
    b, L = planner.space.b, planner.space.L
    np.testing.assert_allclose(rod_residuals(b, L, x), 0.0, atol=1e-12)
    h = 1e-7
    numeric = np.array([(rod_residuals(b, L, x + h * e) - rod_residuals(b, L, x - h * e))
                        / (2 * h) for e in np.eye(18)]).T
    np.testing.assert_allclose(rod_jacobian(b, x), numeric, atol=1e-7)
    back = from_ambient(planner, x)
    np.testing.assert_allclose(back.nodes, s.nodes, atol=1e-12)
    np.testing.assert_allclose(back.agents, s.agents, atol=1e-12)


def test_ompl_solves_a_short_open_move_and_rechecks_it() -> None:
    sc = scenario()
    planner = make_planner(sc)
    sp = planner.space
    a = sp.initial_state(LoadPose.from_euler([1.2, 1.2, 0.2]), np.deg2rad(30.0))
    b = sp.initial_state(LoadPose.from_euler([1.23, 1.21, 0.2]), np.deg2rad(30.0))
    # OMPL's limit is wall time; it returns as soon as it has solved (~2 s CPU here), and a
    # loaded machine must not make that a failure (10 s did at load 16).
    r = solve(planner, sc.field, a, b, 'RRTConnect', time_limit=120.0, seed=1)
    assert r.solved, r.reason
    assert all(planner.violation(s) == '' for s in r.path)
    np.testing.assert_allclose(r.path[0].agents, a.agents, atol=1e-6)
