"""SO(2), planar rotations: the one-dimensional compact group, abelian, in closed form.

An element is ``[[cos t, -sin t], [sin t, cos t]]``; the algebra coordinate is the angle ``t``
(rad; body angular velocity in rad/s). Abelian, so ``Ad = 1``, ``ad = 0`` and
``dexpinv(u, w) = w``; ``log`` is ``atan2``, exact to round-off at every angle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup


class SO2Group(MatrixLieGroup):
    """Planar rotations as ``2 x 2`` orthogonal matrices of determinant 1."""

    matrix_dim = 2
    dim = 1
    name = "SO2"
    injectivity_radius = np.pi

    @property
    def component_names(self) -> tuple[str, ...]:
        return ("theta",)

    def hat(self, xi: ArrayLike) -> Array:
        t = np.asarray(xi, dtype=float)[..., 0]
        X = np.zeros(t.shape + (2, 2))
        X[..., 0, 1] = -t
        X[..., 1, 0] = t
        return X

    def vee(self, X: ArrayLike) -> Array:
        X = np.asarray(X, dtype=float)
        return 0.5 * (X[..., 1, 0] - X[..., 0, 1])[..., None]

    def ad(self, xi: ArrayLike) -> Array:
        return np.zeros(np.shape(xi)[:-1] + (1, 1))

    def exp(self, xi: ArrayLike) -> Array:
        t = np.asarray(xi, dtype=float)[..., 0]
        c, s = np.cos(t), np.sin(t)
        return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)

    def log(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return np.arctan2(g[..., 1, 0], g[..., 0, 0])[..., None]

    def log_norm(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return np.abs(np.arctan2(g[..., 1, 0], g[..., 0, 0]))

    def inverse(self, g: ArrayLike) -> Array:
        return np.swapaxes(np.asarray(g, dtype=float), -1, -2).copy()

    def Ad(self, g: ArrayLike) -> Array:
        return np.ones(np.shape(g)[:-2] + (1, 1))

    def act(self, g: ArrayLike, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        return np.broadcast_to(xi, np.broadcast_shapes(np.shape(g)[:-2], xi.shape[:-1]) + (1,)).copy()

    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        u, w = np.asarray(u, dtype=float), np.asarray(w, dtype=float)
        return np.broadcast_to(w, np.broadcast_shapes(u.shape, w.shape)).copy()

    def constraint_error(self, g: ArrayLike) -> Array:
        """Frobenius norm of ``R^T R - I``."""
        g = np.asarray(g, dtype=float)
        return np.linalg.norm(np.swapaxes(g, -1, -2) @ g - np.eye(2), axis=(-2, -1))

    def __repr__(self) -> str:
        return "SO2"


SO2 = SO2Group()
