"""A group brought by a user: the Heisenberg group H(3), as lcons loads it from a scenario
(``group: {python: "heisenberg:Heisenberg"}``, imported from the scenario's directory).

Elements are ``[[1, a, c], [0, 1, b], [0, 0, 1]]``, algebra coordinates ``(x, y, z)`` with
``hat = [[0, x, z], [0, 0, y], [0, 0, 0]]``. It is nilpotent (``ad_u^2 = 0``), so every series
stops: ``exp = I + X + X^2/2``, ``Ad = I + ad``, ``dexpinv(u, w) = w + 1/2 [u, w]``. Its error
function is ``1/2 sum_k P_k u_k^2`` of ``u = log g`` (symmetric: ``log g^-1 = -log g``), whose
only critical point is the identity (``tau_L = inf``). docs/groups.md walks through it.
"""

import math

import numpy as np

from lcons.error_functions import ErrorFunction
from lcons.groups import MatrixLieGroup


def _ad(u):
    """``ad(u)`` as a matrix: ``[u, w] = (0, 0, u_x w_y - u_y w_x)``."""
    u = np.asarray(u, dtype=float)
    A = np.zeros(u.shape[:-1] + (3, 3))
    A[..., 2, 0] = -u[..., 1]
    A[..., 2, 1] = u[..., 0]
    return A


class Heisenberg(MatrixLieGroup):
    matrix_dim = 3
    dim = 3
    name = "H3"
    injectivity_radius = math.inf  # exp is a global diffeomorphism

    @property
    def component_names(self):
        return ("x", "y", "z")

    def hat(self, xi):
        xi = np.asarray(xi, dtype=float)
        X = np.zeros(xi.shape[:-1] + (3, 3))
        X[..., 0, 1], X[..., 1, 2], X[..., 0, 2] = xi[..., 0], xi[..., 1], xi[..., 2]
        return X

    def vee(self, X):
        X = np.asarray(X, dtype=float)
        return np.stack([X[..., 0, 1], X[..., 1, 2], X[..., 0, 2]], axis=-1)

    def ad(self, xi):
        return _ad(xi)

    def exp(self, xi):
        xi = np.asarray(xi, dtype=float)
        g = self.identity(xi.shape[:-1])
        g[..., 0, 1], g[..., 1, 2] = xi[..., 0], xi[..., 1]
        g[..., 0, 2] = xi[..., 2] + 0.5 * xi[..., 0] * xi[..., 1]
        return g

    def log(self, g):
        g = np.asarray(g, dtype=float)
        a, b, c = g[..., 0, 1], g[..., 1, 2], g[..., 0, 2]
        return np.stack([a, b, c - 0.5 * a * b], axis=-1)

    def inverse(self, g):
        return self.exp(-self.log(g))

    def Ad(self, g):
        return np.eye(3) + _ad(self.log(g))

    def dexpinv(self, u, w):
        u, w = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(w, dtype=float))
        return w + 0.5 * np.einsum("...ij,...j->...i", _ad(u), w)

    def constraint_error(self, g):
        g = np.asarray(g, dtype=float)
        pattern = np.abs(g[..., [1, 2, 2], [0, 0, 1]])  # below the diagonal: zeros
        diagonal = np.abs(np.diagonal(g, axis1=-2, axis2=-1) - 1.0)  # on it: ones
        return np.maximum(pattern.max(axis=-1), diagonal.max(axis=-1))

    def error_function(self, P):
        """What lcons calls for the scenario's ``controller.P`` (3 weights)."""
        return LogSquaredError(self, P)


class LogSquaredError(ErrorFunction):
    """``Psi(g) = 1/2 sum_k P_k u_k^2``, ``u = log g``; ``grad = J_r(u)^-T P u = (I + 1/2 ad_u)^T P u``."""

    def __init__(self, group, P=(1.0, 1.0, 1.0)):
        self.group = group
        self.P = np.asarray(P, dtype=float).reshape(3)

    def value(self, g):
        u = self.group.log(g)
        return 0.5 * np.sum(self.P * u * u, axis=-1)

    def grad(self, g):
        u = self.group.log(g)
        Pu = self.P * u
        return Pu + 0.5 * np.einsum("...ji,...j->...i", _ad(u), Pu)

    def hessvec(self, g, w):
        # d/ds of grad along g exp(s w): u' = (I + 1/2 ad_u) w, and grad is linear in u and ad_u
        u = self.group.log(g)
        du = self.group.dexpinv(u, w)
        return self.P * du + 0.5 * (np.einsum("...ji,...j->...i", _ad(du), self.P * u)
                                    + np.einsum("...ji,...j->...i", _ad(u), self.P * du))

    @property
    def tau_L(self):
        return math.inf  # grad = 0 only at u = 0

    def __repr__(self):
        return f"LogSquaredError(P={self.P.tolist()})"
