"""The bearing measurement model h(X) of Eq. 2-3 and its Jacobian, as the filters see it.

Convention (Eq. 2 taken literally): agent i measures, for every other agent j,

    z_ij = atan2(b_i - b_j, a_i - a_j) + omega,    x_i = (a_i, b_i),

the angle from the world x axis of the vector that points from j to i (the bearing "from i
towards j" is z_ij + pi). With delta = x_i - x_j and rho^2 = |delta|^2, the gradient is

    g_ij = d z_ij / d x_i = (-delta_y, delta_x) / rho^2,    d z_ij / d x_j = -g_ij,

and z_ji has the same gradients (it is z_ij + pi), so the two bearings of a pair carry
independent noise about the same direction.

Innovations are wrapped to (-pi, pi]. A pair closer than ``min_distance`` (two estimates at
the same place) has no usable direction: its gradient is set to zero and it is reported as
invalid, so the filters skip it instead of dividing by zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.geometry import wrap_angle

#: Estimated pairs closer than this [m] give no bearing update (their direction is undefined).
MIN_DISTANCE = 1e-3

__all__ = ['MIN_DISTANCE', 'bearing_jacobian', 'predicted_bearing', 'wrap_angle']


def predicted_bearing(x_i: ArrayLike, x_j: ArrayLike) -> NDArray[np.float64]:
    """Return h = atan2(b_i - b_j, a_i - a_j) [rad] for positions of shape (..., 2)."""
    delta = np.asarray(x_i, dtype=float) - np.asarray(x_j, dtype=float)
    return np.arctan2(delta[..., 1], delta[..., 0])


def bearing_jacobian(x_i: ArrayLike, x_j: ArrayLike, min_distance: float = MIN_DISTANCE
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Return the predicted bearing, its gradient with respect to x_i, and its validity.

    Parameters
    ----------
    x_i, x_j : array_like, shape (..., 2)
        The estimated positions [m] of the measuring agent i and of the measured agent j.
    min_distance : float
        Pairs closer than this [m] are invalid (zero gradient).

    Returns
    -------
    h : ndarray, shape (...)
        atan2(b_i - b_j, a_i - a_j) [rad].
    g : ndarray, shape (..., 2)
        g_ij = dh/dx_i [rad/m]; dh/dx_j = -g_ij.
    valid : ndarray of bool, shape (...)
        False where |x_i - x_j| < min_distance (there g = 0).
    """
    delta = np.asarray(x_i, dtype=float) - np.asarray(x_j, dtype=float)
    dx, dy = delta[..., 0], delta[..., 1]
    rho2 = dx * dx + dy * dy
    valid = rho2 >= min_distance ** 2
    inv = 1.0 / rho2 if valid.all() else np.where(valid, 1.0 / np.where(valid, rho2, 1.0), 0.0)
    g = np.empty(delta.shape)
    np.multiply(dy, inv, out=g[..., 0])
    np.negative(g[..., 0], out=g[..., 0])
    np.multiply(dx, inv, out=g[..., 1])
    return np.arctan2(dy, dx), g, valid
