"""SwarmCarry's decentralized estimator, the default variant ``joint``: a local joint EKF each.

Each agent i keeps its own estimate of *every* agent's position (the anchor's excepted, which
is a known landmark), X^i with a full covariance, so that the geometry the bearings constrain
(above all the swarm's scale, which bearings cannot see and only odometry parallax reveals)
lives in one covariance instead of being spread over N filters that each believe their peers
exactly. For a large swarm X^i holds the agent and ``max_peers`` peers. It is fed only by

- its own odometry step d_i (Eq. 1),
- its own N-1 bearings z_ij (Eq. 2: the angle of the vector from j to i), and
- the estimates the peers share: each peer's own position and 2 x 2 covariance, and nothing
  else (``swarm_msgs_py.types.AgentEstimate``).

The protocol of one time-step k, for every agent (the same order in the study and in a node):

1. ``predict(d_i)``: move the own position by the odometry. The estimate then shared is the
   *prior* ``x~_i(k|k-1)`` (the last reported estimate plus d_i, covariance plus Sigma_i).
2. ``update(z_i, peers)`` with the peers' priors of step k (and their posteriors of step
   k-1, see below):

   a. Peers move in X^i by the change of their shared estimates. Until ``follow_steps`` the
      change is taken between successive priors, which includes the peer's own correction
      (X^i follows what the peers learn: fast convergence from a random start); afterwards
      the reference is the blend ``(1 - beta) x~_j(k-1|k-1) + beta x~_j(k-1|k-2)`` of the
      peer's posterior and prior of k-1, with ``beta = follow_fraction``: the peer moves by
      exactly its odometry step plus the fraction beta of its last correction (beta = 0: X^i
      moves the peer as the peer moved and is fed by nothing but its own bearings; beta = 1:
      it follows all along, and the swarm's scale drifts, a loop through the peers' reports).
      The process noise of a peer is isotropic, ``sigma_v^2`` plus half the trace of
      ``B_ref + Sigma - B_now`` (the covariance of the change that is not motion: beta times
      the peer's last covariance reduction once past following), plus ``follow_noise`` while
      following.
   b. The anchor (an agent whose position is known and shared with zero covariance) is a
      landmark at its shared position: one more bearing, against a known point.
   c. The N-1 own bearings update X^i (innovations wrapped to (-pi, pi]).
   d. The reported estimate of the own position is a one-shot fusion of X^i with the peers'
      shared priors, their covariances inflated by ``fusion_inflation`` (they are correlated
      with X^i and with one another, which a 2 x 2 covariance cannot say). The fusion is never
      fed back into X^i: fed back, the shared estimates carry the swarm's common error back in
      each step and the filters agree on a wrong scale (the paper's stall).

   The reported estimate is the *posterior* ``x~_i(k|k)``, shared too; the next prior is it plus
   the next step.
3. Initialisation: the own position starts where the caller puts it (the study: uniform over
   the field); at the first update, an agent that sees the anchor puts itself on the ray from
   the anchor along its bearing to it, halfway to the wall, with the covariance of that ray
   segment (``ray_init``; without a field, the anchor being only a gauge, a segment of
   ``ray_length``); peers enter X^i, uncorrelated, at their second shared estimate (the first
   is their uninformed start) with its covariance.

Numerics: the bearing update is the Joseph product's value at the optimal gain, through the
Cholesky factor of S (:func:`~.kalman.cholesky_update`), with H P and S = (H P) H^T one
product each per filter (H and H^T buffers whose zeros stay); the report's covariance is a
Cholesky factor's square (PSD by construction); P stays symmetric. Pairs closer than
``MIN_DISTANCE`` are skipped (no NaN for coincident agents); collinear agents only leave some
directions unobserved.

The filter is batched: every array carries a leading batch shape, one element per (run, agent)
filter; ``agent_ids`` says which agent each element is. :class:`~.agent.AgentLocalizer` wraps a
single element for a ROS node. The own position is the last slot of X^i, so every element's own
rows and columns are one slice. ``tests/unit/test_ekf_joint_reference.py`` keeps the previous,
dense formulation (dense H, LU inverses, Joseph products) and checks that both agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.types import NoiseSpec

from .bearing_model import MIN_DISTANCE, bearing_jacobian, wrap_angle
from .kalman import cholesky_update, symmetrize

#: Variance [m^2] standing in for "no measurement" where a block must stay invertible.
_NO_INFO = 1.0
#: The fusion's peers' noise is at least _RY_FLOOR I [m^2], so nu^T Ry^-1 nu <= |nu|^2 / _RY_FLOOR.
_RY_FLOOR = 1e-12
_C_BOUND = 2.0 / _RY_FLOOR


@dataclass
class PeerEstimates:
    """The peers' shared estimates as one filter element sees them (batch shape B).

    Attributes
    ----------
    position : ndarray, shape B + (N, 2)
        Each agent's shared estimate at this step (its prior x~_j(k|k-1)) [m], indexed by id.
    covariance : ndarray, shape B + (N, 2, 2)
        Its covariance [m^2].
    previous_position : ndarray, shape B + (N, 2), optional
        Each agent's shared posterior of the previous step x~_j(k-1|k-1) [m] (NaN: unknown).
    previous_covariance : ndarray, shape B + (N, 2, 2), optional
    valid : ndarray of bool, shape B + (N,), optional
        False where no estimate arrived.
    """

    position: NDArray[np.float64]
    covariance: NDArray[np.float64]
    previous_position: NDArray[np.float64] | None = None
    previous_covariance: NDArray[np.float64] | None = None
    valid: NDArray[np.bool_] | None = None


def _finite(x: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Return where positions x (..., 2) and covariances P (..., 2, 2) are all finite."""
    return np.isfinite(x[..., 0] + x[..., 1] + P[..., 0, 0] + P[..., 0, 1] + P[..., 1, 0]
                       + P[..., 1, 1])


