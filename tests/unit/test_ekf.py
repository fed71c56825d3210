"""The filters' numerical core: Eq. 2's Jacobian, the two update forms, Sec. III's variant."""

import numpy as np
import pytest

from swarm_agent.localization.bearing_model import (MIN_DISTANCE, bearing_jacobian,
                                                    predicted_bearing)
from swarm_agent.localization.kalman import (cholesky_update, forward_substitution,
                                             information_update, joseph_update, lower_inverse)
from swarm_agent.localization.paper import PaperEKF, inflated_sigma, lambda_max
from swarm_msgs_py.types import NoiseSpec

NOISE = NoiseSpec(sigma_theta=float(np.deg2rad(5.0)), sigma_v=0.001)


def random_spd(rng, shape, n, scale=1.0):
    A = rng.normal(size=shape + (n, n))
    return scale * (A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(n))


def test_bearing_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    xi, xj = rng.uniform(0, 1, (50, 2)), rng.uniform(0, 1, (50, 2))
    h, g, valid = bearing_jacobian(xi, xj)
    assert np.all(valid)
    np.testing.assert_allclose(h, predicted_bearing(xi, xj))
    eps = 1e-7
    for c in range(2):
        e = np.zeros(2)
        e[c] = eps
        fd_i = (predicted_bearing(xi + e, xj) - predicted_bearing(xi - e, xj)) / (2 * eps)
        fd_j = (predicted_bearing(xi, xj + e) - predicted_bearing(xi, xj - e)) / (2 * eps)
        np.testing.assert_allclose(g[:, c], fd_i, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(-g[:, c], fd_j, rtol=1e-6, atol=1e-6)


def test_reverse_bearing_has_the_same_gradient():
    rng = np.random.default_rng(1)
    xi, xj = rng.uniform(0, 1, (20, 2)), rng.uniform(0, 1, (20, 2))
    _, g_ij, _ = bearing_jacobian(xi, xj)
    _, g_ji, _ = bearing_jacobian(xj, xi)
    # z_ji = z_ij + pi: d z_ji / d x_i = -g_ji must equal d z_ij / d x_i = g_ij.
    np.testing.assert_allclose(-g_ji, g_ij)


def test_coincident_pair_is_invalid_and_finite():
    h, g, valid = bearing_jacobian(np.array([[0.3, 0.3]]), np.array([[0.3, 0.3 + 1e-5]]))
    assert not valid[0] and np.all(g == 0.0) and np.all(np.isfinite(h))


def test_joseph_equals_information_form_and_stays_symmetric_psd():
    rng = np.random.default_rng(2)
    n, m = 6, 4
    x = rng.normal(size=(30, n))
    P = random_spd(rng, (30,), n, 1e-2)
    H = rng.normal(size=(30, m, n)) * 50.0
    r = rng.uniform(1e-4, 1e-2, (30, m))
    nu = rng.normal(size=(30, m)) * 0.1
    xj, Pj = joseph_update(x, P, H, r, nu)
    Y = np.einsum('...mi,...m,...mj->...ij', H, 1 / r, H)
    b = np.einsum('...mi,...m->...i', H, nu / r)
    xi, Pi = information_update(x, P, Y, b)
    np.testing.assert_allclose(xj, xi, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(Pj, Pi, rtol=1e-7, atol=1e-14)
    for Pn in (Pj, Pi):
        np.testing.assert_array_equal(Pn, np.swapaxes(Pn, -1, -2))
        assert np.min(np.linalg.eigvalsh(Pn)) > 0.0
        # An update never adds uncertainty.
        assert np.all(np.linalg.eigvalsh(P - Pn) > -1e-9 * np.max(np.abs(P)))


def test_joseph_keeps_psd_with_precise_measurements_of_a_vague_state():
    # The regime where the textbook P - K H P loses positive definiteness in floating point.
    rng = np.random.default_rng(3)
    n = 8
    P = random_spd(rng, (200,), n, 1e3)
    H = rng.normal(size=(200, 3, n))
    r = np.full((200, 3), 1e-10)
    _, Pn = joseph_update(np.zeros((200, n)), P, H, r, np.zeros((200, 3)))
    np.testing.assert_array_equal(Pn, np.swapaxes(Pn, -1, -2))
    w = np.linalg.eigvalsh(Pn)
    assert np.all(w > -1e-9 * np.max(np.abs(P)))


def test_forward_substitution_equals_a_general_solve():
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(random_spd(rng, (7, 3), 9))
    B = rng.normal(size=(7, 3, 9, 4))
    np.testing.assert_allclose(forward_substitution(L, B), np.linalg.solve(L, B), rtol=1e-12,
                               atol=1e-12)
    # One factor against a batch of right-hand sides (broadcast), and a single matrix.
    np.testing.assert_allclose(forward_substitution(L[0, 0], B[:, 0]),
                               np.linalg.solve(L[0, 0], B[:, 0]), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match='shape'):
        forward_substitution(L, B[..., :5, :])


def test_lower_inverse_is_the_inverse_and_lower_triangular():
    rng = np.random.default_rng(8)
    L = np.linalg.cholesky(random_spd(rng, (5, 2), 9))
    Li = lower_inverse(L)
    assert Li.flags.c_contiguous and Li.shape == L.shape
    np.testing.assert_allclose(Li @ L, np.broadcast_to(np.eye(9), L.shape), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.triu(Li, 1), 0.0)
    # The same arithmetic as the general forward substitution with B = I, and a single matrix.
    np.testing.assert_allclose(Li, forward_substitution(L, np.broadcast_to(np.eye(9), L.shape)),
                               rtol=1e-14, atol=0)
    np.testing.assert_allclose(lower_inverse(L[1, 0]), np.linalg.inv(L[1, 0]), rtol=1e-12,
                               atol=1e-12)
    with pytest.raises(ValueError, match='square'):
        lower_inverse(L[..., :5, :])


@pytest.mark.parametrize('factor', ['cholesky', 'lu fallback'])
def test_cholesky_update_equals_joseph(factor, monkeypatch):
    rng = np.random.default_rng(6)
    n, m = 7, 4
    x = rng.normal(size=(40, n))
    P = random_spd(rng, (40,), n, 1e-2)
    H = rng.normal(size=(40, m, n)) * 50.0
    r = rng.uniform(1e-4, 1e-2, (40, m))
    nu = rng.normal(size=(40, m)) * 0.1
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt + r[:, None, :] * np.eye(m)
    if factor == 'lu fallback':           # a batch that Cholesky refuses takes the LU inverse
        def refuse(a):
            raise np.linalg.LinAlgError('not positive definite')
        monkeypatch.setattr(np.linalg, 'cholesky', refuse)
    xc, Pc = cholesky_update(x, P, PHt, S, nu)
    xj, Pj = joseph_update(x, P, H, r, nu)
    np.testing.assert_allclose(xc, xj, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(Pc, Pj, rtol=1e-8, atol=1e-15)
    np.testing.assert_array_equal(Pc, np.swapaxes(Pc, -1, -2))
    assert np.min(np.linalg.eigvalsh(Pc)) > 0.0


def test_cholesky_update_keeps_psd_where_joseph_does():
    # The regime of test_joseph_keeps_psd_with_precise_measurements_of_a_vague_state.
    rng = np.random.default_rng(3)
    n = 8
    P = random_spd(rng, (200,), n, 1e3)
    H = rng.normal(size=(200, 3, n))
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt + 1e-10 * np.eye(3)
    _, Pn = cholesky_update(np.zeros((200, n)), P, PHt, S, np.zeros((200, 3)))
    np.testing.assert_array_equal(Pn, np.swapaxes(Pn, -1, -2))
    assert np.all(np.linalg.eigvalsh(Pn) > -1e-9 * np.max(np.abs(P)))


def test_information_update_tolerates_a_known_state():
    x = np.array([0.2, 0.4])
    x_new, P_new = information_update(x, np.zeros((2, 2)), np.eye(2) * 1e4, np.ones(2))
    np.testing.assert_array_equal(x_new, x)
    np.testing.assert_array_equal(P_new, np.zeros((2, 2)))


def test_update_forms_reject_bad_shapes():
    with pytest.raises(ValueError, match='shape'):
        joseph_update(np.zeros(3), np.eye(3), np.zeros((2, 4)), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match='shape'):
        information_update(np.zeros(3), np.eye(3), np.eye(2), np.zeros(3))


def test_lambda_max_and_eq4_readings():
    rng = np.random.default_rng(4)
    P = random_spd(rng, (10,), 2)
    np.testing.assert_allclose(lambda_max(P), np.linalg.eigvalsh(P)[:, -1])
    Pi, Pj = 4e-4 * np.eye(2), 1e-4 * np.eye(2)          # 20 mm and 10 mm std
    d = np.array(0.5)
    s = NOISE.sigma_theta
    assert inflated_sigma(s, Pi, Pj, d, 'sqrt') == pytest.approx(s + 0.03 / 0.5)
    assert inflated_sigma(s, Pi, Pj, d, 'literal') == pytest.approx(s + 5e-4 / 0.5)
    # The literal reading depends on the unit of length, the square-root one does not.
    assert inflated_sigma(s, Pi, Pj, d, 'literal', unit=1e-3) == pytest.approx(s + 1.0)
    with pytest.raises(ValueError, match='Eq. 4'):
        inflated_sigma(s, Pi, Pj, d, 'squared')


def make_paper(ids, n, x0, P0=1e-2, **kw):
    return PaperEKF(ids, n, NOISE, x0, P0 * np.eye(2), **kw)


@pytest.mark.parametrize('eq4', ['literal', 'sqrt'])
def test_paper_filter_moves_towards_the_bearings(eq4):
    truth = np.array([[0.5, 0.5], [0.1, 0.5], [0.5, 0.1], [0.9, 0.9]])
    est = truth.copy()
    est[0] += [0.05, -0.04]
    f = make_paper(0, 4, est[0], eq4=eq4)
    z = np.arctan2(truth[0, 1] - truth[:, 1], truth[0, 0] - truth[:, 0])
    covs = np.tile(1e-8 * np.eye(2), (4, 1, 1))
    before = np.linalg.norm(f.estimate()[0] - truth[0])
    for _ in range(5):
        f.update(z, est, covs)
    x, P = f.estimate()
    assert np.linalg.norm(x - truth[0]) < 0.2 * before
    assert np.all(np.linalg.eigvalsh(P) > 0.0)


def test_paper_innovation_wraps_near_pi():
    # Agent 0 sits just above the line through agent 1 on its left... the bearing of the
    # vector from 1 to 0 is near +pi or -pi; measured and predicted straddle the cut.
    x1 = np.array([0.8, 0.5])
    x0 = np.array([0.3, 0.5 + 1e-3])          # predicted z_01 slightly below +pi
    f = make_paper(0, 2, x0, P0=1e-4)
    z = np.array([0.0, -np.pi + 1e-3])        # measured just above -pi: 2e-3 rad further on
    f.update(z, np.stack([x0, x1]), np.zeros((2, 2, 2)))
    x, _ = f.estimate()
    # A wrapped innovation of about 4e-3 rad at 0.5 m moves the estimate by about a
    # millimetre; an unwrapped one (about 2 pi) would throw it across the field.
    assert np.linalg.norm(x - x0) < 0.01
    assert x[1] < x0[1]


def test_paper_filter_survives_degenerate_geometry():
    # Coincident estimates and perfectly collinear agents.
    est = np.array([[0.2, 0.5], [0.2, 0.5], [0.6, 0.5], [0.9, 0.5]])
    z = np.zeros(4)
    z[1:] = [0.0, np.pi, np.pi]
    ids = np.arange(4)
    f = make_paper(ids, 4, est)
    f.update(np.tile(z, (4, 1)), np.broadcast_to(est, (4, 4, 2)),
             np.zeros((4, 4, 2, 2)))
    x, P = f.estimate()
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(P))
    assert np.all(np.linalg.eigvalsh(P) >= 0.0)


def test_paper_per_agent_equals_batched():
    rng = np.random.default_rng(5)
    R, N = 3, 5
    x0 = rng.uniform(0, 1, (R, N, 2))
    truth = rng.uniform(0, 1, (R, N, 2))
    batched = make_paper(np.broadcast_to(np.arange(N), (R, N)), N, x0, eq4='sqrt')
    single = [[make_paper(i, N, x0[r, i], eq4='sqrt') for i in range(N)] for r in range(R)]
    for _ in range(10):
        d = rng.normal(0, 0.01, (R, N, 2))
        truth = truth + d
        z = np.arctan2(truth[:, :, None, 1] - truth[:, None, :, 1],
                       truth[:, :, None, 0] - truth[:, None, :, 0])
        z = z + rng.normal(0, 0.05, (R, N, N))
        batched.predict(d)
        xs, Ps = batched.estimate()
        batched.update(z, np.broadcast_to(xs[:, None], (R, N, N, 2)),
                       np.broadcast_to(Ps[:, None], (R, N, N, 2, 2)))
        for r in range(R):
            for i in range(N):
                single[r][i].predict(d[r, i])
            for i in range(N):
                single[r][i].update(z[r, i], xs[r], Ps[r])
    xb, Pb = batched.estimate()
    for r in range(R):
        for i in range(N):
            x, P = single[r][i].estimate()
            np.testing.assert_allclose(x, xb[r, i], rtol=0, atol=1e-12)
            np.testing.assert_allclose(P, Pb[r, i], rtol=1e-10, atol=1e-16)


def test_paper_filter_rejects_bad_parameters():
    with pytest.raises(ValueError, match='agent ids'):
        make_paper(5, 4, np.zeros(2))
    with pytest.raises(ValueError, match='Eq. 4'):
        make_paper(0, 4, np.zeros(2), eq4='cubic')
    with pytest.raises(ValueError, match='eq4_unit'):
        make_paper(0, 4, np.zeros(2), eq4_unit=0.0)


def test_min_distance_is_small_against_the_field():
    assert MIN_DISTANCE <= 1e-3
