"""SwarmCarry's domain types: the data that travels between the packages.

Units are SI throughout (positions in metres, angles in radians, world frame ``world``: x, y
on the floor, z up), as REP 103 asks; the paper's "unit length" is one metre here. Every type
validates itself on construction and raises :class:`ContractError` naming the field and the
reason, so that malformed data stops where it enters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .geometry import rotation_matrix

#: Number of agents that carry the 6-PPSS load at any moment (Sec. II-C).
CARRYING_AGENTS = 6
#: The world frame every message is expressed in.
WORLD_FRAME = 'world'
#: Sim time per time-step k [ns]: a 30 Hz camera (Sec. VI-A: 1000 steps are about 30 s).
#: Step k is stamped t_k = k * STEP_PERIOD_NS.
STEP_PERIOD_NS = 33_333_333


class ContractError(ValueError):
    """Malformed data at the contract's boundary; the message names the field and the reason."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(f'{field_name}: {reason}')
        self.field = field_name
        self.reason = reason


def finite_array(value: ArrayLike, field_name: str, shape: tuple[int | None, ...]
                 ) -> NDArray[np.float64]:
    """Return ``value`` as a float array of ``shape`` (None: any size), or raise ContractError."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ContractError(field_name, f'not an array of numbers ({exc})') from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = 'x'.join('n' if s is None else str(s) for s in shape)
        raise ContractError(field_name, f'expected shape {want}, got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ContractError(field_name, 'contains a non-finite value (NaN or infinity)')
    a.setflags(write=False)
    return a


def check_covariance(P: NDArray[np.float64], field_name: str, tol: float = 1e-9) -> None:
    """Raise ContractError unless P is symmetric positive semi-definite (to ``tol``, relative)."""
    if not P.size:
        return
    # Plain reductions rather than np.allclose: every shared estimate passes here (~5x faster).
    scale = max(1.0, float(np.abs(P).max()))
    if float(np.abs(P - P.T).max()) > tol * scale:
        raise ContractError(field_name, 'not symmetric')
    min_eig = float(np.linalg.eigvalsh(P)[0])   # eigenvalues in ascending order
    if min_eig < -tol * scale:
        raise ContractError(field_name,
                            f'not positive semi-definite (smallest eigenvalue {min_eig:.3g})')


def check_agent_id(agent_id: int, n_agents: int | None, field_name: str = 'agent_id') -> int:
    """Return ``agent_id`` as an int, or raise ContractError if it is not in 0..n_agents-1."""
    if isinstance(agent_id, bool) or not isinstance(agent_id, (int, np.integer)):
        raise ContractError(field_name, f'must be an integer, got {agent_id!r}')
    if agent_id < 0 or (n_agents is not None and agent_id >= n_agents):
        raise ContractError(field_name, f'unknown agent id {agent_id} (swarm of {n_agents})')
    return int(agent_id)


@dataclass(frozen=True, eq=False)
class AgentEstimate:
    """One agent's estimate of its own planar position: the only thing agents share (Sec. II-B).

    Attributes
    ----------
    agent_id : int
        The agent i in 0..N-1.
    position : ndarray, shape (2,)
        x~_i [m; world frame].
    covariance : ndarray, shape (2, 2)
        P_i [m^2], symmetric positive semi-definite.
    stamp_ns : int
        Time of the estimate [ns; sim time].
    """

    agent_id: int
    position: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        check_agent_id(self.agent_id, None)
        object.__setattr__(self, 'position', finite_array(self.position, 'position', (2,)))
        P = finite_array(self.covariance, 'covariance', (2, 2))
        check_covariance(P, 'covariance')
        object.__setattr__(self, 'covariance', P)
        _check_stamp(self.stamp_ns)


@dataclass(frozen=True, eq=False)
class PlanarStep:
    """A planar displacement of agent i in one time-step: odometry d_i(k) (Eq. 1) or a command.

    Attributes
    ----------
    agent_id : int
    delta : ndarray, shape (2,)
        [m; world frame] (the compass keeps every agent's axes parallel to the world's, Sec.
        II-A).
    stamp_ns : int
        [ns; sim time].
    release : bool
        Commands only: the agent lets go of its rod before it steps (Sec. II-C: an agent may
        drop the load provided another replaces it; the load settles on the rods left,
        :meth:`swarm_sim.load.LoadSim.release`). Always False in odometry.
    """

    agent_id: int
    delta: NDArray[np.float64]
    stamp_ns: int = 0
    release: bool = False

    def __post_init__(self) -> None:
        check_agent_id(self.agent_id, None)
        object.__setattr__(self, 'delta', finite_array(self.delta, 'delta', (2,)))
        _check_stamp(self.stamp_ns)
        if not isinstance(self.release, (bool, np.bool_)):
            raise ContractError('release', f'must be a bool, got {self.release!r}')
        object.__setattr__(self, 'release', bool(self.release))


@dataclass(frozen=True, eq=False)
class PositionFix:
    """An absolute fix of agent i's planar position at t_k (the anchor's; Sec. II-A).

    Attributes
    ----------
    agent_id : int
    position : ndarray, shape (2,)
        [m; world frame].
    stamp_ns : int
        [ns; sim time]: the instant it was measured (that of the odometry step it goes with).
    """

    agent_id: int
    position: NDArray[np.float64]
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        check_agent_id(self.agent_id, None)
        object.__setattr__(self, 'position', finite_array(self.position, 'position', (2,)))
        _check_stamp(self.stamp_ns)


@dataclass(frozen=True, eq=False)
class Bearings:
    """Agent i's bearings Z_i(k) = {z_ij(k)} to the other agents (Eq. 2-3).

    z_ij = atan2(b_i - b_j, a_i - a_j) + omega: the direction of the vector from agent j to
    agent i, from the world x axis, in (-pi, pi] [rad].

    Attributes
    ----------
    agent_id : int
        i, the agent that measured.
    peer_ids : ndarray of int, shape (M,)
        j, distinct, none equal to i (M = N - 1 when every peer is seen).
    angles : ndarray, shape (M,)
        z_ij [rad].
    stamp_ns : int
        [ns; sim time].
    """

    agent_id: int
    peer_ids: NDArray[np.int64]
    angles: NDArray[np.float64]
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        check_agent_id(self.agent_id, None)
        ids = np.array(self.peer_ids)
        if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
            raise ContractError('peer_ids', 'must be a 1-D array of integers')
        ids = ids.astype(np.int64)
        if np.any(ids < 0) or self.agent_id in ids or len(set(ids.tolist())) != ids.size:
            raise ContractError('peer_ids', 'must be distinct non-negative ids other than '
                                f'agent {self.agent_id}, got {ids.tolist()}')
        ids.setflags(write=False)
        object.__setattr__(self, 'peer_ids', ids)
        object.__setattr__(self, 'angles', finite_array(self.angles, 'angles', (ids.size,)))
        _check_stamp(self.stamp_ns)


def _check_stamp(stamp_ns: int) -> None:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)) \
            or stamp_ns < 0:
        raise ContractError('stamp_ns', f'must be a non-negative integer, got {stamp_ns!r}')


@dataclass(frozen=True, eq=False)
class LoadPose:
    """The load's pose: its reference point p and its rotation R (load to world).

    Attributes
    ----------
    position : ndarray, shape (3,)
        p [m; world frame], the platform's centre (its CoG).
    rotation : ndarray, shape (3, 3)
        R, orthonormal with det +1 (see :mod:`swarm_msgs_py.geometry` for the Euler angles).
    """

    position: NDArray[np.float64]
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'position', finite_array(self.position, 'position', (3,)))
        R = finite_array(self.rotation, 'rotation', (3, 3))
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
            raise ContractError('rotation', 'not a rotation matrix (R^T R != I or det R < 0)')
        object.__setattr__(self, 'rotation', R)

    @classmethod
    def from_euler(cls, position: ArrayLike, psi: float = 0.0, theta: float = 0.0,
                   phi: float = 0.0) -> LoadPose:
        """Build a pose from p and the Z-Y-X Euler angles (psi, theta, phi) [rad]."""
        return cls(np.asarray(position, dtype=float), rotation_matrix(psi, theta, phi))


@dataclass(frozen=True, eq=False)
class PlatformSpec:
    """The 6-PPSS load (Sec. IV, Fig. 1): anchor points and rods.

    Attributes
    ----------
    anchors : ndarray, shape (N, 3)
        b_i [m; load frame], the node that agent i holds, one per agent.
    rod_length : float
        L [m], the minimal rod length: a carrying rod is at exactly L.
    rod_slack : float
        dL [m]: a free agent's rod lies in (L, L + dL] (the paper: dL = 0.2 L).
    """

    anchors: NDArray[np.float64]
    rod_length: float
    rod_slack: float

    def __post_init__(self) -> None:
        b = finite_array(self.anchors, 'anchors', (None, 3))
        if b.shape[0] < CARRYING_AGENTS:
            raise ContractError('anchors', f'need at least {CARRYING_AGENTS} anchor points '
                                f'(N >= 6), got {b.shape[0]}')
        d = np.linalg.norm(b[:, None, :] - b[None, :, :], axis=-1)
        d[np.diag_indices_from(d)] = np.inf
        if np.min(d) <= 0.0:
            raise ContractError('anchors', 'two anchor points coincide')
        object.__setattr__(self, 'anchors', b)
        for name in ('rod_length', 'rod_slack'):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0.0:
                raise ContractError(name, f'must be a positive length, got {v!r}')
            object.__setattr__(self, name, float(v))

    @property
    def n_agents(self) -> int:
        """N, the number of agents (one anchor point each)."""
        return int(self.anchors.shape[0])

    @property
    def radius(self) -> float:
        """The platform's circumradius [m]: the largest |b_i| in the plane of the anchors."""
        return float(np.max(np.linalg.norm(self.anchors, axis=1)))

    @classmethod
    def regular_polygon(cls, n: int, radius: float, rod_length: float,
                        slack_ratio: float = 0.2) -> PlatformSpec:
        """Build a planar regular n-gon of circumradius ``radius`` [m], node 0 on x."""
        angles = 2.0 * np.pi * np.arange(n) / n
        b = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)
        return cls(b, rod_length, slack_ratio * rod_length)


