"""The collision world of Sec. V-A: the swarm's bodies against each other and the obstacles.

Sec. V-A adds the work-space obstacles to the constraint set G, keeping the system from
(1) agent-agent, (2) rod-rod, (3) platform-obstacle, (4) agent-obstacle and (5) rod-obstacle
collision. This module answers those five checks, plus the walls of the field, for one
configuration c (Eq. 5: the agents' planar positions x_i and the load nodes x_i^p), and gives
the signed distances and the direction of the nearest contact that the crawling local planner
(Sec. V-C) restricts its motion with.

The bodies (world frame, metres, z up, the floor at z = 0):

- agent i: a vertical cylinder of radius ``agent_radius`` and height ``agent_height``
  standing on the floor at x_i;
- rod i: a capsule of radius ``rod_radius`` from the agent's grip point (x_i, 0) on the floor
  to its load node x_i^p (its length is l_i, Eq. 5's rod length);
- the platform: a thin prism, the convex hull of the anchor points b_i offset by
  +-``platform_thickness``/2 along the load's z axis, placed at the load pose (p, R);
- ground obstacles: :class:`~swarm_msgs_py.types.Cylinder` and
  :class:`~swarm_msgs_py.types.Box` standing on the floor; spatial obstacles:
  :class:`~swarm_msgs_py.types.Sphere`; the field's four walls bound the agents' discs and the
  load nodes (the field is convex, so nodes inside keep the platform and the rods inside);
  they are obstacles too, moved inwards by the ``inflation``.

Which checks use which tool:

- agent-obstacle, rod-obstacle, platform-obstacle: python-fcl. The robot's 2N + 1 parts live
  in one :class:`fcl.DynamicAABBTreeCollisionManager` whose objects are moved and which is
  *updated* (not rebuilt) per query; the static obstacles live in a second manager built
  once. Signed distances and nearest points come from ``fcl.distance`` (GJK/EPA), except for
  an agent against a ground obstacle, which is exact planar geometry (both stand on the
  floor, so their footprints decide), giving a horizontal contact normal the crawl can use.
- agent-agent: planar disc distances |x_i - x_j| - 2 r - ``clearance`` (numpy, exact): the
  agents' discs are kept ``clearance`` apart, a margin for the agents' estimation error as
  the obstacles' inflation is (Sec. VI-A, :mod:`swarm_planner.inflation`).
- rod-rod: closest points between the rods' axis segments (numpy, vectorised over all pairs);
  two rods meet when their axes come closer than 2 ``rod_radius``. The rods are thin, so rods
  of neighbouring agents, which start near each other and end at neighbouring nodes, meet only
  if they actually cross.
- Not checked: a rod against its own agent and its own node (they are joined), a rod against
  the platform (they meet at the node), a rod against another agent's body (a rod rises from
  its grip point, so it can reach another agent's height only within a few centimetres of its
  own agent, where the agent-agent check already rejects the other agent).

The contact normal ``n`` of a :class:`Proximity` is the unit vector in which the signed
distance grows fastest when the robot part translates (from the other body towards the
robot's part); :meth:`Proximity.gradient` turns it into the gradient of the signed distance in
Eq. 5's coordinates, the row that the crawl adds to the active constraints (Eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull

from swarm_msgs_py.types import Box, Cylinder, Obstacle, Scenario, Sphere

#: The kinds of contact, the five checks of Sec. V-A and the field's walls.
KINDS = ('agent-agent', 'rod-rod', 'platform-obstacle', 'agent-obstacle', 'rod-obstacle',
         'wall')
#: ``part`` of a contact that involves the platform.
PLATFORM = -1


@dataclass(frozen=True)
class RobotGeometry:
    """The shapes of the swarm's bodies [m].

    Attributes
    ----------
    agent_radius : float
        r, the agents' disc radius.
    agent_height : float
        Height of an agent's cylinder above the floor.
    rod_radius : float
        Radius of the rods' capsules.
    platform_thickness : float
        Thickness of the platform's prism along the load's z axis.
    inflation : float
        Every obstacle is grown by this much (radius, height, half-size) and the walls are
        moved inwards by it before any check: the Minkowski inflation of Sec. VI-A (0 = the
        obstacles and the field as given).
    clearance : float or None
        The gap kept between two agents' discs, |x_i - x_j| >= 2 r + clearance [m]: the
        room for the agents' estimation error between two agents, as the inflation is
        against the obstacles (:mod:`swarm_planner.inflation`). None (the default): the
        ``inflation``, so one margin serves against everything: the planner keeps
        ``limits.inflation`` between agents, the agents stepping on their estimates
        ``limits.agent_inflation``, the sim's truth none. The rods keep no clearance (a
        rod's foot moves with its agent, whose disc keeps it; no rod-rod contact blocked a
        step in the fig4 runs of docs/RESULTS.md).
    """

    agent_radius: float
    agent_height: float = 0.05
    rod_radius: float = 0.005
    platform_thickness: float = 0.01
    inflation: float = 0.0
    clearance: float | None = None

    def __post_init__(self) -> None:
        for name in ('agent_radius', 'agent_height', 'rod_radius', 'platform_thickness'):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0.0:
                raise ValueError(f'{name} must be a positive length, got {v!r}')
        if not np.isfinite(self.inflation) or self.inflation < 0.0:
            raise ValueError(f'inflation must be >= 0, got {self.inflation!r}')
        if self.clearance is None:
            object.__setattr__(self, 'clearance', float(self.inflation))
        elif not np.isfinite(self.clearance) or self.clearance < 0.0:
            raise ValueError(f'clearance must be >= 0, got {self.clearance!r}')


@dataclass(frozen=True)
class Collision:
    """One violated check.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    part : int
        The agent (for agent and rod contacts) i, or :data:`PLATFORM`.
    other : int
        The obstacle index (into the world's obstacles), the other agent or rod j, or the wall
        (0: x_min, 1: y_min, 2: x_max, 3: y_max).
    """

    kind: str
    part: int
    other: int


@dataclass(frozen=True)
class Proximity:
    """A nearby (or penetrating) contact with its signed distance and direction.

    Attributes
    ----------
    kind, part, other
        As in :class:`Collision`.
    distance : float
        Signed distance [m]; negative is the penetration depth.
    point : ndarray, shape (3,)
        The nearest point on the robot's part [m; world frame].
    other_point : ndarray, shape (3,)
        The nearest point on the other body [m; world frame].
    normal : ndarray, shape (3,)
        Unit vector in which ``distance`` grows when the part translates [world frame].
    param : float
        Where ``point`` lies along a rod, t in [0, 1] from the grip point (0) to the node
        (1); for rod-rod contacts this is rod ``part``'s and ``other_param`` rod ``other``'s.
        For a wall contact, 0 if agent ``part``'s disc touches the wall, 1 if its node does.
        NaN for other kinds.
    other_param : float
        t along rod ``other`` for rod-rod contacts, else NaN.
    """

    kind: str
    part: int
    other: int
    distance: float
    point: NDArray[np.float64]
    other_point: NDArray[np.float64]
    normal: NDArray[np.float64]
    param: float = float('nan')
    other_param: float = float('nan')

    def gradient(self, n_agents: int, node_weights: NDArray[np.float64] | None = None
                 ) -> NDArray[np.float64]:
        """Return the gradient of ``distance`` in Eq. 5's coordinates, shape (5N,).

        c = (x_1, ..., x_N, x_1^p, ..., x_N^p). An agent's contact point moves with x_i; a
        rod's point at t moves by (1 - t) with its agent and by t with its node; a platform
        point is written as an affine combination sum_k w_k x_k^p of the nodes
        (``node_weights``, see :meth:`CollisionWorld.platform_weights`), which moves with the
        nodes under every rigid motion of the load (to within the half-thickness of the
        prism). Walls and agents see only the agents' planar coordinates.

        Parameters
        ----------
        n_agents : int
            N.
        node_weights : ndarray, shape (N,), optional
            The affine weights of ``point`` for platform contacts (required for them).
        """
        n = n_agents
        g = np.zeros(5 * n)
        nrm = self.normal

        def agent(i: int, w: float, v: NDArray[np.float64]) -> None:
            g[2 * i:2 * i + 2] += w * v[:2]

        def node(i: int, w: float, v: NDArray[np.float64]) -> None:
            g[2 * n + 3 * i:2 * n + 3 * i + 3] += w * v

        if self.kind == 'agent-obstacle':
            agent(self.part, 1.0, nrm)
        elif self.kind == 'wall':                  # an agent's disc (t = 0) or a node (t = 1)
            agent(self.part, 1.0 - self.param, nrm)
            node(self.part, self.param, nrm)
        elif self.kind == 'agent-agent':
            agent(self.part, 1.0, nrm)
            agent(self.other, -1.0, nrm)
        elif self.kind == 'rod-obstacle':
            agent(self.part, 1.0 - self.param, nrm)
            node(self.part, self.param, nrm)
        elif self.kind == 'rod-rod':
            agent(self.part, 1.0 - self.param, nrm)
            node(self.part, self.param, nrm)
            agent(self.other, -(1.0 - self.other_param), nrm)
            node(self.other, -self.other_param, nrm)
        elif self.kind == 'platform-obstacle':
            if node_weights is None:
                raise ValueError('a platform contact needs node_weights')
            for k in range(n):
                node(k, node_weights[k], nrm)
        else:
            raise ValueError(f'unknown contact kind {self.kind!r}')
        return g


def segment_distances(P0: NDArray[np.float64], P1: NDArray[np.float64],
                      Q0: NDArray[np.float64], Q1: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Return the distances and closest-point parameters of segment pairs (vectorised).

    Segments P0 + s (P1 - P0) and Q0 + t (Q1 - Q0), s, t in [0, 1] (Ericson, Real-Time
    Collision Detection, Sec. 5.1.9). Degenerate (zero-length) segments are handled.

    Parameters
    ----------
    P0, P1, Q0, Q1 : ndarray, shape (M, 3)
        End points [m].

    Returns
    -------
    dist : ndarray, shape (M,)
        The distances [m].
    s, t : ndarray, shape (M,)
        The closest points' parameters.
    """
    d1 = P1 - P0
    d2 = Q1 - Q0
    r = P0 - Q0
    a = np.einsum('ij,ij->i', d1, d1)
    e = np.einsum('ij,ij->i', d2, d2)
    f = np.einsum('ij,ij->i', d2, r)
    c = np.einsum('ij,ij->i', d1, r)
    b = np.einsum('ij,ij->i', d1, d2)
    tiny = 1e-18
    a_safe = np.where(a > tiny, a, 1.0)
    e_safe = np.where(e > tiny, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > tiny * np.maximum(a * e, tiny),
                 np.clip((b * f - c * e) / np.where(denom > 0.0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), s)
    s = np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, np.clip((b * s + f) / e_safe, 0.0, 1.0), 0.0)
    diff = (P0 + s[:, None] * d1) - (Q0 + t[:, None] * d2)
    return np.linalg.norm(diff, axis=1), s, t


def fit_pose(anchors: NDArray[np.float64], nodes: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the load pose (p, R) that best maps the anchors b_i onto the nodes x_i^p.

    Kabsch's least-squares fit, x_i^p ~ p + R b_i (Sec. IV); exact when the nodes are a rigid
    image of the anchors. Works for planar anchor sets.

    Parameters
    ----------
    anchors : ndarray, shape (N, 3)
        b_i [m; load frame].
    nodes : ndarray, shape (N, 3)
        x_i^p [m; world frame].
    """
    b0 = anchors.mean(axis=0)
    x0 = nodes.mean(axis=0)
    H = (anchors - b0).T @ (nodes - x0)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return x0 - R @ b0, R


def _yaw_quaternion(yaw: float) -> NDArray[np.float64]:
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])


def _rotation_quaternion(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return fcl's (w, x, y, z) quaternion of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return q / np.linalg.norm(q)


class CollisionWorld:
    """The obstacles, the field and the swarm's bodies, for fast repeated queries.

    Parameters
    ----------
    anchors : array_like, shape (N, 3)
        b_i [m; load frame] (the platform's shape).
    obstacles : sequence of Obstacle
        Cylinders and boxes on the floor, spheres anywhere [m; world frame].
    field : array_like, shape (2, 2)
        ((x_min, x_max), (y_min, y_max)) [m], the walls.
    geometry : RobotGeometry
        The bodies' shapes.

    Notes
    -----
    Every query method takes the agents (N, 2) and nodes (N, 3) of a configuration and,
    optionally, the load pose (p, R) that the nodes come from; without it the pose is fitted
    to the nodes (:func:`fit_pose`). A world is not thread-safe: queries move its fcl objects.
    """

    def __init__(self, anchors: ArrayLike, obstacles: tuple[Obstacle, ...] | list[Obstacle],
                 field: ArrayLike, geometry: RobotGeometry) -> None:
        self.anchors = np.array(anchors, dtype=float)
        if self.anchors.ndim != 2 or self.anchors.shape[1] != 3:
            raise ValueError(f'anchors must be (N, 3), got {self.anchors.shape}')
        self.n_agents = int(self.anchors.shape[0])
        self.field = np.array(field, dtype=float)
        if self.field.shape != (2, 2):
            raise ValueError(f'field must be 2x2, got {self.field.shape}')
        self.geometry = geometry
        self.obstacles = tuple(obstacles)
        self._build_obstacles()
        self._build_robot()
        self._request = fcl.CollisionRequest()
        self._distance_request = fcl.DistanceRequest(enable_nearest_points=True,
                                                     enable_signed_distance=True)
        self._pairs = np.array([(i, j) for i in range(self.n_agents)
                                for j in range(i + 1, self.n_agents)], dtype=int)
        # The least-norm affine coordinates of a load-frame point in terms of the anchors.
        A = np.vstack([self.anchors.T, np.ones(self.n_agents)])
        self._affine_pinv = np.linalg.pinv(A)

    @classmethod
    def from_scenario(cls, scenario: Scenario, agent_height: float = 0.05,
                      rod_radius: float = 0.005, platform_thickness: float = 0.01,
                      inflation: float = 0.0, clearance: float | None = None
                      ) -> CollisionWorld:
        """Build the world of a :class:`~swarm_msgs_py.types.Scenario`."""
        geometry = RobotGeometry(scenario.agent_radius, agent_height, rod_radius,
                                 platform_thickness, inflation, clearance)
        return cls(scenario.platform.anchors, scenario.obstacles, scenario.field, geometry)

    # -- construction -------------------------------------------------------------------

    def _build_obstacles(self) -> None:
        """Make one fcl object per obstacle, their AABBs and the ground footprints."""
        d = self.geometry.inflation
        geoms, objects, lo, hi = [], [], [], []
        # Ground footprints, for the exact planar agent-obstacle distances:
        # obstacle index -> (centre (2,), half-sizes (2,) or radius (1,), cos yaw, sin yaw).
        self._footprints: dict[int, tuple[NDArray[np.float64], NDArray[np.float64],
                                          float, float]] = {}
        for k, ob in enumerate(self.obstacles):
            if isinstance(ob, Cylinder):
                r, h = ob.radius + d, ob.height + d
                geom = fcl.Cylinder(r, h)
                tf = fcl.Transform(np.array([ob.center[0], ob.center[1], h / 2.0]))
                lo.append([ob.center[0] - r, ob.center[1] - r, 0.0])
                hi.append([ob.center[0] + r, ob.center[1] + r, h])
                self._footprints[k] = (np.array(ob.center), np.array([r]), 1.0, 0.0)
            elif isinstance(ob, Box):
                size = np.asarray(ob.size, dtype=float) + np.array([2.0 * d, 2.0 * d, d])
                geom = fcl.Box(*size)
                tf = fcl.Transform(_yaw_quaternion(ob.yaw),
                                   np.array([ob.center[0], ob.center[1], size[2] / 2.0]))
                c, s = float(np.cos(ob.yaw)), float(np.sin(ob.yaw))
                ex = 0.5 * (abs(c) * size[0] + abs(s) * size[1])
                ey = 0.5 * (abs(s) * size[0] + abs(c) * size[1])
                lo.append([ob.center[0] - ex, ob.center[1] - ey, 0.0])
                hi.append([ob.center[0] + ex, ob.center[1] + ey, size[2]])
                self._footprints[k] = (np.array(ob.center), size[:2] / 2.0, c, s)
            elif isinstance(ob, Sphere):
                r = ob.radius + d
                geom = fcl.Sphere(r)
                tf = fcl.Transform(np.array(ob.center, dtype=float))
                lo.append(np.asarray(ob.center) - r)
                hi.append(np.asarray(ob.center) + r)
            else:
                raise TypeError(f'obstacle {k}: unknown type {type(ob).__name__}')
            geoms.append(geom)
            objects.append(fcl.CollisionObject(geom, tf))
        self._obstacle_geometries = geoms
        self._obstacle_objects = objects
        self._obstacle_lo = np.array(lo, dtype=float).reshape(-1, 3)
        self._obstacle_hi = np.array(hi, dtype=float).reshape(-1, 3)
        self._obstacle_manager = fcl.DynamicAABBTreeCollisionManager()
        if objects:
            self._obstacle_manager.registerObjects(objects)
        self._obstacle_manager.setup()

    def _build_robot(self) -> None:
        """Make the 2N + 1 robot parts and register them in the robot's manager."""
        g = self.geometry
        n = self.n_agents
        self._agent_geoms = [fcl.Cylinder(g.agent_radius, g.agent_height) for _ in range(n)]
        self._rod_geoms = [fcl.Capsule(g.rod_radius, 1.0) for _ in range(n)]
        self._rod_lengths = np.ones(n)
        # The platform prism: the hull of the anchors offset along the load's z axis.
        up = np.array([0.0, 0.0, 0.5 * g.platform_thickness])
        verts = np.vstack([self.anchors - up, self.anchors + up])
        hull = ConvexHull(verts)
        centroid = verts.mean(axis=0)
        faces: list[int] = []
        for tri in hull.simplices:
            a, b, c = verts[tri]
            if np.dot(np.cross(b - a, c - a), a - centroid) < 0.0:
                tri = tri[::-1]
            faces.extend([3, int(tri[0]), int(tri[1]), int(tri[2])])
        self._platform_geom = fcl.Convex(verts, len(hull.simplices), faces)
        self._agent_objects = [fcl.CollisionObject(geom, fcl.Transform())
                               for geom in self._agent_geoms]
        self._rod_objects = [fcl.CollisionObject(geom, fcl.Transform())
                             for geom in self._rod_geoms]
        self._platform_object = fcl.CollisionObject(self._platform_geom, fcl.Transform())
        self._tag: dict[int, tuple[str, int]] = {}
        for i, geom in enumerate(self._agent_geoms):
            self._tag[id(geom)] = ('agent', i)
        for i, geom in enumerate(self._rod_geoms):
            self._tag[id(geom)] = ('rod', i)
        self._tag[id(self._platform_geom)] = ('platform', PLATFORM)
        for k, geom in enumerate(self._obstacle_geometries):
            self._tag[id(geom)] = ('obstacle', k)
        self._robot_manager = fcl.DynamicAABBTreeCollisionManager()
        self._robot_manager.registerObjects(
            self._agent_objects + self._rod_objects + [self._platform_object])
        self._robot_manager.setup()

    # -- placing the robot --------------------------------------------------------------

    def _place(self, agents: NDArray[np.float64], nodes: NDArray[np.float64],
               pose: tuple[ArrayLike, ArrayLike] | None) -> None:
        """Move the robot's fcl objects to the configuration and update the manager."""
        g = self.geometry
        n = self.n_agents
        centres = np.column_stack([agents, np.full(n, 0.5 * g.agent_height)])
        for i in range(n):
            self._agent_objects[i].setTranslation(centres[i])
        ground = np.column_stack([agents, np.zeros(n)])
        rods = nodes - ground
        lengths = np.sqrt(np.einsum('ij,ij->i', rods, rods))
        mid = 0.5 * (ground + nodes)
        # fcl's capsules lie along their z axis: the shortest rotation from e_z to the rod,
        # quaternion (w, x, y, z) = (1 + d_z, -d_y, d_x, 0) normalised (rods point upwards).
        d = rods / np.maximum(lengths, 1e-12)[:, None]
        q = np.column_stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(n)])
        q /= np.maximum(np.linalg.norm(q, axis=1), 1e-12)[:, None]
        for i in np.nonzero(np.abs(lengths - self._rod_lengths) > 1e-9)[0]:
            geom = self._rod_geoms[i]
            geom.lz = max(float(lengths[i]), 1e-9)
            geom.computeLocalAABB()
            self._rod_lengths[i] = lengths[i]
        for i in range(n):
            obj = self._rod_objects[i]
            obj.setQuatRotation(q[i])
            obj.setTranslation(mid[i])
        p, R = fit_pose(self.anchors, nodes) if pose is None else pose
        self._platform_object.setQuatRotation(_rotation_quaternion(np.asarray(R, dtype=float)))
        self._platform_object.setTranslation(np.asarray(p, dtype=float))
        self._robot_manager.update()

    def _validate(self, agents: ArrayLike, nodes: ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        x = np.asarray(agents, dtype=float)
        xp = np.asarray(nodes, dtype=float)
        n = self.n_agents
        if x.shape != (n, 2) or xp.shape != (n, 3):
            raise ValueError(f'expected agents ({n}, 2) and nodes ({n}, 3), got {x.shape} and '
                             f'{xp.shape}')
        return x, xp

    # -- the numpy checks: walls, agent-agent, rod-rod ---------------------------------

    def _wall_distances(self, x: NDArray[np.float64], xp: NDArray[np.float64]
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed wall clearances of the agents' discs and of the nodes, shapes (N, 4).

        The walls moved inwards by the inflation (the field's are obstacles too).
        """
        m = self.geometry.inflation
        lo, hi = self.field[:, 0] + m, self.field[:, 1] - m
        da = np.hstack([x - lo, hi - x]) - self.geometry.agent_radius
        dn = np.hstack([xp[:, :2] - lo, hi - xp[:, :2]])
        return da, dn

    def _agent_distances(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """|x_i - x_j| - 2 r - clearance over the pairs i < j (:attr:`_pairs`), shape (P,)."""
        d = x[self._pairs[:, 0]] - x[self._pairs[:, 1]]
        g = self.geometry
        return np.sqrt(np.einsum('ij,ij->i', d, d)) - (2.0 * g.agent_radius + g.clearance)

    def _rod_distances(self, x: NDArray[np.float64], xp: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Axis distance minus 2 rod radii over the pairs i < j, with the parameters."""
        ground = np.column_stack([x, np.zeros(self.n_agents)])
        i, j = self._pairs[:, 0], self._pairs[:, 1]
        dist, s, t = segment_distances(ground[i], xp[i], ground[j], xp[j])
        return dist - 2.0 * self.geometry.rod_radius, s, t

    # -- queries ------------------------------------------------------------------------

    def collides(self, agents: ArrayLike, nodes: ArrayLike,
                 pose: tuple[ArrayLike, ArrayLike] | None = None) -> bool:
        """Return True if any of the five checks of Sec. V-A or the walls is violated.

        Parameters
        ----------
        agents : array_like, shape (N, 2)
            x_i [m; world frame].
        nodes : array_like, shape (N, 3)
            x_i^p [m; world frame].
        pose : (p, R), optional
            The load pose the nodes come from (p [m; world], R load-to-world); fitted to the
            nodes when omitted.
        """
        x, xp = self._validate(agents, nodes)
        m = self.geometry.inflation
        lo, hi = self.field[:, 0] + m, self.field[:, 1] - m
        r = self.geometry.agent_radius
        if np.any(x.min(axis=0) - r < lo) or np.any(x.max(axis=0) + r > hi) \
                or np.any(xp[:, :2].min(axis=0) < lo) or np.any(xp[:, :2].max(axis=0) > hi):
            return True
        if self._pairs.size and self._agent_distances(x).min() < 0.0:
            return True
        self._place(x, xp, pose)
        request = self._request
        for i, j in self._rod_candidates(x, xp):
            if fcl.collide(self._rod_objects[i], self._rod_objects[j], request,
                           fcl.CollisionResult()):
                return True
        if not self._obstacle_objects:
            return False
        hit = [False]

        def callback(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _: object) -> bool:
            if fcl.collide(o1, o2, request, fcl.CollisionResult()):
                hit[0] = True
            return hit[0]

        self._robot_manager.collide(self._obstacle_manager, None, callback)
        return hit[0]

    def _rod_candidates(self, x: NDArray[np.float64], xp: NDArray[np.float64]
                        ) -> NDArray[np.int_]:
        """Return the pairs (i, j) of rods whose axis-aligned boxes overlap, shape (M, 2)."""
        if not self._pairs.size:
            return self._pairs
        ground = np.column_stack([x, np.zeros(self.n_agents)])
        r = self.geometry.rod_radius
        lo = np.minimum(ground, xp) - r
        hi = np.maximum(ground, xp) + r
        i, j = self._pairs[:, 0], self._pairs[:, 1]
        overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
        return self._pairs[overlap]

    def collisions(self, agents: ArrayLike, nodes: ArrayLike,
                   pose: tuple[ArrayLike, ArrayLike] | None = None) -> list[Collision]:
        """Return every violated check (all pairs, not only the first), sorted."""
        x, xp = self._validate(agents, nodes)
        out: list[Collision] = []
        da, dn = self._wall_distances(x, xp)
        for i, w in zip(*np.nonzero((da < 0.0) | (dn < 0.0))):
            out.append(Collision('wall', int(i), int(w)))
        if self._pairs.size:
            for (i, j) in self._pairs[self._agent_distances(x) < 0.0]:
                out.append(Collision('agent-agent', int(i), int(j)))
            for (i, j) in self._pairs[self._rod_distances(x, xp)[0] < 0.0]:
                out.append(Collision('rod-rod', int(i), int(j)))
        if self._obstacle_objects:
            self._place(x, xp, pose)
            found: set[tuple[str, int, int]] = set()
            request = self._request
            tag = self._tag

            def callback(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _: object) -> bool:
                result = fcl.CollisionResult()
                if fcl.collide(o1, o2, request, result):
                    c = result.contacts[0]
                    a, b = tag[id(c.o1)], tag[id(c.o2)]
                    if a[0] == 'obstacle':
                        a, b = b, a
                    found.add((f'{a[0]}-obstacle', a[1], b[1]))
                return False

            self._robot_manager.collide(self._obstacle_manager, None, callback)
            out.extend(Collision(k, p, o) for k, p, o in found)
        return sorted(out, key=lambda c: (KINDS.index(c.kind), c.part, c.other))

    def platform_weights(self, point: ArrayLike, pose: tuple[ArrayLike, ArrayLike]
                         ) -> NDArray[np.float64]:
        """Return least-norm affine weights w (sum 1) with R^T (point - p) ~ sum_k w_k b_k.

        Written so, a point of the rigid platform moves as sum_k w_k x_k^p under every rigid
        motion of the load (exactly for points in the anchors' affine hull).
        """
        p, R = pose
        b = np.asarray(R, dtype=float).T @ (np.asarray(point, dtype=float) - np.asarray(p))
        return self._affine_pinv @ np.append(b, 1.0)

    def proximities(self, agents: ArrayLike, nodes: ArrayLike, margin: float,
                    pose: tuple[ArrayLike, ArrayLike] | None = None,
                    parts: ArrayLike | None = None) -> list[Proximity]:
        """Return every contact whose signed distance is below ``margin``, nearest first.

        Parameters
        ----------
        agents, nodes, pose
            The configuration, as in :meth:`collides`.
        margin : float
            Report contacts closer than this [m] (>= 0).
        parts : array_like of int, optional
            Only contacts involving these agents (their bodies, rods and nodes) and the
            platform; all when omitted.
        """
        x, xp = self._validate(agents, nodes)
        if not np.isfinite(margin) or margin < 0.0:
            raise ValueError(f'margin must be >= 0, got {margin!r}')
        n = self.n_agents
        want = np.ones(n, dtype=bool) if parts is None else np.isin(np.arange(n), parts)
        ga = self.geometry.agent_radius
        gc = ga + 0.5 * self.geometry.clearance     # an agent's disc and half the clearance
        h2 = 0.5 * self.geometry.agent_height
        out: list[Proximity] = []
        # Walls: an agent's disc (param 0) and a node (param 1).
        da, dn = self._wall_distances(x, xp)
        wall_normals = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
        for d_all, param in ((da, 0.0), (dn, 1.0)):
            for i, w in zip(*np.nonzero((d_all < margin) & want[:, None])):
                nrm = wall_normals[w]
                if param == 0.0:
                    pt = np.array([x[i, 0], x[i, 1], h2]) - ga * nrm
                else:
                    pt = xp[i].copy()
                out.append(Proximity('wall', int(i), int(w), float(d_all[i, w]), pt,
                                     pt - d_all[i, w] * nrm, nrm, param))
        # Agent-agent and rod-rod.
        if self._pairs.size:
            sel = want[self._pairs[:, 0]] | want[self._pairs[:, 1]]
            d_aa = self._agent_distances(x)
            for k in np.nonzero((d_aa < margin) & sel)[0]:
                i, j = self._pairs[k]
                v = x[i] - x[j]
                nrm = np.append(v / max(np.linalg.norm(v), 1e-12), 0.0)
                ci = np.array([x[i, 0], x[i, 1], h2])
                cj = np.array([x[j, 0], x[j, 1], h2])
                out.append(Proximity('agent-agent', int(i), int(j), float(d_aa[k]),
                                     ci - gc * nrm, cj + gc * nrm, nrm))
            d_rr, s, t = self._rod_distances(x, xp)
            ground = np.column_stack([x, np.zeros(n)])
            for k in np.nonzero((d_rr < margin) & sel)[0]:
                i, j = self._pairs[k]
                pi = ground[i] + s[k] * (xp[i] - ground[i])
                pj = ground[j] + t[k] * (xp[j] - ground[j])
                v = pi - pj
                norm = np.linalg.norm(v)
                if norm > 1e-12:
                    nrm = v / norm
                else:                               # crossing axes: their common normal
                    nrm = np.cross(xp[i] - ground[i], xp[j] - ground[j])
                    nrm /= max(np.linalg.norm(nrm), 1e-12)
                out.append(Proximity('rod-rod', int(i), int(j), float(d_rr[k]), pi, pj, nrm,
                                     float(s[k]), float(t[k])))
        if self._obstacle_objects:
            out.extend(self._obstacle_proximities(x, xp, margin, pose, want))
        return sorted(out, key=lambda c: c.distance)

    def _obstacle_proximities(self, x: NDArray[np.float64], xp: NDArray[np.float64],
                              margin: float, pose: tuple[ArrayLike, ArrayLike] | None,
                              want: NDArray[np.bool_]) -> list[Proximity]:
        """Agent-, rod- and platform-obstacle contacts closer than ``margin``."""
        g = self.geometry
        n = self.n_agents
        self._place(x, xp, pose)
        out: list[Proximity] = []
        # Candidates by AABB distance: (part kind, i, its AABB lo, hi).
        ground = np.column_stack([x, np.zeros(n)])
        r = g.rod_radius
        t2 = 0.5 * g.platform_thickness
        boxes = []
        for i in np.nonzero(want)[0]:
            boxes.append(('agent', int(i), np.array([x[i, 0] - g.agent_radius,
                                                     x[i, 1] - g.agent_radius, 0.0]),
                          np.array([x[i, 0] + g.agent_radius, x[i, 1] + g.agent_radius,
                                    g.agent_height])))
            boxes.append(('rod', int(i), np.minimum(ground[i], xp[i]) - r,
                          np.maximum(ground[i], xp[i]) + r))
        boxes.append(('platform', PLATFORM, xp.min(axis=0) - t2, xp.max(axis=0) + t2))
        lo_o, hi_o = self._obstacle_lo, self._obstacle_hi
        for kind, i, lo, hi in boxes:
            gap = np.maximum(np.maximum(lo_o - hi, lo - hi_o), 0.0)
            near = np.nonzero(np.sqrt(np.einsum('ij,ij->i', gap, gap)) < margin)[0]
            for k in near:
                prox = self._part_obstacle(kind, i, int(k), x, xp, pose)
                if prox.distance < margin:
                    out.append(prox)
        return out

    def _part_obstacle(self, kind: str, i: int, k: int, x: NDArray[np.float64],
                       xp: NDArray[np.float64], pose: tuple[ArrayLike, ArrayLike] | None
                       ) -> Proximity:
        """Return the signed distance, nearest points and normal of one part and obstacle k."""
        if kind == 'agent' and k in self._footprints:
            return self._agent_ground(i, k, x)
        if kind == 'agent':
            obj = self._agent_objects[i]
        elif kind == 'rod':
            obj = self._rod_objects[i]
        else:
            obj = self._platform_object
        result = fcl.DistanceResult()
        d = fcl.distance(obj, self._obstacle_objects[k], self._distance_request, result)
        p_r, p_o = (np.asarray(v, dtype=float) for v in result.nearest_points)
        v = p_r - p_o
        norm = np.linalg.norm(v)
        if norm > 1e-9:
            nrm = np.sign(d) * v / norm if d != 0.0 else v / norm
        else:                                       # touching: away from the obstacle
            nrm = self._away_from(k, p_r)
        param = float('nan')
        if kind == 'rod':
            a = np.array([x[i, 0], x[i, 1], 0.0])
            axis = xp[i] - a
            param = float(np.clip(np.dot(p_r - a, axis) / max(np.dot(axis, axis), 1e-18),
                                  0.0, 1.0))
        return Proximity(f'{kind}-obstacle', i, k, float(d), p_r, p_o, nrm, param)

    def _away_from(self, k: int, point: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return a unit direction from obstacle k towards ``point`` (a fallback normal)."""
        ob = self.obstacles[k]
        if isinstance(ob, Sphere):
            v = point - ob.center
        else:                                       # ground obstacles: horizontally
            v = np.array([point[0] - ob.center[0], point[1] - ob.center[1], 0.0])
        norm = np.linalg.norm(v)
        return v / norm if norm > 1e-12 else np.array([0.0, 0.0, 1.0])

    def _agent_ground(self, i: int, k: int, x: NDArray[np.float64]) -> Proximity:
        """Agent i's disc against ground obstacle k's footprint, exactly, in the plane."""
        g = self.geometry
        h2 = 0.5 * g.agent_height
        centre, half, c, s = self._footprints[k]
        rel = x[i] - centre
        if half.size == 1:                          # a cylinder: discs
            dist_c = np.linalg.norm(rel)
            u = rel / dist_c if dist_c > 1e-12 else np.array([1.0, 0.0])
            d = dist_c - half[0] - g.agent_radius
            surface = centre + half[0] * u
        else:                                       # a box: the rotated rectangle
            q = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
            e = np.abs(q) - half
            sq = np.where(q >= 0.0, 1.0, -1.0)
            if np.any(e > 0.0):                     # outside: to the nearest boundary point
                out_v = np.maximum(e, 0.0) * sq
                d_rect = float(np.linalg.norm(out_v))
                u_l = out_v / d_rect
                surf_l = np.clip(q, -half, half)
            else:                                   # inside: out through the nearest side
                a = int(np.argmax(e))
                d_rect = float(e[a])
                u_l = np.zeros(2)
                u_l[a] = sq[a]
                surf_l = q.copy()
                surf_l[a] = sq[a] * half[a]
            d = d_rect - g.agent_radius
            u = np.array([c * u_l[0] - s * u_l[1], s * u_l[0] + c * u_l[1]])
            surface = centre + np.array([c * surf_l[0] - s * surf_l[1],
                                         s * surf_l[0] + c * surf_l[1]])
        nrm = np.array([u[0], u[1], 0.0])
        point = np.array([x[i, 0], x[i, 1], h2]) - g.agent_radius * nrm
        return Proximity('agent-obstacle', i, k, float(d), point,
                         np.array([surface[0], surface[1], h2]), nrm)

    def min_distance(self, agents: ArrayLike, nodes: ArrayLike, margin: float = 0.05,
                     pose: tuple[ArrayLike, ArrayLike] | None = None) -> float:
        """Return the smallest signed distance of any contact, capped at ``margin`` [m]."""
        prox = self.proximities(agents, nodes, margin, pose)
        return prox[0].distance if prox else float(margin)

    # -- agents alone (before they hold the load) -----------------------------------------

    def agent_proximities(self, agents: ArrayLike, i: int, margin: float
                          ) -> list[Proximity]:
        """Return agent i's body's contacts closer than ``margin`` with no rods attached.

        For agents that do not hold the load yet (picking it up, Fig. 6): agent i against
        the obstacles (planar and exact for ground obstacles, fcl for spheres), the other
        agents and the walls.
        """
        x = np.asarray(agents, dtype=float)
        g = self.geometry
        h2 = 0.5 * g.agent_height
        out: list[Proximity] = []
        centre = np.array([x[i, 0], x[i, 1], h2])
        lo, hi = self.field[:, 0] + g.inflation, self.field[:, 1] - g.inflation
        d_walls = np.concatenate([x[i] - lo, hi - x[i]]) - g.agent_radius
        wall_normals = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
        for w in np.nonzero(d_walls < margin)[0]:
            nrm = wall_normals[w]
            pt = centre - g.agent_radius * nrm
            out.append(Proximity('wall', i, int(w), float(d_walls[w]), pt,
                                 pt - d_walls[w] * nrm, nrm, 0.0))
        for j in range(self.n_agents):
            if j == i:
                continue
            v = x[i] - x[j]
            dist = float(np.hypot(v[0], v[1]))
            d = dist - 2.0 * g.agent_radius - g.clearance
            if d < margin:
                nrm = np.append(v / max(dist, 1e-12), 0.0)
                cj = np.array([x[j, 0], x[j, 1], h2])
                gc = g.agent_radius + 0.5 * g.clearance
                out.append(Proximity('agent-agent', i, j, d, centre - gc * nrm,
                                     cj + gc * nrm, nrm))
        lo_o, hi_o = self._obstacle_lo, self._obstacle_hi
        a_lo = np.array([x[i, 0] - g.agent_radius, x[i, 1] - g.agent_radius, 0.0])
        a_hi = np.array([x[i, 0] + g.agent_radius, x[i, 1] + g.agent_radius, g.agent_height])
        gap = np.maximum(np.maximum(lo_o - a_hi, a_lo - hi_o), 0.0)
        for k in np.nonzero(np.sqrt(np.einsum('ij,ij->i', gap, gap)) < margin)[0]:
            k = int(k)
            if k in self._footprints:
                prox = self._agent_ground(i, k, x)
            else:
                self._agent_objects[i].setTranslation(centre)
                result = fcl.DistanceResult()
                d = fcl.distance(self._agent_objects[i], self._obstacle_objects[k],
                                 self._distance_request, result)
                p_r, p_o = (np.asarray(v, dtype=float) for v in result.nearest_points)
                v = p_r - p_o
                norm = float(np.linalg.norm(v))
                nrm = (np.sign(d) if d != 0.0 else 1.0) * v / norm if norm > 1e-9 \
                    else self._away_from(k, p_r)
                prox = Proximity('agent-obstacle', i, k, float(d), p_r, p_o, nrm)
            if prox.distance < margin:
                out.append(prox)
        return sorted(out, key=lambda c: c.distance)

    def agent_collides(self, agents: ArrayLike, i: int) -> bool:
        """Return True if agent i's body (no rod attached) hits anything."""
        prox = self.agent_proximities(agents, i, 0.0)
        return bool(prox)
