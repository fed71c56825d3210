"""paper_figures: the summary table read from the tools' JSON, a real run, bad input."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

from swarm_sim import paper_figures

FIGURES = Path(__file__).resolve().parents[2] / 'docs' / 'figures'


def rows_of(table: str, figure: str) -> dict[str, tuple[str, str]]:
    out = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip('|').split('|')]
        if len(cells) == 4 and cells[0] == figure:
            out[cells[1]] = (cells[2], cells[3])
    return out


def test_the_study_rows_quote_the_paper_and_our_json():
    fig2 = json.loads((FIGURES / 'fig2_localization.json').read_text())
    fig3 = json.loads((FIGURES / 'fig3_heading_study.json').read_text())
    table = paper_figures.summary_markdown(
        [(paper_figures.FIGURES['fig2'], fig2, 'localization_study ...'),
         (paper_figures.FIGURES['fig3'], fig3, 'heading_study ...')], seed=0, quick=False)
    rows = rows_of(table, 'fig2')
    paper, ours = rows['mean estimation error at step 1000, our filter (`joint`)']
    assert paper == '8 mm' and ours == f"{fig2['mean_error_mm']['1000']:.1f} mm"
    paper, ours = rows["the same, Sec. III's filter as printed (`paper`)"]
    assert ours == f"{fig2['baselines']['paper']['mean_error_mm']['1000']:.1f} mm"
    assert rows['runs above 50 mm at the last step, our filter'][1] == \
        f"{fig2['diverged_runs']} of {fig2['runs']}"
    rows = rows_of(table, 'fig3')
    assert rows['mean heading error of the load (8 mm agent errors)'] == (
        '0.14 deg', f"{fig3['heading_error_deg']['mean']:.2f} deg")
    assert rows['mean position error of the load (8 mm agent errors)'][0] == '1.4 mm'
    assert '--quick' not in table and 'localization_study ...' in table


def plan_doc(scenario: str) -> dict:
    """A plan JSON's summary fields, from the committed plans' checks."""
    plans = json.loads((FIGURES / 'plan_checks.json').read_text())['plans']
    return next(p for p in plans if p['scenario'] == scenario and p['seed'] == 0)


def test_the_plan_rows_count_the_checked_configurations():
    fig4, fig5 = plan_doc('fig4'), plan_doc('fig5')
    table = paper_figures.summary_markdown(
        [(paper_figures.FIGURES['fig4'], fig4, 'plan ...'),
         (paper_figures.FIGURES['fig5'], fig5, 'plan ...')], seed=0, quick=False)
    rows = rows_of(table, 'fig4')
    assert rows['exactly six agents carry at every step'] == ('yes', 'yes')
    assert rows['hand-overs (an agent withdraws, another attaches)'][1] == str(fig4['switches'])
    violations = rows['constraint violations on the path (every configuration checked)'][1]
    assert violations == f"0 of {fig4['checks']['configurations']} configurations"
    rows = rows_of(table, 'fig5')
    assert rows['way-points (start and goal included)'] == ('4', str(fig5['n_waypoints']))
    assert rows['largest tilt of the load'][0] == 'up to 12 deg'


def test_a_plan_that_failed_or_a_tool_that_wrote_nothing_is_said_so():
    failed = {'solved': False, 'reason': 'time limit'}
    table = paper_figures.summary_markdown(
        [(paper_figures.FIGURES['fig4'], failed, 'plan ...'),
         (paper_figures.FIGURES['fig6'], None, 'plan ...')], seed=3, quick=True)
    assert rows_of(table, 'fig4') == {'solved': ('a solution (frames)', 'no: time limit')}
    assert rows_of(table, 'fig6') == {'(no result)': ('-', 'failed')}
    assert '(seed 3)' in table and '`--quick`' in table


def test_a_quick_run_writes_the_json_the_png_and_the_summary(tmp_path):
    out = tmp_path / 'figs'
    done = subprocess.run([sys.executable, '-m', 'swarm_sim.paper_figures', '--out', str(out),
                           '--only', 'fig3', '--quick'], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / 'fig3.png').stat().st_size > 0
    doc = json.loads((out / 'fig3.json').read_text())
    assert doc['samples'] == 1000
    summary = (out / 'summary.md').read_text()
    assert summary in done.stdout
    assert rows_of(summary, 'fig3')['mean heading error of the load (8 mm agent errors)'][1] \
        == f"{doc['heading_error_deg']['mean']:.2f} deg"
    assert f'heading_study --seed 0 --json {out}/fig3.json' in summary


@pytest.mark.parametrize('argv, message', [
    (['--only', 'fig7'], 'unknown figure(s) fig7'),
    (['--only', ','], 'unknown figure(s) (none given)'),
    (['--seed', '-1'], '--seed must be >= 0'),
])
def test_bad_options_are_refused(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        paper_figures.parse_args(['--out', str(tmp_path), *argv])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_an_out_path_that_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / 'f').write_text('')
    with pytest.raises(SystemExit):
        paper_figures.parse_args(['--out', str(tmp_path / 'f')])
    assert 'is not a folder' in capsys.readouterr().err
