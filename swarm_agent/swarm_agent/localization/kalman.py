"""The Kalman measurement update, batched over any leading axes, in two equivalent forms.

Both return the same posterior in exact arithmetic; each keeps the covariance symmetric
positive semi-definite by construction, and each is the cheaper one in its regime:

- :func:`joseph_update`, the covariance form with the Joseph product
  ``P+ = (I - K H) P (I - K H)^T + K R K^T``, which holds for any gain K, so that a rounding
  error in K reaches P only to second order (evaluated in its expanded O(n^2 m) form). It
  inverts the m x m innovation covariance S, so it suits fewer measurements than states.
- :func:`information_update`, ``P+ = (P^-1 + H^T R^-1 H)^-1``, ``x+ = x + P+ H^T R^-1 nu``,
  computed as ``P+ = (I + P Y)^-1 P`` with ``Y = H^T R^-1 H``: it never inverts P (a known
  agent, P = 0, stays put) and ``I + P Y`` is invertible for any PSD P and Y (the eigenvalues
  of P Y are >= 0). It solves one n x n system and
  takes the measurement information ``H^T R^-1 H`` already summed, so it suits many
  measurements (all N-1 bearings of a 2-state filter, all N(N-1) bearings of the centralized
  filter, whose information is assembled pair by pair without forming H).

A measurement that must not act (a missing bearing, a degenerate pair) is passed with a zero
row of H and a zero innovation: its gain is then exactly zero in both forms.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['cholesky_update', 'forward_substitution', 'information_update', 'joseph_update',
           'lower_inverse', 'symmetrize']


def symmetrize(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return (P + P^T) / 2 over the last two axes."""
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def joseph_update(x: NDArray[np.float64], P: NDArray[np.float64], H: NDArray[np.float64],
                  r: NDArray[np.float64], nu: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update in the covariance form with the Joseph product.

    Parameters
    ----------
    x : ndarray, shape (..., n)
        Prior mean.
    P : ndarray, shape (..., n, n)
        Prior covariance, symmetric PSD.
    H : ndarray, shape (..., m, n)
        Measurement Jacobian.
    r : ndarray, shape (..., m)
        Measurement noise variances (R = diag(r)), > 0.
    nu : ndarray, shape (..., m)
        Innovations z - h(x) (already wrapped for angles).

    Returns
    -------
    x, P : the posterior mean (..., n) and covariance (..., n, n).
    """
    n, m = P.shape[-1], H.shape[-2]
    if x.shape[-1] != n or H.shape[-1] != n or r.shape[-1] != m or nu.shape[-1] != m:
        raise ValueError(f'inconsistent shapes: x {x.shape}, P {P.shape}, H {H.shape}, '
                         f'r {r.shape}, nu {nu.shape}')
    PHt = P @ np.swapaxes(H, -1, -2)
    S = H @ PHt
    S[..., np.arange(m), np.arange(m)] += r
    S = symmetrize(S)
    K = PHt @ np.linalg.inv(S)
    # The Joseph product (I - K H) P (I - K H)^T + K R K^T, expanded so that it costs O(n^2 m)
    # instead of O(n^3): P - K (P H^T)^T - (P H^T) K^T + K S K^T. It holds for any gain K (so a
    # rounding error in K enters the covariance only to second order) and is symmetric by
    # construction.
    KPHt = K @ np.swapaxes(PHt, -1, -2)
    P_new = P - KPHt - np.swapaxes(KPHt, -1, -2) + (K @ S) @ np.swapaxes(K, -1, -2)
    return x + np.einsum('...nm,...m->...n', K, nu), symmetrize(P_new)


def cholesky_update(x: NDArray[np.float64], P: NDArray[np.float64], PHt: NDArray[np.float64],
                    S: NDArray[np.float64], nu: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update from P H^T and S = H P H^T + R, through the Cholesky factor of S.

    With S = L L^T, V = P H^T L^-T and v = L^-1 nu: ``x+ = x + V v`` and ``P+ = P - V V^T``,
    the value of the Joseph product (:func:`joseph_update`) at the optimal gain
    K = P H^T S^-1 (K S K^T = K H P = V V^T). For a caller that forms P H^T and S from the
    structure of a sparse H, and for batches of small matrices, where numpy's Cholesky and a
    vectorised triangular inversion cost a third of its LU inverse. V V^T is one BLAS product
    per matrix of two C-contiguous operands (entry (i, j) and (j, i) the same dot product; P+
    is symmetric when P is, exactly with OpenBLAS at the filters' sizes, to rounding in
    general: the tests check it); it is PSD to rounding, as the expanded Joseph product is
    (the tests cross-check the two). A batch with an S that is not numerically positive
    definite falls back to the LU inverse.

    Parameters
    ----------
    x : ndarray, shape (..., n)
    P : ndarray, shape (..., n, n)
    PHt : ndarray, shape (..., n, m)
    S : ndarray, shape (..., m, m)
        Symmetric positive definite.
    nu : ndarray, shape (..., m)

    Returns
    -------
    x, P : the posterior mean (..., n) and covariance (..., n, n).
    """
    try:
        Li = lower_inverse(np.linalg.cholesky(S))
    except np.linalg.LinAlgError:
        K = PHt @ np.linalg.inv(symmetrize(S))
        return (x + np.einsum('...nm,...m->...n', K, nu),
                symmetrize(P - K @ np.swapaxes(PHt, -1, -2)))
    # numpy's matmul takes its fast BLAS path for operands contiguous in their last axis:
    # V^T = L^-1 H P from H P (the transpose of the given P H^T, contiguous when the caller
    # formed H P), V a contiguous copy (with transposed views the products took 1.7-3x longer).
    Vt = Li @ np.swapaxes(PHt, -1, -2)
    V = np.ascontiguousarray(np.swapaxes(Vt, -1, -2))
    P_new = V @ Vt
    np.subtract(P, P_new, out=P_new)
    return x + (V @ (Li @ nu[..., None]))[..., 0], P_new


def information_update(x: NDArray[np.float64], P: NDArray[np.float64],
                       Y: NDArray[np.float64], b: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update in the information form.

    Parameters
    ----------
    x : ndarray, shape (..., n)
        Prior mean.
    P : ndarray, shape (..., n, n)
        Prior covariance, symmetric PSD (it may be singular).
    Y : ndarray, shape (..., n, n)
        The measurements' information H^T R^-1 H, symmetric PSD.
    b : ndarray, shape (..., n)
        H^T R^-1 nu.

    Returns
    -------
    x, P : the posterior mean (..., n) and covariance (..., n, n).
    """
    n = P.shape[-1]
    if x.shape[-1] != n or Y.shape[-2:] != (n, n) or b.shape[-1] != n:
        raise ValueError(f'inconsistent shapes: x {x.shape}, P {P.shape}, Y {Y.shape}, '
                         f'b {b.shape}')
    P_new = symmetrize(np.linalg.solve(np.eye(n) + P @ Y, P))
    return x + np.einsum('...nm,...m->...n', P_new, b), P_new


def forward_substitution(L: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return L^-1 B for lower-triangular L, batched over the leading axes.

    numpy has no batched triangular solve, and ``np.linalg.solve`` pays a general LU per small
    matrix; ``scipy.linalg.solve_triangular`` takes a batch but solves its matrices one by one
    (500 systems of 9 x 9 with 18 right-hand sides: 6.2 ms there, 0.83 ms here, scipy 1.17).
    This loops over the m rows of L instead, each step one vectorised update of the whole
    batch (the batch axis innermost, so every step touches contiguous memory).

    Parameters
    ----------
    L : ndarray, shape (..., m, m)
        Lower triangular with a non-zero diagonal (a Cholesky factor).
    B : ndarray, shape (..., m, k)

    Returns
    -------
    ndarray, shape (..., m, k)
    """
    m = L.shape[-1]
    if L.shape[-2] != m or B.shape[-2] != m:
        raise ValueError(f'inconsistent shapes: L {L.shape}, B {B.shape}')
    batch = np.broadcast_shapes(L.shape[:-2], B.shape[:-2])
    Lt = np.moveaxis(np.broadcast_to(L, batch + L.shape[-2:]).reshape((-1, m, m)), 0, -1)
    Lt = np.ascontiguousarray(Lt)                                     # (m, m, batch)
    X = np.moveaxis(np.broadcast_to(B, batch + B.shape[-2:]).reshape((-1, m, B.shape[-1])),
                    0, -1).copy()                                      # (m, k, batch)
    for i in range(m):
        X[i] /= Lt[i, i]
        if i + 1 < m:
            X[i + 1:] -= Lt[i + 1:, i, None, :] * X[i]
    return np.moveaxis(X, -1, 0).reshape(batch + B.shape[-2:])


def lower_inverse(L: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return L^-1 for lower-triangular L, batched over the leading axes (C-contiguous).

    :func:`forward_substitution` with B = I, skipping the zeros: row i of L^-1 is non-zero only
    in its first i + 1 columns, so each step updates only those (the same arithmetic on them).

    Parameters
    ----------
    L : ndarray, shape (..., m, m)
        Lower triangular with a non-zero diagonal (a Cholesky factor).

    Returns
    -------
    ndarray, shape (..., m, m)
    """
    m = L.shape[-1]
    if L.shape[-2] != m:
        raise ValueError(f'L must be square, got {L.shape}')
    batch = L.shape[:-2]
    Lt = np.ascontiguousarray(np.moveaxis(L.reshape((-1, m, m)), 0, -1))   # (m, m, batch)
    X = np.zeros_like(Lt)
    d = np.arange(m)
    X[d, d] = 1.0
    for i in range(m):
        X[i, :i + 1] /= Lt[i, i]
        if i + 1 < m:
            X[i + 1:, :i + 1] -= Lt[i + 1:, i, None, :] * X[i, :i + 1]
    return np.ascontiguousarray(np.moveaxis(X, -1, 0)).reshape(batch + (m, m))