@dataclass(frozen=True, eq=False)
class Configuration:
    """A configuration c in R^{5N} (Eq. 5): the agents' planar positions and the load nodes.

    Attributes
    ----------
    agents : ndarray, shape (N, 2)
        x_i [m; world frame, on the floor].
    nodes : ndarray, shape (N, 3)
        x_i^p [m; world frame], the load points the agents hold.
    """

    agents: NDArray[np.float64]
    nodes: NDArray[np.float64]

    def __post_init__(self) -> None:
        x = finite_array(self.agents, 'agents', (None, 2))
        xp = finite_array(self.nodes, 'nodes', (x.shape[0], 3))
        object.__setattr__(self, 'agents', x)
        object.__setattr__(self, 'nodes', xp)

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.agents.shape[0])

    def as_vector(self) -> NDArray[np.float64]:
        """Return c = (x_1, ..., x_N, x_1^p, ..., x_N^p), shape (5N,) (Eq. 5)."""
        return np.concatenate([self.agents.ravel(), self.nodes.ravel()])

    @classmethod
    def from_vector(cls, c: ArrayLike) -> Configuration:
        """Inverse of :meth:`as_vector`."""
        c = np.asarray(c, dtype=float)
        if c.ndim != 1 or c.size % 5 != 0 or c.size == 0:
            raise ContractError('c', f'a configuration has 5N entries, got shape {c.shape}')
        n = c.size // 5
        return cls(c[:2 * n].reshape(n, 2), c[2 * n:].reshape(n, 3))

    @classmethod
    def from_pose(cls, platform: PlatformSpec, pose: LoadPose, agents: ArrayLike
                  ) -> Configuration:
        """Build agents at ``agents`` holding a load at ``pose``: x_i^p = p + R b_i (Sec. IV)."""
        nodes = pose.position + platform.anchors @ pose.rotation.T
        return cls(np.asarray(agents, dtype=float), nodes)

    def rod_lengths(self) -> NDArray[np.float64]:
        """l_i = |x_i^p - x_i| [m], with the agents' grip points on the floor (z = 0)."""
        ground = np.column_stack([self.agents, np.zeros(self.n_agents)])
        return np.linalg.norm(self.nodes - ground, axis=1)


