"""R^n as the matrix group of translations, so that the generic code runs unchanged on it.

An element is the homogeneous matrix ``[[I, x], [0, 1]]`` of size ``n + 1``; the group is
abelian, so ``Ad = I``, ``ad = 0`` and ``dexpinv(u, w) = w``. Every closed loop of lcons is
linear on it, which is what makes it the closed-form check of the nonlinear code.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .error_function import ErrorFunction, positive_weights
from .parts import GroupParts, RandomSettings
from .vocabulary import Vocabulary


class RnGroup(MatrixLieGroup):
    """The additive group ``R^n`` embedded as translations of ``R^n`` (``(n+1) x (n+1)``)."""

    injectivity_radius = np.inf
    #: positions as the element's coordinates, no rotation
    parts = GroupParts(None, None, 0)

    def __init__(self, n: int):
        if int(n) != n or n < 1:
            raise ValueError(f"R^n needs a positive integer n, got {n!r}")
        self.dim = int(n)
        self.matrix_dim = int(n) + 1
        self.name = f"R{self.dim}"
        self.title = f"R^{self.dim}"

    def __repr__(self) -> str:
        return f"RnGroup({self.dim})"

    @property
    def component_names(self) -> tuple[str, ...]:
        return tuple(f"x{k + 1}" for k in range(self.dim))

    @property
    def vocabulary(self) -> Vocabulary:
        return Vocabulary.dimensionless(self.dim)

    def random_states(self, rng: np.random.Generator, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Positions and velocities uniform in the boxes ``max_position`` and ``max_velocity``."""
        return super().random_states(rng, count, settings)

    def error_function(self, P: ArrayLike | None = None) -> "QuadraticErrorRn":
        return QuadraticErrorRn(self, 1.0 if P is None else P)

    def hat(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        X = np.zeros(xi.shape[:-1] + (self.matrix_dim, self.matrix_dim))
        X[..., :-1, -1] = xi
        return X

    def vee(self, X: ArrayLike) -> Array:
        return np.array(np.asarray(X, dtype=float)[..., :-1, -1], copy=True)

    def ad(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        return np.zeros(xi.shape[:-1] + (self.dim, self.dim))

    def exp(self, xi: ArrayLike) -> Array:
        # hat(xi)^2 = 0, so the series stops after the linear term.
        return np.eye(self.matrix_dim) + self.hat(xi)

    def log(self, g: ArrayLike) -> Array:
        return self.vee(g)

    def inverse(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return self.exp(-self.vee(g))

    def Ad(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return np.broadcast_to(np.eye(self.dim), g.shape[:-2] + (self.dim, self.dim)).copy()

    def act(self, g: ArrayLike, xi: ArrayLike) -> Array:
        return np.array(np.broadcast_to(xi, np.shape(g)[:-2] + (self.dim,)), dtype=float)

    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        return np.array(np.broadcast_to(w, np.broadcast_shapes(np.shape(u), np.shape(w))), dtype=float)

    def coordinate_scale(self, g: ArrayLike) -> Array:
        return np.abs(self.vee(g))

    def constraint_error(self, g: ArrayLike) -> Array:
        """Largest deviation from the ``[[I, x], [0, 1]]`` pattern."""
        g = np.asarray(g, dtype=float)
        dev = g - np.eye(self.matrix_dim)
        dev[..., :-1, -1] = 0.0
        return np.max(np.abs(dev), axis=(-2, -1))


def Rn(n: int) -> RnGroup:
    """The translation group of ``R^n``."""
    return RnGroup(n)


class QuadraticErrorRn(ErrorFunction):
    """``Psi(x) = 1/2 x^T P x`` on ``R^n``, ``P = diag(p) > 0``: ``grad = P x``, ``hessvec = P w``.

    Its only critical point is 0, so ``tau_L = inf`` (every initial condition is certified).
    """

    edge_weights = ("P",)  #: ``P`` may be ``(E, n)``, one row per edge (a union of members)

    def __init__(self, group: RnGroup, P: ArrayLike = 1.0):
        if not isinstance(group, RnGroup):
            raise TypeError(f"QuadraticErrorRn needs an RnGroup, got {group!r}")
        self.group = group
        self.P = positive_weights(P, group.dim, "the R^n quadratic error function")

    def value(self, g: ArrayLike) -> Array:
        x = self.group.log(g)
        return 0.5 * np.sum(self.P * x * x, axis=-1)

    def grad(self, g: ArrayLike) -> Array:
        return self.P * self.group.log(g)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return np.broadcast_to(self.P * np.asarray(w, dtype=float), g.shape[:-2] + (self.group.dim,)).copy()

    @property
    def tau_L(self) -> float:
        return math.inf

    def __repr__(self) -> str:
        return f"QuadraticErrorRn({self.group!r}, P={self.P.tolist()})"
