"""Swarm-CPRM (Algorithm 1, Sec. V-B, V-D): the crawling road map in the full configuration space.

The road map Gamma = (V, E) holds way-point configurations c^(m) (Eq. 5) as vertices and the
arcs that the local planner (:mod:`swarm_planner.local_planner`) could populate between them
as edges; the plan is the shortest path from c_0 to c_f on Gamma (scipy.sparse.csgraph).

The sampler (way-points on the constraint set)
----------------------------------------------
A way-point is drawn as a load pose and the agents under it at rod length L:

1. the load's position p uniform over the field (x, y at least the platform's radius plus a
   rod's reach inside the walls) and its height p_z uniform in ``height`` (default 0.14-0.26 m
   for L = 0.3 m: lower poses leave the rods within ~25 deg of the floor, where the forward
   kinematics is poorly conditioned, and higher ones leave the agents almost under the nodes);
   its yaw uniform; its tilt uniform in [0, max_tilt] about a uniformly drawn horizontal axis;
2. the agents by the inverse kinematics (:meth:`CSpace.initial_state`): agent i at the foot of
   its node's rod of length L, turned from the node's outward direction by an alternating
   twist +-tau_i, tau_i uniform in ``twist`` (default 20-45 deg; straight outward is exactly
   singular, see the calibration note); for N > 6 the weight picks the six carriers (or
   ``carrying`` fixes them) and the free rods get the length L + e dL, e uniform in
   ``free_extension``;
3. rejected if it collides (Sec. V-A), exceeds the tilt bound or has Phi(c) >= Phi_0, and,
   where a carrier in tension lets go (``limits.release_in_tension``), if a carrier is in
   tension: the load would not rest there.
The inverse kinematics is exact, so the way-points are on G without a projection step.

The search (lazy, incremental)
------------------------------
Arcs are the expensive part (hundreds of agent steps each), so the road map is searched
lazily, as in Lazy PRM: every vertex gets candidate edges to its ``k`` nearest vertices
(Euclidean in C, over the congruent copies of a regular polygon) within ``radius``; the
shortest candidate path from c_0 to c_f is found with Dijkstra (scipy.sparse.csgraph), its
arcs are populated in order by the local planner, and a failed arc is removed; when no
candidate path is left, a batch of new way-points is sampled. Arcs (successes and failures)
and way-points stay cached in the :class:`Roadmap` across queries.

The same road map with :meth:`LocalPlanner.straight_arc` (all agents together along the
straight line, no crawling) is the straight-line PRM baseline (``connector='straight'``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import math
import time
from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from swarm_msgs_py.types import CARRYING_AGENTS, LoadPose, Scenario
from .collision import CollisionWorld
from .cspace import CSpace, CState, MoveError
from .local_planner import approach, Arc, Event, fast_phi, LocalPlanner, relabel, sides

FloatArray = NDArray[np.float64]

#: The two ways of connecting way-points.
CONNECTORS = ('crawl', 'straight')


@dataclass(frozen=True)
class SamplerConfig:
    """How way-points are drawn (see the module docstring).

    Attributes
    ----------
    height : (float, float)
        p_z range [m].
    twist : (float, float)
        tau range [rad] of the agents' alternating twist.
    free_extension : (float, float)
        e range: a free rod's length is L + e dL (N > 6).
    tilt_fraction : float
        Way-points tilt by at most this fraction of ``max_tilt`` (the arcs between them may
        use the rest: agents moving one at a time tilt the load on the way).
    max_tries : int
        Draws per way-point before giving up.
    sides : tuple of int, optional
        The side of its node's rod each agent stands on (+1: its twist counter-clockwise,
        -1: clockwise; :func:`~swarm_planner.local_planner.sides`). Default alternating by
        index, +1 first, as the start and goal states are made. A swarm that lost agents
        keeps its agents' sides, which no longer alternate by the new indices (oct8 without
        agent 2: +, -, -, +, -, +, -); with the default every way-point would put agents
        3-7 on the other side of their rods, which they cannot cross under, so no arc but
        the failed ones' kept progress connects the start (fig4, kill 2@40).
    carrying : tuple of int, optional
        The six carriers of every way-point (default, N > 6: the weight's choice); a plan
        with a reserve (:attr:`~swarm_planner.local_planner.LocalPlanner.reserve`) fixes them.
    """

    height: tuple[float, float] = (0.14, 0.26)
    twist: tuple[float, float] = (float(np.deg2rad(20.0)), float(np.deg2rad(45.0)))
    free_extension: tuple[float, float] = (0.02, 0.15)
    tilt_fraction: float = 0.5
    max_tries: int = 200
    sides: tuple[int, ...] | None = None
    carrying: tuple[int, ...] | None = None


#: What a planning budget counts (:attr:`RoadmapConfig.clock`), and its unit in messages.
CLOCKS = ('wall', 'cpu', 'steps')
_UNITS = {'wall': 's, wall', 'cpu': 's, cpu', 'steps': 'time-steps'}


@dataclass(frozen=True)
class RoadmapConfig:
    """The road map's search parameters.

    Attributes
    ----------
    k : int
        Candidate edges per vertex (nearest neighbours; at least 1).
    radius : float
        Longest candidate edge [m] (Euclidean in C; positive, ``math.inf`` for no bound).
    batch : int
        Way-points added whenever no candidate path is left (at least 1; 1 grows the road
        map one way-point at a time, so its size is the vertices a query needed).
    max_vertices : int
        The road map stops growing here.
    time_limit : float
        Planning budget, in the unit of ``clock``.
    clock : {'wall', 'cpu', 'steps'}
        What ``time_limit`` counts: wall-clock time [s], this process's CPU time [s] (robust
        on a machine shared with other work), or the local planner's time-steps spent on the
        road map's arcs (:attr:`Roadmap.rounds`): the same budget on any machine, so that a
        query's outcome depends on its seed alone. Wall and CPU time are reported either way.
    max_rounds : int, optional
        Time-steps per arc at most (default the scenario's ``max_steps``).
    extend : float
        A failed crawling arc whose best configuration is at least this far [m; in C] from
        its start adds that configuration as a way-point, with the arc up to it (the crawl's
        progress is kept, as an RRT keeps a blocked extension); 0 disables it. Not used by the
        straight-line baseline.
    """

    k: int = 10
    radius: float = 3.0
    batch: int = 15
    max_vertices: int = 400
    time_limit: float = 60.0
    clock: str = 'wall'
    max_rounds: int | None = None
    extend: float = 0.5

    def __post_init__(self) -> None:
        """Reject a batch that cannot grow the road map, a k or radius with no edge, a clock."""
        if self.clock not in CLOCKS:
            raise ValueError(f'clock must be one of {CLOCKS}, got {self.clock!r}')
        for name in ('batch', 'k'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or value < 1:
                raise ValueError(f'{name} must be an integer >= 1, got {value!r}')
        if isinstance(self.radius, bool) or not isinstance(self.radius, (int, float)) \
                or not self.radius > 0.0:
            raise ValueError(f'radius must be a positive number (inf: no bound), got '
                             f'{self.radius!r}')


@dataclass
class PlanResult:
    """A planning query's outcome.

    Attributes
    ----------
    solved : bool
    reason : str
        Why it failed ('' if solved).
    waypoints : list of CState
        The way-points along the plan, c_0 first and c_f last, in the path's labelling.
    path : list of CState
        Every configuration along the plan.
    events : list of Event
        Crawls, releases and grasps along the path (indices into ``path``).
    vertices : int
        Way-points in the road map (c_0 and c_f included).
    candidate_edges : int
        Candidate (directed) edges in the last road map searched.
    arcs_tried, arcs_ok : int
        Arcs the local planner populated / that succeeded.
    planning_s, cpu_s : float
        Wall-clock and process CPU time [s].
    """

    solved: bool
    reason: str
    waypoints: list[CState] = field(default_factory=list)
    path: list[CState] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    vertices: int = 0
    candidate_edges: int = 0
    arcs_tried: int = 0
    arcs_ok: int = 0
    planning_s: float = 0.0
    cpu_s: float = 0.0
    #: Configurations of the pick-up at the start of ``path`` (Fig. 6; 0 if none).
    pickup_steps: int = 0

    @property
    def switches(self) -> int:
        """Load hand-overs along the path (grasps after the pick-up)."""
        return sum(1 for e in self.events if e.kind == 'grasp' and e.index > self.pickup_steps)

    @property
    def length(self) -> float:
        """Path length in C [m] (Eq. 5's coordinates)."""
        if len(self.path) < 2:
            return 0.0
        c = np.stack([s.c for s in self.path])
        return float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))


