"""What the agents' beliefs lack: fig4 in-process with parts of the truth handed to them.

    .venv/bin/python bench/bench_oracles.py ORACLE --scenario fig4 \
        --plan tests/data/fig4_plan.json --seeds 0 --max-steps 300 [--kill 2@40] [--json OUT]

A research harness, not a feature: ``bench_faults.py inprocess`` (its options and its output)
with one of the oracles below patched into the agents' cores, to measure which missing
knowledge keeps the swarm from carrying out its plans (docs/RESULTS.md, faults, 1,
"Session 15"). The truth comes from the run's :class:`swarm_sim.faults.FaultWorld`; every
noise of the run is drawn as without the oracle (the oracles' own noise from generators of
their own).

``stall-truth``
    Every stall request carries the true configuration instead of the requester's belief.
``belief-truth``
    Each turn's belief is rebuilt from the true load nodes and the true carrying set: each
    carrier's estimated position projected onto the circle where its rod is at L, each free
    one's kept within (L, L + dL].
``belief-pose``
    The same with the belief's own carrying set (the true load pose only).
``belief-carrying``
    The estimates and the belief's pose, with the true carrying set (the load re-solved on it;
    where the estimates do not fit it, on the belief's agents).
``own-carrying``
    The belief's carrying set, but the agent's own rod as it is (a proprioceptive sensor):
    where they disagree, the own rod swaps with the believed carrier whose estimated rod is
    longest (it carries in truth) or the free rod nearest L (it is free in truth).
``pose-sensor``
    A load pose measurement (``--sigma-p`` [m], ``--sigma-r`` [rad] on the true pose), the own
    rod's carrying sensed, the others' inferred: the six shortest rods by the estimates carry.
``rod-range``
    After its bearings each agent (not the anchor) updates its own position with the range to
    its rod's node, sqrt(l_i^2 - z_i^2) from the node's projection: the node from a load pose
    sensor (``--sigma-node`` [m] a coordinate), l_i from its telescoping rod (``--sigma-rod``
    [m]); the ``paper`` filters (the default estimator) only.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

import bench_faults   # bench/ is on sys.path
import swarm_agent.core as agent_core
import swarm_agent.faults as agent_faults
import swarm_planner.degraded as degraded
from swarm_agent.localization.paper import PaperEKF
from swarm_planner.cspace import MoveError
from swarm_sim.faults import FaultWorld

ORACLES = ('stall-truth', 'belief-truth', 'belief-pose', 'belief-carrying', 'own-carrying',
           'pose-sensor', 'rod-range')


class Truth:
    """The run's truth and the oracles' counts (one in-process run at a time)."""

    world: FaultWorld | None = None
    #: The full swarm's ids of a reduced core's agents (a Takeover's), by ``id(core)``.
    live: dict[int, tuple[int, ...]] = {}
    counts: dict[str, int] = {'beliefs': 0, 'failed': 0, 'sets': 0, 'wrong': 0, 'ranges': 0}
    rng = np.random.default_rng(777)


def _count_set(guess: np.ndarray, truth: np.ndarray) -> None:
    """Count one carrying set held against the truth (``sets``; ``wrong``: a rod differs)."""
    Truth.counts['sets'] += 1
    Truth.counts['wrong'] += int(np.any(guess != truth))


def _patch(owner: Any, name: str, make: Callable[[Callable], Callable]) -> None:
    setattr(owner, name, make(getattr(owner, name)))


def _hold_truth() -> None:
    """Keep each run's FaultWorld and each Takeover's live agents in :class:`Truth`."""
    def world_init(init: Callable) -> Callable:
        def wrapped(self: FaultWorld, *args: Any, **kwargs: Any) -> None:
            init(self, *args, **kwargs)
            Truth.world = self
        return wrapped

    def takeover_reduce(reduce: Callable) -> Callable:
        def wrapped(self: agent_faults.Takeover, *args: Any) -> None:
            reduce(self, *args)
            Truth.live[id(self.core)] = self.live
        return wrapped

    _patch(FaultWorld, '__init__', world_init)
    _patch(agent_faults.Takeover, '_reduce', takeover_reduce)


def _stall_truth() -> None:
    class TruthReplanner(degraded.Replanner):
        def request(self, request: degraded.ReplanRequest) -> None:
            if request.stalled:
                request = dataclasses.replace(request, configuration=Truth.world.configuration())
            super().request(request)

    degraded.Replanner = TruthReplanner


def _project(agents: np.ndarray, nodes: np.ndarray, carrying: np.ndarray, L: float,
             dL: float) -> np.ndarray:
    """Put each carrier where its rod is at L, each free agent within (L, L + dL]."""
    out = agents.copy()
    for r in range(len(out)):
        d = out[r] - nodes[r, :2]
        rho = np.linalg.norm(d)
        u = d / rho if rho > 1e-9 else np.array([1.0, 0.0])
        r_L = np.sqrt(max(L ** 2 - nodes[r, 2] ** 2, 0.0))
        r_max = np.sqrt(max((L + dL) ** 2 - nodes[r, 2] ** 2, 0.0))
        radius = r_L if carrying[r] else np.clip(rho, r_L + 1e-4, r_max - 1e-4)
        out[r] = nodes[r, :2] + radius * u
    return out


def _own_rod(core: agent_core.AgentCore, truth: np.ndarray, est: np.ndarray) -> np.ndarray:
    """Return the belief's carrying set, the own rod's made true (``own-carrying``)."""
    mine = core.belief.carrying.copy()
    Truth.counts['sets'] += 1
    if mine[core.i] != truth[core.i]:
        Truth.counts['wrong'] += 1
        lengths = np.linalg.norm(core.belief.nodes - np.c_[est, np.zeros(core.n)], axis=1)
        others = [r for r in range(core.n) if r != core.i and mine[r] == truth[core.i]]
        pick = (max if truth[core.i] else min)(others, key=lambda r: lengths[r])
        mine[pick], mine[core.i] = mine[core.i], truth[core.i]
    return mine


def _sensed(core: agent_core.AgentCore, truth: np.ndarray, est: np.ndarray,
            nodes: np.ndarray, sigma_p: float, sigma_r: float) -> tuple[np.ndarray, np.ndarray]:
    """Return a noisy pose's nodes and the carrying set inferred on them (``pose-sensor``)."""
    centre = nodes.mean(axis=0)
    dR = Rotation.from_rotvec(sigma_r * Truth.rng.standard_normal(3)).as_matrix()
    nodes = (nodes - centre) @ dR.T + centre + sigma_p * Truth.rng.standard_normal(3)
    lengths = np.linalg.norm(nodes - np.c_[est, np.zeros(len(est))], axis=1)
    order = [r for r in np.argsort(lengths) if r != core.i]
    guess = np.zeros(core.n, bool)
    guess[[core.i, *order[:5]] if truth[core.i] else order[:6]] = True
    _count_set(guess, truth)
    return nodes, guess


