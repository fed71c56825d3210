"""The configuration space of the 6-PPSS load (Sec. V-A, Eq. 5-7), as the planner sees it.

Coordinates
-----------
A configuration is Eq. 5's ``c = (x_1, ..., x_N, x_1^p, ..., x_N^p)`` in R^{5N}: the agents'
planar positions x_i [m; world frame, on the floor] and the load nodes x_i^p = p + R b_i
[m; world frame] (:class:`swarm_msgs_py.types.Configuration` is its exchange format). Agent i
grips its rod on the floor, at (x_i, 0); the rod vector is l_i = x_i^p - (x_i, 0) and its
length g_i(c) = |l_i|.

The constraint set G (Sec. V-A)
-------------------------------
- N rod constraints, semi-algebraic: L <= g_i(c) <= L + dL (dL = 0.2 L, the paper's). A rod
  at exactly L *carries*; the others are *free* (Sec. V-D).
- 3N - 6 distances |x_a^p - x_b^p| = |b_a - b_b| that rigidify the platform
  (:func:`rigidity_pairs`: the N perimeter edges and 2(N - 3) diagonals; for N = 6 that is
  6 edges + 6 diagonals. The paper names "4 diagonal constraints" but also counts
  3N - 6 = 12 distances; 6 + 4 = 10 < 12, so we read it as 12, the paper's 4 among them).
- The obstacle constraints of Sec. V-A live in :mod:`swarm_planner.collision`.

:func:`constraint_values` and :func:`constraint_gradients` give G and its gradients in
Eq. 5's coordinates, vectorised over any leading batch dimensions.

The well-posed choice (why not Eq. 5 literally)
-----------------------------------------------
The nodes of a planar platform are coplanar, so every rigidity gradient lies in the plane:
the 3N - 6 distances cannot hold a node out of the plane to first order, and at most 2N - 3
of them are independent. Built literally (Sec. V-C: 12 agent columns, 6 rod gradients,
12 platform distance gradients) J_C is therefore singular in *every* configuration, rank 27
of 30 (``J_C(..., variant='literal')``; measured in the tests). We keep that variant by name
and use a well-posed equivalent everywhere else:

- the load is a rigid body (p, R) and the nodes are p + R b_i, so rigidity holds exactly;
  motions are computed in the reduced coordinates z = (agents' x_i, dp, dtheta), dtheta a
  rotation vector [rad; world frame] applied as R <- exp([dtheta]x) R, and mapped to Eq. 5
  by dc/dz (agents: identity; nodes: dp + dtheta x (x_i^p - p));
- the rigidity block G_load of J_C is replaced by an orthonormal basis of the 3N - 6 = 12
  directions of node space that *change the platform's shape* (the orthogonal complement of
  the rigid-body motions at the current nodes): exactly the span that the 12 distance
  gradients would have if they were independent. J_C = [G_agents, G_rods, G_load] stays
  30 x 30 for six carrying agents (G_rods: the gradients of the rod lengths |l_i|), and it is
  singular exactly where the rod block J_1 of Sec. IV is (a rod set that cannot hold the
  load's 6 DOF).

Phi(c) = cond(J_C) (:func:`phi`) is the proximity to singularity of Sec. V-C. The paper's
bound Phi_0 = 2000 was chosen for its own J_C; ours is calibrated the way the paper did it
(the condition numbers of random admissible configurations, see :data:`PHI_0`).

The local planner's API (issue 5 builds on it)
----------------------------------------------
:class:`CSpace` holds a platform and answers, in the constraint-projection formalism:

- ``space.initial_state(pose, twist)`` / ``space.state(agents, pose, carrying)`` -> a
  :class:`CState` (agents, p, R, nodes, carrying mask; ``state.c`` is Eq. 5's vector);
- ``space.move_agent(state, i, delta)`` -> :class:`Move`: *agent i moves by delta [m] while
  the others hold their positions; where does the load go and which rods carry.* The
  predictor is Eq. 6: K_G is the joint null space of the active constraints (the carrying
  rods, and the other agents' coordinates: G_agents, the standard basis), and V is the
  projection of the desired direction onto it, scaled so that agent i's part is exactly
  delta (with the agent's own displacement prescribed, that projection does not depend on
  the metric). Eq. 7's step is followed by a Newton corrector back onto G (every carrying
  rod at L to 1e-12). About 250 us per move of eps = 1 cm (bench/bench_load.py);
- ``space.move_agents(state, deltas)``: all agents at once (the sim's turn);
- ``space.zeta(state, i, v_i, gain, rest)``: Algorithm 1's objective zeta_i = v_i - (l_i - L)
  grad g_i (its second term weighted by ``gain``, shortening to ``rest`` instead of L);
- ``space.null_space(state, free_agents)``, ``space.project(V_d, K)`` and
  ``space.step(state, V_d, eps, free_agents)``: Eq. 6-7 for a general desired direction in
  Eq. 5's coordinates (e.g. a motion of the load alone with the agents complying: the
  inverse kinematics of Sec. V-C);
- ``space.phi(state)``, ``space.support_forces(state)``, ``space.singular(state)``;
- :func:`congruent_configurations` and :func:`closest_congruent` (Sec. V-C).

Errors are :class:`MoveError` (a ``ValueError``) with a ``reason``; the state passed in is
never changed (states are immutable).

Which rods carry (N > 6): the quasi-static model
-------------------------------------------------
The same rule as the simulator's load (``swarm_sim.load``), implemented independently:

1. Exactly six rods carry, each at length L; they hold the load like the paper's 6-PPSS
   (rigid rods between spherical joints). Their support forces (the KKT multipliers of the
   carrying rods for the load's weight, :meth:`CSpace.support_forces`) are reported, a
   negative one meaning tension; they are not enforced.
2. A free rod is passive: its length follows its agent and the load, in (L, L + dL].
3. A move that takes a free rod beyond L + dL is refused (``reason='overextended'``).
4. When a free rod k reaches L and is pushed shorter (its agent moving under its node, or the
   load coming down on it), it takes over and one carrier j leaves: among the six candidate
   sets S - j + k, those whose re-solved pose keeps every free rod (j included) in
   [L, L + dL] and is not singular, the one whose smallest support force is largest. When
   the old set is in compression this is the simplex ratio test, i.e. the set that a
   compression-only mechanism settles on under its weight. No candidate: the move is
   refused (``reason='blocked'``). The contact is located by halving the sub-step (down to
   1/256 of it), so the hand-over happens where the contact does, whatever the step size.
5. (``tension_release``, the scenario's ``limits.release_in_tension``; the simulator's rule
   6) A carrier in tension lets go after each sub-step: the load comes down onto the free
   rod that goes taut first (:meth:`CSpace.let_go_in_tension`), where one can take over;
   otherwise it holds, as a six-rod platform's rods do. Without this rule the planner's arcs
   held a carrier in tension in 31% of their configurations (fig4's plan of
   ``tests/data/fig4_plan.json`` before it, re-populated arc by arc), each of which the sim's
   load let go of, onto free rods up to 30 mm slack: the true load tilted 17-34 deg against
   the plan's 4 (docs/RESULTS.md, faults).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack
from scipy.optimize import least_squares

from swarm_msgs_py.types import CARRYING_AGENTS, Configuration, LoadPose, PlatformSpec

FloatArray = NDArray[np.float64]

#: Phi_0 calibrated as the paper did (Sec. VI-A: the mean condition number of random
#: admissible configurations), for our well-posed J_C: the regular hexagon of circumradius
#: 0.25 m, L = 0.3 m, CoG height 0.10-0.25 m, yaw uniform, tilt <= 12 deg, agent azimuths
#: uniform; pooled over 5 x 10,000 configurations (bench/calibrate_phi0.py, seeds 0-4). The
#: mean is heavy-tailed (213-419 per seed; median 47, p90 273, p99 2786, and 1.4 % above the
#: paper's 2000): docs/RESULTS.md, section "Fig. 3".
PHI_0 = 286.0
#: Halvings of a sub-step that finds no pose before a move is refused, and halvings that
#: locate a contact (the same in ``swarm_sim.load``, so the two models hand over alike).
_FAIL_DEPTH = 4
_EVENT_DEPTH = 8
#: Default agent twist around its node [rad]: alternating +-30 deg (well-conditioned; straight
#: outward, twist 0, is exactly singular: all rod lines meet the vertical axis).
DEFAULT_TWIST = float(np.deg2rad(30.0))


class MoveError(ValueError):
    """A move that the mechanism cannot make; ``reason`` says why, ``agent`` names the rod.

    Reasons: ``'overextended'`` (a free rod beyond L + dL), ``'blocked'`` (a free rod pushed
    below L and no carrier can hand over), ``'singular'`` (the carrying rods cannot hold the
    load's six DOF), ``'unreachable'`` (the corrector found no nearby pose), ``'floor'`` (a
    node of the load below the floor: the mirrored solution), ``'input'``.
    """

    def __init__(self, reason: str, message: str, agent: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.agent = agent


# ---------------------------------------------------------------------------------------
# G in Eq. 5's coordinates (vectorised over leading batch dimensions)
# ---------------------------------------------------------------------------------------

def rigidity_pairs(n: int) -> NDArray[np.int64]:
    """Return the 3n - 6 node pairs (a, b) whose distances rigidify the platform (Sec. V-A).

    The n perimeter edges (i, i+1), then two fans of diagonals, (0, k) for k = 2..n-2 and
    (1, k) for k = 3..n-1: n + 2(n - 3) = 3n - 6 pairs, shape (3n - 6, 2).
    """
    if n < 4:
        raise ValueError(f'a platform needs at least 4 nodes for 3n - 6 distances, got {n}')
    edges = [(i, (i + 1) % n) for i in range(n)]
    fan0 = [(0, k) for k in range(2, n - 1)]
    fan1 = [(1, k) for k in range(3, n)]
    return np.array(edges + fan0 + fan1, dtype=np.int64)


def split_configuration(c: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Split c (..., 5N) into agents (..., N, 2) and nodes (..., N, 3) [m; world frame]."""
    c = np.asarray(c, dtype=float)
    if c.shape[-1] % 5 != 0 or c.shape[-1] == 0:
        raise ValueError(f'a configuration has 5N entries, got {c.shape[-1]}')
    n = c.shape[-1] // 5
    return (c[..., :2 * n].reshape(c.shape[:-1] + (n, 2)),
            c[..., 2 * n:].reshape(c.shape[:-1] + (n, 3)))


