"""Our decentralized filter (the joint variant) and the per-agent API a node calls."""

import numpy as np
import pytest

from swarm_agent.localization.agent import AgentLocalizer
from swarm_agent.localization.joint import JointEKF, PeerEstimates, ray_prior
from swarm_msgs_py.types import AgentEstimate, NoiseSpec
from swarm_sim.measurements import BearingWorld

NOISE = NoiseSpec(sigma_theta=float(np.deg2rad(5.0)), sigma_v=0.001)
FIELD = np.array([[0.0, 1.0], [0.0, 1.0]])
OPTIONS = {'follow_steps': 4}


def shared(x, P, receivers):
    return (np.broadcast_to(x[:, None], (x.shape[0], receivers) + x.shape[1:]),
            np.broadcast_to(P[:, None], (P.shape[0], receivers) + P.shape[1:]))


def run_batched(world, rng, x0, steps, anchor=0, **options):
    """The study's exchange over (runs, N-1) filters; yields (truth, estimates) per step."""
    R, N = x0.shape[:2]
    ids = np.array([i for i in range(N) if i != anchor])
    f = JointEKF(np.broadcast_to(ids, (R, ids.size)), N, NOISE, x0[:, ids],
                 np.eye(2) / 12, anchor, FIELD, **options)
    state = world.reset(rng)
    prev = None
    out = []
    for _ in range(steps):
        state, meas = world.step(rng, state)
        f.predict(meas.odometry[:, ids])
        x, P = np.zeros((R, N, 2)), np.zeros((R, N, 2, 2))
        xi, Pi = f.estimate()
        x[:, ids], P[:, ids] = xi, Pi
        x[:, anchor] = state.positions[:, anchor]
        pp = (None, None) if prev is None else shared(*prev, ids.size)
        f.update(meas.bearings[:, ids], PeerEstimates(*shared(x, P, ids.size), *pp))
        post, postP = np.zeros((R, N, 2)), np.zeros((R, N, 2, 2))
        xi, Pi = f.estimate()
        post[:, ids], postP[:, ids] = xi, Pi
        post[:, anchor] = state.positions[:, anchor]
        prev = (post, postP)
        out.append((state.positions.copy(), meas, x, P, post, postP))
    return out


def test_per_agent_equals_batched():
    R, N, steps = 2, 5, 12
    world = BearingWorld(N, (R,), NOISE)
    x0 = np.random.default_rng(1).uniform(0, 1, (R, N, 2))
    trace = run_batched(world, np.random.default_rng(2), x0, steps, **OPTIONS)
    for r in range(R):
        agents = {i: AgentLocalizer(i, N, NOISE, x0[r, i], np.eye(2) / 12, anchor=0,
                                    field=FIELD, **OPTIONS) for i in range(N)}
        posts: dict[int, AgentEstimate] = {}
        for k, (truth, meas, x, P, post, postP) in enumerate(trace):
            stamp = k + 1
            priors = {}
            for i, loc in agents.items():
                priors[i] = loc.predict(meas.odometry[r, i], stamp)
                if i == 0:
                    loc.set_position(truth[r, 0])      # the anchor's fix after its move
                    priors[i] = loc.estimate()
                np.testing.assert_allclose(priors[i].position, x[r, i], atol=1e-12)
            received = list(posts.values()) + list(priors.values())
            for i, loc in agents.items():
                e = loc.update(meas.bearings[r, i], received)
                np.testing.assert_allclose(e.position, post[r, i], rtol=0, atol=1e-10)
                np.testing.assert_allclose(e.covariance, postP[r, i], rtol=1e-8, atol=1e-14)
                assert e.stamp_ns == stamp
                posts[i] = e