def _belief_oracle(oracle: str, sigma_p: float, sigma_r: float) -> None:
    def make(believe: Callable) -> Callable:
        def wrapped(self: agent_core.AgentCore, peers: dict) -> None:
            believe(self, peers)
            world = Truth.world
            ids = list(Truth.live.get(id(self), range(self.n)))
            if world is None or not set(ids) <= set(world._inside()):
                return     # this core's swarm is not the mechanism's (a retiree let go)
            c = world.configuration()
            truth = world.carrying()[ids]
            est = self._shared_agents.copy()
            est[self.i] = self.filter.estimate().position
            nodes = c.nodes[ids]
            platform = self.scenario.platform
            try:
                if oracle in ('belief-carrying', 'own-carrying'):
                    if oracle == 'belief-carrying':
                        _count_set(self.belief.carrying, truth)
                        carrying = truth
                    else:
                        carrying = _own_rod(self, truth, est)
                    try:
                        self.belief = self.space.state(est, self.belief.pose(),
                                                       np.flatnonzero(carrying))
                    except MoveError:   # the estimates do not fit: the belief's agents
                        self.belief = self.space.state(self.belief.agents, self.belief.pose(),
                                                       np.flatnonzero(carrying))
                else:
                    if oracle == 'belief-pose':
                        _count_set(self.belief.carrying, truth)
                        carrying = self.belief.carrying.copy()
                    elif oracle == 'pose-sensor':
                        nodes, carrying = _sensed(self, truth, est, nodes, sigma_p, sigma_r)
                    else:
                        carrying = truth
                    agents = _project(est, nodes, carrying, platform.rod_length,
                                      platform.rod_slack)
                    self.belief = self.space.state_from_configuration(
                        np.concatenate([agents.ravel(), nodes.ravel()]),
                        np.flatnonzero(carrying))
                Truth.counts['beliefs'] += 1
            except MoveError:
                Truth.counts['failed'] += 1   # keep the usual belief
        return wrapped

    _patch(agent_core.AgentCore, '_believe', make)


