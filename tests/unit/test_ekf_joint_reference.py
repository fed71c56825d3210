"""The joint filter cross-checked against its previous formulation, kept here as a reference.

``ReferenceJointEKF`` is ``swarm_agent.localization.joint.JointEKF`` as it was at commit
bbe11ac (before the filter was vectorised): the agent's own slot among its peers in id order,
a dense bearing Jacobian H with the expanded Joseph update and an LU inverse of S, and the
report's fusion by an LU solve with the Joseph product of the own marginal. The filter now
keeps its own slot last, forms P H^T and S from the sparse H, updates through the Cholesky
factor of S and takes the fusion from one Cholesky factorisation: the same estimator in exact
arithmetic, so the two must agree to rounding, step after step, on the same measurements.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from swarm_agent.localization.bearing_model import MIN_DISTANCE, bearing_jacobian, wrap_angle
from swarm_agent.localization.joint import JointEKF, PeerEstimates, ray_prior
from swarm_agent.localization.kalman import joseph_update, symmetrize
from swarm_msgs_py.types import NoiseSpec
from swarm_sim.measurements import BearingWorld

NOISE = NoiseSpec(sigma_theta=float(np.deg2rad(5.0)), sigma_v=0.001)
FIELD = np.array([[0.0, 1.0], [0.0, 1.0]])
_NO_INFO = 1.0


class ReferenceJointEKF:
    """JointEKF as of commit bbe11ac (dense H, LU inverse, Joseph forms)."""

    def __init__(self, agent_ids: ArrayLike, n_agents: int, noise: NoiseSpec, x0: ArrayLike,
                 P0: ArrayLike, anchor: int | None = None, field: ArrayLike | None = None,
                 ray_length: float = 1.0, max_peers: int | None = None,
                 fusion_inflation: float = 9.0,
                 follow_steps: int = 150, follow_noise: float = 9e-6,
                 ray_init: bool = True) -> None:
        # The arguments are the ones JointEKF validated in the same test (no checks here).
        ids = np.asarray(agent_ids, dtype=int)
        self.batch_shape = ids.shape
        self.n_agents = N = int(n_agents)
        self.noise = noise
        self.anchor = anchor
        self.field = None if field is None else np.asarray(field, dtype=float)
        self.ray_length = float(ray_length)
        self.alpha = float(fusion_inflation)
        self.follow_steps = int(follow_steps)
        self.follow_noise = float(follow_noise)
        self.ray_init = bool(ray_init) and anchor is not None
        self.ids = ids.reshape(-1)
        M = self.ids.size
        self._m = np.arange(M)
        # The states of X^i ("slots"): the agent itself and its peers, never the anchor.
        others = N - 1 - (anchor is not None)
        k = others if max_peers is None else min(int(max_peers), others)
        cyc = (self.ids[:, None] + np.arange(1, N)[None, :]) % N       # (M, N-1), cyclic
        if anchor is not None:
            cyc = cyc[cyc != anchor].reshape(M, N - 2)
        self.members = np.sort(np.concatenate([self.ids[:, None], cyc[:, :k]], axis=1), axis=1)
        S = self.members.shape[1]
        # Every element holds the same agents (all of them): gather by a plain index.
        self._common = self.members[0] if np.all(self.members == self.members[:1]) else None
        self.own = np.argmax(self.members == self.ids[:, None], axis=1)  # (M,) own slot
        self._own_cols = 2 * self.own[:, None] + np.arange(2)
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), self.batch_shape + (2,)).reshape(M, 2)
        P0 = np.broadcast_to(np.asarray(P0, dtype=float),
                             self.batch_shape + (2, 2)).reshape(M, 2, 2)
        self.X = np.zeros((M, S, 2))
        self.X[self._m, self.own] = x0
        self.P = np.zeros((M, 2 * S, 2 * S))
        self._set_block(self.own, P0, np.ones(M, dtype=bool))
        # What the agent reports (its own position) and what it shares now.
        self.report_x, self.report_P = x0.copy(), P0.copy()
        self.shared_x, self.shared_P = x0.copy(), P0.copy()
        # The peers' priors used at the last update (the reference while following).
        self._last_x = np.full((M, S, 2), np.nan)
        self._last_P = np.full((M, S, 2, 2), np.nan)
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
        """Pick the member agents' entries (M, S, ...) out of per-agent data (M, N, ...)."""
        if self._common is not None:
            return a[:, self._common]
        idx = self.members.reshape(self.members.shape + (1,) * (a.ndim - 2))
        return np.take_along_axis(a, idx, axis=1)

    def _out(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        return a.reshape(self.batch_shape + a.shape[1:]).copy()

    # -- the API ---------------------------------------------------------------------------
    def predict(self, odometry: ArrayLike) -> None:
        """Propagate the own position with the measured step d_i [m], shape B + (2,) (Eq. 1)."""
        d = np.asarray(odometry, dtype=float).reshape(-1, 2)
        sv2 = self.noise.sigma_v ** 2
        self.X[self._m, self.own] += d
        c = self._own_cols
        self.P[self._m[:, None], c, c] += sv2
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
        S = self.members.shape[1]
        m, own = self._m, self.own
        sv2 = self.noise.sigma_v ** 2
        z_all = np.asarray(bearings, dtype=float).reshape(M, N)
        y_all = np.asarray(peers.position, dtype=float).reshape(M, N, 2)
        B_all = np.asarray(peers.covariance, dtype=float).reshape(M, N, 2, 2)
        ok_all = np.all(np.isfinite(y_all), -1) & np.all(np.isfinite(B_all), (-1, -2))
        if peers.valid is not None:
            ok_all = ok_all & np.asarray(peers.valid, dtype=bool).reshape(M, N)
        y, By, z = self._gather(y_all), self._gather(B_all), self._gather(z_all)
        valid = self._gather(ok_all) & ~self._is_own

        # (a) peers move with the change of their shared estimates.
        following = self.step <= self.follow_steps
        ref_x, ref_P = self._last_x, self._last_P
        if not following and peers.previous_position is not None:
            px = self._gather(np.asarray(peers.previous_position, dtype=float).reshape(M, N, 2))
            pP = self._gather(np.asarray(peers.previous_covariance,
                                         dtype=float).reshape(M, N, 2, 2))
            have = np.all(np.isfinite(px), -1) & np.all(np.isfinite(pP), (-1, -2))
            ref_x = np.where(have[..., None], px, ref_x)
            ref_P = np.where(have[..., None, None], pP, ref_P)
        moving = valid & self._known & np.all(np.isfinite(ref_x), -1) \
            & np.all(np.isfinite(ref_P), (-1, -2))
        self.X += np.where(moving[..., None], y - np.nan_to_num(ref_x), 0.0)
        # Known peers without a new estimate (or without a reference) move blind: a step of
        # unknown direction.
        blind = self._known & ~self._is_own & ~moving
        # Isotropic process noise per peer: sigma_v^2 plus the part of the estimate's change
        # that its covariance says was a correction (zero once the reference is the posterior).
        change = np.nan_to_num(ref_P) + sv2 * np.eye(2) - By
        q = np.where(moving, np.maximum(0.5 * (change[..., 0, 0] + change[..., 1, 1]), 0.0)
                     + sv2 + (self.follow_noise if following else 0.0), 0.0)
        q = q + blind * 0.5 * (0.01 + 3.0 * self.noise.sigma_v) ** 2
        diag = np.arange(2 * S)
        self.P[:, diag, diag] += np.repeat(q, 2, axis=1)
        # Peers enter X^i from their second shared estimate on (the first is their
        # uninformed start, before they saw a bearing), uncorrelated, with their covariance.
        new = valid & ~self._known & (self.step >= 2)
        if np.any(new):
            self.X = np.where(new[..., None], y, self.X)
            for s in np.flatnonzero(np.any(new, axis=0)):
                self._set_block(np.full(M, s), By[:, s], new[:, s])
            self._known |= new
        self._last_x = np.where(valid[..., None], y, self._last_x)
        self._last_P = np.where(valid[..., None, None], By, self._last_P)

        # (b) the anchor, a landmark at its shared position; at first sight of it, the own
        # position goes on its ray.
        if self.anchor is not None:
            a = self.anchor
            anchor_ok = ok_all[:, a] & np.isfinite(z_all[:, a])
            xa = np.nan_to_num(y_all[:, a])
            if self.ray_init and self.step <= 1 and np.any(anchor_ok):
                x_r, P_r = ray_prior(xa, np.nan_to_num(z_all[:, a]), self.field,
                                     self.noise.sigma_theta, self.ray_length)
                self.X[m[anchor_ok], own[anchor_ok]] = x_r[anchor_ok]
                self._set_block(own, P_r, anchor_ok)
            # The anchor is one more bearing, against a known position.
            pos = np.concatenate([self.X, xa[:, None]], axis=1)            # (M, S+1, 2)
            z = np.concatenate([z, z_all[:, a, None]], axis=1)
            usable = np.concatenate([valid & self._known, anchor_ok[:, None]], axis=1)
        else:
            pos, usable = self.X, valid & self._known

        # (c) the own bearings, Joseph form.
        xi = self.X[m, own]
        h, g, ok = bearing_jacobian(xi[:, None, :], pos, MIN_DISTANCE)
        use = usable & ok & np.isfinite(z)
        g = g * use[..., None]
        nu = np.where(use, wrap_angle(np.where(use, z, 0.0) - h), 0.0)
        rows = pos.shape[1]
        H = np.zeros((M, rows, S, 2))
        H[:, :S] = -g[:, :S, None, :] * np.eye(S)[None, :, :, None]       # d z_ij / d x_j
        H[m, :, own, :] += g                                                # d z_ij / d x_i
        r = np.full((M, rows), self.noise.sigma_theta ** 2)
        x, self.P = joseph_update(self.X.reshape(M, 2 * S), self.P, H.reshape(M, rows, 2 * S),
                                  r, nu)
        self.X = x.reshape(M, S, 2)

        # (d) the report: a one-shot fusion with the peers' shared priors.
        fuse = valid & self._known
        self.report_x, self.report_P = self._fuse(y, By, fuse)
        self.shared_x, self.shared_P = self.report_x.copy(), self.report_P.copy()

    def _fuse(self, y: NDArray[np.float64], By: NDArray[np.float64], fuse: NDArray[np.bool_]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the own marginal of X^i fused with the peers' estimates y (of x_j, j in fuse)."""
        M, S = self.X.shape[:2]
        n = 2 * S
        f2 = np.repeat(fuse, 2, axis=1).astype(float)                   # (M, n)
        PHt = self.P * f2[:, None, :]              # P H^T, H the selection of the fused peers
        Sm = PHt * f2[:, :, None]
        Ry = np.where(fuse[..., None, None], self.alpha * By + 1e-12 * np.eye(2),
                      _NO_INFO * np.eye(2))                              # (M, S, 2, 2)
        blocks = np.arange(S)
        for a in range(2):
            for b in range(2):
                Sm[:, 2 * blocks + a, 2 * blocks + b] += Ry[..., a, b]
        nu = (np.where(fuse[..., None], y - self.X, 0.0)).reshape(M, n)
        own_rows = PHt[self._m[:, None], self._own_cols]                 # (M, 2, n)
        sol = np.linalg.solve(Sm, np.concatenate([np.swapaxes(own_rows, -1, -2),
                                                  nu[..., None]], axis=-1))
        K = np.swapaxes(sol[..., :2], -1, -2)                            # (M, 2, n)
        x = self.X[self._m, self.own] + np.einsum('man,mn->ma', own_rows, sol[..., 2])
        # Joseph form of the own marginal: A = E_i - K H, and K R K^T with R block-diagonal.
        A = -K * f2[:, None, :]
        A[self._m[:, None], np.arange(2)[None, :], self._own_cols] += 1.0
        Kb = np.swapaxes(K.reshape(M, 2, S, 2), 1, 2) * fuse[..., None, None]  # (M, S, 2, 2)
        KRK = (Kb @ Ry @ np.swapaxes(Kb, -1, -2)).sum(axis=1)
        P = A @ self.P @ np.swapaxes(A, -1, -2) + KRK
        return x, symmetrize(P)


def shared(x, P, receivers):
    return (np.broadcast_to(x[:, None], (x.shape[0], receivers) + x.shape[1:]),
            np.broadcast_to(P[:, None], (P.shape[0], receivers) + P.shape[1:]))


def run_both(R, N, steps, anchor=0, max_peers=None, drop=0.0, seed=0, **options):
    """The study's exchange with both filters on one world; yields their estimates per step.

    Each filter is fed the shared estimates of its own swarm; ``drop`` is the probability
    that a peer's estimate does not arrive at a filter (the same draws for both).
    """
    world = BearingWorld(N, (R,), NOISE)
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(0, 1, (R, N, 2))
    gauge = 0 if anchor is None else anchor
    ids = np.array([i for i in range(N) if i != gauge])
    # The reference's settings (it predates follow_fraction, and its alpha was 9).
    new = {'fusion_inflation': 9.0, 'follow_fraction': 0.0} | options
    filters = [cls(np.broadcast_to(ids, (R, ids.size)), N, NOISE, x0[:, ids], np.eye(2) / 12,
                   gauge, None if anchor is None else FIELD, max_peers=max_peers, **opts)
               for cls, opts in ((ReferenceJointEKF, options), (JointEKF, new))]
    state = world.reset(rng)
    known = state.positions[:, gauge] if anchor is not None else x0[:, gauge]
    prev = [None, None]
    for _ in range(steps):
        state, meas = world.step(rng, state)
        known = state.positions[:, gauge] if anchor is not None else known + \
            meas.odometry[:, gauge]
        valid = rng.uniform(size=(R, ids.size, N)) >= drop
        out = []
        for k, f in enumerate(filters):
            f.predict(meas.odometry[:, ids])
            x, P = np.zeros((R, N, 2)), np.zeros((R, N, 2, 2))
            x[:, ids], P[:, ids] = f.estimate()
            x[:, gauge] = known
            pp = (None, None) if prev[k] is None else shared(*prev[k], ids.size)
            f.update(meas.bearings[:, ids],
                     PeerEstimates(*shared(x, P, ids.size), *pp, valid=valid))
            post, postP = np.zeros((R, N, 2)), np.zeros((R, N, 2, 2))
            post[:, ids], postP[:, ids] = f.estimate()
            post[:, gauge] = known
            prev[k] = (post, postP)
            out.append((x, P, post, postP))
        yield state.positions, out


@pytest.mark.parametrize('case', [
    dict(),                                              # the study's default exchange
    dict(follow_steps=5, fusion_inflation=4.0),          # past following, another alpha
    dict(max_peers=3),                                   # a subset of the peers per agent
    dict(drop=0.2, follow_steps=10),                     # estimates that do not arrive
    dict(anchor=None, follow_steps=10),                  # no anchor: agent 0 is the gauge
])
def test_the_vectorised_filter_equals_its_previous_formulation(case):
    steps = 60
    worst_x = worst_P = 0.0
    for truth, (ref, new) in run_both(3, 7, steps, **case):
        (x0, P0, post0, postP0), (x1, P1, post1, postP1) = ref, new
        np.testing.assert_allclose(x1, x0, rtol=0, atol=1e-11)
        np.testing.assert_allclose(P1, P0, rtol=1e-8, atol=1e-15)
        np.testing.assert_allclose(post1, post0, rtol=0, atol=1e-11)
        scale = np.max(np.abs(postP0), axis=(-1, -2), keepdims=True) + 1e-300
        np.testing.assert_allclose(postP1 / scale, postP0 / scale, rtol=0, atol=1e-9)
        worst_x = max(worst_x, np.abs(post1 - post0).max())
        worst_P = max(worst_P, (np.abs(postP1 - postP0) / scale).max())
    # The filters did localize (the comparison is not of two filters that stand still): the
    # swarm's shape, its mean offset removed (the frame is the gauge's without an anchor).
    rel = (post1 - post1.mean(axis=1, keepdims=True)) - (truth - truth.mean(axis=1, keepdims=True))
    assert np.linalg.norm(rel, axis=-1).mean() < 0.1
    assert worst_x < 1e-11 and worst_P < 1e-9


def test_the_fallbacks_without_cholesky_give_the_same_filter(monkeypatch):
    # Cholesky refuses a matrix that is not numerically positive definite; the bearing update
    # and the fusion then take LU, for the same posterior.
    def refuse(a):
        raise np.linalg.LinAlgError('not positive definite')
    monkeypatch.setattr(np.linalg, 'cholesky', refuse)
    for _, ((_, _, post0, postP0), (_, _, post1, postP1)) in run_both(2, 6, 30, drop=0.1):
        np.testing.assert_allclose(post1, post0, rtol=0, atol=1e-11)
        np.testing.assert_allclose(postP1, postP0, rtol=1e-8, atol=1e-15)