def _rods(agents: FloatArray, nodes: FloatArray) -> FloatArray:
    """l_i = x_i^p - (x_i, 0) [m; world frame], shape (..., N, 3)."""
    rods = nodes.copy()
    rods[..., :2] -= agents
    return rods


@dataclass(frozen=True)
class ConstraintValues:
    """The values of G at c: rod lengths g_i [m] and rigidity distances [m] with targets."""

    rods: FloatArray
    rigidity: FloatArray
    rigidity_target: FloatArray


def constraint_values(platform: PlatformSpec, c: ArrayLike) -> ConstraintValues:
    """Evaluate G (Sec. V-A) at c, shape (..., 5N): rods (..., N), rigidity (..., 3N - 6)."""
    agents, nodes = split_configuration(c)
    _check_n(platform, agents.shape[-2])
    pairs = rigidity_pairs(platform.n_agents)
    rods = np.linalg.norm(_rods(agents, nodes), axis=-1)
    d = np.linalg.norm(nodes[..., pairs[:, 0], :] - nodes[..., pairs[:, 1], :], axis=-1)
    b = platform.anchors
    target = np.linalg.norm(b[pairs[:, 0]] - b[pairs[:, 1]], axis=-1)
    return ConstraintValues(rods, d, target)


def constraint_gradients(platform: PlatformSpec, c: ArrayLike
                         ) -> tuple[FloatArray, FloatArray]:
    """Return the gradients of G in Eq. 5's coordinates.

    Returns
    -------
    rods : ndarray, shape (..., N, 5N)
        Row i is grad g_i = d|l_i|/dc: -l_i,xy/|l_i| at x_i and l_i/|l_i| at x_i^p.
    rigidity : ndarray, shape (..., 3N - 6, 5N)
        Row (a, b) is grad |x_a^p - x_b^p|: +w at x_a^p and -w at x_b^p, w the unit vector
        from x_b^p to x_a^p.
    """
    agents, nodes = split_configuration(c)
    n = agents.shape[-2]
    _check_n(platform, n)
    batch = agents.shape[:-2]
    u = _rods(agents, nodes)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    idx = np.arange(n)
    g_rods = np.zeros(batch + (n, 5 * n))
    for k in range(2):
        g_rods[..., idx, 2 * idx + k] = -u[..., k]
    for k in range(3):
        g_rods[..., idx, 2 * n + 3 * idx + k] = u[..., k]
    pairs = rigidity_pairs(n)
    m = np.arange(len(pairs))
    w = nodes[..., pairs[:, 0], :] - nodes[..., pairs[:, 1], :]
    w /= np.linalg.norm(w, axis=-1, keepdims=True)
    g_rig = np.zeros(batch + (len(pairs), 5 * n))
    for k in range(3):
        g_rig[..., m, 2 * n + 3 * pairs[:, 0] + k] = w[..., k]
        g_rig[..., m, 2 * n + 3 * pairs[:, 1] + k] = -w[..., k]
    return g_rods, g_rig


def violation(platform: PlatformSpec, c: ArrayLike) -> FloatArray:
    """Return how far c is outside G [m]: the largest rod bound or rigidity error (0 inside)."""
    v = constraint_values(platform, c)
    L, dL = platform.rod_length, platform.rod_slack
    rod = np.maximum(np.maximum(L - v.rods, v.rods - (L + dL)), 0.0)
    return np.maximum(np.max(rod, axis=-1), np.max(np.abs(v.rigidity - v.rigidity_target),
                                                   axis=-1))


def _check_n(platform: PlatformSpec, n: int) -> None:
    if n != platform.n_agents:
        raise ValueError(f'configuration has {n} agents, the platform {platform.n_agents}')


# ---------------------------------------------------------------------------------------
# J_C and Phi (Sec. V-C)
# ---------------------------------------------------------------------------------------