def _rod_range(sigma_node: float, sigma_rod: float) -> None:
    rng = np.random.default_rng(12345)

    def make(update: Callable) -> Callable:
        def wrapped(self: agent_core.AgentCore, bearings: Any, peers: dict) -> None:
            update(self, bearings, peers)
            f = self.filter._filter
            world = Truth.world
            if not isinstance(f, PaperEKF) or self.i not in world.live:
                return
            c = world.configuration()
            node = c.nodes[self.i] + sigma_node * rng.standard_normal(3)
            length = (np.linalg.norm(c.nodes[self.i] - np.r_[c.agents[self.i], 0.0])
                      + sigma_rod * rng.standard_normal())
            r2 = length ** 2 - node[2] ** 2
            d = f.x - node[:2]
            rho = np.linalg.norm(d)
            if r2 <= 1e-6 or rho < 1e-6:
                return
            H = (d / rho)[None, :]
            var = ((length ** 2 * sigma_rod ** 2 + node[2] ** 2 * sigma_node ** 2) / r2
                   + sigma_node ** 2)
            K = (f.P @ H.T) / ((H @ f.P @ H.T).item() + var)
            I_KH = np.eye(2) - K @ H
            f.x = f.x + (K * (np.sqrt(r2) - rho)).ravel()
            f.P = I_KH @ f.P @ I_KH.T + var * (K @ K.T)   # Joseph form
            Truth.counts['ranges'] += 1
        return wrapped

    _patch(agent_core.AgentCore, 'update', make)


def main() -> None:
    """Patch the oracle in, then run ``bench_faults.py inprocess`` with the other options."""
    parser = argparse.ArgumentParser(
        description=__doc__.split('\n')[0],
        epilog='Every other option is `bench_faults.py inprocess`\'s (--scenario, --plan, '
        '--seeds, --kill, --max-steps, --json, ...). The oracles: this file\'s docstring.')
    parser.add_argument('oracle', choices=ORACLES)
    parser.add_argument('--sigma-p', type=float, default=0.002,
                        help='pose-sensor: the load position noise [m]')
    parser.add_argument('--sigma-r', type=float, default=float(np.deg2rad(0.2)),
                        help='pose-sensor: the load rotation noise [rad]')
    parser.add_argument('--sigma-node', type=float, default=0.002,
                        help='rod-range: the node position noise [m], a coordinate')
    parser.add_argument('--sigma-rod', type=float, default=0.001,
                        help='rod-range: the rod length noise [m]')
    args, rest = parser.parse_known_args()
    _hold_truth()
    if args.oracle == 'stall-truth':
        _stall_truth()
    elif args.oracle == 'rod-range':
        _rod_range(args.sigma_node, args.sigma_rod)
    else:
        _belief_oracle(args.oracle, args.sigma_p, args.sigma_r)
    sys.argv = ['bench_faults.py', 'inprocess', *rest]
    try:
        bench_faults.main()
    finally:
        print(f'# {args.oracle}: {Truth.counts}', flush=True)


if __name__ == '__main__':
    main()
