"""Scenario files: YAML to :class:`~swarm_msgs_py.types.Scenario`, with clear errors.

The schema (lengths in metres, angles in degrees in the file, radians in memory)::

    name: fig5
    description: one paragraph
    field: [[0.0, 3.0], [0.0, 3.0]]       # [[x_min, x_max], [y_min, y_max]], the walls
    platform:
      regular_polygon: {sides: 6, radius: 0.25}   # or  anchors: [[x, y, z], ...] (load frame)
      rod_length: 0.3                              # L
      rod_slack: 0.06                              # dL, optional, default 0.2 L
    agents:
      radius: 0.05
      start: [[x, y], ...]        # optional: N rows; omitted = the planner chooses them
    anchor_agent: 0               # optional, default 0; null = no agent's position is known
    obstacles:
      - {type: cylinder, center: [x, y], radius: 0.08, height: 0.5}
      - {type: box, center: [x, y], size: [sx, sy, sz], yaw_deg: 0}
      - {type: sphere, center: [x, y, z], radius: 0.4}
    start: {position: [x, y, z], euler_deg: [psi, theta, phi]}   # the load's start pose
    goal:  {position: [x, y, z], euler_deg: [psi, theta, phi]}
    limits: {max_tilt_deg: 12, cond_bound: 2000, step: 0.01, max_steps: 5000,
             goal_tolerance: 0.02, inflation: 0.03,
             agent_inflation: 0.015,      # optional, default inflation / 2
             release_in_tension: false}   # optional (N > 6): a rod in tension lets go
    noise: {sigma_theta_deg: 5, sigma_v: 0.001,
            sigma_fix: 0.001}             # optional, default null: the anchor's fix, std [m]

Every error is a :class:`ScenarioError` whose message starts with the file and names the key:
``fig5.yaml: obstacles[3].radius: must be a positive number, got -1``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

import numpy as np
import yaml

from .types import (Box, ContractError, Cylinder, finite_array, Limits, LoadPose, NoiseSpec,
                    Obstacle, PlatformSpec, Scenario, Sphere)

T = TypeVar('T')


class ScenarioError(ValueError):
    """A scenario file that cannot be loaded; the message names the file, the key and why."""


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario YAML file.

    Raises
    ------
    ScenarioError
        If the file is missing, is not YAML, or breaks the schema.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError(f'{path}: cannot read ({exc.strerror})') from None
    except UnicodeDecodeError:
        raise ScenarioError(f'{path}: not a UTF-8 text file') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        raise ScenarioError(f'{path.name}: not valid YAML{where}') from None
    try:
        return scenario_from_dict(doc)
    except ContractError as exc:
        raise ScenarioError(f'{path.name}: {exc}') from None


def scenario_from_dict(doc: Any) -> Scenario:
    """Build a Scenario from the parsed YAML document; raises ContractError naming the key."""
    doc = _mapping(doc, 'scenario')
    _no_unknown(doc, '', {'name', 'description', 'field', 'platform', 'agents',
                          'anchor_agent', 'obstacles', 'start', 'goal', 'limits', 'noise'})
    platform = _platform(_mapping(_required(doc, 'platform', ''), 'platform'))
    agents = _mapping(_required(doc, 'agents', ''), 'agents')
    _no_unknown(agents, 'agents', {'radius', 'start'})
    field = _required(doc, 'field', '')
    if not _is_numeric_table(field):
        raise ContractError('field', 'must be [[x_min, x_max], [y_min, y_max]] (numbers)')
    obstacles = doc.get('obstacles') or []
    if not isinstance(obstacles, list):
        raise ContractError('obstacles', 'must be a list')
    scenario = Scenario(
        name=_string(_required(doc, 'name', ''), 'name'),
        description=_string(doc.get('description', ''), 'description'),
        platform=platform,
        agent_radius=_number(_required(agents, 'radius', 'agents'), 'agents.radius'),
        field=np.array(field, dtype=float),
        obstacles=tuple(_obstacle(o, f'obstacles[{k}]') for k, o in enumerate(obstacles)),
        start_pose=_pose(_required(doc, 'start', ''), 'start'),
        goal_pose=_pose(_required(doc, 'goal', ''), 'goal'),
        start_agents=None if agents.get('start') is None else finite_array(
            agents['start'], 'agents.start', (platform.n_agents, 2)),
        noise=_nested('noise', lambda: _noise(_mapping(doc.get('noise') or {}, 'noise'))),
        limits=_nested('limits', lambda: _limits(_mapping(doc.get('limits') or {}, 'limits'))),
        anchor_agent=doc.get('anchor_agent', 0),
    )
    if scenario.noise.sigma_fix is not None and scenario.anchor_agent is None:
        raise ContractError('noise.sigma_fix', 'a position fix needs an anchor_agent to '
                            'receive it')
    return scenario


def _platform(p: Mapping[str, Any]) -> PlatformSpec:
    _no_unknown(p, 'platform', {'regular_polygon', 'anchors', 'rod_length', 'rod_slack'})
    L = _number(_required(p, 'rod_length', 'platform'), 'platform.rod_length')
    dL = _number(p.get('rod_slack', 0.2 * L), 'platform.rod_slack')
    if ('regular_polygon' in p) == ('anchors' in p):
        raise ContractError('platform', 'give exactly one of regular_polygon and anchors')
    if 'anchors' in p:
        return _nested('platform', lambda: PlatformSpec(p['anchors'], L, dL))
    poly = _mapping(p['regular_polygon'], 'platform.regular_polygon')
    _no_unknown(poly, 'platform.regular_polygon', {'sides', 'radius'})
    sides = _required(poly, 'sides', 'platform.regular_polygon')
    if isinstance(sides, bool) or not isinstance(sides, int):
        raise ContractError('platform.regular_polygon.sides', f'must be an integer, got '
                            f'{sides!r}')
    radius = _number(_required(poly, 'radius', 'platform.regular_polygon'),
                     'platform.regular_polygon.radius')
    return _nested('platform', lambda: PlatformSpec.regular_polygon(sides, radius, L, dL / L))


def _obstacle(o: Any, where: str) -> Obstacle:
    o = _mapping(o, where)
    kind = o.get('type')
    makers: dict[str, tuple[set[str], Callable[[], Obstacle]]] = {
        'cylinder': ({'center', 'radius', 'height'},
                     lambda: Cylinder(o.get('center'), o.get('radius'), o.get('height'))),
        'box': ({'center', 'size', 'yaw_deg'},
                lambda: Box(o.get('center'), o.get('size'),
                            np.deg2rad(_number(o.get('yaw_deg', 0.0), 'yaw_deg')))),
        'sphere': ({'center', 'radius'}, lambda: Sphere(o.get('center'), o.get('radius'))),
    }
    if kind not in makers:
        raise ContractError(f'{where}.type', f'must be one of {sorted(makers)}, got {kind!r}')
    keys, make = makers[kind]
    _no_unknown(o, where, keys | {'type'})
    for key in keys - {'yaw_deg'}:
        _required(o, key, where)
    return _nested(where, make)


def _pose(p: Any, where: str) -> LoadPose:
    p = _mapping(p, where)
    _no_unknown(p, where, {'position', 'euler_deg'})
    euler = p.get('euler_deg', [0.0, 0.0, 0.0])
    if not _is_numeric_table([euler]) or len(euler) != 3:
        raise ContractError(f'{where}.euler_deg', 'must be three numbers [psi, theta, phi]')
    return _nested(where, lambda: LoadPose.from_euler(_required(p, 'position', where),
                                                      *np.deg2rad(euler)))


def _noise(n: Mapping[str, Any]) -> NoiseSpec:
    _no_unknown(n, 'noise', {'sigma_theta_deg', 'sigma_v', 'sigma_fix'})
    d = NoiseSpec()
    fix = n.get('sigma_fix')
    return NoiseSpec(
        sigma_theta=float(np.deg2rad(_number(n.get('sigma_theta_deg',
                                                   np.rad2deg(d.sigma_theta)),
                                             'sigma_theta_deg'))),
        sigma_v=_number(n.get('sigma_v', d.sigma_v), 'sigma_v'),
        sigma_fix=None if fix is None else _number(fix, 'sigma_fix'))


def _limits(m: Mapping[str, Any]) -> Limits:
    _no_unknown(m, 'limits', {'max_tilt_deg', 'cond_bound', 'step', 'max_steps',
                              'goal_tolerance', 'inflation', 'agent_inflation',
                              'release_in_tension'})
    d = Limits()
    return Limits(
        max_tilt=float(np.deg2rad(_number(m.get('max_tilt_deg', np.rad2deg(d.max_tilt)),
                                          'max_tilt_deg'))),
        cond_bound=_number(m.get('cond_bound', d.cond_bound), 'cond_bound'),
        step=_number(m.get('step', d.step), 'step'),
        max_steps=m.get('max_steps', d.max_steps),
        goal_tolerance=_number(m.get('goal_tolerance', d.goal_tolerance), 'goal_tolerance'),
        inflation=_number(m.get('inflation', d.inflation), 'inflation'),
        agent_inflation=(_number(m['agent_inflation'], 'agent_inflation')
                         if 'agent_inflation' in m else None),
        release_in_tension=m.get('release_in_tension', d.release_in_tension))


# --- small helpers: each raises ContractError naming the key --------------------------------

def _nested(prefix: str, make: Callable[[], T]) -> T:
    """Call ``make`` and prefix the key of any ContractError it raises with ``prefix``."""
    try:
        return make()
    except ContractError as exc:
        if not prefix or exc.field.startswith(prefix):
            raise
        raise ContractError(f'{prefix}.{exc.field}', exc.reason) from None


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise ContractError(where, f'must be a mapping, got {type(value).__name__}')
    return value


def _required(m: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in m or m[key] is None:
        raise ContractError(f'{where}.{key}' if where else key, 'is required')
    return m[key]


def _no_unknown(m: Mapping[str, Any], where: str, allowed: set[str]) -> None:
    unknown = sorted(set(m) - allowed)
    if unknown:
        raise ContractError(where or 'scenario', f'unknown key {unknown[0]!r} (allowed: '
                            f'{", ".join(sorted(allowed))})')


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ContractError(where, f'must be a number, got {value!r}')
    return float(value)


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ContractError(where, f'must be a string, got {value!r}')
    return value


def _is_numeric_table(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(row, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                      for v in row) for row in value)