@dataclass(frozen=True, eq=False)
class Waypoints:
    """The plan: the way-point configurations c^(0), ..., c^(W-1) (Algorithm 1), in order."""

    configurations: tuple[Configuration, ...]

    def __post_init__(self) -> None:
        cs = tuple(self.configurations)
        if not cs:
            raise ContractError('configurations', 'a plan has at least one way-point')
        n = cs[0].n_agents
        for k, c in enumerate(cs):
            if not isinstance(c, Configuration):
                raise ContractError(f'configurations[{k}]', 'not a Configuration')
            if c.n_agents != n:
                raise ContractError(f'configurations[{k}]',
                                    f'has {c.n_agents} agents, way-point 0 has {n}')
        object.__setattr__(self, 'configurations', cs)

    @property
    def n_agents(self) -> int:
        """N."""
        return self.configurations[0].n_agents

    def as_matrix(self) -> NDArray[np.float64]:
        """Return the plan as a (W, 5N) matrix, one configuration (Eq. 5) per row."""
        return np.stack([c.as_vector() for c in self.configurations])

    @classmethod
    def from_matrix(cls, rows: ArrayLike) -> Waypoints:
        """Inverse of :meth:`as_matrix`."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2:
            raise ContractError('waypoints', f'expected a (W, 5N) matrix, got {rows.shape}')
        return cls(tuple(Configuration.from_vector(r) for r in rows))


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A vertical cylinder standing on the floor (a ground obstacle) [m]."""

    center: NDArray[np.float64]
    radius: float
    height: float

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', finite_array(self.center, 'center', (2,)))
        _positive(self, 'radius', 'height')


