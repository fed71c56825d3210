"""The local planner of Swarm-CPRM (Sec. V-B, V-C, Eq. 6-7, Algorithm 1): way-point to way-point.

The individual-decision scheme (Algorithm 1)
--------------------------------------------
Between way-points c^(m) and c^(n) the agents take turns: at every time-step each agent, one
at a time and in a random order, moves on the floor by the same step epsilon (Sec. V-B: the
step size is equal for all agents) along its objective (Algorithm 1)

    zeta_i = v_i - (l_i - L) grad g_i,

v_i = pi_i(c^(n) - c) the way-point difference on its own two coordinates (taken from the
current configuration, so that a detour is made good), grad g_i the gradient of its rod length
on its position; the second term shortens a free rod (l_i > L) towards L and is zero for a
carrying rod (weighted by ``shortening``: 1 as printed, the planner's arcs; the agents
stepping on their estimates weight it by :data:`swarm_agent.core.SHORTENING_GAIN`). The
other agents hold their positions and the load complies: the constraint
model of :mod:`swarm_planner.cspace` (Eq. 6's projection onto K_G, Eq. 7's step and a
corrector; every carrying rod at L, the load rigid) gives the load's new pose and, for N > 6,
the hand-overs that the load's weight decides (a free rod pushed to L takes over from a
carrier). An agent within epsilon of its way-point position steps exactly onto it.

Every step keeps, at every configuration (:meth:`LocalPlanner.violation`):

- the five collision checks of Sec. V-A and the walls (:mod:`swarm_planner.collision`);
- the tilt bound: the angle between the load's normal and the vertical <= ``max_tilt``;
- the condition-number bound Phi(c) = cond(J_C) < Phi_0 (Sec. V-C; the calibrated bound of
  :data:`swarm_planner.cspace.PHI_0` unless the scenario gives another);
- the rods: six carrying at L, the others in (L, L + dL] (the constraint model refuses the
  rest).

Crawling (Sec. V-B, V-C)
------------------------
When the straight step is refused, the agent crawls on what blocks it: the contacts closer
than ``crawl_margin`` (:meth:`~swarm_planner.collision.CollisionWorld.proximities`, and the
tilt bound as one more constraint) whose distance the straight step would reduce are the
active constraints; their gradients *on the agent's own two coordinates* (for a carrier,
through the load's compliance: dh/dx_i = dh/dx_i|direct + dh/dz dz/dx_i, z the load's pose)
span what the step must not enter. The step is then Eq. 6 restricted to the agent's plane: its
objective projected onto the null space of the active gradients, or, where that is empty or
zero (a head-on contact, a corner), along one of the active constraints' tangents that the
others admit, the one that brings the agent nearest its way-point position (the paper: "crawl
on the obstacle minimizing ||v_i||"); a contact already closer than a small buffer adds a push
back out along its gradient. The step length stays epsilon.

Release and grasp (eta > 6)
---------------------------
With more than six agents, a carrier whose every step is refused releases the load: one free
agent whose rod is close to L takes over (the load settles onto it, its rod now at L), and
the released agent moves as a free agent; its rod lengthens. A carrier that must be free at the
way-point also hands over as soon as a free agent that must carry there has its rod near L.
Arriving with every agent on its way-point position, the carrying set is made the way-point's.

A reserve (issue 7's spare policy ``'reserve'``)
-----------------------------------------------
Agents named the :attr:`LocalPlanner.reserve` keep their rods free and slack: a reserve's
shortening term holds its rod at :data:`RESERVE_EXTENSION` of dL beyond L (from either
side), and a step that leaves a reserve's rod shorter than L + :data:`RESERVE_MIN_EXTENSION`
dL, or carrying, is refused (``'reserve'``) unless it was so already and the step does not
shorten it further, and a carrier that lets go does not hand the load to a reserve. So
which six rods carry is fixed; when a carrier dies the load sinks onto the reserve's rod.

Targets: the closest congruent configuration
--------------------------------------------
For a regular polygon the way-point's N congruent configurations (Sec. V-C: agent i in the
place of agent i + k, the same physical configuration) are all targets; the arc heads for the
one nearest the start (chosen once, at the start of the arc: re-choosing during the arc lets
two nearly equidistant labelings alternate) and reports its ``shift`` k.

An arc succeeds when every agent stands on its target position and the load's pose equals the
target's to 1e-6 (an arc can end on a neighbouring solution branch of the forward kinematics:
that is a failure, ``reason='branch'``). It fails when a whole time-step passes with no agent
able to move (``'blocked'``), when the agents stop getting closer (``'stalled'``), or after
``max_rounds`` time-steps (``'max_steps'``).

Levelling (:meth:`LocalPlanner.level`): a start tilted beyond the bound (the load settled
on the agents left after a death), or with a node below the floor bound or Phi beyond Phi_0,
is levelled by a descent of the tilt, one carrier a step along d n_z / d x_i, every
configuration checked and no violated bound growing; the road map then plans from inside the
bounds.

The live agent node calls :meth:`LocalPlanner.agent_step`: *agent i's next step toward the
way-point, given the current configuration*.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.types import CARRYING_AGENTS, Configuration, Limits, LoadPose
from .collision import CollisionWorld
from .cspace import (closest_congruent, congruent_configurations, CSpace, CState,
                     is_regular_polygon, MoveError)

FloatArray = NDArray[np.float64]

#: Reasons for a refused step or a failed arc.
REASONS = ('collision', 'tilt', 'phi', 'floor', 'overextended', 'blocked', 'singular',
           'unreachable', 'reserve', 'stalled', 'max_steps', 'branch', 'invalid_start',
           'invalid_target')
#: The bounds that a configuration on estimates may lie beyond and recover from
#: (:meth:`LocalPlanner.relaxed_bounds`): the tilt, the floor, Phi.
RECOVERABLE = ('tilt', 'floor', 'phi')
#: A reserve's rod rests at L + this dL (:attr:`LocalPlanner.reserve`): 12 mm in fig4. A
#: compromise: the agents' beliefs of the rods are off by 1-4 cm (fig4 without a fault, the
#: beliefs' load nodes 21 / 43 mm off at p50 / p90; docs/RESULTS.md, faults, "Session
#: 17"), and the longer the slack the farther the load sinks onto the rod when a carrier
#: dies, or does not reach it: oct8free, kill 2@30 and 4@45, a reserve 28 mm slack was not
#: caught (the five rods left reach a singular pose with its rod 7.5 mm slack).
RESERVE_EXTENSION = 0.2
#: A step may not leave a reserve's rod shorter than L + this dL (6 mm in fig4).
RESERVE_MIN_EXTENSION = 0.1


@dataclass(frozen=True)
class Bounds:
    """The bounds of admissibility that a configuration keeps (:meth:`LocalPlanner.violation`).

    Attributes
    ----------
    cos_tilt : float
        n_z, the vertical component of the load's normal, at least this: cos(max_tilt).
    min_height : float
        The lowest load node at least this high [m]: an agent's height.
    cond_bound : float
        Phi(c) below this: Phi_0.
    """

    cos_tilt: float
    min_height: float
    cond_bound: float


@dataclass(frozen=True)
class AgentStep:
    """Agent i's step on its turn (:meth:`LocalPlanner.agent_step`).

    Attributes
    ----------
    agent : int
        i.
    mode : str
        ``'advance'`` (along zeta_i), ``'crawl'`` (on an obstacle or bound), ``'release'`` (it
        handed the load over, then stepped), ``'level'`` (recovering beyond the tilt bound: a
        carrier's step that raises n_z, :meth:`LocalPlanner.agent_step`), ``'arrived'`` (on
        its way-point position; no move) or ``'wait'`` (no admissible step this turn).
    delta : ndarray, shape (2,)
        The displacement taken [m; world frame] (zero for ``'arrived'`` and ``'wait'``).
    states : tuple of CState
        The configurations the step passes through, in order (a hand-over's settling, then the
        step); empty when the agent does not move.
    grasped, released : tuple of int
        The agents that took over / let go of the load during the step.
    reason : str
        Why the straight step was refused (for ``'crawl'``, ``'release'`` and ``'wait'``).
    """

    agent: int
    mode: str
    delta: FloatArray
    states: tuple[CState, ...] = ()
    grasped: tuple[int, ...] = ()
    released: tuple[int, ...] = ()
    reason: str = ''

    @property
    def state(self) -> CState | None:
        """The configuration after the step (None when the agent did not move)."""
        return self.states[-1] if self.states else None


@dataclass(frozen=True)
class Event:
    """Something that happened along an arc: ``kind`` in {'crawl', 'release', 'grasp'}."""

    index: int          #: the path index of the configuration it led to
    kind: str
    agent: int


@dataclass
class Arc:
    """The result of connecting two way-points.

    Attributes
    ----------
    success : bool
    reason : str
        Why it failed ('' on success); one of :data:`REASONS`.
    states : list of CState
        Every configuration, from the start to the end (the target on success).
    events : list of Event
        Crawls, releases and grasps.
    shift : int
        The congruent configuration k of the target that was used (0 if none).
    rounds : int
        Time-steps used.
    moves : int
        Agent steps taken.
    best : int
        The index in ``states`` of the configuration nearest the target (at the end of a
        time-step): where a failed arc got to.
    """

    success: bool
    reason: str
    states: list[CState]
    events: list[Event] = field(default_factory=list)
    shift: int = 0
    rounds: int = 0
    moves: int = 0
    best: int = 0

    @property
    def length(self) -> float:
        """The path's length in C [m]: the sum of |c(k+1) - c(k)| (Eq. 5's coordinates)."""
        if len(self.states) < 2:
            return 0.0
        c = np.stack([s.c for s in self.states])
        return float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))

    @property
    def switches(self) -> int:
        """The number of load hand-overs (grasps) along the arc."""
        return sum(1 for e in self.events if e.kind == 'grasp')


def relabel(space: CSpace, state: CState, k: int) -> CState:
    """Return the congruent copy of ``state`` with agent i in the place of agent i + k.

    x_i <- x_{i+k}, x_i^p <- x_{i+k}^p and R <- R Rz(2 pi k / N) (regular polygons only, node
    0 on the load's x axis, counter-clockwise, as :meth:`PlatformSpec.regular_polygon`).
    """
    n = state.n_agents
    k = int(k) % n
    if k == 0:
        return state
    a = 2.0 * np.pi * k / n
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    R = state.rotation @ Rz
    return CState(np.roll(state.agents, -k, axis=0), state.position.copy(), R,
                  space.b @ R.T + state.position, np.roll(state.carrying, -k))


def _rotation_angle(Ra: FloatArray, Rb: FloatArray) -> float:
    """Return the angle [rad] of the rotation Ra^T Rb."""
    c = 0.5 * (float(np.trace(Ra.T @ Rb)) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


def _rotation_vector(R: FloatArray) -> FloatArray:
    """Return the rotation vector [rad] of a rotation matrix (the inverse of :func:`_exp`)."""
    angle = _rotation_angle(np.eye(3), R)
    if angle < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return angle * w / (2.0 * math.sin(angle))


def _exp(w: FloatArray) -> FloatArray:
    """Return exp([w]x), Rodrigues' formula, for a rotation vector w [rad]."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def fast_phi(state: CState) -> float:
    """Return Phi(c) = cond(J_C) of :func:`swarm_planner.cspace.phi` (variant 'rigid'), faster.

    J_C = [G_agents, G_rods, G_load] over the six carriers' 30 coordinates; G_load is an
    orthonormal basis of the node directions orthogonal to the rigid-body motions, so
    J_C J_C^T = diag(I_12, P) + G_rods G_rods^T with P the projector onto that complement
    (independent of the basis chosen), and cond(J_C) = sqrt(lambda_max / lambda_min) of that
    symmetric 30 x 30 matrix. Equal to ``cspace.phi`` (tested); about half its cost, which
    matters at one evaluation per agent step.
    """
    idx = np.flatnonzero(state.carrying)
    m = len(idx)
    nodes = state.nodes[idx]
    rods = nodes.copy()
    rods[:, :2] -= state.agents[idx]
    u = rods / np.sqrt(np.einsum('ij,ij->i', rods, rods))[:, None]
    k = np.arange(m)
    G_rods = np.zeros((5 * m, m))
    G_rods[2 * k, k] = -u[:, 0]
    G_rods[2 * k + 1, k] = -u[:, 1]
    for d in range(3):
        G_rods[2 * m + 3 * k + d, k] = u[:, d]
    r = nodes - nodes.mean(axis=0)
    T = np.zeros((m, 3, 6))                       # rigid motions: translations, e_d x r
    T[:, 0, 0] = T[:, 1, 1] = T[:, 2, 2] = 1.0
    T[:, 0, 4], T[:, 0, 5] = r[:, 2], -r[:, 1]
    T[:, 1, 3], T[:, 1, 5] = -r[:, 2], r[:, 0]
    T[:, 2, 3], T[:, 2, 4] = r[:, 1], -r[:, 0]
    Q, _ = np.linalg.qr(T.reshape(3 * m, 6))
    M = G_rods @ G_rods.T
    M[np.arange(2 * m), np.arange(2 * m)] += 1.0
    M[2 * m:, 2 * m:] += np.eye(3 * m) - Q @ Q.T
    w = np.linalg.eigvalsh(M)
    if w[0] <= 1e-14 * w[-1]:
        return math.inf
    return float(np.sqrt(w[-1] / w[0]))


def sides(state: CState) -> NDArray[np.int8]:
    """Return which side of its node each agent stands on, shape (N,).

    +1: turned counter-clockwise from the node's outward direction (seen from above), -1:
    clockwise, 0: straight outward.
    """
    out = state.nodes[:, :2] - state.position[:2]
    off = state.agents - state.nodes[:, :2]
    cross = out[:, 0] * off[:, 1] - out[:, 1] * off[:, 0]
    return np.sign(np.where(np.abs(cross) < 1e-12, 0.0, cross)).astype(np.int8)


def twists(state: CState) -> FloatArray:
    """Return each agent's twist [rad], shape (N,): from its node's outward direction.

    In (-pi, pi], the azimuth of :meth:`~swarm_planner.cspace.CSpace.agents_for_pose`'s
    ``twist``; its sign is :func:`sides`'s.
    """
    out = state.nodes[:, :2] - state.position[:2]
    off = state.agents - state.nodes[:, :2]
    cross = out[:, 0] * off[:, 1] - out[:, 1] * off[:, 0]
    return np.arctan2(cross, np.einsum('ij,ij->i', out, off))


def congruent_shifts(start: CState, target: CState) -> NDArray[np.int64]:
    """Return the shifts k whose congruent copy of ``target`` keeps every agent's side."""
    a, b = sides(start), sides(target)
    n = len(a)
    return np.array([k for k in range(n) if np.array_equal(np.roll(b, -k), a)],
                    dtype=np.int64)


def leash_aims(start: FloatArray, goal: FloatArray, agents: FloatArray, leash: float
               ) -> FloatArray:
    """Return each agent's aim on its straight line, at most ``leash`` ahead of the slowest.

    Agent i's line runs from x_i^(m) to x_i^(n) (d_i = x_i^(n) - x_i^(m)); its progress is
    s_i = (x_i - x_i^(m)) . d_i / |d_i|^2 in [0, 1], and the swarm's is s = min_i s_i. Every
    agent aims at x_i^(m) + min(1, s + leash / max_j |d_j|) d_i: the straight line of
    Algorithm 1 in sub-way-points that the agents reach one at a time with equal steps, so that
    no agent runs far ahead of the others (the configuration stays near the line in C). Each
    agent can compute this from the shared position estimates.

    Parameters
    ----------
    start, goal, agents : ndarray, shape (N, 2)
        x^(m), x^(n) and the current positions [m; world frame].
    leash : float
        [m].
    """
    d = goal - start
    length2 = np.einsum('ij,ij->i', d, d)
    moving = length2 > 1e-18
    progress = np.ones(len(d))
    progress[moving] = np.clip(np.einsum('ij,ij->i', agents[moving] - start[moving],
                                         d[moving]) / length2[moving], 0.0, 1.0)
    longest = float(np.sqrt(length2.max())) if moving.any() else 1.0
    s = min(1.0, float(progress.min()) + leash / max(longest, 1e-12))
    return start + s * d


class LocalPlanner:
    """The individual-decision local planner with crawling (Sec. V-B, V-C; Algorithm 1).

    Parameters
    ----------
    space : CSpace
        The constraint model of the platform.
    world : CollisionWorld
        The obstacles and the swarm's bodies.
    limits : Limits
        ``step`` (epsilon [m]), ``max_tilt`` [rad], ``cond_bound`` (Phi_0) and
        ``max_steps`` (time-steps per arc at most).
    crawl : bool
        Crawl on what blocks a step (False: an agent whose straight step is refused waits).
    release : bool
        Let a blocked carrier hand the load over (eta > 6).
    crawl_margin : float, optional
        Contacts closer than this [m] can block a step (default 2 epsilon).
    leash : float or None
        Keep the agents within this much [m] of the slowest one's progress along the line
        from c^(m) to c^(n) (:func:`leash_aims`); None: the literal scheme, every agent heads
        for its way-point position from the start (default 10 epsilon).
    shortening : float
        The weight of zeta_i's rod-shortening term (default 1: Algorithm 1 as printed; the
        agents stepping on their estimates use :data:`swarm_agent.core.SHORTENING_GAIN`).
    reserve : sequence of int
        The agents whose rods stay free and slack (the module docstring; :meth:`set_reserve`).
    """

    def __init__(self, space: CSpace, world: CollisionWorld, limits: Limits, *,
                 crawl: bool = True, release: bool = True,
                 crawl_margin: float | None = None, leash: float | None = -1.0,
                 shortening: float = 1.0, reserve: Sequence[int] = ()) -> None:
        if not (math.isfinite(shortening) and shortening >= 0.0):
            raise ValueError(f'shortening must be finite and >= 0, got {shortening}')
        if world.n_agents != space.n:
            raise ValueError(f'the world has {world.n_agents} agents, the platform {space.n}')
        self.space = space
        self.world = world
        self.limits = limits
        self.eps = float(limits.step)
        self.crawl = bool(crawl)
        self.release = bool(release) and space.n > CARRYING_AGENTS
        self.crawl_margin = 2.0 * self.eps if crawl_margin is None else float(crawl_margin)
        self.buffer = 0.25 * self.eps
        self.max_crawl_tries = 3
        #: A slide along a contact needs at least this much of the objective (|cos| to the
        #: contact's tangent); nearer head-on the agent turns round the contact.
        self.slide_min = 0.3
        self.leash = 10.0 * self.eps if leash is not None and leash < 0 else leash
        self.shortening = float(shortening)
        #: Time-steps without getting closer after which an arc has stalled.
        self.patience = 15
        self.cos_max_tilt = math.cos(limits.max_tilt)
        self.symmetric = is_regular_polygon(space.platform)
        self.min_node_height = world.geometry.agent_height
        #: The admissible set's bounds (a recovering step keeps :meth:`relaxed_bounds`).
        self.bounds = Bounds(self.cos_max_tilt, self.min_node_height, limits.cond_bound)
        #: Arrival tolerances: agents [m] and the load's pose [m, rad].
        self.arrive_tol = 1e-9
        self.pose_tol = 1e-6
        #: The bounds of the step being planned (None: :attr:`bounds`; see
        #: :meth:`relaxed_bounds`).
        self._bounds: Bounds | None = None
        #: The reserve agents' indices, increasing (the module docstring).
        self.reserve: NDArray[np.int64] = np.zeros(0, np.int64)
        self.set_reserve(reserve)

    def set_reserve(self, reserve: Sequence[int]) -> None:
        """Name the reserve agents (none: ``()``); at least six others must be left to carry."""
        ids = sorted({int(k) for k in reserve})
        if len(ids) != len(reserve) or any(not 0 <= k < self.space.n for k in ids):
            raise ValueError(f'reserve must be distinct agents in 0..{self.space.n - 1}, got '
                             f'{list(reserve)}')
        if self.space.n - len(ids) < CARRYING_AGENTS:
            raise ValueError(f'a reserve of {len(ids)} leaves fewer than {CARRYING_AGENTS} of '
                             f'{self.space.n} agents to carry')
        self.reserve = np.asarray(ids, dtype=np.int64)

    def fixed_carriers(self) -> tuple[int, ...] | None:
        """Return the six carriers that a reserve fixes (the others), or None without one."""
        if not self.reserve.size:
            return None
        return tuple(int(k) for k in np.setdiff1d(np.arange(self.space.n), self.reserve))

    def reserve_slack(self, state: CState) -> FloatArray:
        """Return each reserve's rod slack l_r - L [m] (0 for one that carries)."""
        r = self.reserve
        return np.where(state.carrying[r], 0.0, state.rod_lengths[r] - self.space.L)

    def _reserve_shrinks(self, before: CState, after: CState) -> bool:
        """Tell whether a step leaves a reserve's rod too short, and shorter than before."""
        if not self.reserve.size:
            return False
        slack = self.reserve_slack(after)
        low = slack < RESERVE_MIN_EXTENSION * self.space.dL
        return bool(np.any(low & (slack < self.reserve_slack(before) - 1e-12)))

    # -- validity -----------------------------------------------------------------------

    def collides(self, state: CState) -> bool:
        """Tell whether a configuration fails one of the five checks of Sec. V-A."""
        return self.world.collides(state.agents, state.nodes, (state.position, state.rotation))

    def violation(self, state: CState, check_phi: bool = True,
                  bounds: Bounds | None = None) -> str:
        """Return why a configuration is not admissible ('' if it is).

        Checks the tilt bound, the nodes' height above the floor (at least an agent's height:
        the forward kinematics also has mirror solutions with the load under the floor, and a
        rod flatter than ~10 deg holds nothing up), the collisions (Sec. V-A) and, unless
        ``check_phi`` is False, Phi(c) < Phi_0; the rod bounds hold by construction.
        ``bounds`` replaces :attr:`bounds` (:meth:`relaxed_bounds`).
        """
        b = self.bounds if bounds is None else bounds
        if state.rotation[2, 2] < b.cos_tilt - 1e-12:
            return 'tilt'
        if state.nodes[:, 2].min() < b.min_height:
            return 'floor'
        if self.collides(state):
            return 'collision'
        if check_phi and not fast_phi(state) < b.cond_bound:
            return 'phi'
        return ''

    def relaxed_bounds(self, state: CState) -> Bounds:
        """Return the bounds that a recovering step from ``state`` must keep.

        :attr:`bounds`, but where ``state`` lies beyond one of them (a live belief built on
        noisy estimates can, and so can a re-plan's start, made of one), that one at
        ``state``'s own value: its n_z, its lowest node's height, its Phi. A step that makes
        none of them worse (a free agent's, or one that levels the load) is then admissible,
        and the swarm does not deadlock outside the admissible set
        (``agent_step(..., recover=True)``, :meth:`level`).
        """
        b = self.bounds
        nz = float(state.rotation[2, 2])
        low = float(state.nodes[:, 2].min())
        phi = fast_phi(state)
        return Bounds(nz if nz < b.cos_tilt - 1e-12 else b.cos_tilt,
                      low if low < b.min_height else b.min_height,
                      float(np.nextafter(phi, np.inf)) if not phi < b.cond_bound
                      else b.cond_bound)

    def _try_move(self, state: CState, i: int, delta: FloatArray
                  ) -> tuple[CState | None, str, tuple[int, ...], tuple[int, ...]]:
        """Move agent i by delta; return (state or None, reason, grasped, released)."""
        try:
            move = self.space.move_agent(state, i, delta)
        except MoveError as exc:
            return None, exc.reason, (), ()
        s = move.state
        if self._reserve_shrinks(state, s):
            return None, 'reserve', (), ()
        # J_C depends on the carriers only: a free agent's move keeps Phi.
        load_moved = bool(state.carrying[i]) or bool(move.grasped) or bool(move.released)
        why = self.violation(s, check_phi=load_moved, bounds=self._bounds)
        if why:
            return None, why, (), ()
        return s, '', move.grasped, move.released

    # -- the single-agent step (the live agent node calls this) -------------------------

    def agent_step(self, state: CState, i: int, target: CState,
                   rng: np.random.Generator | None = None,
                   aim: FloatArray | None = None, origin: CState | None = None,
                   recover: bool = False) -> AgentStep:
        """Return agent i's next step toward the way-point ``target``, given ``state``.

        Algorithm 1's per-agent advance: along zeta_i if that step is admissible, else
        crawling on what blocks it, else (eta > 6) handing the load over and stepping as a
        free agent, else waiting.

        Parameters
        ----------
        state : CState
            The current configuration (from the agent's own estimates, in the live system).
        i : int
            The agent whose turn it is.
        target : CState
            The way-point c^(n), already the congruent copy to head for (see :meth:`arc`).
        rng : numpy.random.Generator, optional
            Breaks ties between equally good crawl directions.
        aim : ndarray, shape (2,), optional
            Where agent i heads for now [m; world frame] (default its target position; see
            :func:`leash_aims`).
        origin : CState, optional
            The way-point c^(m) the swarm set out from: with it (and no ``aim``) the agent
            heads for its leashed aim (:func:`leash_aims`), as :meth:`arc` plans it.
        recover : bool
            ``state`` may lie beyond a bound (a live belief, after waiting there: tilted, a
            node too low, Phi too large): admit the steps that make none of them worse
            (:meth:`relaxed_bounds`), and a carrier that has none toward its way-point
            levels the load instead (mode ``'level'``, the step of :meth:`level` that raises
            n_z most): waiting there, the belief stays beyond the bound for good (fig4
            without a fault, seed 4: the swarm stalled on the tilt; with the levelling step
            it reaches, docs/RESULTS.md, faults, "Session 11").
        """
        self._bounds = self.relaxed_bounds(state) if recover else None
        try:
            step = self._agent_step(state, int(i), target, rng, aim, origin)
        finally:
            self._bounds = None
        if recover and step.mode == 'wait' and step.reason in RECOVERABLE and state.carrying[i]:
            level = self._level_step(state, int(i))
            if level is not None:
                s2, _, grasped, released = level
                return AgentStep(i, 'level', s2.agents[i] - state.agents[i], (s2,), grasped,
                                 released, 'tilt')
        return step

    def _agent_step(self, state: CState, i: int, target: CState,
                    rng: np.random.Generator | None, aim: FloatArray | None,
                    origin: CState | None) -> AgentStep:
        """:meth:`agent_step`, with the tilt bound of this step set."""
        if aim is None and origin is not None and self.leash is not None:
            aim = leash_aims(origin.agents, target.agents, state.agents, self.leash)[i]
        v_i = (target.agents[i] if aim is None else np.asarray(aim, float)) - state.agents[i]
        dist = float(np.hypot(v_i[0], v_i[1]))
        if dist <= self.arrive_tol:
            return AgentStep(i, 'arrived', np.zeros(2))
        if dist <= self.eps:
            desired = v_i.copy()                   # the last step: exactly onto it
        else:
            zeta = self.space.zeta(state, i, v_i, self.shortening,
                                   rest=self.rest_length(state, i, target),
                                   hold=bool(np.any(self.reserve == i)))
            nz = float(np.hypot(zeta[0], zeta[1]))
            desired = self.eps * (zeta / nz if nz > 1e-12 else v_i / dist)
        if self.release and state.carrying[i] and not target.carrying[i]:
            handed = self._hand_over_to_target(state, i, target)
            if handed is not None:
                s2, j = handed
                step = self._advance_or_crawl(s2, i, desired, v_i, target, rng)
                if step is not None:
                    return self._released(step, s2, i, j, 'target')
        s, why, grasped, released = self._try_move(state, i, desired)
        if s is not None:
            return AgentStep(i, 'advance', desired, (s,), grasped, released)
        step = self._crawl(state, i, desired, v_i, why, rng) if self.crawl else None
        if step is not None:
            return AgentStep(i, 'crawl', step[1], (step[0],), step[2], step[3], why)
        if self.release and state.carrying[i]:
            for s2, j in self._releases(state, i):
                moved = self._advance_or_crawl(s2, i, desired, v_i, target, rng)
                if moved is not None:
                    return self._released(moved, s2, i, j, why)
        return AgentStep(i, 'wait', np.zeros(2), reason=why)

    def rest_length(self, state: CState, i: int, target: CState) -> float:
        """Return the rod length that zeta_i's shortening term shortens agent i's rod to [m].

        L, as printed, except near a way-point that holds the rod longer, l_i^(n) > L (a
        way-point's free rods hang anywhere in (L, L + dL]: a re-plan's start is where the
        swarm stood at the death, and a failed crawl's kept progress held them as they hung
        before :meth:`~swarm_planner.cprm.Roadmap._keep_progress` chose short ones): within
        l_i^(n) - L + epsilon of its way-point position, l_i^(n). Toward L alone the term
        balances v_i short of such a way-point, the farther the larger the gain (the
        shortening term's excess grows as v_i shrinks), and the agent steps to and fro there:
        fig4 after a death, a way-point at L + 0.59 dL (35 mm of slack) held agent 7 40 mm
        short of it with the agents' gain of 20, and the swarm never counted it arrived.
        Approaching along the rod the balance lies e gain / (1 + gain h) short (e the
        way-point's slack, h the rod's horizontal share, about 0.7), so for a large gain it
        can lie up to e / h away, somewhat beyond this zone (whether that happened in the
        runs of docs/RESULTS.md, "Session 8", was not checked). Inside the zone, zeta_i =
        (I + gain grad g_i grad g_i^T) v_i to first order, which heads for the way-point.
        A reserve's rod rests at L + :data:`RESERVE_EXTENSION` dL outside that zone.
        """
        rest = float(np.linalg.norm(target.rods[i]))
        near = float(np.linalg.norm(target.agents[i] - state.agents[i])) \
            <= rest - self.space.L + self.eps
        if np.any(self.reserve == i) and not near:
            return self.space.L + RESERVE_EXTENSION * self.space.dL
        return rest if near and rest > self.space.L else self.space.L

    def _released(self, step: AgentStep, settled: CState, i: int, j: int, why: str
                  ) -> AgentStep:
        return AgentStep(i, 'release', step.delta, (settled,) + step.states,
                         (j,) + step.grasped, (i,) + step.released, why)

    def _advance_or_crawl(self, state: CState, i: int, desired: FloatArray, v_i: FloatArray,
                          target: CState, rng: np.random.Generator | None
                          ) -> AgentStep | None:
        s, why, grasped, released = self._try_move(state, i, desired)
        if s is not None:
            return AgentStep(i, 'advance', desired, (s,), grasped, released)
        if self.crawl:
            step = self._crawl(state, i, desired, v_i, why, rng)
            if step is not None:
                return AgentStep(i, 'crawl', step[1], (step[0],), step[2], step[3], why)
        return None

    # -- crawling -----------------------------------------------------------------------

    def _compliance(self, state: CState, i: int) -> FloatArray:
        """Return dz/dx_i, shape (6, 2): the load's pose rate (dp, dtheta) per unit agent move.

        For a carrier: keeping every carrying rod at L, B dz = e_i (u_i,xy . dx_i), with B
        the carrying rods' block (rows (u_j, a_j x u_j)), so dz/dx_i = B^-1 e_i u_i,xy^T.
        Zero for a free agent (the load does not follow it).
        """
        if not state.carrying[i]:
            return np.zeros((6, 2))
        rows = np.flatnonzero(state.carrying)
        rods = state.rods[rows]
        u = rods / np.linalg.norm(rods, axis=1)[:, None]
        a = state.nodes[rows] - state.position
        B = np.hstack([u, np.cross(a, u)])
        e = np.zeros(len(rows))
        e[int(np.flatnonzero(rows == i)[0])] = 1.0
        try:
            col = np.linalg.solve(B, e)
        except np.linalg.LinAlgError:
            return np.zeros((6, 2))
        return np.outer(col, u[int(np.flatnonzero(rows == i)[0]), :2])

    def _blocking(self, state: CState, i: int, why: str) -> list[tuple[float, FloatArray]]:
        """Return the nearby constraints as (value h >= 0 admissible, dh/dx_i (2,)).

        ``why`` is what refused the straight step: the contacts for ``'collision'``, the tilt
        bound for ``'tilt'``.
        """
        n = state.n_agents
        pose = (state.position, state.rotation)
        carrier = bool(state.carrying[i])
        dz = self._compliance(state, i)
        a = state.nodes - state.position
        out: list[tuple[float, FloatArray]] = []
        if why == 'tilt':
            if carrier:
                # h = n_z - cos(max_tilt), n = R e_z, dn = dtheta x n.
                nrm = state.rotation[:, 2]
                dh_dz = np.array([0.0, 0.0, 0.0, nrm[1], -nrm[0], 0.0])
                out.append((float(nrm[2] - self.cos_max_tilt), dh_dz @ dz))
            return out
        prox = self.world.proximities(state.agents, state.nodes, self.crawl_margin, pose,
                                      parts=None if carrier else [i])
        for c in prox:
            moves_with_i = (c.part == i or (c.kind in ('agent-agent', 'rod-rod')
                                            and c.other == i))
            if not carrier and not moves_with_i:
                continue
            weights = (self.world.platform_weights(c.point, pose)
                       if c.kind == 'platform-obstacle' else None)
            g = c.gradient(n, weights)
            grad = g[2 * i:2 * i + 2].copy()
            if carrier:
                g_nodes = g[2 * n:].reshape(n, 3)
                dh_dz = np.concatenate([g_nodes.sum(axis=0), np.cross(a, g_nodes).sum(axis=0)])
                grad += dh_dz @ dz
            out.append((c.distance, grad))
        return out

    def _crawl(self, state: CState, i: int, desired: FloatArray, v_i: FloatArray, why: str,
               rng: np.random.Generator | None
               ) -> tuple[CState, FloatArray, tuple[int, ...], tuple[int, ...]] | None:
        """Eq. 6 in the agent's plane: slide along, or turn around, the active constraints.

        Only a step refused by a collision or by the tilt bound is crawled; one refused by the
        mechanism itself (its reach, Phi, a rod bound) waits for the others to move.
        """
        if why not in ('collision', 'tilt'):
            return None
        active = [(h, g) for h, g in self._blocking(state, i, why)
                  if float(g @ g) > 1e-18 and (h < self.buffer or g @ desired < 0.0)]
        if not active:
            return None
        G = np.array([g / np.linalg.norm(g) for _, g in active])
        d_hat = desired / max(np.linalg.norm(desired), 1e-15)
        candidates = []
        # The objective projected onto the null space of the active gradients (a slide along
        # the contact), when the objective is not almost head-on (then the slide's sign would
        # flip from step to step).
        _, sv, Vt = np.linalg.svd(G)
        rank = int(np.sum(sv > 1e-9))
        if rank < 2:
            t = Vt[1] if rank == 1 else d_hat
            proj = (t @ d_hat) * t
            if np.linalg.norm(proj) > self.slide_min:
                candidates.append(proj / np.linalg.norm(proj))
        # The tangents of each active constraint that the others admit: counter-clockwise
        # round the contact first (a fixed sense, as a bug algorithm keeps its hand on the
        # wall: choosing the side nearer the way-point anew at every step makes an agent in
        # front of a round obstacle swing from one side to the other), then clockwise.
        # Among them, the paper's rule: the one that leaves the agent nearest its way-point.
        tangents = []
        for sign in (1.0, -1.0):
            for g in G:
                t = sign * np.array([-g[1], g[0]])
                if np.all(G @ t >= -1e-9):
                    tangents.append((sign, float(np.linalg.norm(v_i - self.eps * t)), t))
        tangents.sort(key=lambda e: (-e[0], e[1]))
        candidates += [t for _, _, t in tangents]
        if not candidates:
            return None
        push = np.zeros(2)
        for (h, g), gn in zip(active, G):
            if h < self.buffer:
                push += (self.buffer - h) * gn / np.linalg.norm(g)
        for t in candidates[:self.max_crawl_tries]:
            delta = self.eps * t + push
            delta *= self.eps / max(float(np.linalg.norm(delta)), 1e-15)   # equal steps
            s, _, grasped, released = self._try_move(state, i, delta)
            if s is not None:
                return s, delta, grasped, released
        return None

    # -- hand-overs (eta > 6) -----------------------------------------------------------

    def _settle(self, state: CState, mask: NDArray[np.bool_], reach: float = 1.0
                ) -> CState | None:
        """Let the load settle onto the carrying set ``mask``, if that is a small move.

        The load may move by at most ``reach`` epsilon (its nodes by as much through a
        rotation); the poses in between (linear in p and in the rotation vector) are checked
        for collisions and the tilt bound at epsilon / 4 spacing, the end pose fully.
        """
        try:
            s2 = self.space.state(state.agents, state.pose(), np.flatnonzero(mask))
        except MoveError:
            return None
        shift = float(np.linalg.norm(s2.position - state.position))
        turn = _rotation_angle(s2.rotation, state.rotation) * self.space.radius
        if max(shift, turn) > reach * self.eps:
            return None
        bounds = self._bounds
        if self.violation(s2, bounds=bounds):
            return None
        n_mid = int(math.ceil(4.0 * max(shift, turn) / self.eps))
        if n_mid > 1:
            w = _rotation_vector(state.rotation.T @ s2.rotation)
            for t in np.linspace(0.0, 1.0, n_mid + 1)[1:-1]:
                R = state.rotation @ _exp(t * w)
                p = state.position + t * (s2.position - state.position)
                mid = CState(state.agents, p, R, p + self.space.b @ R.T, mask)
                if self.violation(mid, check_phi=False, bounds=bounds):
                    return None
        return s2

    def _releases(self, state: CState, i: int) -> list[tuple[CState, int]]:
        """Carrier i lets go: the settled states for each free agent that can take over.

        A reserve does not take over (the module docstring).
        """
        free = np.setdiff1d(np.flatnonzero(~state.carrying), self.reserve)
        ell = state.rod_lengths
        out = []
        for j in free[np.argsort(ell[free])]:
            if ell[j] > self.space.L + self.eps:
                break
            mask = state.carrying.copy()
            mask[i], mask[j] = False, True
            s2 = self._settle(state, mask)
            if s2 is not None:
                out.append((s2, int(j)))
        return out

    def _hand_over_to_target(self, state: CState, i: int, target: CState
                             ) -> tuple[CState, int] | None:
        """Carrier i, free at the way-point, hands over to a free agent carrying there."""
        ell = state.rod_lengths
        for j in np.flatnonzero(~state.carrying & target.carrying):
            if ell[j] - self.space.L <= 0.2 * self.eps:
                mask = state.carrying.copy()
                mask[i], mask[j] = False, True
                s2 = self._settle(state, mask)
                if s2 is not None:
                    return s2, int(j)
        return None

    # -- arcs ---------------------------------------------------------------------------

    def congruent_target(self, start: CState, target: CState) -> tuple[int, CState]:
        """Return (k, the congruent copy of ``target`` nearest ``start``) (Sec. V-C).

        Only the copies that keep every agent on the same side of its node as at the start
        are considered (:func:`sides`): with alternating twists, a copy shifted by an odd k
        is the mirror formation, and reaching it means every agent crossing under its node's
        rod, which the mechanism cannot follow (measured: that was most failed arcs).
        """
        if not self.symmetric:
            return 0, target
        allowed = congruent_shifts(start, target)
        if allowed.size == 0:
            k, _ = closest_congruent(self.space.platform, start.c, target.c)
            return k, relabel(self.space, target, k)
        copies = congruent_configurations(self.space.platform, target.c)[allowed]
        k = int(allowed[np.argmin(np.linalg.norm(copies - start.c, axis=1))])
        return k, relabel(self.space, target, k)

    def arc(self, start: CState, target: CState, rng: np.random.Generator,
            max_rounds: int | None = None, congruent: bool = True) -> Arc:
        """Connect ``start`` to ``target`` with the individual-decision scheme (Algorithm 1).

        Parameters
        ----------
        start, target : CState
            c^(m) and c^(n), both admissible.
        rng : numpy.random.Generator
            The random turn order of every time-step.
        max_rounds : int, optional
            Time-steps at most (default: the scenario's ``max_steps``).
        congruent : bool
            Head for the closest congruent configuration of the target (regular polygons).
        """
        if self.violation(start):
            return Arc(False, 'invalid_start', [start])
        k, goal = self.congruent_target(start, target) if congruent else (0, target)
        if self.violation(goal):
            return Arc(False, 'invalid_target', [start], shift=k)
        n = start.n_agents
        limit = self.limits.max_steps if max_rounds is None else int(max_rounds)
        states = [start]
        events: list[Event] = []
        s = start
        best, best_index = math.inf, 0
        since_best = 0
        moves = 0
        for rnd in range(1, limit + 1):
            moved = False
            for i in rng.permutation(n):
                aim = None if self.leash is None else leash_aims(start.agents, goal.agents,
                                                                 s.agents, self.leash)[i]
                step = self.agent_step(s, int(i), goal, rng, aim)
                if not step.states:
                    continue
                moved = True
                moves += 1
                for st in step.states:
                    states.append(st)
                index = len(states) - 1
                if step.mode == 'crawl':
                    events.append(Event(index, 'crawl', step.agent))
                for j in step.released:
                    events.append(Event(index, 'release', j))
                for j in step.grasped:
                    events.append(Event(index, 'grasp', j))
                s = step.states[-1]
            remaining = float(np.sum(np.linalg.norm(goal.agents - s.agents, axis=1)))
            if remaining <= n * self.arrive_tol:
                return self._arrive(s, goal, states, events, k, rnd, moves)
            if not moved:
                return Arc(False, 'blocked', states, events, k, rnd, moves, best_index)
            if remaining < best - 0.1 * self.eps:
                best, best_index, since_best = remaining, len(states) - 1, 0
            else:
                since_best += 1
                if since_best > self.patience:
                    return Arc(False, 'stalled', states, events, k, rnd, moves, best_index)
        return Arc(False, 'max_steps', states, events, k, limit, moves, best_index)

    def _arrive(self, s: CState, goal: CState, states: list[CState], events: list[Event],
                k: int, rounds: int, moves: int) -> Arc:
        """Every agent is on its target: fix the carrying set, then compare the load's pose."""
        if not np.array_equal(s.carrying, goal.carrying):
            settled = self._settle(s, goal.carrying, reach=3.0)
            if settled is None:
                return Arc(False, 'branch', states, events, k, rounds, moves)
            index = len(states)
            for j in np.flatnonzero(s.carrying & ~goal.carrying):
                events.append(Event(index, 'release', int(j)))
            for j in np.flatnonzero(~s.carrying & goal.carrying):
                events.append(Event(index, 'grasp', int(j)))
            states.append(settled)
            s = settled
        if np.linalg.norm(s.position - goal.position) > self.pose_tol \
                or _rotation_angle(s.rotation, goal.rotation) > self.pose_tol:
            return Arc(False, 'branch', states, events, k, rounds, moves)
        return Arc(True, '', states, events, k, rounds, moves)

    # -- levelling a start beyond the tilt bound -------------------------------------------

    #: The step lengths :meth:`level` tries, as fractions of epsilon.
    LEVEL_FRACTIONS = tuple(0.5 ** k for k in range(7))
    #: The directions :meth:`level` tries, turned from d n_z / d x_i [rad]: where the
    #: gradient's own direction is refused (by the Phi bound, an obstacle), one that still
    #: raises n_z to first order may not be.
    LEVEL_TURNS = tuple(np.deg2rad(a) for a in (0, 30, -30, 60, -60, 85, -85))

    def tilt_gradient(self, state: CState, i: int) -> FloatArray:
        """Return d n_z / d x_i, shape (2,): how agent i's move changes the load's normal.

        n = R e_z and dn = dtheta x n, so dn_z = dtheta_x n_y - dtheta_y n_x, with dtheta
        from the load's compliance (:meth:`_compliance`); zero for a free agent.
        """
        nrm = state.rotation[:, 2]
        return np.array([0.0, 0.0, 0.0, nrm[1], -nrm[0], 0.0]) @ self._compliance(state, i)

    def _level_step(self, s: CState, i: int
                    ) -> tuple[CState, str, tuple[int, ...], tuple[int, ...]] | None:
        """Return carrier i's admissible step that raises n_z most (:meth:`level`), or None.

        The directions of :data:`LEVEL_TURNS` from d n_z / d x_i in turn, the first that has
        an admissible step raising n_z; along it the best of :data:`LEVEL_FRACTIONS`.
        """
        g = self.tilt_gradient(s, i)
        norm = float(np.hypot(g[0], g[1]))
        if norm < 1e-12:
            return None
        g = g / norm
        bounds = replace(self.relaxed_bounds(s), cos_tilt=float(s.rotation[2, 2]))
        for turn in self.LEVEL_TURNS:
            c, t = math.cos(turn), math.sin(turn)
            d = np.array([c * g[0] - t * g[1], t * g[0] + c * g[1]])
            best = None
            for fraction in self.LEVEL_FRACTIONS:
                self._bounds = bounds
                try:
                    tried = self._try_move(s, i, fraction * self.eps * d)
                finally:
                    self._bounds = None
                if tried[0] is not None and tried[0].rotation[2, 2] > s.rotation[2, 2] and (
                        best is None or tried[0].rotation[2, 2] > best[0].rotation[2, 2]):
                    best = tried
            if best is not None:
                return best
        return None

    def level(self, start: CState, rng: np.random.Generator, tilt: float | None = None,
              max_rounds: int | None = None) -> Arc:
        """Level the load from ``start``: a constrained descent of its tilt, one agent a step.

        A start tilted beyond ``max_tilt`` (the swarm settled on the agents left after a
        death, :mod:`swarm_planner.degraded`) is not admissible, and no road map leaves it.
        Here, in every time-step, each carrier in a random order steps along d n_z / d x_i
        (:meth:`tilt_gradient`), or turned from it (:data:`LEVEL_TURNS`) where that is
        refused, by the one of :data:`LEVEL_FRACTIONS` of epsilon that raises n_z most (a
        line search: near a singular configuration a step of epsilon turns the load by
        several degrees, past level; fig4 without agent 2, seed 6: 1 cm of one carrier's move
        changed the tilt by ~8 deg, and the gradient led onto the Phi bound), and the step is
        taken only if it raises n_z and the configuration passes every check of
        :meth:`violation` (collisions, Phi, the floor) with the bounds relaxed to the current
        configuration (:meth:`relaxed_bounds`: the tilt bound at its n_z, and a node below
        the floor bound or a Phi beyond Phi_0 no worse than it is), the rods and the
        rigidity kept by the constraint model (a free rod pushed to L takes over). So the
        tilt never increases, nor does a violation of the other two; the descent stops at
        ``tilt`` once every bound holds.

        Parameters
        ----------
        start : CState
            Any configuration on G that does not collide (it may lie beyond the tilt, floor
            and Phi bounds, as a re-plan's start made of a belief can).
        rng : numpy.random.Generator
            The carriers' order in each time-step.
        tilt : float, optional
            The tilt [rad] to level to (default half of ``max_tilt``: the road map's
            way-points tilt by at most that, :class:`swarm_planner.cprm.SamplerConfig`).
        max_rounds : int, optional
            Time-steps at most (default the scenario's ``max_steps``).

        Returns
        -------
        Arc
            Successful when it ends admissible (:meth:`violation`) with the tilt at most
            ``tilt``; else ``'blocked'`` (no carrier can raise n_z), ``'max_steps'`` or, for a
            start that collides, ``'invalid_start'``.
        """
        if self.violation(start, bounds=self.relaxed_bounds(start)):
            return Arc(False, 'invalid_start', [start])
        cos_goal = math.cos(0.5 * self.limits.max_tilt if tilt is None else float(tilt))
        limit = self.limits.max_steps if max_rounds is None else int(max_rounds)
        states, events = [start], []
        s, moves = start, 0

        def done(state: CState) -> bool:
            return state.rotation[2, 2] >= cos_goal and not self.violation(state)

        for rnd in range(1, limit + 1):
            moved = False
            for i in rng.permutation(s.n_agents):
                if done(s):
                    return Arc(True, '', states, events, 0, rnd, moves, len(states) - 1)
                best = self._level_step(s, int(i))
                if best is None:
                    continue
                s2, _, grasped, released = best
                s, moved, moves = s2, True, moves + 1
                states.append(s)
                events += [Event(len(states) - 1, 'release', j) for j in released]
                events += [Event(len(states) - 1, 'grasp', j) for j in grasped]
            if done(s):
                return Arc(True, '', states, events, 0, rnd, moves, len(states) - 1)
            if not moved:
                return Arc(False, 'blocked', states, events, 0, rnd, moves, len(states) - 1)
        return Arc(False, 'max_steps', states, events, 0, limit, moves, len(states) - 1)

    def straight_arc(self, start: CState, target: CState, congruent: bool = True) -> Arc:
        """Connect like the baseline: every agent at once along the straight line, no crawling.

        The agents move together (sub-steps of at most epsilon per agent), the load complies
        (:meth:`CSpace.move_agents`), and the arc fails at the first refused configuration.
        """
        if self.violation(start):
            return Arc(False, 'invalid_start', [start])
        k, goal = self.congruent_target(start, target) if congruent else (0, target)
        if self.violation(goal):
            return Arc(False, 'invalid_target', [start], shift=k)
        d = goal.agents - start.agents
        n_sub = max(1, math.ceil(float(np.max(np.linalg.norm(d, axis=1))) / self.eps))
        states = [start]
        events: list[Event] = []
        s = start
        for m in range(n_sub):
            try:
                move = self.space.move_agents(s, d / n_sub)
            except MoveError as exc:
                return Arc(False, exc.reason, states, events, k, m, m)
            s = move.state
            why = self.violation(s)
            if why:
                return Arc(False, why, states, events, k, m, m)
            states.append(s)
            for j in move.grasped:
                events.append(Event(len(states) - 1, 'grasp', j))
            for j in move.released:
                events.append(Event(len(states) - 1, 'release', j))
        return self._arrive(s, goal, states, events, k, n_sub, n_sub)


def state_from_configuration(space: CSpace, c: Configuration | ArrayLike,
                             tol: float = 1e-6) -> CState:
    """Build a CState from a way-point configuration: the rods within ``tol`` of L carry.

    The live agent node receives way-points as :class:`~swarm_msgs_py.types.Configuration`
    (Eq. 5); this recovers the load pose (fitted to the nodes) and the carrying set (the six
    shortest rods, which must be at L).
    """
    vec = c.as_vector() if isinstance(c, Configuration) else np.asarray(c, dtype=float)
    conf = Configuration.from_vector(vec)
    ell = conf.rod_lengths()
    carrying = np.argsort(ell)[:CARRYING_AGENTS]
    if np.any(np.abs(ell[carrying] - space.L) > tol):
        raise MoveError('input', f'a way-point needs six rods at L = {space.L} m; the six '
                        f'shortest are {np.round(ell[carrying], 6).tolist()} m')
    return space.state_from_configuration(vec, np.sort(carrying))


def pose_of(state: CState) -> LoadPose:
    """Return the load pose of a state (the contract's type)."""
    return LoadPose(state.position, state.rotation)


def approach(planner: LocalPlanner, agents: ArrayLike, grasp: CState,
             rng: np.random.Generator, max_rounds: int | None = None) -> Arc:
    """Bring free agents to their grasp positions under a resting load (Fig. 6's pick-up).

    Before the agents hold the load, each one is a disc on the floor: at every time-step, one
    at a time in a random order, each steps by epsilon toward its grasp position (exactly
    onto it within epsilon), crawling along the obstacles, the other agents and the walls
    (the tangents of the contacts its step would enter, the one nearest its goal first), or
    waits. For a regular polygon the grasp formation is turned to the congruent copy nearest
    the agents (smallest total walk). The path's configurations keep the load at rest
    (``carrying`` all False) until the last, where every agent grasps (``grasp``'s carrying
    set). Fails like :meth:`LocalPlanner.arc` (``'blocked'``, ``'stalled'``,
    ``'max_steps'``).
    """
    world, eps = planner.world, planner.eps
    x = np.array(agents, dtype=float)
    n = len(x)
    k = 0
    if planner.symmetric:
        costs = [float(np.sum(np.linalg.norm(np.roll(grasp.agents, -j, axis=0) - x, axis=1)))
                 for j in range(n)]
        k = int(np.argmin(costs))
    goal = relabel(planner.space, grasp, k)
    rest = np.zeros(n, dtype=bool)

    def state(a: FloatArray) -> CState:
        return CState(a.copy(), goal.position, goal.rotation, goal.nodes, rest)

    states = [state(x)]
    events: list[Event] = []
    limit = planner.limits.max_steps if max_rounds is None else int(max_rounds)
    best, best_index, since = math.inf, 0, 0
    for rnd in range(1, limit + 1):
        moved = False
        for i in rng.permutation(n):
            v = goal.agents[i] - x[i]
            dist = float(np.hypot(v[0], v[1]))
            if dist <= planner.arrive_tol:
                continue
            desired = v if dist <= eps else eps * v / dist
            trial = x.copy()
            trial[i] += desired
            crawled = False
            if world.agent_collides(trial, int(i)):
                trial = None
                prox = [c for c in world.agent_proximities(x, int(i), planner.crawl_margin)
                        if c.normal[:2] @ desired < 0.0 or c.distance < planner.buffer]
                cands = []
                for c in prox:
                    g = c.normal[:2] / max(np.linalg.norm(c.normal[:2]), 1e-12)
                    for sign in (1.0, -1.0):
                        t = sign * np.array([-g[1], g[0]])
                        cands.append((-sign, float(np.linalg.norm(v - eps * t)), t))
                cands.sort(key=lambda e: (e[0], e[1]))     # counter-clockwise first
                for _, _, t in cands[:planner.max_crawl_tries]:
                    cand = x.copy()
                    cand[i] += eps * t
                    if not world.agent_collides(cand, int(i)):
                        trial, crawled = cand, True
                        break
                if trial is None:
                    continue
            x = trial
            moved = True
            states.append(state(x))
            if crawled:
                events.append(Event(len(states) - 1, 'crawl', int(i)))
        remaining = float(np.sum(np.linalg.norm(goal.agents - x, axis=1)))
        if remaining <= n * planner.arrive_tol:
            states.append(goal)
            for j in np.flatnonzero(goal.carrying):
                events.append(Event(len(states) - 1, 'grasp', int(j)))
            return Arc(True, '', states, events, k, rnd, len(states) - 2)
        if not moved:
            return Arc(False, 'blocked', states, events, k, rnd, len(states) - 1, best_index)
        if remaining < best - 0.1 * eps:
            best, best_index, since = remaining, len(states) - 1, 0
        else:
            since += 1
            if since > planner.patience:
                return Arc(False, 'stalled', states, events, k, rnd, len(states) - 1,
                           best_index)
    return Arc(False, 'max_steps', states, events, k, limit, len(states) - 1, best_index)