def _carrying_indices(n: int, carrying: ArrayLike | None) -> NDArray[np.int64]:
    if carrying is None:
        if n != CARRYING_AGENTS:
            raise ValueError(f'N = {n} > 6: say which six agents carry')
        return np.arange(n)
    idx = np.asarray(carrying)
    if idx.dtype == bool:
        idx = np.flatnonzero(idx)
    idx = np.sort(idx.astype(np.int64))
    if idx.size != CARRYING_AGENTS or len(set(idx.tolist())) != CARRYING_AGENTS \
            or idx.min() < 0 or idx.max() >= n:
        raise ValueError(f'need six distinct carrying agents in 0..{n - 1}, got {idx}')
    return idx


def J_C(platform: PlatformSpec, c: ArrayLike, carrying: ArrayLike | None = None,
        variant: str = 'rigid') -> FloatArray:
    """Return the configuration-space Jacobian J_C = [G_agents, G_rods, G_load] (Sec. V-C).

    Built for the six carrying agents over their 30 coordinates (12 agent, 18 node).

    Parameters
    ----------
    platform : PlatformSpec
    c : array_like, shape (..., 5N)
        Configurations (Eq. 5).
    carrying : array_like of int or bool mask, optional
        The six carrying agents (required when N > 6).
    variant : {'rigid', 'literal'}
        ``'literal'``: the paper's columns, gradients of the *squared* distance maps of the
        rods and of 12 platform distances (:func:`rigidity_pairs` of the six nodes); singular
        for a planar platform (rank 27 of 30). ``'rigid'`` (ours): G_rods the gradients of the
        rod lengths |l_i| and G_load an orthonormal basis of the shape-changing directions of
        node space (see the module docstring); full rank unless J_1 is singular.

    Returns
    -------
    ndarray, shape (..., 30, 30)
        Columns as named above, rows the 30 coordinates (agents' x, y; nodes' x, y, z).
    """
    agents, nodes = split_configuration(c)
    idx = _carrying_indices(agents.shape[-2], carrying)
    agents, nodes = agents[..., idx, :], nodes[..., idx, :]
    batch = agents.shape[:-2]
    m = CARRYING_AGENTS
    rods = _rods(agents, nodes)
    g_agents = np.broadcast_to(np.eye(5 * m)[:, :2 * m], batch + (5 * m, 2 * m))
    g_rods = np.zeros(batch + (5 * m, m))
    i = np.arange(m)
    if variant == 'literal':
        scale = 2.0 * np.ones(batch + (m,))
    elif variant == 'rigid':
        scale = 1.0 / np.linalg.norm(rods, axis=-1)
    else:
        raise ValueError(f"variant must be 'rigid' or 'literal', got {variant!r}")
    for k in range(2):
        g_rods[..., 2 * i + k, i] = -rods[..., k] * scale
    for k in range(3):
        g_rods[..., 2 * m + 3 * i + k, i] = rods[..., k] * scale
    if variant == 'literal':
        pairs = rigidity_pairs(m)
        q = np.arange(len(pairs))
        w = 2.0 * (nodes[..., pairs[:, 0], :] - nodes[..., pairs[:, 1], :])
        g_load = np.zeros(batch + (5 * m, len(pairs)))
        for k in range(3):
            g_load[..., 2 * m + 3 * pairs[:, 0] + k, q] = w[..., k]
            g_load[..., 2 * m + 3 * pairs[:, 1] + k, q] = -w[..., k]
    else:
        # The rigid-body motions of the nodes: 3 translations, 3 rotations about the centroid.
        r = nodes - nodes.mean(axis=-2, keepdims=True)
        tangent = np.zeros(batch + (m, 3, 6))
        tangent[..., :, :, :3] = np.eye(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            tangent[..., :, :, 3 + k] = np.cross(e, r)
        tangent = tangent.reshape(batch + (3 * m, 6))
        U = np.linalg.svd(tangent, full_matrices=True)[0]
        g_load = np.zeros(batch + (5 * m, 3 * m - 6))
        g_load[..., 2 * m:, :] = U[..., :, 6:]
    return np.concatenate([g_agents, g_rods, g_load], axis=-1)


def phi(platform: PlatformSpec, c: ArrayLike, carrying: ArrayLike | None = None,
        variant: str = 'rigid') -> FloatArray:
    """Return Phi(c) = cond(J_C) (Sec. V-C), shape (...) (inf where J_C is singular)."""
    s = np.linalg.svd(J_C(platform, c, carrying, variant), compute_uv=False)
    with np.errstate(divide='ignore'):
        return s[..., 0] / s[..., -1]


# ---------------------------------------------------------------------------------------
# Congruent configurations of a regular polygon (Sec. V-C)
# ---------------------------------------------------------------------------------------

def is_regular_polygon(platform: PlatformSpec, tol: float = 1e-9) -> bool:
    """Whether turning the anchors by 2 pi / N about the load's z axis maps b_i to b_{i+1}."""
    n = platform.n_agents
    a = 2.0 * np.pi / n
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    b = platform.anchors
    atol = tol * max(1.0, platform.radius)
    return bool(np.allclose(b @ Rz.T, np.roll(b, -1, axis=0), atol=atol))


def congruent_configurations(platform: PlatformSpec, c: ArrayLike) -> FloatArray:
    """Return the N congruent configurations of c (Sec. V-C), shape (N, 5N); row 0 is c.

    Row k has agent i in the place of agent i + k (and node i in the place of node i + k):
    the same physical configuration with the load turned by 2 pi k / N about its normal.
    Requires a regular polygon (:func:`is_regular_polygon`).
    """
    if not is_regular_polygon(platform):
        raise ValueError('congruent configurations need a regular-polygon platform')
    agents, nodes = split_configuration(c)
    if agents.ndim != 2:
        raise ValueError('congruent_configurations takes one configuration, shape (5N,)')
    _check_n(platform, agents.shape[0])
    n = platform.n_agents
    rows = [np.concatenate([np.roll(agents, -k, axis=0).ravel(),
                            np.roll(nodes, -k, axis=0).ravel()]) for k in range(n)]
    return np.stack(rows)


def closest_congruent(platform: PlatformSpec, c: ArrayLike, target: ArrayLike
                      ) -> tuple[int, FloatArray]:
    """Return (k, c_k): the congruent configuration of ``target`` nearest to c (Euclidean in C).

    Sec. V-C: during each step the swarm heads towards the closest congruent configuration.
    """
    options = congruent_configurations(platform, target)
    k = int(np.argmin(np.linalg.norm(options - np.asarray(c, dtype=float), axis=1)))
    return k, options[k]


# ---------------------------------------------------------------------------------------
# The working state and the constraint-projection model
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CState:
    """A configuration on G with its load pose and carrying set (made by :class:`CSpace`).

    Attributes
    ----------
    agents : ndarray, shape (N, 2)
        x_i [m; world frame].
    position : ndarray, shape (3,)
        p [m; world frame].
    rotation : ndarray, shape (3, 3)
        R, load to world.
    nodes : ndarray, shape (N, 3)
        x_i^p = p + R b_i [m; world frame].
    carrying : ndarray of bool, shape (N,)
        The six rods at length L that hold the load.
    """

    agents: FloatArray
    position: FloatArray
    rotation: FloatArray
    nodes: FloatArray
    carrying: NDArray[np.bool_]
    #: Cache: the carrying rods' rows (u_j, a_j x u_j) of grad |l_j| over the load.
    load_block: FloatArray | None = field(default=None, repr=False)

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.agents.shape[0])

    @property
    def rods(self) -> FloatArray:
        """l_i = x_i^p - (x_i, 0) [m; world frame], shape (N, 3)."""
        return _rods(self.agents, self.nodes)

    @property
    def rod_lengths(self) -> FloatArray:
        """|l_i| [m], shape (N,)."""
        return np.linalg.norm(self.rods, axis=1)

    @property
    def carriers(self) -> tuple[int, ...]:
        """The indices of the carrying agents."""
        return tuple(int(i) for i in np.flatnonzero(self.carrying))

    @property
    def c(self) -> FloatArray:
        """Eq. 5's vector (x_1, ..., x_N, x_1^p, ..., x_N^p), shape (5N,)."""
        return np.concatenate([self.agents.ravel(), self.nodes.ravel()])

    def configuration(self) -> Configuration:
        """Return the contract's (validated) :class:`~swarm_msgs_py.types.Configuration`."""
        return Configuration(self.agents, self.nodes)

    def pose(self) -> LoadPose:
        """Return the load pose as a :class:`~swarm_msgs_py.types.LoadPose`."""
        return LoadPose(self.position, self.rotation)