def _diagonal(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return a writeable view of the diagonals of a stack of square matrices A (..., n, n)."""
    return np.einsum('...ii->...i', A)


def ray_prior(anchor: NDArray[np.float64], bearing: NDArray[np.float64],
              field: NDArray[np.float64] | None, sigma_theta: float, length: float = 1.0
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return a position and covariance on the ray from the anchor along a bearing, in the field.

    Parameters
    ----------
    anchor : ndarray, shape (..., 2)
        The anchor's position [m].
    bearing : ndarray, shape (...)
        z_i,anchor [rad], the direction of the vector from the anchor to agent i (Eq. 2).
    field : ndarray, shape (2, 2) or None
        The walls [m]: the segment ends at the wall. None: the segment is ``length`` long (the
        anchor's position is only a gauge, not where it is in the field).
    sigma_theta : float
        Bearing noise std [rad].
    length : float
        The segment's length [m] without a field.

    Returns
    -------
    x : ndarray, shape (..., 2)
        The middle of the segment from the anchor to the wall [m].
    P : ndarray, shape (..., 2, 2)
        Uniform along the segment (length^2 / 12), sigma_theta times the range across it [m^2].
    """
    u = np.stack([np.cos(bearing), np.sin(bearing)], axis=-1)
    if field is None:
        length = np.full(u.shape[:-1], float(length))
    else:
        with np.errstate(divide='ignore', invalid='ignore'):
            t = np.maximum((field[:, 0] - anchor) / u, (field[:, 1] - anchor) / u)
        t = np.where(np.isfinite(t) & (t > 0.0), t, np.inf)
        length = np.min(t, axis=-1)
        length = np.where(np.isfinite(length), length, 0.0)
    x = anchor + 0.5 * length[..., None] * u
    v = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    across = (2.0 * sigma_theta * 0.5 * length) ** 2 + (0.01) ** 2
    P = ((length ** 2 / 12.0 + 1e-6)[..., None, None] * u[..., :, None] * u[..., None, :]
         + across[..., None, None] * v[..., :, None] * v[..., None, :])
    return x, P


class JointEKF:
    """Each agent's local joint EKF over the swarm's positions (the ``joint`` variant), batched.

    Parameters
    ----------
    agent_ids : array_like of int, shape B
        The agent of each filter element (never the anchor: it knows its position).
    n_agents : int
        N.
    noise : NoiseSpec
        sigma_theta [rad] and sigma_v [m].
    x0 : array_like, shape B + (2,)
        Initial own estimate [m].
    P0 : array_like, shape B + (2, 2)
        Its covariance [m^2].
    anchor : int or None
        The agent whose position is known (it shares it with zero covariance); it is not a
        state of X^i but a landmark.
    field : array_like, shape (2, 2), optional
        The walls [m], where the anchor's ray ends (``ray_init``); None: the anchor's position
        is a gauge only (no agent knows where it is), the ray is ``ray_length`` long.
    ray_length : float
        See ``field``.
    max_peers : int or None
        Keep at most this many peers in X^i (besides the anchor): agent i's peers are then the
        ``max_peers`` agents after i in cyclic id order (the ids carry no geometry, so this is an
        arbitrary subset); bearings to other agents are not used. None: all N-1. A filter costs
        O((2 (max_peers + 1))^3) per step.
    fusion_inflation : float
        alpha >= 1: the peers' covariances are multiplied by it in the reported fusion.
    follow_steps : int
        Steps during which peers move in X^i with their full estimate change (see the module).
    follow_fraction : float
        beta in [0, 1]: after ``follow_steps`` peers move by their odometry plus this fraction of
        their last correction (see the module).
    follow_noise : float
        Extra process noise variance [m^2] per coordinate of a followed peer.
    ray_init : bool
        Start the own position on the anchor's ray at the first update.
    """

    def __init__(self, agent_ids: ArrayLike, n_agents: int, noise: NoiseSpec, x0: ArrayLike,
                 P0: ArrayLike, anchor: int | None = None, field: ArrayLike | None = None,
                 ray_length: float = 1.0, max_peers: int | None = None,
                 fusion_inflation: float = 6.0,
                 follow_steps: int = 150, follow_fraction: float = 0.3,
                 follow_noise: float = 9e-6,
                 ray_init: bool = True) -> None:
        ids = np.asarray(agent_ids, dtype=int)
        self.batch_shape = ids.shape
        self.n_agents = N = int(n_agents)
        if N < 2 or np.any(ids < 0) or np.any(ids >= N):
            raise ValueError(f'agent ids must lie in 0..{N - 1} (N >= 2)')
        if anchor is not None and not 0 <= anchor < N:
            raise ValueError(f'anchor must be an agent id in 0..{N - 1}, got {anchor!r}')
        if anchor is not None and np.any(ids == anchor):
            raise ValueError('the anchor knows its position and runs no filter')
        if not fusion_inflation >= 1.0:
            raise ValueError(f'fusion_inflation must be >= 1, got {fusion_inflation!r}')
        if not ray_length > 0.0:
            raise ValueError(f'ray_length must be > 0, got {ray_length!r}')
        self.noise = noise
        self.anchor = anchor
        self.field = None if field is None else np.asarray(field, dtype=float)
        self.ray_length = float(ray_length)
        self.alpha = float(fusion_inflation)
        self.follow_steps = int(follow_steps)
        self.follow_noise = float(follow_noise)
        if not 0.0 <= follow_fraction <= 1.0:
            raise ValueError(f'follow_fraction must lie in [0, 1], got {follow_fraction!r}')
        self.follow_fraction = float(follow_fraction)
        self.ray_init = bool(ray_init) and anchor is not None
        self.ids = ids.reshape(-1)
        M = self.ids.size
        self._m = np.arange(M)
        # The states of X^i ("slots"): the agent itself and its peers, never the anchor.
        others = N - 1 - (anchor is not None)
        k = others if max_peers is None else min(int(max_peers), others)
        if k < 0:
            raise ValueError(f'max_peers must be >= 0, got {max_peers!r}')
        cyc = (self.ids[:, None] + np.arange(1, N)[None, :]) % N       # (M, N-1), cyclic
        if anchor is not None:
            cyc = cyc[cyc != anchor].reshape(M, N - 2)
        # The peers in id order, then the agent itself: its own slot is the last one, so
        # that every element's own rows and columns are the same slice.
        self.members = np.concatenate([np.sort(cyc[:, :k], axis=1), self.ids[:, None]], axis=1)
        S = self.members.shape[1]
        self._flat = self._m[:, None] * N + self.members                 # into (M * N, ...)
        self.own = np.full(M, S - 1)                                     # (M,) own slot
        # The bearing rows of the update: the peers' slots, then the anchor (index S of the
        # positions it is measured against).
        self._rows = np.arange(S - 1) if anchor is None else np.append(np.arange(S - 1), S)
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), self.batch_shape + (2,)).reshape(M, 2)
        P0 = np.broadcast_to(np.asarray(P0, dtype=float),
                             self.batch_shape + (2, 2)).reshape(M, 2, 2)
        self.X = np.zeros((M, S, 2))
        self.X[:, -1] = x0
        self.P = np.zeros((M, 2 * S, 2 * S))
        self._Z = np.empty((M, 2 * S + 1, 2 * S + 1))
        # The bearings' Jacobian H and its transpose, buffers whose zeros stay, and strided
        # views of their entries -g_r at slot r (H's row r, columns 2r and 2r + 1).
        b, n = self._rows.size, 2 * S
        self._H = np.zeros((M, b, n))
        self._Ht = np.zeros((M, n, b))
        Hf, Htf = self._H.reshape(M, b * n), self._Ht.reshape(M, n * b)
        self._H_peer = (Hf[:, 0:(S - 1) * (n + 2):n + 2], Hf[:, 1:(S - 1) * (n + 2):n + 2])
        self._Ht_peer = (Htf[:, 0:(S - 1) * (2 * b + 1):2 * b + 1],
                         Htf[:, b:b + (S - 1) * (2 * b + 1):2 * b + 1])
        # Views of the peers' 2 x 2 diagonal blocks of the fusion's matrix, one per entry
        # (a, c) of the blocks, each (M, S-1).
        self._Z_blocks = {(a, c): _diagonal(self._Z[:, a:2 * S - 2:2, c:2 * S - 2:2])
                          for a in (0, 1) for c in (0, 1)}
        self._set_block(self.own, P0, np.ones(M, dtype=bool))
        # What the agent reports (its own position) and what it shares now.
        self.report_x, self.report_P = x0.copy(), P0.copy()
        self.shared_x, self.shared_P = x0.copy(), P0.copy()
        # The peers' priors used at the last update (the reference while following).
        self._last_x = np.full((M, S, 2), np.nan)
        self._last_tr = np.full((M, S), np.nan)                 # the trace of their covariance
        # The own slot's entries are never used; finite, they leave the usual case unmasked.
        self._last_x[:, -1], self._last_tr[:, -1] = 0.0, 0.0
        self._is_own = self.members == self.ids[:, None]
        self._known = self._is_own.copy()                  # states already in X^i
        self.step = 0

    # -- helpers ---------------------------------------------------------------------------
    def _set_block(self, slots: NDArray[np.int_], cov: NDArray[np.float64],
                   where: NDArray[np.bool_]) -> None:
        """Reset the rows and columns of state ``slots`` (M,) in P to an uncorrelated ``cov``."""
        m, c = self._m[where], 2 * slots[where][:, None] + np.arange(2)
        self.P[m[:, None], c, :] = 0.0
        self.P[m[:, None], :, c] = 0.0
        self.P[m[:, None, None], c[:, :, None], c[:, None, :]] = cov[where]

    def _gather(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pick the member agents' entries (M, S, ...) out of per-agent data (M, N, ...).

        (np.take: 4 us against 38 us for the same fancy index, 450 x 10 x 2 x 2.)
        """
        return np.take(a.reshape((-1,) + a.shape[2:]), self._flat, axis=0)

    def _out(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        return a.reshape(self.batch_shape + a.shape[1:]).copy()

    # -- the API ---------------------------------------------------------------------------
    def predict(self, odometry: ArrayLike) -> None:
        """Propagate the own position with the measured step d_i [m], shape B + (2,) (Eq. 1)."""
        d = np.asarray(odometry, dtype=float).reshape(-1, 2)
        sv2 = self.noise.sigma_v ** 2
        self.X[:, -1] += d
        self.P[:, -2, -2] += sv2
        self.P[:, -1, -1] += sv2
        self.shared_x = self.report_x + d
        self.shared_P = self.report_P + sv2 * np.eye(2)
        self.step += 1

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the estimate to share now [m] and its covariance [m^2].

        After :meth:`predict` it is the prior x~_i(k|k-1), after :meth:`update` the posterior
        x~_i(k|k).
        """
        return self._out(self.shared_x), self._out(self.shared_P)

    def update(self, bearings: ArrayLike, peers: PeerEstimates) -> None:
        """Update with the own bearings and the peers' shared estimates (see the module).

        Parameters
        ----------
        bearings : array_like, shape B + (N,)
            z_ij [rad]; the own entry and NaN (not measured) are ignored.
        peers : PeerEstimates
            The shared estimates, each of shape B + (N, ...), indexed by agent id.
        """
        N, M = self.n_agents, self._m.size
        sv2 = self.noise.sigma_v ** 2
        z_all = np.asarray(bearings, dtype=float).reshape(M, N)
        y_all = np.asarray(peers.position, dtype=float).reshape(M, N, 2)
        B_all = np.asarray(peers.covariance, dtype=float).reshape(M, N, 2, 2)
        ok_all = _finite(y_all, B_all)
        if peers.valid is not None:
            ok_all = ok_all & np.asarray(peers.valid, dtype=bool).reshape(M, N)
        y, By, z = self._gather(y_all), self._gather(B_all), self._gather(z_all)
        valid = self._gather(ok_all) & ~self._is_own

        # (a) peers move with the change of their shared estimates.
        following = self.step <= self.follow_steps
        # The reference: a position and the trace of its covariance (all the noise needs).
        ref_x, ref_t = self._last_x, self._last_tr
        if not following and peers.previous_position is not None:
            px = self._gather(np.asarray(peers.previous_position, dtype=float).reshape(M, N, 2))
            pP = self._gather(np.asarray(peers.previous_covariance,
                                         dtype=float).reshape(M, N, 2, 2))
            have = _finite(px, pP)
            pt = pP[..., 0, 0] + pP[..., 1, 1]
            beta = self.follow_fraction
            if beta > 0.0:
                # Where the last prior is unknown the reference stays the posterior.
                known_prior = np.isfinite(ref_x[..., 0] + ref_x[..., 1] + ref_t)
                if np.all(known_prior):
                    px, pt = (1.0 - beta) * px + beta * ref_x, (1.0 - beta) * pt + beta * ref_t
                else:
                    px = np.where(known_prior[..., None], (1.0 - beta) * px
                                  + beta * np.nan_to_num(ref_x), px)
                    pt = np.where(known_prior, (1.0 - beta) * pt + beta * np.nan_to_num(ref_t),
                                  pt)
            if np.all(have):
                ref_x, ref_t = px, pt
            else:
                ref_x = np.where(have[..., None], px, ref_x)
                ref_t = np.where(have, pt, ref_t)
        moving = valid & self._known & np.isfinite(ref_x[..., 0] + ref_x[..., 1] + ref_t)
        # (NaN where not moving, and there replaced.)
        self.X += np.where(moving[..., None], y - ref_x, 0.0)
        # Known peers without a new estimate (or without a reference) move blind: a step of
        # unknown direction.
        blind = self._known & ~self._is_own & ~moving
        # Isotropic process noise per peer: sigma_v^2 plus the part of the estimate's change
        # that its covariance says was a correction (zero once the reference is the posterior).
        tr_By = By[..., 0, 0] + By[..., 1, 1]
        change = 0.5 * (ref_t - tr_By) + sv2
        q = np.where(moving, np.maximum(change, 0.0)
                     + sv2 + (self.follow_noise if following else 0.0), 0.0)
        q = q + blind * 0.5 * (0.01 + 3.0 * self.noise.sigma_v) ** 2
        n = self.P.shape[-1]
        P_flat = self.P.reshape(M, n * n)
        P_flat[:, ::2 * n + 2] += q                           # P's entries (2s, 2s)
        P_flat[:, n + 1::2 * n + 2] += q                      # and (2s + 1, 2s + 1)
        # Peers enter X^i from their second shared estimate on (the first is their
        # uninformed start, before they saw a bearing), uncorrelated, with their covariance.
        new = valid & ~self._known & (self.step >= 2)
        if np.any(new):
            self.X = np.where(new[..., None], y, self.X)
            for s in np.flatnonzero(np.any(new, axis=0)):
                self._set_block(np.full(M, s), By[:, s], new[:, s])
            self._known |= new
        self._last_x = np.where(valid[..., None], y, self._last_x)
        self._last_tr = np.where(valid, tr_By, self._last_tr)

        # (b) the anchor, a landmark at its shared position; at first sight of it, the own
        # position goes on its ray.
        if self.anchor is not None:
            a = self.anchor
            anchor_ok = ok_all[:, a] & np.isfinite(z_all[:, a])
            xa = y_all[:, a]
            if not np.all(np.isfinite(xa)):
                xa = np.nan_to_num(xa)
            if self.ray_init and self.step <= 1 and np.any(anchor_ok):
                x_r, P_r = ray_prior(xa, np.nan_to_num(z_all[:, a]), self.field,
                                     self.noise.sigma_theta, self.ray_length)
                self.X[anchor_ok, -1] = x_r[anchor_ok]
                self._set_block(self.own, P_r, anchor_ok)
            # The anchor is one more bearing, against a known position: the bearings' other
            # ends are the peers' slots, then the anchor (the rows of the update).
            pos = np.concatenate([self.X[:, :-1], xa[:, None]], axis=1)   # (M, S, 2)
            z = np.concatenate([z[:, :-1], z_all[:, a, None]], axis=1)
            usable = np.concatenate([(valid & self._known)[:, :-1], anchor_ok[:, None]], axis=1)
        else:
            pos, z, usable = self.X[:, :-1], z[:, :-1], (valid & self._known)[:, :-1]

        # (c) the own bearings.
        h, g, ok = bearing_jacobian(self.X[:, -1:], pos, MIN_DISTANCE)
        use = usable & ok & np.isfinite(z)
        if np.all(use):
            nu = wrap_angle(z - h)
        else:
            g = g * use[..., None]
            nu = np.where(use, wrap_angle(np.where(use, z, 0.0) - h), 0.0)
        if self._rows.size:
            self.X, self.P = self._bearing_update(g, nu)

        # (d) the report: a one-shot fusion with the peers' shared priors.
        fuse = valid & self._known
        self.report_x, self.report_P = self._fuse(y, By, fuse)
        self.shared_x, self.shared_P = self.report_x.copy(), self.report_P.copy()

    def _bearing_update(self, g: NDArray[np.float64], nu: NDArray[np.float64]
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return X^i and P after the bearings with gradients g (M, b, 2), innovations nu.

        Row r < S - 1 is the bearing of the peer in slot r, the last row (with an anchor) the
        anchor's. The Jacobian is sparse: row r is g_r at the own slot and -g_r at slot r (the
        anchor's row only the former). H P is one product with H written into a buffer whose
        other entries stay zero (one BLAS call per filter: faster than gathering P's own rows
        and the peers' rows separately, 0.15 against 0.24 ms for 450 filters of 18 states),
        and S = (H P) H^T + R one more, with H^T a second such buffer (0.09 ms, and 0.03 to
        write H^T, against 0.33 ms for S assembled from H P's columns and H's structure, in a
        line profile of the study). Only H's non-zero entries are written, -g_r through strided
        views of the two buffers.
        """
        M, S = self.X.shape[:2]
        p = S - 1
        H, Ht = self._H, self._Ht
        H[:, :, -2:] = g
        Ht[:, -2:, :] = np.swapaxes(g, -1, -2)
        for c in (0, 1):
            self._H_peer[c][...] = -g[:, :p, c]
            self._Ht_peer[c][...] = -g[:, :p, c]
        HP = H @ self.P                                       # (M, b, n)
        Sb = HP @ Ht                                          # S = H P H^T + R
        _diagonal(Sb)[...] += self.noise.sigma_theta ** 2
        x, P = cholesky_update(self.X.reshape(M, 2 * S), self.P, np.swapaxes(HP, -1, -2), Sb,
                               nu)
        return x.reshape(M, S, 2), P

    def _fuse(self, y: NDArray[np.float64], By: NDArray[np.float64], fuse: NDArray[np.bool_]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the own marginal of X^i fused with the peers' estimates y (of x_j, j in fuse).

        With the peers' measurement noise Ry_j = alpha B_j, A = P_ff + Ry (f: the fused peers'
        coordinates), C = P_of and the innovations nu = y_f - x_f, the own posterior is
        x_o + C A^-1 nu and P_oo - C A^-1 C^T (the Joseph product's value for the optimal gain).
        Both come out of one Cholesky factorisation of

            Z = [[A, C^T, nu], [C, P_oo, 0], [nu^T, 0, c]] = L L^T:

        L_oo L_oo^T = P_oo - C A^-1 C^T (so the covariance is PSD by construction) and
        -L_oo l_o, with l_o the own part of the last row of L, is the gain times nu. The last
        diagonal entry c enters only L's last diagonal entry, so it only has to make Z positive
        definite: c > nu^T (P_f|o + Ry)^-1 nu, which is at most nu^T Ry^-1 nu <= |nu|^2 / floor
        (Ry >= floor I); c = 1 + 2 |nu|^2 / floor, without inverting Ry. Peers not fused get an
        identity block with no coupling.
        """
        M, S = self.X.shape[:2]
        n, f = 2 * S, 2 * (S - 1)
        Z = self._Z                                           # a buffer: no page faults
        Z[:, :n, :n] = self.P
        for (a, c), block in self._Z_blocks.items():                    # Ry = alpha B + floor I
            block += self.alpha * By[:, :-1, a, c] + (_RY_FLOOR if a == c else 0.0)
        nu = (y[:, :-1] - self.X[:, :-1]).reshape(M, f)
        fp = fuse[:, :-1]
        if not np.all(fp):
            w = np.repeat(fp, 2, axis=1).astype(float)                   # (M, f)
            Z[:, :f, :n] *= w[:, :, None]
            Z[:, :n, :f] *= w[:, None, :]
            i = np.arange(f)
            Z[:, i, i] += _NO_INFO * (1.0 - w)
            nu = nu * w
        Z[:, :f, n] = nu
        Z[:, n, :f] = nu
        Z[:, f:n, n] = 0.0
        Z[:, n, f:n] = 0.0
        Z[:, n, n] = 1.0 + _C_BOUND * np.einsum('mf,mf->m', nu, nu)
        xo = self.X[:, -1]
        try:
            L = np.linalg.cholesky(Z)
        except np.linalg.LinAlgError:
            # Not numerically positive definite (rounding in P): the same posterior by LU.
            C = Z[:, f:n, :f]
            sol = np.linalg.solve(Z[:, :f, :f], np.concatenate(
                [np.swapaxes(C, -1, -2), nu[..., None]], axis=-1))
            return xo + (C @ sol[..., 2:])[..., 0], symmetrize(self.P[:, f:, f:]
                                                               - C @ sol[..., :2])
        Loo, lo = L[:, f:n, f:n], L[:, n, f:n]
        x = xo - (Loo @ lo[..., None])[..., 0]
        a, b, d = Loo[:, 0, 0], Loo[:, 1, 0], Loo[:, 1, 1]
        P = np.empty((M, 2, 2))
        P[:, 0, 0], P[:, 0, 1], P[:, 1, 0], P[:, 1, 1] = a * a, a * b, a * b, b * b + d * d
        return x, P