def test_covariance_stays_symmetric_psd_and_the_error_shrinks():
    R, N = 3, 6
    world = BearingWorld(N, (R,), NOISE)
    x0 = np.random.default_rng(3).uniform(0, 1, (R, N, 2))
    trace = run_batched(world, np.random.default_rng(4), x0, 200)
    for truth, _, _, _, post, postP in trace[::20]:
        np.testing.assert_array_equal(postP, np.swapaxes(postP, -1, -2))
        assert np.min(np.linalg.eigvalsh(postP[:, 1:])) > 0.0
    first = np.linalg.norm(x0[:, 1:] - trace[0][0][:, 1:], axis=-1).mean()
    truth, post = trace[-1][0], trace[-1][4]
    assert np.linalg.norm(post[:, 1:] - truth[:, 1:], axis=-1).mean() < 0.1 * first


def test_degenerate_geometry_gives_no_nan():
    # Every agent's start at one place, then all agents on one line.
    N = 5
    f = JointEKF(np.arange(1, N), N, NOISE, np.full((N - 1, 2), 0.5), 1e-2 * np.eye(2), 0,
                 FIELD)
    line = np.stack([np.linspace(0.1, 0.9, N), np.full(N, 0.5)], axis=1)
    z = np.arctan2(line[:, None, 1] - line[None, :, 1], line[:, None, 0] - line[None, :, 0])
    prev = None
    for k in range(4):
        f.predict(np.zeros((N - 1, 2)))
        x = np.full((N, 2), 0.5) if k < 2 else line.copy()
        x[0] = line[0]
        P = np.tile(1e-2 * np.eye(2), (N, 1, 1))
        P[0] = 0.0
        pp = (None, None) if prev is None else shared(*prev, N - 1)
        f.update(z[1:], PeerEstimates(*shared(x[None], P[None], N - 1), *pp))
        xe, Pe = f.estimate()
        assert np.all(np.isfinite(xe)) and np.all(np.isfinite(Pe)) and np.all(np.isfinite(f.P))
        assert np.min(np.linalg.eigvalsh(Pe)) >= 0.0
        prev = (x[None], P[None])


def test_innovation_wraps_near_pi():
    # Agent 1 just left of agent 2, its bearing of agent 2 straddles the +-pi cut.
    x = np.array([[0.9, 0.9], [0.3, 0.5 + 1e-3], [0.8, 0.5]])
    P = np.tile(1e-6 * np.eye(2), (3, 1, 1))
    P[0] = 0.0
    f = JointEKF(np.array(1), 3, NOISE, x[1], 1e-4 * np.eye(2), 0, FIELD, ray_init=False)
    z = np.arctan2(x[1, 1] - x[:, 1], x[1, 0] - x[:, 0])
    for _ in range(2):
        f.predict(np.zeros(2))
        f.update(z, PeerEstimates(x, P))
    z[2] = -np.pi + 1e-3                     # predicted just below +pi, measured above -pi
    f.predict(np.zeros(2))
    f.update(z, PeerEstimates(x, P))
    xe, _ = f.estimate()
    assert np.linalg.norm(xe - x[1]) < 0.01 and xe[1] < x[1, 1]


def test_ray_prior_lies_on_the_ray_inside_the_field():
    anchor = np.array([[0.2, 0.2], [0.5, 0.5]])
    bearing = np.array([np.pi / 4, np.pi])
    x, P = ray_prior(anchor, bearing, FIELD, NOISE.sigma_theta)
    np.testing.assert_allclose(x, [[0.6, 0.6], [0.25, 0.5]])
    u = np.array([[1, 1], [-1, 0]]) / np.array([[np.sqrt(2)], [1.0]])
    along = np.einsum('ka,kab,kb->k', u, P, u)
    np.testing.assert_allclose(along, np.array([0.8 * np.sqrt(2), 0.5]) ** 2 / 12 + 1e-6)
    # Without a field (the anchor is a gauge), the segment has the given length.
    x, _ = ray_prior(anchor, bearing, None, NOISE.sigma_theta, length=0.4)
    np.testing.assert_allclose(x, [[0.2 + 0.2 / np.sqrt(2), 0.2 + 0.2 / np.sqrt(2)],
                                   [0.3, 0.5]])


