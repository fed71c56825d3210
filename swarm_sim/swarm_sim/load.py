"""The 6-PPSS load (Sec. IV, Fig. 1): the simulator's ground truth for how the load moves.

This is the sim's own model, independent of the planner's configuration space
(``swarm_planner.cspace``): it integrates the paper's differential kinematics in Euler
angles, while the planner projects onto constraint null spaces. The two are cross-checked in
``tests/unit/test_load_crosscheck.py``.

Geometry (Fig. 1)
-----------------
Agent i stands at x_i [m; world frame, on the floor] and grips its rod on the floor, at the
point (x_i, 0) (the grip points are at z = 0; an agent's own height is the collision
model's business, not the kinematics'). The rod reaches the load node x_i^p = p + R b_i,
b_i [m; load frame] the anchor (:class:`~swarm_msgs_py.types.PlatformSpec`), so

    x_i + l_i = p + R b_i,      R = R_z(psi) R_y(theta) R_x(phi)

(the contract's Z-Y-X convention, :mod:`swarm_msgs_py.geometry`). The load's pose is
q = (p, psi, theta, phi). Differentiating |l_i| = L gives Sec. IV's

    l_i^T x_i' = l_i^T p' + l_i^T R' b_i,   i.e.   J_1 q' = J_2 x',

with the gripper's Jacobian J_1 (row i: l_i^T, l_i^T dR/dpsi b_i, l_i^T dR/dtheta b_i,
l_i^T dR/dphi b_i) and the actuation Jacobian J_2 = diag(l_1^T, ..., l_6^T). The agents move
on the floor, so J_2 acts on the planar velocities: its blocks are the rods' horizontal parts
l_i,xy^T (6 x 12). The load's Euler rates are omega = (psi', theta', phi'); the angles are
singular at theta = +-90 deg, far beyond any admissible tilt (flagged as ``gimbal``).

Forward kinematics (:meth:`LoadSim.forward_kinematics`): given the carrying agents' motion,
q' = J_1^{-1} J_2 x' is integrated with classical Runge-Kutta over the move, and a Newton
corrector on (|l_i|^2 - L^2)/2 = 0 (its Jacobian is J_1 again) brings every carrying rod back
to L to 1e-12 m (at worst 1e-10). Long moves are split into sub-steps of at most
``max_substep``; a sub-step whose corrector fails is halved (four times at most).

Inverse kinematics (:func:`inverse_kinematics`): from a load pose, each agent stands where its
rod of length L (or a given l_i) meets the floor: at the horizontal distance
sqrt(l_i^2 - h_i^2) from its node's foot, h_i the node's height. Where on that circle is a
free choice, the *azimuth*: the node's outward direction (from p) plus a twist. Straight
outward (twist 0) is exactly singular (every rod line meets the load's vertical axis, so yaw
costs no rod length); all twisted the same way is nearly as bad (the rods are rulings of a
hyperboloid); alternating +-30 deg (the default, :func:`alternating_twist`) is well
conditioned (cond(J_1) ~ 5-15 over level and tilted poses).

Singular configurations (:meth:`LoadSim.singularity`): the condition number of the
dimensionless J_1 (rows divided by |l_i|, the angle columns by the platform radius), its
numerical rank, and the rank of J_2. All rods vertical (J_1 rank 3, J_2 zero), all agents
straight outward (rank 5), rods in the platform's plane (the load at the floor's level:
rank 3), collinear anchors (a free rotation about their line) are detected; a move that
starts or ends in a singular configuration is refused, never integrated into garbage.

Which six carry (N > 6) and how the load moves when that changes: the quasi-static model
--------------------------------------------------------------------------------------------
1. Exactly six rods carry, each at L, and hold the load like the paper's 6-PPSS (rigid rods
   between spherical joints). :meth:`LoadSim.support_forces` gives their forces per unit of
   the load's weight from the virtual work of the weight, J_1^T (lambda_i / |l_i|) =
   grad_q p_z = (0, 0, 1, 0, 0, 0); positive is compression. With six agents tension is
   reported, not enforced (the paper does not model it either); with more, see rule 6.
2. A free rod (N - 6 of them) is passive and exerts no force: its length follows its agent
   and the load, within (L, L + dL].
3. A move that would take a free rod beyond L + dL is refused (``'overextended'``): the rod is
   at its stop.
4. A free rod k that reaches L and is pushed shorter (its agent moving in under its node, or
   the load coming down on it) takes over the load, and one carrier j leaves. The new set is
   S - j + k for the j such that the pose re-solved with that set keeps every free rod (j
   included) in [L, L + dL] and is not singular, and, among those, whose smallest support
   force is largest: where the load settles under its weight. With the old set in
   compression this is the simplex ratio test of the rods' static balance: exactly the set a
   compression-only mechanism lands on. No such j: the move is refused (``'blocked'``).
   Several contacts in one sub-step are resolved one at a time, the deepest first; the
   contact is located by halving the sub-step (down to 1/256 of it), so the hand-over
   happens where the contact does, whatever the step size.
5. A carrier that *lets go* of its rod (the agent's command says so:
   :attr:`swarm_msgs_py.types.PlanarStep.release`; Sec. II-C: an agent may drop the load
   provided another replaces it) stops holding the load before its move
   (:meth:`LoadSim.release`): the load settles onto the five rods left and the free rod that
   goes taut first, the k whose re-solved pose keeps every other free rod (the released one
   included) in [L, L + dL] and is not singular (among several, the weight's choice as in
   rule 4). No such k: the release is refused (``'blocked'``) and the carrier keeps holding.
6. (``tension_release``: the scenario's ``limits.release_in_tension``) A carrying rod in
   tension (support force below zero: the agent pulls away, Sec. VI-B:
   "the rod related to this agent would thus lengthen, transferring the carrying task to
   the other agents") lets go by rule 5 after each sub-step, where a free rod can take
   over; otherwise it holds, as the rods of a six-agent platform do.

The simulator node calls :meth:`LoadSim.step` once per turn: ``step(state, agent_moves) ->
state``; a refused move raises :class:`LoadMoveError` and leaves the state as it was.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.geometry import euler_angles, rotation_matrix
from swarm_msgs_py.types import CARRYING_AGENTS, Configuration, LoadPose, PlatformSpec

FloatArray = NDArray[np.float64]

#: The default twist of an agent around its node [rad] (alternating +-30 deg).
DEFAULT_TWIST = float(np.deg2rad(30.0))
#: Halvings of a sub-step that finds no pose before a move is refused, and halvings that
#: locate a contact (the same as the planner's model, so the two hand over alike).
_FAIL_DEPTH = 4
_EVENT_DEPTH = 8
#: The weight's generalized force in q = (p, psi, theta, phi): grad_q of the height p_z.
_WEIGHT = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


class LoadMoveError(ValueError):
    """A move the load cannot make; ``reason`` says why, ``agent`` names the rod if one.

    Reasons: ``'overextended'``, ``'blocked'``, ``'singular'``, ``'unreachable'`` (no pose
    near the current one holds the carrying rods at L: the edge of the mechanism's reach),
    ``'floor'`` (a node of the load would be below the floor), ``'input'``.
    """

    def __init__(self, reason: str, message: str, agent: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.agent = agent


# ---------------------------------------------------------------------------------------
# The rotation and its Euler-angle derivatives (vectorised over leading dimensions)
# ---------------------------------------------------------------------------------------

def rotation_and_derivatives(euler: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Return R(psi, theta, phi) and its partial derivatives.

    R = R_z(psi) R_y(theta) R_x(phi), so dR/dpsi = R_z' R_y R_x, dR/dtheta = R_z R_y' R_x
    and dR/dphi = R_z R_y R_x'; written out below (c*, s*: cosines and sines).

    Parameters
    ----------
    euler : array_like, shape (..., 3)
        (psi, theta, phi) [rad].

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    dR : ndarray, shape (..., 3, 3, 3)
        dR[..., k, :, :] = dR / d euler_k [1/rad].
    """
    e = np.asarray(euler, dtype=float)
    if e.ndim == 1:
        # One pose: the same formulas on floats (numpy's stacking dominates otherwise).
        cps, sps = math.cos(e[0]), math.sin(e[0])
        cth, sth = math.cos(e[1]), math.sin(e[1])
        cph, sph = math.cos(e[2]), math.sin(e[2])
        zero = 0.0
    else:
        cps, sps = np.cos(e[..., 0]), np.sin(e[..., 0])
        cth, sth = np.cos(e[..., 1]), np.sin(e[..., 1])
        cph, sph = np.cos(e[..., 2]), np.sin(e[..., 2])
        zero = np.zeros_like(cps)
    R = [cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph,
         sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph,
         -sth, cth * sph, cth * cph]
    d_psi = [-sps * cth, -sps * sth * sph - cps * cph, -sps * sth * cph + cps * sph,
             cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph,
             zero, zero, zero]
    d_theta = [-cps * sth, cps * cth * sph, cps * cth * cph,
               -sps * sth, sps * cth * sph, sps * cth * cph,
               -cth, -sth * sph, -sth * cph]
    d_phi = [zero, cps * sth * cph + sps * sph, -cps * sth * sph + sps * cph,
             zero, sps * sth * cph - cps * sph, -sps * sth * sph - cps * cph,
             zero, cth * cph, -cth * sph]
    if e.ndim == 1:
        return np.array(R).reshape(3, 3), np.array(d_psi + d_theta + d_phi).reshape(3, 3, 3)
    R = np.stack(R, axis=-1).reshape(e.shape[:-1] + (3, 3))
    dR = np.stack(d_psi + d_theta + d_phi, axis=-1).reshape(e.shape[:-1] + (3, 3, 3))
    return R, dR


def rotation_matrix_batch(euler: ArrayLike) -> FloatArray:
    """Return R(psi, theta, phi) for euler of shape (..., 3) (the contract's convention)."""
    return rotation_and_derivatives(euler)[0]


# ---------------------------------------------------------------------------------------
# Sec. IV: rods, J_1, J_2 (vectorised)
# ---------------------------------------------------------------------------------------

def rod_vectors(anchors: FloatArray, agents: FloatArray, position: FloatArray,
                R: FloatArray) -> FloatArray:
    """Return l_i = p + R b_i - (x_i, 0) [m; world frame], shape (..., M, 3)."""
    rods = np.einsum('...jk,mk->...mj', R, anchors) + position[..., None, :]
    rods[..., :2] -= agents
    return rods


def gripper_jacobian(anchors: FloatArray, agents: FloatArray, position: FloatArray,
                     euler: FloatArray) -> FloatArray:
    """Return J_1 (Sec. IV), shape (..., M, 6), for the M rods given.

    Row i is (l_i^T, l_i^T dR/dpsi b_i, l_i^T dR/dtheta b_i, l_i^T dR/dphi b_i) [m^2, m^2/rad]:
    d(|l_i|^2 / 2) / dq for q = (p, psi, theta, phi).

    Parameters
    ----------
    anchors : ndarray, shape (M, 3)
        b_i [m; load frame] of the rods.
    agents : ndarray, shape (..., M, 2)
        x_i [m; world frame].
    position : ndarray, shape (..., 3)
    euler : ndarray, shape (..., 3)
    """
    return _rods_and_J1(anchors, agents, position, euler)[1]


def _rods_and_J1(anchors: FloatArray, agents: FloatArray, position: FloatArray,
                 euler: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return the rods l_i (..., M, 3) and J_1 (..., M, 6) from one evaluation of R, dR."""
    R, dR = rotation_and_derivatives(euler)
    rods = rod_vectors(anchors, agents, position, R)
    dRb = np.einsum('...kij,mj->...kmi', dR, anchors)
    return rods, np.concatenate([rods, np.einsum('...mi,...kmi->...mk', rods, dRb)], axis=-1)


def actuation_jacobian(rods: FloatArray) -> FloatArray:
    """Return J_2 = diag(l_1^T, ..., l_M^T) on the planar velocities, shape (..., M, 2M).

    Block i is the rod's horizontal part l_i,xy^T [m]: the agents move on the floor.
    """
    m = rods.shape[-2]
    J = np.zeros(rods.shape[:-2] + (m, 2 * m))
    i = np.arange(m)
    J[..., i, 2 * i] = rods[..., 0]
    J[..., i, 2 * i + 1] = rods[..., 1]
    return J


def pose_rates(anchors: FloatArray, agents: FloatArray, velocities: FloatArray,
               position: FloatArray, euler: FloatArray) -> FloatArray:
    """Return q' = J_1^{-1} J_2 x' [m/s, rad/s], shape (..., 6), for six carrying rods."""
    rods, J1 = _rods_and_J1(anchors, agents, position, euler)
    rhs = np.einsum('...mk,...mk->...m', rods[..., :2], velocities)   # J_2 x'
    return np.linalg.solve(J1, rhs[..., None])[..., 0]


def _safe_solve(J: FloatArray, rhs: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Solve J x = rhs over a batch, marking (and skipping) the singular members."""
    scale = np.max(np.abs(J), axis=(-2, -1))
    det = np.abs(np.linalg.det(J / np.maximum(scale, 1e-300)[..., None, None]))
    ok = np.isfinite(det) & (det > 1e-14)
    Jsafe = np.where(ok[..., None, None], J, np.eye(J.shape[-1]))
    x = np.linalg.solve(Jsafe, rhs[..., None])[..., 0]
    return np.where(ok[..., None], x, 0.0), ok


def solve_pose(anchors: FloatArray, agents: FloatArray, position: FloatArray,
               euler: FloatArray, rod_length: float, tol: float = 1e-12, max_iter: int = 12
               ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Newton's corrector: the pose near (p, euler) with every given rod at L (vectorised).

    Solves (|l_i|^2 - L^2) / 2 = 0 with the Jacobian J_1, the agents held.

    Returns
    -------
    position, euler : ndarray, shapes (..., 3)
    converged : ndarray of bool, shape (...)
        Every rod within ``tol`` of L (1e-10 accepted after ``max_iter`` iterations); False
        where J_1 is singular or the iteration runs away.
    """
    p = np.array(position, dtype=float)
    e = np.array(euler, dtype=float)
    alive = np.ones(p.shape[:-1], bool)
    err = np.full(p.shape[:-1], np.inf)
    for it in range(max_iter + 1):
        rods, J1 = _rods_and_J1(anchors, agents, p, e)
        length = np.sqrt(np.einsum('...mk,...mk->...m', rods, rods))
        err = np.where(alive, np.max(np.abs(length - rod_length), axis=-1), np.inf)
        todo = alive & (err > tol)
        if it == max_iter or not np.any(todo):
            break
        residual = 0.5 * (length ** 2 - rod_length ** 2)
        dq, ok = _safe_solve(J1, -residual)
        alive &= ok | ~todo
        sane = (np.linalg.norm(dq[..., :3], axis=-1) < rod_length) \
            & (np.linalg.norm(dq[..., 3:], axis=-1) < 0.5)
        alive &= sane | ~todo
        dq = np.where((todo & alive)[..., None], dq, 0.0)
        p = p + dq[..., :3]
        e = e + dq[..., 3:]
    return p, e, alive & (err <= max(tol, 1e-10))


def integrate_pose(anchors: FloatArray, agents0: FloatArray, agents1: FloatArray,
                   position: FloatArray, euler: FloatArray, rod_length: float,
                   tol: float = 1e-12) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Differential forward kinematics over one straight agent move, then the corrector.

    Integrates q' = J_1^{-1} J_2 x' with one classical Runge-Kutta step over tau in [0, 1],
    x(tau) = agents0 + tau (agents1 - agents0), for six carrying rods (vectorised), then
    :func:`solve_pose` at agents1.
    """
    v = agents1 - agents0
    q = np.concatenate([position, euler], axis=-1)
    ok = np.ones(q.shape[:-1], bool)

    def f(tau: float, q: FloatArray) -> FloatArray:
        x = agents0 + tau * v
        rods, J1 = _rods_and_J1(anchors, x, q[..., :3], q[..., 3:])
        rhs = np.einsum('...mk,...mk->...m', rods[..., :2], v)
        dq, good = _safe_solve(J1, rhs)
        ok[...] &= good
        return dq

    k1 = f(0.0, q)
    k2 = f(0.5, q + 0.5 * k1)
    k3 = f(0.5, q + 0.5 * k2)
    k4 = f(1.0, q + k3)
    q = q + (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
    p, e, conv = solve_pose(anchors, agents1, q[..., :3], q[..., 3:], rod_length, tol)
    return p, e, conv & ok


# ---------------------------------------------------------------------------------------
# Inverse kinematics
# ---------------------------------------------------------------------------------------

def alternating_twist(n: int, twist: float = DEFAULT_TWIST) -> FloatArray:
    """Return the twists +t, -t, +t, ... [rad] of n agents around their nodes."""
    return twist * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)


def inverse_kinematics(anchors: FloatArray, position: FloatArray, R: FloatArray,
                       twist: ArrayLike, rod_lengths: ArrayLike) -> FloatArray:
    """Place the agents on the floor under a load pose (vectorised over poses).

    Parameters
    ----------
    anchors : ndarray, shape (N, 3)
    position : ndarray, shape (..., 3)
    R : ndarray, shape (..., 3, 3)
    twist : array_like, shape (..., N)
        Each agent's azimuth around its node relative to the node's outward direction [rad].
    rod_lengths : array_like, shape (..., N) or scalar
        l_i [m].

    Returns
    -------
    ndarray, shape (..., N, 2)
        x_i [m; world frame]; NaN where a node is below the floor or out of its rod's reach.
    """
    nodes = np.einsum('...jk,nk->...nj', R, anchors) + position[..., None, :]
    h = nodes[..., 2]
    ell = np.asarray(rod_lengths, dtype=float)
    with np.errstate(invalid='ignore'):
        rho = np.sqrt(ell ** 2 - h ** 2)
    rho = np.where(h >= 0.0, rho, np.nan)
    out = nodes[..., :2] - position[..., None, :2]
    azimuth = np.arctan2(out[..., 1], out[..., 0]) + np.asarray(twist, dtype=float)
    return nodes[..., :2] + rho[..., None] * np.stack([np.cos(azimuth), np.sin(azimuth)],
                                                      axis=-1)


# ---------------------------------------------------------------------------------------
# The simulator's load
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LoadState:
    """The load and the agents holding it.

    Attributes
    ----------
    agents : ndarray, shape (N, 2)
        x_i [m; world frame, on the floor].
    position : ndarray, shape (3,)
        p [m; world frame], the platform's centre (its CoG).
    euler : ndarray, shape (3,)
        (psi, theta, phi) [rad], R = R_z(psi) R_y(theta) R_x(phi).
    carrying : ndarray of bool, shape (N,)
        The six rods at length L that hold the load.
    """

    agents: FloatArray
    position: FloatArray
    euler: FloatArray
    carrying: NDArray[np.bool_]
    #: Cache of derived quantities (the singularity report); not part of the state.
    cache: dict = field(default_factory=dict, repr=False)

    @property
    def rotation(self) -> FloatArray:
        """R, load to world."""
        return rotation_matrix(*self.euler)

    @property
    def carriers(self) -> tuple[int, ...]:
        """The indices of the carrying agents."""
        return tuple(int(i) for i in np.flatnonzero(self.carrying))

    def pose(self) -> LoadPose:
        """Return the pose as the contract's :class:`~swarm_msgs_py.types.LoadPose`."""
        return LoadPose(self.position, self.rotation)

    def nodes(self, platform: PlatformSpec) -> FloatArray:
        """Return x_i^p = p + R b_i [m; world frame], shape (N, 3)."""
        return self.position + platform.anchors @ self.rotation.T

    def rods(self, platform: PlatformSpec) -> FloatArray:
        """Return l_i = x_i^p - (x_i, 0) [m; world frame], shape (N, 3)."""
        return rod_vectors(platform.anchors, self.agents, self.position, self.rotation)

    def rod_lengths(self, platform: PlatformSpec) -> FloatArray:
        """Return |l_i| [m], shape (N,)."""
        return np.linalg.norm(self.rods(platform), axis=1)

    def configuration(self, platform: PlatformSpec) -> Configuration:
        """Return Eq. 5's configuration c = (agents, nodes) as the contract's type."""
        return Configuration(self.agents, self.nodes(platform))


@dataclass(frozen=True)
class SingularityReport:
    """How close a carrying set is to a singular configuration.

    Attributes
    ----------
    cond_J1 : float
        Condition number of the dimensionless J_1 (rows / |l_i|, angle columns / radius).
    rank_J1 : int
        Its numerical rank (relative tolerance 1e-9).
    rank_J2 : int
        The rank of J_2: below 6 when a carrying rod is vertical (its agent cannot move the
        load to first order).
    gimbal : bool
        |cos theta| < 1e-6: the Euler angles, not the mechanism, are singular.
    singular : bool
        cond_J1 above the simulator's ``cond_limit`` (or rank below 6).
    """

    cond_J1: float
    rank_J1: int
    rank_J2: int
    gimbal: bool
    singular: bool


class LoadSim:
    """The load's physics for the simulator: ``step(state, agent_moves) -> state``.

    Parameters
    ----------
    platform : PlatformSpec
    max_substep : float
        Largest agent displacement [m] per integration sub-step.
    tol : float
        Corrector tolerance on every carrying rod's length [m].
    contact_tol : float
        A free rod shorter than L - ``contact_tol`` [m] is in contact (rule 4 of the module
        docstring); longer than L + dL + ``contact_tol``, it is over-extended.
    cond_limit : float
        The dimensionless J_1's condition number beyond which a configuration is singular.
    tension_release : bool
        Rule 6 of the module docstring (N > 6): a carrying rod in tension lets the load go.
        Off by default, where the model is the planner's (``swarm_planner.cspace``, the
        cross-check); the live sim follows the scenario's ``limits.release_in_tension``.
    """

    def __init__(self, platform: PlatformSpec, *, max_substep: float = 0.01,
                 tol: float = 1e-12, contact_tol: float = 1e-9,
                 cond_limit: float = 1e8, tension_release: bool = False) -> None:
        if not max_substep > 0.0:
            raise ValueError(f'max_substep must be > 0, got {max_substep}')
        self.platform = platform
        self.n = platform.n_agents
        self.anchors = platform.anchors
        self.L = platform.rod_length
        self.dL = platform.rod_slack
        self.radius = max(platform.radius, 1e-9)
        self.max_substep = float(max_substep)
        self.tol = float(tol)
        self.contact_tol = float(contact_tol)
        self.cond_limit = float(cond_limit)
        self.tension_release = bool(tension_release)
        #: A carrier whose support force (per unit weight) is below minus this is in tension.
        self.tension_tol = 1e-9

    # -- states ---------------------------------------------------------------------------

    def inverse_kinematics(self, pose: LoadPose, twist: ArrayLike | float | None = None,
                           rod_lengths: ArrayLike | float | None = None) -> FloatArray:
        """Return the agents' floor positions (N, 2) [m] for ``pose`` (module docstring).

        ``twist``: a float t means :func:`alternating_twist` (default 30 deg); an array gives
        every agent's twist [rad]. ``rod_lengths``: default L for all.
        """
        t = alternating_twist(self.n) if twist is None else np.asarray(twist, dtype=float)
        if t.ndim == 0:
            t = alternating_twist(self.n, float(t))
        if t.shape != (self.n,) or not np.all(np.isfinite(t)):
            raise LoadMoveError('input', f'twist must be a number or shape ({self.n},)')
        ell = self.L if rod_lengths is None else rod_lengths
        agents = inverse_kinematics(self.anchors, pose.position, pose.rotation, t, ell)
        if not np.all(np.isfinite(agents)):
            h = self.anchors @ pose.rotation.T[:, 2] + pose.position[2]
            raise LoadMoveError('input', 'a node is below the floor or out of its rod\'s '
                                f'reach (node heights {np.round(h, 4).tolist()} m)')
        return agents

    def initial_state(self, pose: LoadPose, twist: ArrayLike | float | None = None,
                      carrying: ArrayLike | None = None, free_extension: float = 0.5
                      ) -> LoadState:
        """Build the agents under ``pose``: six carrying rods at L, the others at L + e dL.

        ``carrying`` (six indices) defaults to the six, every rod at L, whose smallest
        support force is largest (the weight's choice); ``free_extension`` is e in (0, 1].
        """
        if not 0.0 < free_extension <= 1.0:
            raise LoadMoveError('input', f'free_extension must be in (0, 1], got '
                                f'{free_extension}')
        euler = euler_angles(pose.rotation)
        agents = self.inverse_kinematics(pose, twist)
        if carrying is None:
            mask = self._weight_choice(agents, pose.position, euler)
        else:
            mask = self._mask(carrying)
        if self.n > CARRYING_AGENTS:
            agents = self.inverse_kinematics(
                pose, twist, np.where(mask, self.L, self.L + free_extension * self.dL))
        return LoadState(agents, pose.position.copy(), euler, mask)

    def state(self, agents: ArrayLike, pose: LoadPose, carrying: ArrayLike | None = None
              ) -> LoadState:
        """Build a state from agents and a nearby pose, corrected so the carriers are at L."""
        agents = np.array(agents, dtype=float)
        if agents.shape != (self.n, 2) or not np.all(np.isfinite(agents)):
            raise LoadMoveError('input', f'agents must be finite, shape ({self.n}, 2)')
        mask = self._mask(carrying)
        rows = np.flatnonzero(mask)
        p, e, ok = solve_pose(self.anchors[rows], agents[rows], pose.position,
                              euler_angles(pose.rotation), self.L, self.tol)
        if not ok:
            raise LoadMoveError('unreachable', 'no load pose near the given one holds the '
                                'carrying rods at L')
        s = LoadState(agents, p, e, mask)
        self._check_free(s)
        return s

    def _mask(self, carrying: ArrayLike | None) -> NDArray[np.bool_]:
        if carrying is None:
            if self.n != CARRYING_AGENTS:
                raise LoadMoveError('input', f'N = {self.n} > 6: say which six carry')
            return np.ones(self.n, bool)
        idx = np.asarray(carrying)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        mask = np.zeros(self.n, bool)
        if idx.size != CARRYING_AGENTS or np.any(idx < 0) or np.any(idx >= self.n):
            raise LoadMoveError('input', f'need six carrying agents in 0..{self.n - 1}')
        mask[idx.astype(int)] = True
        if mask.sum() != CARRYING_AGENTS:
            raise LoadMoveError('input', 'the six carrying agents must be distinct')
        return mask

    # -- diagnostics ------------------------------------------------------------------

    def J_1(self, state: LoadState) -> FloatArray:
        """Return the gripper's Jacobian of the carrying rods, 6 x 6 (Sec. IV)."""
        rows = np.flatnonzero(state.carrying)
        return gripper_jacobian(self.anchors[rows], state.agents[rows], state.position,
                                state.euler)

    def J_2(self, state: LoadState) -> FloatArray:
        """Return the actuation Jacobian of the carrying rods, diag(l_i,xy^T), 6 x 12."""
        rows = np.flatnonzero(state.carrying)
        return actuation_jacobian(state.rods(self.platform)[rows])

    def singularity(self, state: LoadState) -> SingularityReport:
        """Return how singular the carrying set is (see :class:`SingularityReport`)."""
        cached = state.cache.get('singularity')
        if cached is not None and cached[0] == self.cond_limit:
            return cached[1]
        J1 = self.J_1(state)
        length = np.linalg.norm(state.rods(self.platform)[state.carrying], axis=1)
        Jd = J1 / length[:, None]
        Jd[:, 3:] /= self.radius
        sv = np.linalg.svd(Jd, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
        rank1 = int(np.sum(sv > 1e-9 * sv[0]))
        # J_2 is block diagonal: its rank is the number of rods with a horizontal part.
        horizontal = np.linalg.norm(state.rods(self.platform)[state.carrying][:, :2], axis=1)
        rank2 = int(np.sum(horizontal > 1e-9 * length))
        gimbal = abs(math.cos(float(state.euler[1]))) < 1e-6
        singular = not (cond <= self.cond_limit) or rank1 < CARRYING_AGENTS
        report = SingularityReport(cond, rank1, rank2, gimbal, singular)
        state.cache['singularity'] = (self.cond_limit, report)
        return report

    def support_forces(self, state: LoadState) -> FloatArray:
        """Return the rod forces per unit of the load's weight, shape (N,) (rule 1).

        From the weight's virtual work: J_1^T mu = (0, 0, 1, 0, 0, 0), lambda_i = |l_i| mu_i.
        Positive: compression; 0 for free rods; NaN when J_1 is singular.
        """
        rows = np.flatnonzero(state.carrying)
        J1 = self.J_1(state)
        out = np.zeros(self.n)
        length = np.linalg.norm(state.rods(self.platform)[rows], axis=1)
        try:
            out[rows] = length * np.linalg.solve(J1.T, _WEIGHT)
        except np.linalg.LinAlgError:
            out[rows] = np.nan
        return out

    # -- motion ---------------------------------------------------------------------------

    def forward_kinematics(self, state: LoadState, agents: ArrayLike) -> LoadState:
        """Move the agents to ``agents`` (N, 2) in a straight line, the carrying set fixed.

        The differential kinematics of Sec. IV with the corrector; raises
        :class:`LoadMoveError` (``'singular'`` or ``'unreachable'``).
        """
        target = np.asarray(agents, dtype=float)
        if target.shape != (self.n, 2) or not np.all(np.isfinite(target)):
            raise LoadMoveError('input', f'agents must be finite, shape ({self.n}, 2)')
        s = state
        self._refuse_singular(s)
        d = target - state.agents
        n_sub = max(1, math.ceil(float(np.max(np.linalg.norm(d, axis=1)))
                                 / self.max_substep - 1e-12))
        for _ in range(n_sub):
            s = self._fk_substep(s, d / n_sub, 0)
        self._refuse_singular(s)
        return s

    def _fk_substep(self, s: LoadState, d: FloatArray, depth: int) -> LoadState:
        moved = self._try_integrate(s, d)
        if moved is not None:
            return moved
        if depth >= _FAIL_DEPTH:
            raise LoadMoveError('unreachable', 'no load pose holds the carrying rods at L '
                                'for this move: the edge of the mechanism\'s reach')
        return self._fk_substep(self._fk_substep(s, d / 2.0, depth + 1), d / 2.0, depth + 1)

    def step(self, state: LoadState, agent_moves: ArrayLike) -> LoadState:
        """Apply one turn's agent displacements [m], shape (N, 2); return the new state.

        The agents move in straight lines at once; the load follows the carrying rods, and
        the carrying set changes by the quasi-static rule of the module docstring. Raises
        :class:`LoadMoveError` when the move cannot be made (the state is unchanged).
        """
        d = np.asarray(agent_moves, dtype=float)
        if d.shape != (self.n, 2) or not np.all(np.isfinite(d)):
            raise LoadMoveError('input', f'agent_moves must be finite, shape ({self.n}, 2)')
        self._refuse_singular(state)
        n_sub = max(1, math.ceil(float(np.max(np.linalg.norm(d, axis=1)))
                                 / self.max_substep - 1e-12))
        s = state
        for _ in range(n_sub):
            s = self._substep(s, d / n_sub, 0)
        return s

    def _substep(self, s: LoadState, d: FloatArray, depth: int) -> LoadState:
        """Integrate one sub-step; halve it where it fails or where a free rod meets L.

        A contact is located by halving down to 1/256 of the sub-step, so the hand-over
        happens where the contact does; a sub-step that finds no pose is halved 4 times.
        """
        moved = self._try_integrate(s, d)
        if moved is None:
            if depth >= _FAIL_DEPTH:
                raise LoadMoveError('unreachable', 'no load pose holds the carrying rods at '
                                    'L for this move: the edge of the mechanism\'s reach '
                                    f'(cond(J_1) {self.singularity(s).cond_J1:.3g} before it)')
            return self._substep(self._substep(s, d / 2.0, depth + 1), d / 2.0, depth + 1)
        if self.n > CARRYING_AGENTS:
            free = ~moved.carrying
            if depth < _EVENT_DEPTH and np.any(
                    moved.rod_lengths(self.platform)[free] < self.L - self.contact_tol):
                return self._substep(self._substep(s, d / 2.0, depth + 1), d / 2.0,
                                     depth + 1)
            moved = self._hand_over(moved)
            if self.tension_release:
                moved = self._let_go_in_tension(moved)
            self._check_free(moved)
        self._refuse_singular(moved)
        self._refuse_floor(moved)
        return moved

    def _let_go_in_tension(self, s: LoadState) -> LoadState:
        """Rule 6: a carrying rod in tension extends; the load settles on the others (rule 5).

        The rods are passive and held at L by the load's weight alone (Fig. 1): a carrier
        whose support force turns negative (its agent pulling away, say held back by an
        obstacle, Sec. VI-B) lets the load go. The most stretched first; where no free rod
        can take over it holds, as a six-rod platform does.
        """
        for _ in range(self.n):
            force = np.where(s.carrying, self.support_forces(s), np.inf)
            j = int(np.argmin(force))
            if not force[j] < -self.tension_tol:
                return s
            try:
                s = self.release(s, j)
            except LoadMoveError:
                return s
        return s

    def release(self, state: LoadState, i: int) -> LoadState:
        """Rule 5: carrier i lets go; return the state with the load settled on the others.

        The agents do not move; the load's pose is re-solved on the five carriers left and
        the free rod that takes over (module docstring). Raises :class:`LoadMoveError`
        (``'blocked'``, the state unchanged) when no free rod can take over, ``'floor'`` when
        the load would settle below the floor, and ``'input'`` when rod i does not carry.
        """
        if not 0 <= int(i) < self.n or not state.carrying[int(i)]:
            raise LoadMoveError('input', f'rod {i} does not carry: nothing to let go', agent=i)
        best = self._best_settled(state, [(int(i), k) for k in np.flatnonzero(~state.carrying)])
        if best is None:
            raise LoadMoveError('blocked', f'rod {i} cannot let go: no free rod can take the '
                                'load over', agent=int(i))
        self._refuse_floor(best)
        return best

    def _settled(self, s: LoadState, mask: NDArray[np.bool_]) -> LoadState | None:
        """Return the pose re-solved on the set ``mask``, if every free rod stays in range.

        None when no pose near the current one holds ``mask`` at L, when it is singular, or
        when a free rod would be shorter than L or past L + dL.
        """
        rows = np.flatnonzero(mask)
        p, e, ok = solve_pose(self.anchors[rows], s.agents[rows], s.position, s.euler,
                              self.L, self.tol)
        if not ok:
            return None
        cand = LoadState(s.agents, p, e, mask)
        if self.singularity(cand).singular:
            return None
        free = cand.rod_lengths(self.platform)[~mask]
        if np.any(free < self.L - self.contact_tol) \
                or np.any(free > self.L + self.dL + self.contact_tol):
            return None
        return cand

    def _best_settled(self, s: LoadState, swaps: list[tuple[int, int]]) -> LoadState | None:
        """Return where the load settles under its weight when rod j leaves and k takes over.

        Of the swaps (j, k) whose re-solved pose is :meth:`_settled`, the one whose smallest
        support force is largest (the first such, in the given order); None if none is.
        """
        best, best_force = None, -math.inf
        for j, k in swaps:
            mask = s.carrying.copy()
            mask[j], mask[k] = False, True
            cand = self._settled(s, mask)
            if cand is None:
                continue
            force = float(np.min(self.support_forces(cand)[mask]))
            if force > best_force:
                best, best_force = cand, force
        return best

    def _below_floor(self, s: LoadState) -> bool:
        """Tell whether a node of the load is below the floor (z < 0).

        The pose equations also hold for the load mirrored through the floor, and a move past
        a near-flat rod can land there (fig4 after a death, seed 0: the lowest node went from
        112 mm to -83 mm in one agent step, and the load ended under the floor, its centre at
        z = -0.19 m): a load cannot pass through the floor, so such a move is refused.
        """
        return bool(s.nodes(self.platform)[:, 2].min() < 0.0)

    def _refuse_floor(self, s: LoadState) -> None:
        if self._below_floor(s):
            raise LoadMoveError('floor', 'a node of the load would be below the floor '
                                f'(z = {s.nodes(self.platform)[:, 2].min():.4f} m)')

    def _refuse_singular(self, s: LoadState) -> None:
        rep = self.singularity(s)
        if rep.singular:
            raise LoadMoveError('singular', 'the carrying rods cannot hold the load: '
                                f'cond(J_1) {rep.cond_J1:.3g}, rank {rep.rank_J1}')

    def _try_integrate(self, s: LoadState, d: FloatArray) -> LoadState | None:
        """One Runge-Kutta step and the corrector, carrying set fixed; None if it fails."""
        rows = np.flatnonzero(s.carrying)
        agents = s.agents + d
        if not np.any(d[rows]):
            return LoadState(agents, s.position, s.euler, s.carrying)
        p, e, ok = integrate_pose(self.anchors[rows], s.agents[rows], agents[rows],
                                  s.position, s.euler, self.L, self.tol)
        return LoadState(agents, p, e, s.carrying) if ok else None

    def _hand_over(self, s: LoadState) -> LoadState:
        """Rule 4: a free rod pushed below L takes the load over from the weight's choice."""
        for _ in range(self.n):
            length = s.rod_lengths(self.platform)
            depth = np.where(s.carrying, -np.inf, self.L - length)
            k = int(np.argmax(depth))
            if depth[k] <= self.contact_tol:
                return s
            best = self._best_settled(s, [(int(j), k) for j in np.flatnonzero(s.carrying)])
            if best is None:
                raise LoadMoveError('blocked', f'rod {k} would be shorter than L and no '
                                    'carrier can hand the load over', agent=k)
            s = best
        raise LoadMoveError('blocked', 'the hand-overs do not settle')

    def _check_free(self, s: LoadState) -> None:
        length = s.rod_lengths(self.platform)
        free = ~s.carrying
        over = np.flatnonzero(free & (length > self.L + self.dL + self.contact_tol))
        if over.size:
            k = int(over[0])
            raise LoadMoveError('overextended', f'rod {k} would be {length[k]:.4f} m, past '
                                f'L + dL = {self.L + self.dL:.4f} m', agent=k)
        short = np.flatnonzero(free & (length < self.L - self.contact_tol))
        if short.size:
            k = int(short[0])
            raise LoadMoveError('blocked', f'rod {k} is shorter than L', agent=k)

    def _weight_choice(self, agents: FloatArray, position: FloatArray, euler: FloatArray
                       ) -> NDArray[np.bool_]:
        if self.n == CARRYING_AGENTS:
            return np.ones(self.n, bool)
        best, best_force = None, -math.inf
        for combo in combinations(range(self.n), CARRYING_AGENTS):
            mask = np.zeros(self.n, bool)
            mask[list(combo)] = True
            s = LoadState(agents, position, euler, mask)
            if self.singularity(s).singular:
                continue
            force = float(np.min(self.support_forces(s)[mask]))
            if force > best_force:
                best, best_force = mask, force
        if best is None:
            raise LoadMoveError('singular', 'no six rods can hold the load in this pose')
        return best
