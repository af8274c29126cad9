"""What SE(2) and SE(3) share: homogeneous matrices ``[[R, p], [0, 1]]`` with ``R`` of size ``k``,
random poses, and the pose error function (a rotation part plus ``k/2 |p|^2``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .error_function import ErrorFunction, scalar_position_weight
from .parts import RandomSettings, box


def rigid_inverse(g: ArrayLike) -> Array:
    """``[[R^T, -R^T p], [0, 1]]``: exact, unlike a matrix inverse."""
    g = np.asarray(g, dtype=float)
    k = g.shape[-1] - 1
    Rt = np.swapaxes(g[..., :k, :k], -1, -2)
    out = np.zeros_like(g)
    out[..., :k, :k] = Rt
    out[..., :k, k] = -np.einsum("...ij,...j->...i", Rt, g[..., :k, k])
    out[..., k, k] = 1.0
    return out


def rigid_constraint_error(g: ArrayLike) -> Array:
    """Frobenius norm of ``R^T R - I``, or the last row's deviation from ``(0, ..., 0, 1)`` if larger."""
    g = np.asarray(g, dtype=float)
    k = g.shape[-1] - 1
    R = g[..., :k, :k]
    orth = np.linalg.norm(np.swapaxes(R, -1, -2) @ R - np.eye(k), axis=(-2, -1))
    last = np.zeros(k + 1)
    last[k] = 1.0
    return np.maximum(orth, np.max(np.abs(g[..., k, :] - last), axis=-1))


def random_poses(G: MatrixLieGroup, rotations: Array, rng: np.random.Generator, settings: RandomSettings) -> tuple[Array, Array]:
    """Poses of the drawn ``rotations`` ``(count, k, k)``, drawn on from ``rng``: body angular
    velocities uniform per axis in ``max_omega_deg_s``, positions and body linear velocities uniform
    in the boxes ``max_position`` and ``max_velocity`` (in that order)."""
    count, k = rotations.shape[0], rotations.shape[-1]
    omega = np.deg2rad(settings.max_omega_deg_s) * rng.uniform(-1, 1, (count, G.dim - k))
    g = G.identity((count,))
    g[:, :k, :k], g[:, :k, k] = rotations, box(rng, count, k, settings.max_position)
    return g, np.concatenate([box(rng, count, k, settings.max_velocity), omega], axis=-1)


class PoseError(ErrorFunction):
    """A rotation part plus ``k/2 |p|^2`` on SE(k), twists ``(v, omega)``: the position term's
    gradient is ``k R^T p`` and its Hessian along ``w`` is ``k (w_v - omega_w x R^T p)`` (the body
    position turns against the rotation); ``tau_L`` is the rotation part's (``p = 0`` there)."""

    k_dim: int  #: translation components

    def __init__(self, rotation: ErrorFunction, k: ArrayLike, group: MatrixLieGroup | None = None):
        if group is not None:  # a subclass of the group (a user's): the function is on it
            self.group = group
        self.rotation = rotation
        self.P = rotation.P
        self.k = scalar_position_weight(k)

    def _parts(self, g: ArrayLike) -> tuple[Array, Array]:
        g = np.asarray(g, dtype=float)
        k = self.k_dim
        return g[..., :k, :k], g[..., :k, k]

    def _turn(self, w_omega: Array, body_p: Array) -> Array:
        """``omega_w x R^T p`` in the plane or in space."""
        raise NotImplementedError

    def _k_column(self):
        """``k`` against a vector per edge: the number, or ``(E, 1)`` for one weight per edge."""
        return self.k if np.ndim(self.k) == 0 else self.k[:, None]

    def value(self, g: ArrayLike) -> Array:
        R, p = self._parts(g)
        return self.rotation.value(R) + 0.5 * self.k * np.sum(p * p, axis=-1)

    def grad(self, g: ArrayLike) -> Array:
        R, p = self._parts(g)
        body_p = np.einsum("...ji,...j->...i", R, p)  # R^T p
        return np.concatenate([self._k_column() * body_p, self.rotation.grad(R)], axis=-1)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        R, p = self._parts(g)
        w = np.asarray(w, dtype=float)
        k = self.k_dim
        body_p = np.einsum("...ji,...j->...i", R, p)
        top = self._k_column() * (w[..., :k] - self._turn(w[..., k:], body_p))
        return np.concatenate([top, self.rotation.hessvec(R, w[..., k:])], axis=-1)

    def on_edges(self, functions: "list[ErrorFunction]", edges: int) -> "ErrorFunction | None":
        united = super().on_edges(functions, edges)
        if united is not None:
            united.P = united.rotation.P
        return united

    @property
    def tau_L(self) -> float:
        return self.rotation.tau_L

    def __repr__(self) -> str:
        k = f"{self.k:g}" if np.ndim(self.k) == 0 else str(self.k.tolist())
        return f"{type(self).__name__}(P={self.P.tolist()}, k={k})"
