"""SO(3), the rotation group: closed-form exp, log, Ad, ad and dexpinv, safe near 0 and pi.

Elements are rotation matrices ``R`` (body to inertial), algebra coordinates angular
velocities ``w`` with ``hat(w) v = w x v``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup

# Below this angle (rad) the coefficient of u x (u x w) in dexpinv is evaluated by its Taylor
# series; at 0.05 the dropped theta^6 term is 1e-13 relative and the closed form's cancellation
# above it costs at most ~1e-12 relative.
_DEXPINV_SERIES_BELOW = 0.05
# Below this sine of the half angle, log uses the series of 2 atan2(s, c) / s (dropped s^4 term).
_LOG_SERIES_BELOW = 1e-6


class SO3Group(MatrixLieGroup):
    """The special orthogonal group SO(3); ``Ad(R) = R`` and ``ad(w) = hat(w)``."""

    matrix_dim = 3
    dim = 3
    name = "SO3"
    #: body axes of the angular velocity
    component_names = ("x", "y", "z")
    injectivity_radius = np.pi

    def hat(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        X = np.zeros(xi.shape[:-1] + (3, 3))
        X[..., 0, 1] = -xi[..., 2]
        X[..., 0, 2] = xi[..., 1]
        X[..., 1, 0] = xi[..., 2]
        X[..., 1, 2] = -xi[..., 0]
        X[..., 2, 0] = -xi[..., 1]
        X[..., 2, 1] = xi[..., 0]
        return X

    def vee(self, X: ArrayLike) -> Array:
        """Coordinates of the skew-symmetric part of ``X`` (so ``vee(A) = vee(skew(A))``)."""
        X = np.asarray(X, dtype=float)
        return 0.5 * np.stack(
            (X[..., 2, 1] - X[..., 1, 2], X[..., 0, 2] - X[..., 2, 0], X[..., 1, 0] - X[..., 0, 1]),
            axis=-1,
        )

    def ad(self, xi: ArrayLike) -> Array:
        return self.hat(xi)

    def inverse(self, g: ArrayLike) -> Array:
        return np.swapaxes(np.asarray(g, dtype=float), -1, -2)

    def exp(self, xi: ArrayLike) -> Array:
        """Rodrigues' formula ``I + sin(t)/t K + (1 - cos t)/t^2 K^2``, ``t = |xi|``.

        Both coefficients are written with ``sinc`` (the second as ``2 sin^2(t/2)/t^2``), which
        is exact at 0 and has no cancellation for small angles.
        """
        xi = np.asarray(xi, dtype=float)
        theta = np.linalg.norm(xi, axis=-1)[..., None, None]
        a = np.sinc(theta / np.pi)
        b = 0.5 * np.sinc(theta / (2.0 * np.pi)) ** 2
        K = self.hat(xi)
        return np.eye(3) + a * K + b * (K @ K)

    def log(self, g: ArrayLike) -> Array:
        """Principal logarithm via the unit quaternion (Shepperd's pivoting) and ``atan2``.

        The quaternion is accurate to round-off for every rotation, and the angle
        ``2 atan2(|q_v|, q_w)`` is well conditioned from 0 up to and including pi, where the
        rotation vector of norm pi is returned with either sign.
        """
        q = quaternion_from_matrix(g)
        qw, qv = q[..., 0], q[..., 1:]
        s = np.linalg.norm(qv, axis=-1)
        small = s < _LOG_SERIES_BELOW
        s_safe = np.where(small, 1.0, s)
        factor = np.where(
            small,
            (2.0 / qw) * (1.0 - s**2 / (3.0 * qw**2)),
            2.0 * np.arctan2(s, qw) / s_safe,
        )
        return factor[..., None] * qv

    def log_norm(self, g: ArrayLike) -> Array:
        """The rotation angle ``atan2(sin t, cos t)``, ``sin t = |vee(R - R^T)| / 2``,
        ``cos t = (tr R - 1) / 2``: each part is accurate where the angle depends on it (the
        sine near 0 and pi, the cosine near pi/2), and it is 20x cheaper than the log."""
        g = np.asarray(g, dtype=float)
        a = g[..., 2, 1] - g[..., 1, 2]
        b = g[..., 0, 2] - g[..., 2, 0]
        c = g[..., 1, 0] - g[..., 0, 1]
        return np.arctan2(0.5 * np.sqrt(a * a + b * b + c * c), 0.5 * (g[..., 0, 0] + g[..., 1, 1] + g[..., 2, 2] - 1.0))

    def Ad(self, g: ArrayLike) -> Array:
        return np.array(g, dtype=float, copy=True)

    def act(self, g: ArrayLike, xi: ArrayLike) -> Array:
        return np.matmul(g, np.asarray(xi, dtype=float)[..., None])[..., 0]

    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        """``w + 1/2 u x w + c(|u|) u x (u x w)``, ``c(t) = (1 - (t/2) cot(t/2)) / t^2`` (SPEC 5)."""
        u = np.asarray(u, dtype=float)
        w = np.asarray(w, dtype=float)
        theta = np.linalg.norm(u, axis=-1)
        small = theta < _DEXPINV_SERIES_BELOW
        t = np.where(small, 1.0, theta)
        t2 = theta**2
        c = np.where(
            small,
            1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0,
            (1.0 - 0.5 * t / np.tan(0.5 * t)) / t**2,
        )
        # u x w and u x (u x w) as products with hat(u): two matmuls instead of six-term crosses
        U = self.hat(u)
        uxw = U @ w[..., None]
        return w + (0.5 * uxw + c[..., None, None] * (U @ uxw))[..., 0]

    def constraint_error(self, g: ArrayLike) -> Array:
        """Frobenius norm of ``R^T R - I``."""
        g = np.asarray(g, dtype=float)
        return np.linalg.norm(np.swapaxes(g, -1, -2) @ g - np.eye(3), axis=(-2, -1))


def quaternion_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``.

    Each of the four classical formulas divides by one quaternion component; the one with the
    largest component (read off the trace and the diagonal) is used, so nothing is divided by a
    small number. Each formula below is that component times ``4 q`` before normalisation.
    """
    R = np.asarray(R, dtype=float)
    d0, d1, d2 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = d0 + d1 + d2
    cand = np.empty(R.shape[:-2] + (4, 4))
    # pivot on w
    cand[..., 0, :] = np.stack(
        (1.0 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]),
        axis=-1,
    )
    # pivot on x, y, z
    cand[..., 1, :] = np.stack(
        (R[..., 2, 1] - R[..., 1, 2], 1.0 + 2 * d0 - tr, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]),
        axis=-1,
    )
    cand[..., 2, :] = np.stack(
        (R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1.0 + 2 * d1 - tr, R[..., 1, 2] + R[..., 2, 1]),
        axis=-1,
    )
    cand[..., 3, :] = np.stack(
        (R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1.0 + 2 * d2 - tr),
        axis=-1,
    )
    pivot = np.argmax(np.stack((tr, d0, d1, d2), axis=-1), axis=-1)
    q = np.take_along_axis(cand, pivot[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


SO3 = SO3Group()