def test_agent_localizer_variants_and_bad_input():
    anchor = AgentLocalizer(0, 4, NOISE, [0.1, 0.1], np.zeros((2, 2)), anchor=0)
    assert anchor.variant == 'known'
    e = anchor.predict([0.01, 0.0], 5)                # no fix: it dead-reckons
    np.testing.assert_allclose(e.position, [0.11, 0.1])
    anchor.set_position([0.2, 0.3])
    e = anchor.estimate()
    np.testing.assert_array_equal(e.position, [0.2, 0.3])
    assert e.stamp_ns == 5 and np.all(e.covariance == 0.0)
    anchor.set_position([0.4, 0.3])                  # a fix before the step is kept by it
    np.testing.assert_array_equal(anchor.predict([0.01, 0.0], 6).position, [0.4, 0.3])
    paper = AgentLocalizer(1, 4, NOISE, [0.5, 0.5], 1e-3 * np.eye(2), variant='paper')
    paper.predict([0.0, 0.01], 1)
    z = np.full(4, np.nan)
    z[0] = np.arctan2(0.51 - 0.3, 0.5 - 0.2)
    est = paper.update(z, [e])
    assert np.all(np.isfinite(est.position))
    with pytest.raises(ValueError, match='variant'):
        AgentLocalizer(1, 4, NOISE, [0.5, 0.5], np.eye(2), variant='magic')
    with pytest.raises(ValueError, match='bearings'):
        paper.update(np.zeros(3), [])
    with pytest.raises(ValueError, match='odometry'):
        paper.predict([np.nan, 0.0])
    with pytest.raises(ValueError, match='agent'):
        AgentLocalizer(4, 4, NOISE, [0.5, 0.5], np.eye(2))


def test_joint_filter_rejects_bad_parameters():
    with pytest.raises(ValueError, match='anchor knows'):
        JointEKF(np.array([0, 1]), 3, NOISE, np.zeros((2, 2)), np.eye(2), 0, FIELD)
    with pytest.raises(ValueError, match='fusion_inflation'):
        JointEKF(np.array(1), 3, NOISE, np.zeros(2), np.eye(2), 0, FIELD,
                 fusion_inflation=0.5)
    with pytest.raises(ValueError, match='ray_length'):
        JointEKF(np.array(1), 3, NOISE, np.zeros(2), np.eye(2), 0, ray_length=0.0)
    with pytest.raises(ValueError, match='agent ids'):
        JointEKF(np.array(3), 3, NOISE, np.zeros(2), np.eye(2), 0, FIELD)


@pytest.mark.parametrize('beta', [0.0, 0.3, 1.0])
def test_past_following_a_peer_moves_by_its_odometry_and_a_fraction_of_its_correction(beta):
    # Agent 1 keeps peer 2 in its filter; no bearings arrive, so only the motion acts.
    x = np.array([[0.1, 0.1], [0.3, 0.3], [0.7, 0.6]])
    P = np.tile(1e-4 * np.eye(2), (3, 1, 1))
    P[0] = 0.0
    f = JointEKF(np.array(1), 3, NOISE, x[1], 1e-4 * np.eye(2), 0, FIELD, ray_init=False,
                 follow_steps=2, follow_fraction=beta)
    z = np.full(3, np.nan)
    for _ in range(2):                                 # the peer enters at its 2nd estimate
        f.predict(np.zeros(2))
        f.update(z, PeerEstimates(x, P))
    np.testing.assert_allclose(f.X[0, 0], x[2])
    correction, step = np.array([0.02, -0.01]), np.array([0.01, 0.0])
    posterior = x.copy()
    posterior[2] += correction                        # the peer's correction at step 2
    prior = posterior.copy()
    prior[2] += step                                  # and its odometry step 3
    f.predict(np.zeros(2))
    f.update(z, PeerEstimates(prior, P, posterior, P))
    np.testing.assert_allclose(f.X[0, 0], x[2] + step + beta * correction, atol=1e-15)
    with pytest.raises(ValueError, match='follow_fraction'):
        JointEKF(np.array(1), 3, NOISE, x[1], np.eye(2), 0, FIELD, follow_fraction=1.5)
