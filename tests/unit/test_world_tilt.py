"""The sim's record of the true load's largest tilt (``max_tilt_deg`` in the summary)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_msgs_py.scenario import load_scenario
from swarm_sim.world import SimWorld

DATA = Path(__file__).resolve().parent.parent / 'data'


def tilt_deg(world: SimWorld) -> float:
    return float(np.degrees(np.arccos(world.load_pose().rotation[2, 2])))


def test_the_summary_holds_the_largest_true_tilt_of_the_run() -> None:
    """A carrier pulled outward tilts the load; back again, the record keeps the largest."""
    world = SimWorld(load_scenario(DATA / 'short6.yaml'), np.random.default_rng(0))
    assert world.summary()['max_tilt_deg'] == tilt_deg(world)
    i = int(np.flatnonzero(world.carrying())[0])
    out = world.state.agents[i] - world.state.nodes(world.scenario.platform)[i, :2]
    out /= np.linalg.norm(out)
    seen = [tilt_deg(world)]
    for sign in (1.0,) * 4 + (-1.0,) * 4:
        world.apply(i, sign * 0.004 * out)
        seen.append(tilt_deg(world))
    assert max(seen) > seen[0] + 0.5 and seen[-1] < max(seen) - 0.5   # it tilted and came back
    assert world.summary()['max_tilt_deg'] == max(seen)
