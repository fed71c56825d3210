"""Obstacle inflation for the load's pose uncertainty (Sec. VI-A).

The agents' position estimates are off by some millimetres (Sec. III, Fig. 2), so the load's
pose computed from them is off too (Fig. 3): its CoG by a position error e_p [m] and its
normal by a heading error e_theta [rad]. Sec. VI-A: "to avoid the load's obstacle one should
inflate the obstacle twofold - by the position error value and the load radius multiplied
with the orientation error". Any point of the platform, at most r (its circumradius) from the
CoG, is then off by at most

    m = e_p + r e_theta        (small angles: a rotation by e_theta moves it by <= r e_theta)

and the Minkowski sum of an obstacle with a ball of radius m holds every place the platform
may really be. The third part of the paper's sentence, "the load geometry at all possible
orientations", is the platform's own shape, which the collision checks of
:mod:`swarm_planner.collision` handle at every pose; it is not folded into the margin.

The same reasoning holds for every other body the swarm must keep off on its estimates: the
field's walls are moved inwards by the margin, and two agents' discs are kept the margin apart
(:class:`swarm_planner.collision.RobotGeometry`, ``inflation`` and ``clearance``; the
clearance is the inflation unless given). The sim's ground truth keeps none of it.

:func:`inflate` returns a conservative superset of the Minkowski sum in the same obstacle type
(the exact sum of a cylinder or a box with a ball has rounded edges): a cylinder grows by m in
radius and height, a box by m on every side and on top (it stands on the floor), a sphere by
m in radius (exact). :func:`margin_from_study` reads the figures from a ``heading_study``
JSON.
"""

from __future__ import annotations

import json
from os import PathLike
from typing import Any, Iterable, Mapping

import numpy as np

from swarm_msgs_py.types import Box, Cylinder, Obstacle, Sphere

#: The statistics of the heading study's error distributions that a margin may use.
STATISTICS = ('mean', 'p50', 'p90', 'p99', 'max')


def inflation_margin(position_error: float, heading_error: float, load_radius: float
                     ) -> float:
    """Return m = e_p + r e_theta [m], the Minkowski inflation of Sec. VI-A.

    Parameters
    ----------
    position_error : float
        e_p [m], the load's CoG position error.
    heading_error : float
        e_theta [rad], the angle between the true and the estimated platform normal.
    load_radius : float
        r [m], the platform's circumradius (``PlatformSpec.radius``).
    """
    for name, v in (('position_error', position_error), ('heading_error', heading_error),
                    ('load_radius', load_radius)):
        if not np.isfinite(v) or v < 0.0:
            raise ValueError(f'{name} must be a finite number >= 0, got {v!r}')
    return float(position_error + load_radius * heading_error)


def inflate(obstacle: Obstacle, margin: float) -> Obstacle:
    """Return ``obstacle`` grown by ``margin`` [m] (a superset of its Minkowski sum)."""
    if not np.isfinite(margin) or margin < 0.0:
        raise ValueError(f'margin must be a finite number >= 0, got {margin!r}')
    if isinstance(obstacle, Cylinder):
        return Cylinder(obstacle.center, obstacle.radius + margin, obstacle.height + margin)
    if isinstance(obstacle, Box):
        grow = np.array([2.0 * margin, 2.0 * margin, margin])
        return Box(obstacle.center, obstacle.size + grow, obstacle.yaw)
    if isinstance(obstacle, Sphere):
        return Sphere(obstacle.center, obstacle.radius + margin)
    raise TypeError(f'not an obstacle: {type(obstacle).__name__}')


def inflate_all(obstacles: Iterable[Obstacle], margin: float) -> tuple[Obstacle, ...]:
    """Return every obstacle grown by ``margin`` [m] (see :func:`inflate`)."""
    return tuple(inflate(o, margin) for o in obstacles)


def margin_from_study(study: Mapping[str, Any] | str | PathLike[str], load_radius: float,
                      statistic: str = 'p90') -> float:
    """Return the inflation margin [m] from a ``heading_study`` result.

    Parameters
    ----------
    study : mapping or path
        The study's JSON (``heading_error_deg`` and ``position_error_mm``, each with the
        statistic), or the path of its file.
    load_radius : float
        r [m].
    statistic : {'mean', 'p50', 'p90', 'p99', 'max'}
        Which error to cover; the paper quotes the means, p90 (the default) covers nine in
        ten estimates.
    """
    if statistic not in STATISTICS:
        raise ValueError(f'statistic must be one of {STATISTICS}, got {statistic!r}')
    if not isinstance(study, Mapping):
        with open(study, encoding='utf-8') as f:
            study = json.load(f)
    try:
        heading_deg = float(study['heading_error_deg'][statistic])
        position_mm = float(study['position_error_mm'][statistic])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'not a heading_study result: missing {statistic!r} of '
                         f'heading_error_deg / position_error_mm ({exc})') from None
    return inflation_margin(position_mm * 1e-3, float(np.deg2rad(heading_deg)), load_radius)