@dataclass(frozen=True)
class Move:
    """The outcome of an agent move: the new state and the hand-overs it caused."""

    state: CState
    grasped: tuple[int, ...] = ()
    released: tuple[int, ...] = ()


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp_so3(w: FloatArray) -> FloatArray:
    """Rodrigues: the rotation exp([w]x) = I + A K + B K^2 of a rotation vector w [rad]."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-24:
        A, Bc = 1.0, 0.5
    else:
        th = math.sqrt(th2)
        A, Bc = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.array([[1.0 - Bc * (y * y + z * z), -A * z + Bc * x * y, A * y + Bc * x * z],
                     [A * z + Bc * x * y, 1.0 - Bc * (x * x + z * z), -A * x + Bc * y * z],
                     [-A * y + Bc * x * z, A * x + Bc * y * z, 1.0 - Bc * (x * x + y * y)]])


def _load_block(a: FloatArray, rod: FloatArray, length: FloatArray) -> FloatArray:
    """Rows (u_j, a_j x u_j): grad |l_j| over the load's (dp, dtheta), u_j = l_j / |l_j|."""
    B = np.empty((len(length), 6))
    u = B[:, :3]
    np.divide(rod, length[:, None], out=u)
    B[:, 3] = a[:, 1] * u[:, 2] - a[:, 2] * u[:, 1]
    B[:, 4] = a[:, 2] * u[:, 0] - a[:, 0] * u[:, 2]
    B[:, 5] = a[:, 0] * u[:, 1] - a[:, 1] * u[:, 0]
    return B


def _solve(A: FloatArray, b: FloatArray) -> tuple[FloatArray, int]:
    """Solve A x = b by LAPACK's dgesv (no numpy wrapper overhead); info != 0: singular."""
    _, _, x, info = lapack.dgesv(A, b)
    return x, int(info)


def _orthonormalize(R: FloatArray) -> FloatArray:
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


