"""The scenario loader: a valid file loads; each kind of bad file fails with its key named."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from swarm_msgs_py.geometry import tilt
from swarm_msgs_py.scenario import load_scenario, ScenarioError
from swarm_msgs_py.types import Box, Cylinder, Sphere

VALID = textwrap.dedent('''\
    name: test
    description: a small valid scenario
    field: [[0.0, 3.0], [0.0, 2.0]]
    platform:
      regular_polygon: {sides: 6, radius: 0.25}
      rod_length: 0.3
    agents: {radius: 0.05}
    obstacles:
      - {type: cylinder, center: [1.0, 1.0], radius: 0.08, height: 0.5}
      - {type: box, center: [2.0, 1.0], size: [0.1, 0.2, 0.3], yaw_deg: 30}
      - {type: sphere, center: [1.5, 1.5, 0.55], radius: 0.4}
    start: {position: [0.5, 0.5, 0.25]}
    goal: {position: [2.5, 1.5, 0.25], euler_deg: [90, 10, 0]}
    limits: {max_tilt_deg: 12}
    noise: {sigma_theta_deg: 2}
    ''')


def write(tmp_path, text, name='s.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_valid_file_loads_with_units_converted(tmp_path):
    s = load_scenario(write(tmp_path, VALID))
    assert s.name == 'test' and s.n_agents == 6 and s.anchor_agent == 0
    assert [type(o) for o in s.obstacles] == [Cylinder, Box, Sphere]
    assert s.obstacles[1].yaw == pytest.approx(np.pi / 6)
    assert s.platform.rod_slack == pytest.approx(0.06)
    assert s.limits.max_tilt == pytest.approx(np.deg2rad(12))
    assert s.limits.agent_inflation == pytest.approx(0.5 * s.limits.inflation)
    assert s.limits.release_in_tension is False
    assert s.noise.sigma_theta == pytest.approx(np.deg2rad(2))
    assert s.noise.sigma_v == pytest.approx(0.001)
    assert s.noise.sigma_fix is None            # the anchor only starts at a known position
    assert tilt(s.goal_pose.rotation) == pytest.approx(np.deg2rad(10))
    np.testing.assert_allclose(s.field, [[0, 3], [0, 2]])
    assert s.start_agents is None


@pytest.mark.parametrize('old, new, message', [
    ('radius: 0.08', 'radius: -1', 'obstacles[0].radius: must be a positive number'),
    ('type: box', 'type: cone', "obstacles[1].type: must be one of"),
    ('sides: 6', 'sides: 4', 'platform.anchors: need at least 6'),
    ('sides: 6', 'sides: six', 'platform.regular_polygon.sides: must be an integer'),
    ('max_tilt_deg: 12', 'max_tilt_dg: 12', "limits: unknown key 'max_tilt_dg'"),
    ('max_tilt_deg: 12', 'max_tilt_deg: 95', 'limits.max_tilt: must be in [0, 90)'),
    ('max_tilt_deg: 12', 'max_tilt_deg: 12, inflation: 0.02, agent_inflation: 0.03',
     'limits.agent_inflation: must be in [0, inflation = 0.02], got 0.03'),
    ('max_tilt_deg: 12', 'max_tilt_deg: 12, release_in_tension: 1',
     'limits.release_in_tension: must be true or false, got 1'),
    ('agents: {radius: 0.05}', 'agents: {radius: 0.05, start: [[0, 0]]}',
     'agents.start: expected shape 6x2'),
    ('field: [[0.0, 3.0], [0.0, 2.0]]', 'field: [[3.0, 0.0], [0.0, 2.0]]',
     'field: needs x_min < x_max'),
    ('field: [[0.0, 3.0], [0.0, 2.0]]', 'field: 7', 'field: must be'),
    ('start: {position: [0.5, 0.5, 0.25]}', 'start: {position: [0.5, .nan, 0.25]}',
     'start.position: contains a non-finite value'),
    ('goal: {position: [2.5, 1.5, 0.25], euler_deg: [90, 10, 0]}', 'goal: {position: [1, 1]}',
     'goal.position: expected shape 3'),
    ('start: {position: [0.5, 0.5, 0.25]}\n', '', 'start: is required'),
    ('noise: {sigma_theta_deg: 2}', 'noise: {sigma_theta_deg: -2}', 'noise.sigma_theta'),
    ('name: test', 'name: test\nanchor_agent: 6', 'anchor_agent: unknown agent id 6'),
    ('noise: {sigma_theta_deg: 2}', 'noise: {sigma_fix: -0.001}', 'noise.sigma_fix'),
    ('noise: {sigma_theta_deg: 2}', 'noise: {sigma_fix: fine}', 'noise.sigma_fix: must be a '
     'number'),
    ('noise: {sigma_theta_deg: 2}', 'noise: {sigma_fix: 0.001}\nanchor_agent: null',
     'noise.sigma_fix: a position fix needs an anchor_agent'),
])
def test_bad_files_name_the_key(tmp_path, old, new, message):
    assert old in VALID
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, VALID.replace(old, new)))
    assert str(err.value).startswith('s.yaml: ')
    assert message in str(err.value)


def test_unreadable_and_non_yaml_files(tmp_path):
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'missing.yaml')
    with pytest.raises(ScenarioError, match=r'not valid YAML \(line 2\)'):
        load_scenario(write(tmp_path, 'name: [\n'))
    with pytest.raises(ScenarioError, match='scenario: must be a mapping'):
        load_scenario(write(tmp_path, '- 1\n- 2\n'))
    path = tmp_path / 'binary.yaml'
    path.write_bytes(b'\xff\xfe\x00')
    with pytest.raises(ScenarioError, match='not a UTF-8'):
        load_scenario(path)


def test_truncated_file_fails_cleanly(tmp_path):
    with pytest.raises(ScenarioError):
        load_scenario(write(tmp_path, VALID[:len(VALID) // 2]))