def make_planner(scenario: Scenario, shortening: float = 1.0,
                 **world_options: float) -> LocalPlanner:
    """Build the constraint model, the collision world and the local planner of a scenario.

    ``shortening`` is the local planner's weight of zeta_i's rod-shortening term (1: as
    printed); ``world_options`` go to :meth:`CollisionWorld.from_scenario`.
    """
    space = CSpace(scenario.platform, max_substep=scenario.limits.step,
                   tension_release=scenario.limits.release_in_tension)
    world = CollisionWorld.from_scenario(scenario, **world_options)
    return LocalPlanner(space, world, scenario.limits, shortening=shortening)


class Roadmap:
    """Gamma = (V, E) for one scenario: way-points, candidate edges and cached arcs.

    Parameters
    ----------
    planner : LocalPlanner
        The local planner (its space, world and limits define admissibility).
    field : ndarray, shape (2, 2)
        ((x_min, x_max), (y_min, y_max)) [m].
    connector : {'crawl', 'straight'}
        Swarm-CPRM's individual-decision local planner, or the straight-line baseline.
    sampler : SamplerConfig
    config : RoadmapConfig
    """

    def __init__(self, planner: LocalPlanner, field: FloatArray, connector: str = 'crawl',
                 sampler: SamplerConfig = SamplerConfig(),
                 config: RoadmapConfig = RoadmapConfig()) -> None:
        if connector not in CONNECTORS:
            raise ValueError(f'connector must be one of {CONNECTORS}, got {connector!r}')
        self.planner = planner
        self.space = planner.space
        self.field = np.asarray(field, dtype=float)
        self.connector = connector
        self.sampler = sampler
        self.config = config
        self.vertices: list[CState] = []
        self._c = np.zeros((0, 5 * self.space.n))
        self._sides = np.zeros((0, self.space.n), dtype=np.int8)
        #: The neighbour table: _d[i, j] = :meth:`_distances` (i, j), grown by a row and a
        #: column per way-point (:meth:`add_vertex`), not rebuilt per search.
        self._d = np.zeros((0, 0))
        #: Cached arcs, keyed by (from, to) vertex indices; failures as well.
        self.arcs: dict[tuple[int, int], Arc] = {}
        self.arcs_tried = 0
        #: The local planner's time-steps spent on this road map: its arcs' (cached or not,
        #: successful or not) and a pick-up's (:func:`plan_scenario`); the ``'steps'`` clock.
        self.rounds = 0
        self._progress: Callable[[int, int], None] | None = None
        #: The last query's (c_0, c_f) vertex indices (:meth:`plan`; :meth:`resume`).
        self.query: tuple[int, int] | None = None
        #: The candidate edges and the path being checked where the budget cut the search
        #: off (:meth:`_lazy_search`), for :meth:`resume`.
        self._cut_off: tuple[dict[tuple[int, int], float], list[int] | None] | None = None
        #: Why the sampler's draws were rejected, by cause (a failed pose, ``'tension'``, or
        #: the violated bound: ``'collision'``, ``'tilt'``, ``'phi'``, ...): a road map whose
        #: sampler finds nothing says why.
        self.rejected: Counter[str] = Counter()

    # -- vertices -----------------------------------------------------------------------

    def add_vertex(self, state: CState) -> int:
        """Add a way-point; return its index. Its distances join the neighbour table."""
        self.vertices.append(state)
        self._c = np.vstack([self._c, state.c])
        self._sides = np.vstack([self._sides, sides(state)])
        v = len(self.vertices) - 1
        d = np.empty((v + 1, v + 1))
        d[:v, :v] = self._d
        everyone = slice(None)
        d[v] = self._distances(v, everyone)
        d[:, v] = self._distances(everyone, v)
        self._d = d
        return v

    def sample(self, rng: np.random.Generator) -> CState | None:
        """Draw one admissible way-point (the module docstring's sampler), or None."""
        sp = self.space
        lim = self.planner.limits
        cfg = self.sampler
        inset = sp.platform.radius + 0.5 * sp.L
        (x0, x1), (y0, y1) = self.field
        sign = ((-1.0) ** np.arange(sp.n) if cfg.sides is None
                else np.asarray(cfg.sides, dtype=float))
        if sign.shape != (sp.n,) or not np.all(np.abs(sign) == 1.0):
            raise ValueError(f'sides must be {sp.n} values of +1 or -1, got {cfg.sides}')
        for _ in range(cfg.max_tries):
            p = np.array([rng.uniform(x0 + inset, x1 - inset),
                          rng.uniform(y0 + inset, y1 - inset), rng.uniform(*cfg.height)])
            tilt = rng.uniform(0.0, cfg.tilt_fraction * lim.max_tilt)
            axis = rng.uniform(0.0, 2.0 * np.pi)
            pose = LoadPose.from_euler(p, rng.uniform(-np.pi, np.pi), tilt * np.cos(axis),
                                       tilt * np.sin(axis))
            twist = rng.uniform(*cfg.twist, sp.n) * sign
            try:
                s = sp.initial_state(pose, twist, carrying=cfg.carrying,
                                     free_extension=rng.uniform(*cfg.free_extension))
            except MoveError as err:
                self.rejected[err.reason] += 1
                continue
            if sp.tension_release and sp.in_tension(s) is not None:
                # A carrier in tension would let go: the load does not rest here.
                self.rejected['tension'] += 1
                continue
            why = self.planner.violation(s)
            if not why:
                return s
            self.rejected[why] += 1
        return None

    def grow(self, count: int, rng: np.random.Generator) -> int:
        """Add up to ``count`` sampled way-points; return how many were added."""
        added = 0
        for _ in range(count):
            s = self.sample(rng)
            if s is not None:
                self.add_vertex(s)
                added += 1
        return added

    # -- distances and candidate edges --------------------------------------------------

    def _distances(self, i: int | slice, j: int | slice) -> FloatArray:
        """Return |c_i - c_j| over the congruent copies of c_j that keep the sides.

        ``i`` and ``j`` are a way-point's index and ``slice(None)`` (every way-point), either
        way round: a row of the neighbour table, or a column. For a regular polygon, the
        copies of c_j considered are those that keep every agent on the side of its node it
        has in c_i (see :meth:`LocalPlanner.congruent_target`); a pair with none is
        infinitely far.
        """
        c, side = self._c, self._sides
        if not self.planner.symmetric:
            return np.linalg.norm(c[j] - c[i], axis=-1)
        n = self.space.n
        cj = c[j]
        agents = cj[..., :2 * n].reshape(*cj.shape[:-1], n, 2)
        nodes = cj[..., 2 * n:].reshape(*cj.shape[:-1], n, 3)
        best = np.full(len(c), np.inf)
        for k in range(n):
            ok = np.all(np.roll(side[j], -k, axis=-1) == side[i], axis=-1)
            ck = np.concatenate([np.roll(agents, -k, axis=-2).reshape(*cj.shape[:-1], -1),
                                 np.roll(nodes, -k, axis=-2).reshape(*cj.shape[:-1], -1)],
                                axis=-1)
            d = np.linalg.norm(ck - c[i], axis=-1)
            best = np.where(ok, np.minimum(best, d), best)
        return best

    def candidate_edges(self) -> dict[tuple[int, int], float]:
        """Return the candidate edges (k nearest within ``radius``), minus the failed arcs.

        Keys are directed (from, to) vertex pairs; values the weights: the arc's length in C
        when it has been populated, the straight distance otherwise. The distances come from
        the neighbour table, O(V k) per call plus a sort per row.
        """
        edges: dict[tuple[int, int], float] = {}
        for i in range(len(self.vertices)):
            d = self._d[i].copy()
            d[i] = np.inf
            for j in np.argsort(d)[:self.config.k]:
                if d[j] > self.config.radius or d[j] == np.inf:   # inf: itself, or no copy
                    break
                for a, b in ((i, int(j)), (int(j), i)):
                    arc = self.arcs.get((a, b))
                    if arc is None:
                        edges[(a, b)] = max(float(d[j]), 1e-9)
                    elif arc.success:
                        edges[(a, b)] = max(arc.length, 1e-9)
        return edges

    # -- arcs ---------------------------------------------------------------------------

    def connect(self, a: int, b: int, rng: np.random.Generator) -> Arc:
        """Populate (or fetch from the cache) the arc from way-point a to way-point b."""
        key = (a, b)
        if key not in self.arcs:
            start, target = self.vertices[a], self.vertices[b]
            if self.connector == 'crawl':
                arc = self.planner.arc(start, target, rng, self.config.max_rounds)
            else:
                arc = self.planner.straight_arc(start, target)
            self.arcs[key] = arc
            self.arcs_tried += 1
            self.rounds += arc.rounds
            if self._progress is not None:
                self._progress(len(self.vertices), self.arcs_tried)
            if not arc.success and self.connector == 'crawl' and self.config.extend > 0.0:
                self._keep_progress(a, arc)
        return self.arcs[key]

    def _keep_progress(self, a: int, arc: Arc) -> None:
        """Add a failed arc's best configuration as a way-point, reached by its first part.

        The best, that is, among those whose free rods hang no longer than a sampled
        way-point's (``sampler.free_extension``): the swarm comes to rest on a way-point, and
        a load let go of falls through the slack of the free rod that catches it. A crawl's
        free rods hang anywhere in (L, L + dL]; kept as they were, they gave fig4's re-plans
        way-points with a free rod at L + 0.58 dL (kill 2@40, seed 0; docs/RESULTS.md,
        faults, "Session 8").
        """
        if arc.best <= 0 or len(self.vertices) >= self.config.max_vertices:
            return
        longest = self.space.L + self.sampler.free_extension[1] * self.space.dL + 1e-9
        best = next((k for k in range(arc.best, 0, -1)
                     if np.all(arc.states[k].rod_lengths[~arc.states[k].carrying] <= longest)),
                    0)
        if best == 0:
            return
        end = arc.states[best]
        if np.linalg.norm(end.c - arc.states[0].c) < self.config.extend:
            return
        v = self.add_vertex(end)
        head = [e for e in arc.events if e.index <= best]
        self.arcs[(a, v)] = Arc(True, '', arc.states[:best + 1], head, 0,
                                arc.rounds, arc.moves)

    # -- the query ----------------------------------------------------------------------

    def plan(self, start: CState, goal: CState, rng: np.random.Generator,
             time_limit: float | None = None,
             progress: Callable[[int, int], None] | None = None) -> PlanResult:
        """Find a path from c_0 to c_f (Algorithm 1), growing the road map as needed.

        Parameters
        ----------
        start, goal : CState
            c_0 and c_f (added as vertices).
        rng : numpy.random.Generator
            The sampler's and the local planner's randomness.
        time_limit : float, optional
            Budget (default ``config.time_limit``; in the unit of ``config.clock``).
        progress : callable, optional
            Called as ``progress(vertices, arcs_tried)`` after every arc.
        """
        t0, c0 = time.perf_counter(), time.process_time()
        for s, name in ((start, 'start'), (goal, 'goal')):
            why = self.planner.violation(s)
            if why:
                return PlanResult(False, f'{name} configuration not admissible ({why})',
                                  planning_s=time.perf_counter() - t0,
                                  cpu_s=time.process_time() - c0)
        self.query = (self.add_vertex(start), self.add_vertex(goal))
        self._cut_off = None
        return self._search(*self.query, rng, time_limit, progress)

    def resume(self, rng: np.random.Generator, time_limit: float | None = None,
               progress: Callable[[int, int], None] | None = None) -> PlanResult:
        """Go on with the last query (:meth:`plan`) for another budget, where it stopped.

        Its way-points, arcs and failed arcs are all kept, and the candidate path whose
        check the budget cut off is checked on: the same search as one with the two budgets
        together (but for a tie in the shortest paths, which the edges' order may break
        otherwise).
        """
        if self.query is None:
            raise ValueError('resume: no query was planned on this road map')
        return self._search(*self.query, rng, time_limit, progress)

    def _search(self, ia: int, ib: int, rng: np.random.Generator, time_limit: float | None,
                progress: Callable[[int, int], None] | None) -> PlanResult:
        """Search from vertex ``ia`` to ``ib``, growing the road map (:meth:`plan`)."""
        t0, c0 = time.perf_counter(), time.process_time()
        self._progress = progress
        clock = self._clock()
        k0 = clock()
        budget = self.config.time_limit if time_limit is None else float(time_limit)
        tried0 = self.arcs_tried

        def result(solved: bool, reason: str, path_idx: list[int] | None = None
                   ) -> PlanResult:
            out = PlanResult(solved, reason, vertices=len(self.vertices),
                             arcs_tried=self.arcs_tried - tried0,
                             arcs_ok=sum(1 for a in self.arcs.values() if a.success),
                             planning_s=time.perf_counter() - t0,
                             cpu_s=time.process_time() - c0)
            if path_idx is not None:
                self._assemble(path_idx, out)
            return out

        edges = 0
        while True:
            if self._cut_off is not None:      # resumed: the search that the budget cut off
                (candidates, pending), self._cut_off = self._cut_off, None
            else:
                candidates, pending = self.candidate_edges(), None
            edges = max(edges, len(candidates))
            found = self._lazy_search(candidates, ia, ib, rng, k0, budget, pending)
            if found is not None:
                out = result(True, '', found)
                out.candidate_edges = edges
                return out
            if clock() - k0 > budget:
                out = result(False, f'time limit ({budget:g} '
                             f'{_UNITS[self.config.clock]}) reached')
                out.candidate_edges = edges
                return out
            if len(self.vertices) >= self.config.max_vertices:
                out = result(False, f'road map full ({self.config.max_vertices} vertices)')
                out.candidate_edges = edges
                return out
            if self.grow(min(self.config.batch, self.config.max_vertices
                             - len(self.vertices)), rng) == 0:
                causes = ', '.join(f'{why} {n}' for why, n in self.rejected.most_common())
                out = result(False, 'the sampler finds no admissible way-points (draws '
                             f'rejected: {causes})')
                out.candidate_edges = edges
                return out

    def _clock(self) -> Callable[[], float]:
        """Return the clock the time limit counts (see :class:`RoadmapConfig`)."""
        if self.config.clock == 'steps':
            return lambda: float(self.rounds)
        return time.perf_counter if self.config.clock == 'wall' else time.process_time

    def _lazy_search(self, edges: dict[tuple[int, int], float], ia: int, ib: int,
                     rng: np.random.Generator, t0: float, budget: float,
                     pending: list[int] | None = None) -> list[int] | None:
        """Shortest candidate paths, checked arc by arc; return a verified path or None.

        Where the budget cuts the search off, its candidate edges (as the checks left them)
        and the path being checked (``pending``) are kept, and a resumed query
        (:meth:`resume`) goes on with them: the search that it would have been uncut.
        """
        m = len(self.vertices)
        clock = self._clock()
        while True:
            if clock() - t0 > budget:
                self._cut_off = (edges, pending)
                return None
            if not edges:
                return None
            path, pending = pending, None
            if path is None:
                keys = list(edges)
                rows = [a for a, _ in keys]
                cols = [b for _, b in keys]
                graph = csr_matrix(([edges[k] for k in keys], (rows, cols)), shape=(m, m))
                dist, pred = dijkstra(graph, indices=ia, return_predecessors=True)
                if not np.isfinite(dist[ib]):
                    return None
                path = [ib]
                while path[-1] != ia:
                    path.append(int(pred[path[-1]]))
                path.reverse()
            ok = True
            pairs = list(zip(path[:-1], path[1:]))
            # Check from both ends alternately (Lazy PRM): failures near the goal show early.
            order = [pairs[k // 2] if k % 2 == 0 else pairs[-1 - k // 2]
                     for k in range(len(pairs))]
            for k, (a, b) in enumerate(order):
                arc = self.connect(a, b, rng)
                if not arc.success:
                    del edges[(a, b)]
                    ok = False
                    break
                edges[(a, b)] = max(arc.length, 1e-9)
                # Out of budget with arcs of the path left to check: stop here. A path whose
                # last arc ran past the budget is verified, and returned.
                if k < len(order) - 1 and clock() - t0 > budget:
                    self._cut_off = (edges, path)
                    return None
            if ok:
                return path

    def _assemble(self, path_idx: list[int], out: PlanResult) -> None:
        """Chain the arcs along the path, relabelled so that the agents keep their identity."""
        shift = 0
        states: list[CState] = [self.vertices[path_idx[0]]]
        waypoints: list[CState] = [states[0]]
        events: list[Event] = []
        for a, b in zip(path_idx[:-1], path_idx[1:]):
            arc = self.arcs[(a, b)]
            offset = len(states) - 1
            for st in arc.states[1:]:
                states.append(relabel(self.space, st, shift) if shift else st)
            for e in arc.events:
                agent = (e.agent - shift) % self.space.n
                events.append(Event(e.index + offset, e.kind, agent))
            shift = (shift + arc.shift) % self.space.n
            waypoints.append(states[-1])
        out.path, out.waypoints, out.events = states, waypoints, events


def holds_load(planner: LocalPlanner, scenario: Scenario) -> bool:
    """Whether the scenario's start agents hold the load (six rods at L, the rest in range)."""
    if scenario.start_agents is None:
        return True
    sp = planner.space
    pose = scenario.start_pose
    ell = np.linalg.norm(pose.position + sp.b @ pose.rotation.T
                         - np.column_stack([scenario.start_agents, np.zeros(sp.n)]), axis=1)
    short = np.sort(ell)
    return bool(np.all(np.abs(short[:CARRYING_AGENTS] - sp.L) < 1e-6)
                and np.all(short <= sp.L + sp.dL + 1e-9))


#: A free rod's length at c_0 and c_f (N > 6; by the inverse kinematics, and a re-plan's
#: goal, :func:`swarm_planner.degraded.held_goal`), L + e dL: e the sampler's largest
#: (:class:`SamplerConfig`), 9 mm beyond L in fig4. With e = 0.5 (30 mm):
#: - where a carrier in tension lets go (``limits.release_in_tension``) the load comes down
#:   onto the free rod that goes taut first, by its slack: fig4's level start (which rests
#:   on four rods, two carriers at zero force) tilted 17.6 deg in the sim at the first step,
#:   and with the planner modelling the release no plan left it (seeds 0 and 1: the road
#:   map full at 400 vertices; docs/RESULTS.md);
#: - a free agent farther than epsilon from its goal position steps along zeta_i, whose
#:   -(l_i - L) grad g_i pulls it toward L: it balanced ~12 mm short of a re-plan's goal and
#:   the arc stalled (fig4 without agent 2, seed 0's settled starts of agents 5 and 7: 0 and
#:   2 of 12 arcs from way-points within 0.5 m reached the goal; 7 and 4 of 12 with 0.15).
REST_FREE_EXTENSION = 0.15


def start_state(planner: LocalPlanner, scenario: Scenario,
                twist: float = float(np.deg2rad(30.0))) -> CState:
    """Return c_0: the load's start pose held at L.

    By the scenario's start agents if they hold it (:func:`holds_load`), else by the inverse
    kinematics at L (alternating twists of ``twist``): where agents that start elsewhere
    come to grasp it (:func:`plan_scenario`).
    """
    sp = planner.space
    if scenario.start_agents is not None and holds_load(planner, scenario):
        ell = np.linalg.norm(scenario.start_pose.position
                             + sp.b @ scenario.start_pose.rotation.T
                             - np.column_stack([scenario.start_agents, np.zeros(sp.n)]),
                             axis=1)
        carrying = np.argsort(ell)[:CARRYING_AGENTS]
        return sp.state(scenario.start_agents, scenario.start_pose, np.sort(carrying))
    return sp.initial_state(scenario.start_pose, twist, free_extension=REST_FREE_EXTENSION)


def goal_state(planner: LocalPlanner, scenario: Scenario,
               twist: float = float(np.deg2rad(30.0))) -> CState:
    """Return c_f: the goal pose with the agents by the inverse kinematics at L."""
    return planner.space.initial_state(scenario.goal_pose, twist,
                                       free_extension=REST_FREE_EXTENSION)


def plan_scenario(scenario: Scenario, rng: np.random.Generator,
                  connector: str = 'crawl', config: RoadmapConfig = RoadmapConfig(),
                  sampler: SamplerConfig = SamplerConfig(),
                  planner: LocalPlanner | None = None,
                  progress: Callable[[int, int], None] | None = None
                  ) -> tuple[PlanResult, Roadmap]:
    """Plan a scenario end to end: the pick-up if the agents start elsewhere, then the carry.

    If the scenario's start agents do not hold the load (Fig. 6), they first walk to their
    grasp positions under the resting load (:func:`~swarm_planner.local_planner.approach`);
    the road map then plans from the grasp configuration to the goal, and the two paths are
    joined (the carry relabelled to the agents' identities).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    planner = make_planner(scenario) if planner is None else planner
    roadmap = Roadmap(planner, scenario.field, connector, sampler, config)
    clock = roadmap._clock()
    k0 = clock()
    c_0, c_f = start_state(planner, scenario), goal_state(planner, scenario)
    pickup: Arc | None = None
    if not holds_load(planner, scenario):
        pickup = approach(planner, scenario.start_agents, c_0, rng, config.max_rounds)
        if not pickup.success:
            return PlanResult(False, f'pick-up failed ({pickup.reason})', path=pickup.states,
                              events=pickup.events, planning_s=time.perf_counter() - t0,
                              cpu_s=time.process_time() - c0), roadmap
        roadmap.rounds += pickup.rounds   # the pick-up's time-steps count as the arcs' do
    budget = config.time_limit - (clock() - k0)
    result = roadmap.plan(c_0, c_f, rng, time_limit=budget, progress=progress)
    result.planning_s = time.perf_counter() - t0
    result.cpu_s = time.process_time() - c0
    if pickup is not None:
        k = pickup.shift
        carry = [relabel(planner.space, st, k) for st in result.path]
        offset = len(pickup.states) - 1
        events = list(pickup.events)
        events += [Event(e.index + offset, e.kind, (e.agent - k) % planner.space.n)
                   for e in result.events]
        result.path = pickup.states[:-1] + carry if result.solved else pickup.states
        result.waypoints = [pickup.states[0]] + [relabel(planner.space, w, k)
                                                 for w in result.waypoints]
        result.events = events if result.solved else list(pickup.events)
        result.pickup_steps = len(pickup.states) - 1
    return result, roadmap


def mean_way_point_gap(result: PlanResult) -> float:
    """Return the mean distance in C between consecutive way-points of a plan [m]."""
    if len(result.waypoints) < 2:
        return math.nan
    c = np.stack([w.c for w in result.waypoints])
    return float(np.mean(np.linalg.norm(np.diff(c, axis=0), axis=1)))


def verify_path(planner: LocalPlanner, path: list[CState], pickup_steps: int = 0
                ) -> dict[str, float | int]:
    """Check every configuration of a path; return the worst figures (the Fig. 4 target).

    Carrying phase (from ``pickup_steps`` on): exactly six rods at L (the largest error
    |l_i - L| [m]), the free rods in (L, L + dL] (violations counted), rigidity (the largest
    error of the 3N - 6 platform distances and of |x_i^p - x_j^p| = |b_i - b_j| over all
    pairs [m]), collisions (Sec. V-A), tilt [deg] against the bound, Phi against Phi_0, and
    one agent moving at a time by at most epsilon. Pick-up phase: the agents' bodies only.
    """
    sp = planner.space
    b = sp.b
    iu = np.triu_indices(sp.n, 1)
    ref = np.linalg.norm(b[:, None] - b[None], axis=-1)[iu]
    out: dict[str, float | int] = {
        'configurations': len(path), 'carriers_not_six': 0, 'rod_error_m': 0.0,
        'free_rod_violations': 0, 'rigidity_error_m': 0.0, 'collisions': 0,
        'max_tilt_deg': 0.0, 'tilt_violations': 0, 'max_phi': 0.0, 'phi_violations': 0,
        'multi_agent_moves': 0, 'max_step_m': 0.0}
    for k, s in enumerate(path):
        if k:
            moved = np.linalg.norm(s.agents - path[k - 1].agents, axis=1)
            out['multi_agent_moves'] += int(np.count_nonzero(moved > 1e-12) > 1)
            out['max_step_m'] = max(out['max_step_m'], float(moved.max()))
        if k < pickup_steps:
            out['collisions'] += sum(planner.world.agent_collides(s.agents, i)
                                     for i in range(sp.n))
            continue
        ell = s.rod_lengths
        out['carriers_not_six'] += int(s.carrying.sum() != CARRYING_AGENTS)
        out['rod_error_m'] = max(out['rod_error_m'],
                                 float(np.max(np.abs(ell[s.carrying] - sp.L))))
        free = ell[~s.carrying]
        out['free_rod_violations'] += int(np.sum((free < sp.L - 1e-9)
                                                 | (free > sp.L + sp.dL + 1e-9)))
        dist = np.linalg.norm(s.nodes[:, None] - s.nodes[None], axis=-1)[iu]
        out['rigidity_error_m'] = max(out['rigidity_error_m'],
                                      float(np.max(np.abs(dist - ref))))
        out['collisions'] += int(planner.collides(s))
        t = float(np.rad2deg(np.arccos(np.clip(s.rotation[2, 2], -1.0, 1.0))))
        out['max_tilt_deg'] = max(out['max_tilt_deg'], t)
        out['tilt_violations'] += int(t > np.rad2deg(planner.limits.max_tilt) + 1e-6)
        ph = fast_phi(s)
        out['max_phi'] = max(out['max_phi'], ph)
        out['phi_violations'] += int(not ph < planner.limits.cond_bound)
    return out
