"""Bad parameters and files (issue 7): one line on stderr and a non-zero exit, at start-up.

``run_scenario`` checks everything before it starts a process (and before it creates its
output folder); ``validate`` and ``replay`` refuse a malformed or truncated bag. Run
in-process: none of these gets as far as ROS.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rclpy.serialization import serialize_message
from std_msgs.msg import UInt64

from swarm_msgs_py.bag import BagWriter
from swarm_msgs_py.scenario import load_scenario, ScenarioError
from swarm_sim import replay, run_scenario, validate
from swarm_sim.startup import check_start

DATA = Path(__file__).resolve().parent.parent / 'data'


def scenario_file(tmp_path: Path, name: str, **changes: object) -> Path:
    """Write a copy of short6.yaml with top-level keys replaced."""
    doc = yaml.safe_load((DATA / 'short6.yaml').read_text())
    doc.update(changes, name=name)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def one_line_exit(capsys: pytest.CaptureFixture, call, *argv: str) -> str:
    """Call a CLI's main(argv); return its single stderr line, having checked the exit."""
    with pytest.raises(SystemExit) as info:
        call(list(argv))
    assert info.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize('case, argv, message', [
    ('unknown scenario', ['--scenario', 'no_such_scenario'],
     "run_scenario: unknown scenario 'no_such_scenario'"),
    ('missing file', ['--scenario', 'nowhere/x.yaml'], 'run_scenario: nowhere/x.yaml: no such'),
    ('negative seed', ['--seed', '-1'], 'run_scenario: --seed must be >= 0, got -1'),
    ('negative step limit', ['--max-steps', '-3'], 'run_scenario: --max-steps must be >= 0'),
    ('negative fault step', ['--fault', 'kill:1@-5'], 'run_scenario: --fault '),
    ('bad fault', ['--fault', 'explode:1'], 'run_scenario: --fault '),
    ('bad drop', ['--fault', 'drop:1.5'], 'run_scenario: --fault drop:1.5: the drop'),
    ('bad deadline', ['--liveness-timeout', '0'], 'run_scenario: --liveness-timeout must be'),
    ('deadlines', ['--liveness-timeout', '9', '--turn-timeout', '3'],
     'run_scenario: --liveness-timeout must be below --turn-timeout'),
    ('bad spare turns', ['--spare-turns', '-2'],
     'run_scenario: --spare-turns must be >= 0, or -1 for never, got -2'),
    ('bad option', ['--no-such-option'], 'run_scenario: unrecognized arguments'),
])
def test_run_scenario_refuses_bad_options_in_one_line(capsys, tmp_path, case, argv, message):
    out = tmp_path / 'out'
    line = one_line_exit(capsys, run_scenario.main, *argv, '--out', str(out))
    assert line.startswith(message), (case, line)
    assert not out.exists()


def test_run_scenario_refuses_bad_scenarios_before_anything_starts(capsys, tmp_path):
    short6 = str(DATA / 'short6.yaml')
    five = scenario_file(tmp_path, 'five', platform={'regular_polygon': {'sides': 5,
                                                                         'radius': 0.25},
                                                     'rod_length': 0.3})
    overlap = scenario_file(tmp_path, 'overlap', obstacles=[
        {'type': 'cylinder', 'center': [0.6, 1.0], 'radius': 0.2, 'height': 0.5}])
    negative_step = scenario_file(tmp_path, 'negstep', limits={'step': -0.01})
    truncated = tmp_path / 'truncated.yaml'
    truncated.write_text((DATA / 'short6.yaml').read_text()[:300])
    cases = [
        (['--scenario', str(five)], 'need at least 6 anchor points (N >= 6), got 5'),
        (['--scenario', str(overlap)], 'the start configuration collides: '),
        (['--scenario', str(negative_step)], 'limits.step: must be positive'),
        (['--scenario', str(truncated)], 'truncated.yaml'),
        (['--scenario', short6, '--fault', 'kill:6@3'],
         'agent 6 is not an agent of the scenario (0..5)'),
        (['--scenario', short6, '--fault', 'kill:1@3', '--fault', 'kill:1@9'],
         'agent 1 is given twice'),
        (['--scenario', short6, '--plan', str(DATA / 'oct8free_plan.json')],
         '--plan: ' + str(DATA / 'oct8free_plan.json') + ' plans 8 agents, the scenario has 6'),
    ]
    for argv, message in cases:
        out = tmp_path / 'out'
        line = one_line_exit(capsys, run_scenario.main, *argv, '--out', str(out))
        assert line.startswith('run_scenario: ') and message in line, (argv, line)
        assert not out.exists()


def test_the_start_check_names_what_collides(tmp_path):
    check_start(load_scenario(DATA / 'short6.yaml'))   # the shipped test scenario is free
    overlap = load_scenario(scenario_file(tmp_path, 'overlap', obstacles=[
        {'type': 'box', 'center': [0.6, 1.0], 'size': [0.05, 0.05, 0.5]}]))
    with pytest.raises(ScenarioError, match=r'overlap: the start configuration collides: '
                       r'(the platform|rod \d|agent \d) against obstacle 0'):
        check_start(overlap)
    wall = load_scenario(scenario_file(tmp_path, 'wall', field=[[0.45, 2.0], [0.0, 2.0]]))
    with pytest.raises(ScenarioError, match='against wall x_min'):
        check_start(wall)


def test_validate_and_replay_refuse_a_malformed_or_truncated_bag(capsys, tmp_path):
    good = tmp_path / 'good'
    with BagWriter(good, chunk_size=2048) as bag:
        bag.add_topic('/n', 'std_msgs/msg/UInt64')
        for k in range(200):
            bag.write('/n', k * 1000, serialize_message(UInt64(data=k)))
    mcap = next(good.glob('*.mcap'))
    data = mcap.read_bytes()
    truncated = tmp_path / 'truncated.mcap'
    truncated.write_bytes(data[:len(data) // 2])
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not a bag at all' * 10)
    meta = tmp_path / 'badmeta'
    meta.mkdir()
    (meta / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed')
    for bag in (truncated, garbage, meta, tmp_path / 'missing'):
        with pytest.raises(SystemExit) as info:
            validate.main(['bag', str(bag)])
        assert info.value.code == 1
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith('validate: '), (bag, lines)
        assert replay.main([str(bag)]) == 1
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith('replay: error: '), (bag, lines)
    # The good bag is fine (so the failures above are the damage's).
    validate.main(['bag', str(good)])
    assert '200 messages on 1 topics decoded' in capsys.readouterr().out