class CSpace:
    """The constraint-projection model of one platform (Sec. V-A, V-C, Eq. 5-7).

    Parameters
    ----------
    platform : PlatformSpec
    max_substep : float
        Largest agent displacement [m] per predictor-corrector step; longer moves are split.
    tol : float
        The corrector stops when every carrying rod is within ``tol`` [m] of L.
    contact_tol : float
        A free rod shorter than L - ``contact_tol`` [m] has come into contact (rule 4 of the
        module docstring); a free rod longer than L + dL + ``contact_tol`` is over-extended.
    cond_limit : float
        A carrying set whose rod block (dimensionless: rotations scaled by the platform's
        radius) has a condition number above this is singular.
    tension_release : bool
        Rule 5 of the module docstring (N > 6; the scenario's ``limits.release_in_tension``):
        a carrying rod in tension lets go after each sub-step, as the simulator's rods do.
    tension_tol : float
        A support force (per unit of the load's weight) below minus this is tension.
    """

    def __init__(self, platform: PlatformSpec, *, max_substep: float = 0.01,
                 tol: float = 1e-12, contact_tol: float = 1e-9,
                 cond_limit: float = 1e8, tension_release: bool = False,
                 tension_tol: float = 1e-9) -> None:
        self.platform = platform
        self.n = platform.n_agents
        self.b = platform.anchors
        self.L = platform.rod_length
        self.dL = platform.rod_slack
        self.radius = max(platform.radius, 1e-9)
        self.max_substep = float(max_substep)
        self.tol = float(tol)
        self.contact_tol = float(contact_tol)
        self.cond_limit = float(cond_limit)
        self.tension_release = bool(tension_release) and self.n > CARRYING_AGENTS
        self.tension_tol = float(tension_tol)

    # -- making states ------------------------------------------------------------------

    def _make(self, agents: FloatArray, p: FloatArray, R: FloatArray,
              carrying: NDArray[np.bool_], B: FloatArray | None = None) -> CState:
        nodes = p + self.b @ R.T
        return CState(agents, p, R, nodes, carrying, B)

    def _B(self, s: CState) -> FloatArray:
        """Return the carrying rods' load block at s (cached on the state)."""
        if s.load_block is None:
            _, B, _ = self._rod_block(s, np.flatnonzero(s.carrying))
            object.__setattr__(s, 'load_block', B)
        return s.load_block

    def agents_for_pose(self, pose: LoadPose, twist: ArrayLike | float | None = None,
                        rod_lengths: ArrayLike | float | None = None) -> FloatArray:
        """Place the agents on the floor under a load pose (the inverse kinematics).

        Agent i stands at the distance sqrt(l_i^2 - h_i^2) from its node's foot, h_i the
        node's height, at the azimuth of the node's outward direction (from p) plus
        ``twist[i]``. The azimuth is a free choice: straight outward (twist 0) is exactly
        singular; the default is alternating +-30 deg (:data:`DEFAULT_TWIST`).

        Parameters
        ----------
        pose : LoadPose
        twist : float or array_like, shape (N,), optional
            [rad]; a float t means alternating +t, -t, ...
        rod_lengths : float or array_like, shape (N,), optional
            l_i [m]; default L for every rod.

        Returns
        -------
        ndarray, shape (N, 2)
            x_i [m; world frame].
        """
        twist = _twist(self.n, twist)
        ell = np.broadcast_to(np.asarray(self.L if rod_lengths is None else rod_lengths,
                                         dtype=float), (self.n,))
        nodes = pose.position + self.b @ pose.rotation.T
        h = nodes[:, 2]
        if np.any(h < 0.0) or np.any(h > ell):
            raise MoveError('input', 'a node is below the floor or out of its rod\'s reach '
                            f'(heights {np.round(h, 4).tolist()} m, rods {ell.tolist()} m)')
        out = nodes[:, :2] - pose.position[:2]
        azimuth = np.arctan2(out[:, 1], out[:, 0]) + twist
        rho = np.sqrt(ell ** 2 - h ** 2)
        return nodes[:, :2] + rho[:, None] * np.column_stack([np.cos(azimuth),
                                                              np.sin(azimuth)])

    def initial_state(self, pose: LoadPose, twist: ArrayLike | float | None = None,
                      carrying: ArrayLike | None = None, free_extension: float = 0.5
                      ) -> CState:
        """Build a state under ``pose``: six carrying rods at L, the others at L + e dL.

        Parameters
        ----------
        pose : LoadPose
        twist : see :meth:`agents_for_pose`
        carrying : array_like of six ints, optional
            Default (N > 6): the six whose smallest support force is largest, with every
            rod at L (the weight's choice).
        free_extension : float
            e in (0, 1]: a free rod's length is L + e dL.
        """
        if not 0.0 < free_extension <= 1.0:
            raise MoveError('input', f'free_extension must be in (0, 1], got {free_extension}')
        agents = self.agents_for_pose(pose, twist)
        p, R = pose.position.copy(), pose.rotation.copy()
        if carrying is None:
            mask = self._choose_carriers(agents, p, R)
        else:
            mask = np.zeros(self.n, bool)
            mask[_carrying_indices(self.n, carrying)] = True
        if self.n > CARRYING_AGENTS:
            ell = np.where(mask, self.L, self.L + free_extension * self.dL)
            agents = self.agents_for_pose(pose, twist, ell)
        return self._make(agents, p, R, mask)

    def state(self, agents: ArrayLike, pose: LoadPose, carrying: ArrayLike | None = None
              ) -> CState:
        """Build a state from agents and a (nearby) load pose, corrected onto G.

        ``carrying`` defaults to all six for N = 6; for N > 6 it is required.
        """
        agents = np.array(agents, dtype=float).reshape(self.n, 2)
        mask = np.zeros(self.n, bool)
        mask[_carrying_indices(self.n, carrying)] = True
        s = self._make(agents, pose.position.copy(), pose.rotation.copy(), mask)
        s, ok = self._correct(s)
        if not ok:
            raise MoveError('unreachable', 'no load pose near the given one holds the '
                            'carrying rods at L')
        self._check_free(s)
        return s

    def sink(self, agents: ArrayLike, pose: LoadPose, carrying: ArrayLike, k: int) -> CState:
        """Return the state where the load comes down onto rod ``k``: ``carrying`` holds it.

        The load hangs on the five rods of ``carrying`` other than k, at L, and sinks (a
        one-degree-of-freedom motion) until rod k is at L too. :meth:`state`'s Newton from
        ``pose`` fails where the sink is long (a rod 28 mm slack: oct8free, kill 2@30 and 0@45
        under ``spare_policy='reserve'``, "no load pose near the given one"), so the motion is
        followed: rod k's length taken
        from its length at ``pose`` down to L in steps of at most a tenth of dL, Newton from
        the last pose at each. Raises :class:`MoveError` as :meth:`state` does.
        """
        agents = np.array(agents, dtype=float).reshape(self.n, 2)
        mask = np.zeros(self.n, bool)
        mask[_carrying_indices(self.n, carrying)] = True
        k = int(k)
        if not mask[k]:
            raise MoveError('input', f'rod {k} is not among the carrying rods')
        rows = np.flatnonzero(mask)
        p, R = pose.position.copy(), pose.rotation.copy()
        start = float(np.linalg.norm(p + R @ self.b[k] - np.append(agents[k], 0.0)))
        count = max(1, math.ceil(abs(start - self.L) / (0.1 * self.dL)))
        lengths = np.full(len(rows), self.L)
        for ell in np.linspace(start, self.L, count + 1)[1:]:
            lengths[rows == k] = ell
            p, R, B = self._solve_pose(agents, p, R, rows, lengths=lengths)
            if B is None:
                raise MoveError('unreachable', f'the load cannot come down onto rod {k} '
                                f'(lost at {ell:.4f} m)')
        return self.state(agents, LoadPose(p, R), rows)

    def nearest_state(self, agents: ArrayLike, pose: LoadPose, carrying: ArrayLike | None = None
                      ) -> CState:
        """Build a state on G near ``agents`` where none holds them exactly (:meth:`state`).

        Estimated positions need not fit the mechanism: no load pose holds six carrying rods
        at L on them, and Newton's corrector from ``pose`` diverges. Here the pose is the
        least-squares one, sum_j (|l_j| - L)^2 over the carrying rods least (Levenberg-
        Marquardt from ``pose``), and each carrier then moves along its rod's ground line,
        towards or away from its node's foot, to where its rod is at L (the residual, a few
        mm for estimation errors); the free agents stay. Raises :class:`MoveError` as
        :meth:`state` does (``'unreachable'``: a node higher than L, or no pose;
        ``'overextended'`` or ``'blocked'``: a free rod out of its range).
        """
        agents = np.array(agents, dtype=float).reshape(self.n, 2)
        mask = np.zeros(self.n, bool)
        mask[_carrying_indices(self.n, carrying)] = True
        rows = np.flatnonzero(mask)
        b = self.b[rows]
        grip = np.zeros((len(rows), 3))
        grip[:, :2] = agents[rows]
        p0, R0 = pose.position, pose.rotation

        def residual(z: FloatArray) -> FloatArray:
            rod = b @ (_exp_so3(z[3:]) @ R0).T + (p0 + z[:3] - grip)
            return np.sqrt(np.einsum('ij,ij->i', rod, rod)) - self.L

        fit = least_squares(residual, np.zeros(6), method='lm')
        p, R = p0 + fit.x[:3], _orthonormalize(_exp_so3(fit.x[3:]) @ R0)
        nodes = b @ R.T + p
        if not fit.success or np.any(nodes[:, 2] >= self.L) or np.any(nodes[:, 2] <= 0.0):
            raise MoveError('unreachable', 'no load pose holds the carrying rods near L')
        foot = agents[rows] - nodes[:, :2]
        if np.any(np.linalg.norm(foot, axis=1) < 1e-9):
            raise MoveError('singular', 'a carrier stands below its node')
        reach = np.sqrt(self.L ** 2 - nodes[:, 2] ** 2)
        agents[rows] = nodes[:, :2] + foot * (reach / np.linalg.norm(foot, axis=1))[:, None]
        s, ok = self._correct(self._make(agents, p, R, mask))
        if not ok:
            raise MoveError('unreachable', 'no load pose holds the carrying rods at L')
        self._check_free(s)
        return s

    def state_from_configuration(self, c: ArrayLike, carrying: ArrayLike | None = None
                                 ) -> CState:
        """Build a state from Eq. 5's vector c: fit (p, R) to the nodes, correct onto G."""
        agents, nodes = split_configuration(c)
        _check_n(self.platform, agents.shape[0])
        b0 = self.b - self.b.mean(axis=0)
        n0 = nodes - nodes.mean(axis=0)
        U, _, Vt = np.linalg.svd(b0.T @ n0)
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
        p = nodes.mean(axis=0) - R @ self.b.mean(axis=0)
        return self.state(agents, LoadPose(p, R), carrying)

    # -- the constraint gradients in reduced coordinates --------------------------------

    def _rod_block(self, s: CState, rows: NDArray[np.int64]) -> tuple[FloatArray, FloatArray,
                                                                      FloatArray]:
        """Return unit rods u, the load block B (rows (u_j, a_j x u_j)), lengths of ``rows``."""
        nodes = s.nodes[rows]
        rod = nodes.copy()
        rod[:, :2] -= s.agents[rows]
        length = np.sqrt(np.einsum('ij,ij->i', rod, rod))
        B = _load_block(nodes - s.position, rod, length)
        return B[:, :3], B, length

    def _solve_pose(self, agents: FloatArray, p: FloatArray, R: FloatArray,
                    rows: NDArray[np.int64], max_iter: int = 12,
                    lengths: FloatArray | None = None
                    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Newton on |l_j| = L for the rods ``rows``, agents held: (p, R, B at the solution).

        ``lengths`` replaces L, rod by rod. B is None when the iteration fails (singular,
        diverging or not converged).
        """
        b = self.b[rows]
        grip = np.zeros((len(rows), 3))
        grip[:, :2] = agents[rows]
        target = self.L if lengths is None else lengths
        for it in range(max_iter + 1):
            a = b @ R.T
            rod = a + (p - grip)
            length = np.sqrt(np.einsum('ij,ij->i', rod, rod))
            r = length - target
            err = float(abs(r).max())
            B = _load_block(a, rod, length)
            if err <= self.tol or (it == max_iter and err <= 1e-10):
                return p, R, B
            if it == max_iter:
                break
            dz, info = _solve(B, -r)
            if info != 0:
                return p, R, None
            if not (abs(dz[0]) + abs(dz[1]) + abs(dz[2]) < self.L
                    and abs(dz[3]) + abs(dz[4]) + abs(dz[5]) < 0.5):
                return p, R, None
            p = p + dz[:3]
            R = _exp_so3(dz[3:]) @ R
        return p, R, None

    def _correct(self, s: CState) -> tuple[CState, bool]:
        """Newton's projection back onto G: carrying rods to L, agents held (Eq. 7's corrector)."""
        p, R, B = self._solve_pose(s.agents, s.position, s.rotation,
                                   np.flatnonzero(s.carrying))
        if B is None:
            return s, False
        R = _orthonormalize(R) if abs(np.linalg.det(R) - 1.0) > 1e-12 else R
        return self._make(s.agents, p, R, s.carrying, B), True

    def rod_gradients(self, state: CState) -> FloatArray:
        """Return grad_{x_i} g_i = -l_i,xy / |l_i|, shape (N, 2) (the rod's agent gradient)."""
        rods = state.rods
        return -rods[:, :2] / np.linalg.norm(rods, axis=1)[:, None]

    def zeta(self, state: CState, i: int, v_i: ArrayLike, gain: float = 1.0,
             rest: float | None = None, hold: bool = False) -> FloatArray:
        """Algorithm 1's objective zeta_i = v_i - gain (l_i - L) grad g_i [m], shape (2,).

        ``v_i`` is pi_i(c^(n) - c^(m)), the way-point difference on agent i's coordinates;
        the second term shortens a free rod towards L (zero for a carrying rod). ``gain`` 1
        is Algorithm 1 as printed (:class:`swarm_planner.local_planner.LocalPlanner`'s
        ``shortening``). ``rest`` [m] replaces L as the length the term shortens to (a rod
        already shorter is left alone): the local planner's near a way-point that holds the
        rod longer (:meth:`~swarm_planner.local_planner.LocalPlanner.rest_length`).
        ``hold``: the term also lengthens a rod shorter than ``rest``, holding it there (a
        reserve's, :attr:`~swarm_planner.local_planner.LocalPlanner.reserve`).
        """
        rods = state.rods[i]
        length = float(np.linalg.norm(rods))
        excess = length - (self.L if rest is None else float(rest))
        excess = excess if hold else max(excess, 0.0)
        return np.asarray(v_i, dtype=float) - gain * excess * (-rods[:2] / length)

    def support_forces(self, state: CState) -> FloatArray:
        """Return the carrying rods' forces, per unit of the load's weight, shape (N,).

        The KKT multipliers lambda of the carrying rods for the load's height: grad p_z =
        sum_j lambda_j grad g_j over the load's coordinates (the static balance of the weight
        against rod forces along the rods). Positive: compression; negative: tension; zero
        for free rods; NaN when the carrying set is singular.
        """
        rows = np.flatnonzero(state.carrying)
        B = self._B(state)
        out = np.zeros(self.n)
        try:
            out[rows] = np.linalg.solve(B.T, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
        except np.linalg.LinAlgError:
            out[rows] = np.nan
        return out

    def rod_block_cond(self, state: CState) -> float:
        """Return cond of the carrying rods' load block (rotations scaled by the radius)."""
        B = self._B(state).copy()
        B[:, 3:] /= self.radius
        sv = lapack.dgesdd(B, compute_uv=0)[1]
        return float(sv[0] / sv[-1]) if sv[-1] > 0.0 else float('inf')

    def singular(self, state: CState) -> bool:
        """Whether the carrying rods cannot hold the load's six DOF (cond > ``cond_limit``)."""
        c = self.rod_block_cond(state)
        return not (np.isfinite(c) and c <= self.cond_limit)

    def phi(self, state: CState, variant: str = 'rigid') -> float:
        """Phi(c) = cond(J_C) of the state (Sec. V-C); see :func:`phi`."""
        return float(phi(self.platform, state.c, state.carrying, variant))

    # -- Eq. 6-7 for a general desired direction ----------------------------------------

    def _active_rows(self, s: CState) -> NDArray[np.int64]:
        length = s.rod_lengths
        at_bound = (np.abs(length - self.L) <= self.contact_tol) \
            | (np.abs(length - self.L - self.dL) <= self.contact_tol)
        return np.flatnonzero(s.carrying | at_bound)

    def _reduced_jacobian(self, s: CState, rows: NDArray[np.int64],
                          free: NDArray[np.int64]) -> FloatArray:
        """Gradients of rods ``rows`` over z = (free agents' x, y; dp; dtheta)."""
        u, B, _ = self._rod_block(s, rows)
        A = np.zeros((len(rows), 2 * len(free) + 6))
        where = {int(j): k for k, j in enumerate(free)}
        for r, j in enumerate(rows):
            k = where.get(int(j))
            if k is not None:
                A[r, 2 * k:2 * k + 2] = -u[r, :2]
        A[:, 2 * len(free):] = B
        return A

    def _tangent_map(self, s: CState, free: NDArray[np.int64]) -> FloatArray:
        """dc/dz: Eq. 5's coordinates over z = (free agents' x, y; dp; dtheta), (5N, 2F + 6)."""
        n, f = self.n, len(free)
        T = np.zeros((5 * n, 2 * f + 6))
        for k, j in enumerate(free):
            T[2 * j, 2 * k] = 1.0
            T[2 * j + 1, 2 * k + 1] = 1.0
        a = s.nodes - s.position
        for i in range(n):
            T[2 * n + 3 * i:2 * n + 3 * i + 3, 2 * f:2 * f + 3] = np.eye(3)
            T[2 * n + 3 * i:2 * n + 3 * i + 3, 2 * f + 3:] = -_skew(a[i])
        return T

    def _free_agents(self, free_agents: ArrayLike | None) -> NDArray[np.int64]:
        if free_agents is None:
            return np.arange(self.n)
        free = np.unique(np.asarray(free_agents, dtype=np.int64))
        if free.size and (free.min() < 0 or free.max() >= self.n):
            raise MoveError('input', f'free_agents must be in 0..{self.n - 1}, got {free}')
        return free

    def null_space(self, state: CState, free_agents: ArrayLike | None = None
                   ) -> FloatArray:
        """Return K_G: an orthonormal basis (columns) of the admissible directions in C.

        The joint null space of the active constraints' gradients (the carrying rods and any
        free rod at a bound; the agents not in ``free_agents`` held, i.e. G_agents' standard
        basis), with the load moving rigidly; in Eq. 5's coordinates, shape (5N, k).
        """
        K, _, _ = self._null_space(state, self._free_agents(free_agents))
        return K

    def _null_space(self, s: CState, free: NDArray[np.int64]
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        rows = self._active_rows(s)
        A = self._reduced_jacobian(s, rows, free)
        _, sv, Vt = np.linalg.svd(A)
        rank = int(np.sum(sv > 1e-10 * max(1.0, sv[0]))) if sv.size else 0
        N_z = Vt[rank:].T
        Q, Rq = np.linalg.qr(self._tangent_map(s, free) @ N_z)
        return Q, Rq, N_z

    @staticmethod
    def project(V_d: ArrayLike, K: FloatArray) -> FloatArray:
        """Eq. 6: V = sum_k (K_k^T V_d) K_k, the projection of V_d onto span(K) (orthonormal)."""
        V_d = np.asarray(V_d, dtype=float)
        return K @ (K.T @ V_d)

    def step(self, state: CState, V_d: ArrayLike, eps: float = 1.0,
             free_agents: ArrayLike | None = None) -> CState:
        """Eq. 7: c(k+1) = c(k) + eps V with V from Eq. 6, then the corrector back onto G.

        The corrector is a minimum-norm Gauss-Newton projection over the free agents and the
        load, holding the active rods at their bounds; a free rod that would leave
        [L, L + dL] is held at the bound it crossed (the motion crawls on that constraint).
        The carrying set does not change here (hand-overs come from agent moves).

        Parameters
        ----------
        state : CState
        V_d : array_like, shape (5N,)
            The desired direction in Eq. 5's coordinates [m].
        eps : float
            epsilon, the step size.
        free_agents : array_like of int, optional
            The agents that may move (default all); the others are held.
        """
        free = self._free_agents(free_agents)
        V_d = np.asarray(V_d, dtype=float)
        if V_d.shape != (5 * self.n,) or not np.all(np.isfinite(V_d)):
            raise MoveError('input', f'V_d must be finite with shape ({5 * self.n},)')
        Q, Rq, N_z = self._null_space(state, free)
        if Q.shape[1] == 0:
            return state
        V = Q @ (Q.T @ V_d)
        dz = N_z @ np.linalg.solve(Rq, Q.T @ (eps * V))
        hold = self._active_rows(state)
        target = np.where(state.rod_lengths[hold] > self.L + 0.5 * self.dL,
                          self.L + self.dL, self.L)
        s = self._apply(state, free, dz)
        for _ in range(3):
            s, ok = self._gauss_newton(s, free, hold, target)
            if not ok:
                raise MoveError('unreachable', 'no configuration on G near the step')
            length = s.rod_lengths
            low = np.flatnonzero(length < self.L - self.contact_tol)
            high = np.flatnonzero(length > self.L + self.dL + self.contact_tol)
            if low.size == 0 and high.size == 0:
                return s
            hold = np.concatenate([hold, low, high])
            target = np.concatenate([target, np.full(low.size, self.L),
                                     np.full(high.size, self.L + self.dL)])
        raise MoveError('unreachable', 'the step keeps leaving the rod bounds')

    def _apply(self, s: CState, free: NDArray[np.int64], dz: FloatArray) -> CState:
        agents = s.agents.copy()
        f = len(free)
        agents[free] += dz[:2 * f].reshape(f, 2)
        return self._make(agents, s.position + dz[2 * f:2 * f + 3],
                          _exp_so3(dz[2 * f + 3:]) @ s.rotation, s.carrying)

    def _gauss_newton(self, s: CState, free: NDArray[np.int64], rows: NDArray[np.int64],
                      target: FloatArray, max_iter: int = 15) -> tuple[CState, bool]:
        for _ in range(max_iter):
            rod = s.nodes[rows].copy()
            rod[:, :2] -= s.agents[rows]
            r = np.linalg.norm(rod, axis=1) - target
            if np.max(np.abs(r), initial=0.0) <= self.tol:
                return s, True
            A = self._reduced_jacobian(s, rows, free)
            dz = -np.linalg.lstsq(A, r, rcond=None)[0]
            s = self._apply(s, free, dz)
        return s, False

    # -- agent moves: the local planner's hot path ---------------------------------------

    def move_agent(self, state: CState, i: int, delta: ArrayLike) -> Move:
        """Agent i moves by ``delta`` [m] on the floor, the others hold; the load complies.

        Returns the new state and the hand-overs (rule 4 of the module docstring). Raises
        :class:`MoveError` when the mechanism cannot make the move.
        """
        if not 0 <= int(i) < self.n:
            raise MoveError('input', f'agent {i} is not in 0..{self.n - 1}')
        deltas = np.zeros((self.n, 2))
        deltas[int(i)] = _vector2(delta)
        return self._move(state, deltas, single=int(i))

    def move_agents(self, state: CState, deltas: ArrayLike) -> Move:
        """All agents move at once by ``deltas`` [m], shape (N, 2); the load complies."""
        d = np.asarray(deltas, dtype=float)
        if d.shape != (self.n, 2) or not np.all(np.isfinite(d)):
            raise MoveError('input', f'deltas must be finite with shape ({self.n}, 2)')
        return self._move(state, d, single=None)

    def _move(self, state: CState, deltas: FloatArray, single: int | None) -> Move:
        dmax = float(np.max(np.linalg.norm(deltas, axis=1)))
        n_sub = max(1, math.ceil(dmax / self.max_substep - 1e-12))
        s = state
        for _ in range(n_sub):
            s = self._substep(s, deltas / n_sub, single, depth=0)
        before, after = state.carrying, s.carrying
        return Move(s, tuple(int(k) for k in np.flatnonzero(after & ~before)),
                    tuple(int(k) for k in np.flatnonzero(before & ~after)))

    def _substep(self, s: CState, deltas: FloatArray, single: int | None, depth: int
                 ) -> CState:
        """One predictor-corrector step; halved where it fails or where a contact happens.

        A sub-step in which a free rod comes into contact is halved (down to 1/256 of
        ``max_substep``) so that the hand-over happens where the contact does, not at the end
        of the sub-step; one that finds no pose is halved at most 4 times.
        """
        moved = self._predict_correct(s, deltas, single)
        if moved is None:
            if depth >= _FAIL_DEPTH:
                raise MoveError('unreachable', 'no load pose holds the carrying rods at L '
                                'for this move: the mechanism is at the edge of its reach '
                                f'(cond {self.rod_block_cond(s):.3g} before the move)')
            half = deltas / 2.0
            return self._substep(self._substep(s, half, single, depth + 1), half, single,
                                 depth + 1)
        if self.n > CARRYING_AGENTS:
            if depth < _EVENT_DEPTH and self._in_contact(moved):
                half = deltas / 2.0
                return self._substep(self._substep(s, half, single, depth + 1), half,
                                     single, depth + 1)
            moved = self._hand_over(moved)
            if self.tension_release:
                moved = self.let_go_in_tension(moved)
            self._check_free(moved)
        if self.singular(moved):
            raise MoveError('singular', 'the move ends where the carrying rods cannot hold '
                            f'the load (cond {self.rod_block_cond(moved):.3g})')
        if moved.nodes[:, 2].min() < 0.0:
            # The pose equations also hold for the load mirrored through the floor; a move
            # past a near-flat rod can land there (the sim refuses it likewise).
            raise MoveError('floor', 'the move ends with a node of the load below the floor '
                            f'(z = {moved.nodes[:, 2].min():.4f} m)')
        return moved

    def _in_contact(self, s: CState) -> bool:
        free = ~s.carrying
        return bool(np.any(s.rod_lengths[free] < self.L - self.contact_tol))

    def _predict_correct(self, s: CState, deltas: FloatArray, single: int | None
                         ) -> CState | None:
        """Eq. 6-7 predictor (K_G of the carrying rods, the other agents held) + corrector."""
        if single is None:
            movers = np.flatnonzero(np.any(deltas != 0.0, axis=1) & s.carrying)
        else:
            movers = np.array([single]) if s.carrying[single] else np.zeros(0, np.int64)
        agents = s.agents + deltas
        p, R = s.position, s.rotation
        if movers.size:
            # K_G over z = (moving carriers' x, y; dp; dtheta); the rest of G_agents is held.
            B = self._B(s)
            rows = np.flatnonzero(s.carrying)
            m2 = 2 * movers.size
            A = np.zeros((len(rows), m2 + 6))
            A[:, m2:] = B
            for k, j in enumerate(movers):
                r = int(np.searchsorted(rows, j))
                A[r, 2 * k:2 * k + 2] = -B[r, :2]
            _, sv, Vt, info = lapack.dgesdd(A)
            if info != 0 or sv[-1] <= 1e-12 * sv[0]:
                return None
            K = Vt[len(rows):].T                      # (2m + 6, 2m), orthonormal
            # Eq. 6 with the V_d whose projection moves the agents by exactly d.
            a, info = _solve(K[:m2], deltas[movers].ravel())
            if info != 0:
                return None
            V = K @ a
            p = p + V[m2:m2 + 3]
            R = _exp_so3(V[m2 + 3:]) @ R
        elif single is not None or not np.any(s.carrying & np.any(deltas != 0.0, axis=1)):
            # Only free agents move: the load stays.
            return self._make(agents, p, R, s.carrying, s.load_block)
        moved, ok = self._correct(self._make(agents, p, R, s.carrying))
        return moved if ok else None

    def _hand_over(self, s: CState) -> CState:
        """Rule 4: a free rod pushed below L takes over from the carrier the weight picks."""
        for _ in range(self.n):
            length = s.rod_lengths
            depth = np.where(s.carrying, -np.inf, self.L - length)
            k = int(np.argmax(depth))
            if depth[k] <= self.contact_tol:
                return s
            best = self._best_swap(s, [(int(j), k) for j in np.flatnonzero(s.carrying)])
            if best is None:
                raise MoveError('blocked', f'rod {k} would be shorter than L and no carrier '
                                'can hand the load over', agent=k)
            s = best
        raise MoveError('blocked', 'the hand-overs do not settle')

    def let_go_in_tension(self, s: CState) -> CState:
        """Rule 5: a carrier in tension lets go; the load settles on the free rod taut first.

        The most stretched carrier j first; of the free rods k, the set S - j + k whose
        re-solved pose (the load coming down onto rod k) keeps every free rod, j included,
        in [L, L + dL] and is not singular, and among those the one whose smallest support
        force is largest. Where no free rod can take over, j holds (as a six-rod platform's
        rods do). Returns ``s`` itself when no carrier is in tension.
        """
        for _ in range(self.n):
            j = self.in_tension(s)
            if j is None:
                return s
            best = self._best_swap(s, [(j, int(k)) for k in np.flatnonzero(~s.carrying)])
            if best is None:
                return s
            s = best
        return s

    def in_tension(self, s: CState) -> int | None:
        """Return the most stretched carrier, or None if no support force is below -tension_tol."""
        force = np.where(s.carrying, self.support_forces(s), np.inf)
        j = int(np.argmin(force))
        return j if force[j] < -self.tension_tol else None

    def _best_swap(self, s: CState, swaps: list[tuple[int, int]]) -> CState | None:
        """Return where the load settles when carrier j leaves and rod k takes over.

        Of the swaps (j, k) whose pose re-solved on S - j + k is not singular and keeps every
        free rod in [L, L + dL], the one whose smallest support force is largest (the
        weight's choice; the first such in the given order); None if none is.
        """
        best, best_force = None, -np.inf
        for j, k in swaps:
            mask = s.carrying.copy()
            mask[j], mask[k] = False, True
            cand, ok = self._correct(self._make(s.agents, s.position, s.rotation, mask))
            if not ok or self.singular(cand):
                continue
            ell = cand.rod_lengths[~mask]
            if np.any(ell < self.L - self.contact_tol) \
                    or np.any(ell > self.L + self.dL + self.contact_tol):
                continue
            force = float(np.min(self.support_forces(cand)[mask]))
            if force > best_force:
                best, best_force = cand, force
        return best

    def _check_free(self, s: CState) -> None:
        length = s.rod_lengths
        over = np.flatnonzero(~s.carrying & (length > self.L + self.dL + self.contact_tol))
        if over.size:
            k = int(over[0])
            raise MoveError('overextended', f'rod {k} would be {length[k]:.4f} m, longer '
                            f'than L + dL = {self.L + self.dL:.4f} m', agent=k)
        short = np.flatnonzero(~s.carrying & (length < self.L - self.contact_tol))
        if short.size:
            k = int(short[0])
            raise MoveError('blocked', f'rod {k} is shorter than L', agent=k)

    def _choose_carriers(self, agents: FloatArray, p: FloatArray, R: FloatArray
                         ) -> NDArray[np.bool_]:
        """Pick the six (all rods at L) whose smallest support force is largest."""
        from itertools import combinations
        if self.n == CARRYING_AGENTS:
            return np.ones(self.n, bool)
        best, best_force = None, -np.inf
        for combo in combinations(range(self.n), CARRYING_AGENTS):
            mask = np.zeros(self.n, bool)
            mask[list(combo)] = True
            s = self._make(agents, p, R, mask)
            if self.singular(s):
                continue
            force = float(np.min(self.support_forces(s)[mask]))
            if force > best_force:
                best, best_force = mask, force
        if best is None:
            raise MoveError('singular', 'no six rods can hold the load in this pose')
        return best


def _twist(n: int, twist: ArrayLike | float | None) -> FloatArray:
    if twist is None:
        twist = DEFAULT_TWIST
    t = np.asarray(twist, dtype=float)
    if t.ndim == 0:
        return float(t) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if t.shape != (n,) or not np.all(np.isfinite(t)):
        raise MoveError('input', f'twist must be a number or shape ({n},)')
    return t


def _vector2(delta: ArrayLike) -> FloatArray:
    d = np.asarray(delta, dtype=float)
    if d.shape != (2,) or not np.all(np.isfinite(d)):
        raise MoveError('input', f'delta must be a finite planar vector, got {delta!r}')
    return d