@dataclass(frozen=True, eq=False)
class Box:
    """A box standing on the floor, turned by ``yaw`` [rad] about z (a ground obstacle) [m]."""

    center: NDArray[np.float64]
    size: NDArray[np.float64]
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', finite_array(self.center, 'center', (2,)))
        size = finite_array(self.size, 'size', (3,))
        if np.any(size <= 0.0):
            raise ContractError('size', f'every side must be > 0, got {size.tolist()}')
        object.__setattr__(self, 'size', size)
        if not np.isfinite(self.yaw):
            raise ContractError('yaw', 'not finite')


@dataclass(frozen=True, eq=False)
class Sphere:
    """A sphere anywhere in space, e.g. hovering above the floor (a spatial obstacle) [m]."""

    center: NDArray[np.float64]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', finite_array(self.center, 'center', (3,)))
        _positive(self, 'radius')


Obstacle = Cylinder | Box | Sphere


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) \
                or v <= 0.0:
            raise ContractError(name, f'must be a positive number, got {v!r}')
        object.__setattr__(obj, name, float(v))


@dataclass(frozen=True, eq=False)
class NoiseSpec:
    """The noise models of Eq. 1-2, as standard deviations.

    Attributes
    ----------
    sigma_theta : float
        Bearing noise std [rad] (the paper: 5 deg; Eq. 2's omega).
    sigma_v : float
        Process noise std per axis [m] (the paper: "variance 1 mm"; Eq. 1's v_i, Sigma_i =
        sigma_v^2 I).
    sigma_fix : float or None
        Std per axis [m] of the anchor agent's absolute position fix, one at every time-step
        (Sec. II-A: "at least the position of one of the connected robots is assumed to be
        known"; a fix device such as motion capture or RTK GNSS). None: no fix, the anchor
        only starts at a known position and then localizes like the others.
    """

    sigma_theta: float = float(np.deg2rad(5.0))
    sigma_v: float = 0.001
    sigma_fix: float | None = None

    def __post_init__(self) -> None:
        for name in ('sigma_theta', 'sigma_v', 'sigma_fix'):
            v = getattr(self, name)
            if name == 'sigma_fix' and v is None:
                continue
            if not np.isfinite(v) or v < 0.0:
                raise ContractError(name, f'must be a non-negative number, got {v!r}')


