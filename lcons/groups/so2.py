"""SO(2), planar rotations: the one-dimensional compact group, abelian, in closed form.

An element is ``[[cos t, -sin t], [sin t, cos t]]``; the algebra coordinate is the angle ``t``
(rad; body angular velocity in rad/s). Abelian, so ``Ad = 1``, ``ad = 0`` and
``dexpinv(u, w) = w``; ``log`` is ``atan2``, exact to round-off at every angle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .error_function import ErrorFunction, positive_weights
from .parts import GroupParts, RandomSettings
from .vocabulary import Vocabulary


class SO2Group(MatrixLieGroup):
    """Planar rotations as ``2 x 2`` orthogonal matrices of determinant 1."""

    matrix_dim = 2
    dim = 1
    name = "SO2"
    title = "SO(2)"
    injectivity_radius = np.pi
    parts = GroupParts("heading_deg", 0, 1)
    vocabulary = Vocabulary.rotational(1)

    def random_states(self, rng: np.random.Generator, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Headings uniform in ``[-max_angle_deg, max_angle_deg]`` (the Haar measure of SO(2)
        restricted, so both distributions agree here), angular velocities uniform in
        ``[-max_omega_deg_s, max_omega_deg_s]`` (rad/s)."""
        R = random_headings(rng, count, settings.max_angle_deg)
        return R, np.deg2rad(settings.max_omega_deg_s) * rng.uniform(-1, 1, (count, 1))

    def error_function(self, P: ArrayLike | None = None) -> "CosineErrorSO2":
        return CosineErrorSO2(1.0 if P is None else P, group=self)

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


def random_headings(rng: np.random.Generator, count: int, max_angle_deg: float) -> Array:
    """``count`` rotations ``(count, 2, 2)`` by headings uniform in ``[-max_angle_deg, max_angle_deg]``."""
    return SO2.exp(np.deg2rad(max_angle_deg) * rng.uniform(-1, 1, (count, 1)))


class CosineErrorSO2(ErrorFunction):
    """``Psi(R) = p (1 - cos t)`` on SO(2), ``p > 0``: ``grad = p sin t``, ``hessvec = p cos t w``.

    Its critical points are ``t = 0`` and ``t = pi``, where ``Psi = 2 p``: ``tau_L = 2 p``.
    """

    group = SO2
    edge_weights = ("P",)  #: ``P`` may be ``(E, 1)``, one row per edge (a union of members)

    def __init__(self, P: ArrayLike = 1.0, group: SO2Group | None = None):
        self.P = positive_weights(P, 1, "the SO(2) cosine error function")
        if group is not None:  # a subclass of SO2Group (a user's): the function is on it
            self.group = group

    def value(self, g: ArrayLike) -> Array:
        # 1 - cos t = sin^2 t / (1 + cos t) where cos t > 0: no cancellation near the identity
        g = np.asarray(g, dtype=float)
        c, s = g[..., 0, 0], g[..., 1, 0]
        near = c > 0.0
        return self.P[..., 0] * np.where(near, s * s / np.where(near, 1.0 + c, 1.0), 1.0 - c)

    def grad(self, g: ArrayLike) -> Array:
        return self.P * np.asarray(g, dtype=float)[..., 1, 0][..., None]

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        return self.P * np.asarray(g, dtype=float)[..., 0, 0][..., None] * np.asarray(w, dtype=float)

    @property
    def tau_L(self) -> float:
        return float(2 * np.min(self.P[..., 0]))  # per edge: the smallest

    def __repr__(self) -> str:
        return f"CosineErrorSO2(P={self.P.tolist()})"