@dataclass(frozen=True, eq=False)
class Limits:
    """The constraints that hold at every step of a plan and a run.

    Attributes
    ----------
    max_tilt : float
        Largest angle [rad] between the load's normal and the vertical (Fig. 4: 0, Fig. 5:
        12 deg).
    cond_bound : float
        Phi_0: a configuration with Phi(c) = cond(J_C) above it is rejected (the paper: 2000).
    step : float
        epsilon [m], an agent's step length per turn (Eq. 7).
    max_steps : int
        Time-steps after which a run gives up.
    goal_tolerance : float
        The load has reached the goal when |p - p_goal| is below this [m].
    inflation : float
        The Minkowski inflation of the obstacles [m] that the planner keeps for a live run
        (Sec. VI-A): a margin for the agents' estimation error and the load pose it implies;
        the sim checks the obstacles as they are.
    agent_inflation : float
        The inflation [m] the agents keep when they step on their estimates, at most
        ``inflation`` (default: half of it): the difference is the room the plan leaves for
        their estimation error, so that an estimate a little off the planned path is not
        taken for a contact (with the planner's whole margin, fig5 stalled on 1 of 10 seeds;
        docs/RESULTS.md).
    release_in_tension : bool
        For N > 6: a carrying rod in tension lets the load go (the rods are passive, held at
        L by the weight alone; Sec. VI-B: a lagging agent's rod lengthens and the others take
        over), in the sim's truth and in the agents' beliefs (:mod:`swarm_sim.load`, rule 6).
        Default False: a carrying rod holds in tension, as the planner's model does.
    """

    max_tilt: float = float(np.deg2rad(12.0))
    cond_bound: float = 2000.0
    step: float = 0.01
    max_steps: int = 5000
    goal_tolerance: float = 0.02
    inflation: float = 0.03
    agent_inflation: float | None = None
    release_in_tension: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.release_in_tension, bool):
            raise ContractError('release_in_tension', f'must be true or false, got '
                                f'{self.release_in_tension!r}')
        if not 0.0 <= self.max_tilt < np.pi / 2:
            raise ContractError('max_tilt', f'must be in [0, 90) deg, got {self.max_tilt!r}')
        for name in ('cond_bound', 'step', 'goal_tolerance'):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0.0:
                raise ContractError(name, f'must be positive, got {v!r}')
        if not np.isfinite(self.inflation) or self.inflation < 0.0:
            raise ContractError('inflation', f'must be >= 0, got {self.inflation!r}')
        if self.agent_inflation is None:
            object.__setattr__(self, 'agent_inflation', 0.5 * self.inflation)
        if not 0.0 <= self.agent_inflation <= self.inflation:
            raise ContractError('agent_inflation', f'must be in [0, inflation = '
                                f'{self.inflation!r}], got {self.agent_inflation!r}')
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) \
                or self.max_steps < 1:
            raise ContractError('max_steps', f'must be a positive integer, got '
                                f'{self.max_steps!r}')


@dataclass(frozen=True, eq=False)
class Scenario:
    """A complete problem: platform, agents, obstacles, start, goal, noise and limits.

    Attributes
    ----------
    name : str
        Short name (``fig5``).
    platform : PlatformSpec
        The load; its number of anchors is N.
    agent_radius : float
        Agents are discs (cylinders) of this radius [m].
    field : ndarray, shape (2, 2)
        ((x_min, x_max), (y_min, y_max)) [m], the walls.
    obstacles : tuple of Obstacle
    start_pose, goal_pose : LoadPose
    start_agents : ndarray, shape (N, 2) or None
        Where the agents stand at the start; None lets the planner choose them (inverse
        kinematics at rod length L).
    noise : NoiseSpec
    limits : Limits
    anchor_agent : int or None
        An agent whose position is known (Sec. II-A); None: none is.
    description : str
    """

    name: str
    platform: PlatformSpec
    agent_radius: float
    field: NDArray[np.float64]
    obstacles: tuple[Obstacle, ...]
    start_pose: LoadPose
    goal_pose: LoadPose
    start_agents: NDArray[np.float64] | None = None
    noise: NoiseSpec = NoiseSpec()
    limits: Limits = Limits()
    anchor_agent: int | None = 0
    description: str = ''

    def __post_init__(self) -> None:
        n = self.platform.n_agents
        _positive(self, 'agent_radius')
        f = finite_array(self.field, 'field', (2, 2))
        if not (f[0, 0] < f[0, 1] and f[1, 0] < f[1, 1]):
            raise ContractError('field', 'needs x_min < x_max and y_min < y_max')
        object.__setattr__(self, 'field', f)
        object.__setattr__(self, 'obstacles', tuple(self.obstacles))
        if self.start_agents is not None:
            object.__setattr__(self, 'start_agents',
                               finite_array(self.start_agents, 'start_agents', (n, 2)))
        if self.anchor_agent is not None:
            check_agent_id(self.anchor_agent, n, 'anchor_agent')

    @property
    def n_agents(self) -> int:
        """N."""
        return self.platform.n_agents
