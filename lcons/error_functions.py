"""Error functions ``Psi_G``: value, left-trivialised gradient, and its derivative along a velocity.

``grad(g)`` is defined by ``d/ds Psi(g exp(s xi)) = grad(g) . xi`` and
``hessvec(g, w) = d/ds grad(g exp(s w))`` (SPEC section 1). Along a pair error
``g_ij = g_j^{-1} g_i`` this gives ``d/dt grad(g_ij) = hessvec(g_ij, w_ij)``, which the
objective II/III controllers need.
"""

from __future__ import annotations

import abc
import math

import numpy as np
from numpy.typing import ArrayLike

from .groups.base import Array, MatrixLieGroup
from .groups.rn import RnGroup
from .groups.se2 import SE2
from .groups.se3 import SE3
from .groups.so2 import SO2
from .groups.so3 import SO3


def _positive_weights(P: ArrayLike, size: int, what: str) -> Array:
    P = np.array(P, dtype=float).reshape(-1)
    if P.size == 1:
        P = np.full(size, float(P[0]))
    if P.shape != (size,) or not np.all(np.isfinite(P)) or np.any(P <= 0):
        raise ValueError(f"{what} needs {size} positive weights, got {P.tolist()}")
    return P


class ErrorFunction(abc.ABC):
    """A proper, non-negative ``Psi_G`` with ``Psi(e) = 0`` and a positive-definite Hessian at ``e``."""

    group: MatrixLieGroup

    @abc.abstractmethod
    def value(self, g: ArrayLike) -> Array:
        """``Psi(g)``, shape ``(...)``."""

    @abc.abstractmethod
    def grad(self, g: ArrayLike) -> Array:
        """Left-trivialised gradient ``(..., m)``."""

    @abc.abstractmethod
    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        """``d/ds grad(g exp(s w))`` at ``s = 0``, shape ``(..., m)``."""

    @property
    @abc.abstractmethod
    def tau_L(self) -> float:
        """Smallest value of ``Psi`` at a critical point other than ``e`` (``inf`` if none).

        The paper's certified sets ``S^1``-``S^3`` are sublevel sets below it.
        """


_OFF_DIAGONAL = 1.0 - np.eye(3)


class TraceErrorSO3(ErrorFunction):
    """``Psi(R) = 1/2 tr(P (I - R))`` with ``P = diag(p1, p2, p3) > 0`` (paper, Section IV).

    ``grad(R) = vee(skew(P R))``; ``hessvec(R, w) = 1/2 (tr(R^T P) I - R^T P) w``.
    Its critical points are ``I`` and the rotations by pi about the axes ``e_k``, where
    ``Psi`` equals the sum of the weights other than ``p_k``.
    """

    group = SO3

    def __init__(self, P: ArrayLike = (1.0, 1.0, 1.0)):
        self.P = _positive_weights(P, 3, "the SO(3) trace error function")

    def value(self, g: ArrayLike) -> Array:
        # 1 - R_kk cancels near the identity, and an R off SO(3) by round-off e makes it wrong
        # by ~e. For a unit column, 1 - R_kk = sum_{j != k} R_jk^2 / (1 + R_kk): no cancellation,
        # and a normalisation error only enters at second order. Used where R_kk > 0.
        g = np.asarray(g, dtype=float)
        diag = np.diagonal(g, axis1=-2, axis2=-1)
        off = np.sum((g * _OFF_DIAGONAL) ** 2, axis=-2)  # sum over j != k of R_jk^2, per column k
        near = diag > 0.0
        one_minus = np.where(near, off / np.where(near, 1.0 + diag, 1.0), 1.0 - diag)
        return 0.5 * np.sum(self.P * one_minus, axis=-1)

    def grad(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        return SO3.vee(self.P[:, None] * g)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        w = np.asarray(w, dtype=float)
        A = self.P[:, None] * g  # P R
        trace = np.trace(A, axis1=-2, axis2=-1)[..., None]
        # vee(skew(A hat(w))) = 1/2 (tr(A) I - A^T) w, with A = P R
        return 0.5 * (trace * w - np.einsum("...ji,...j->...i", A, w))

    @property
    def tau_L(self) -> float:
        return float(np.sum(self.P) - np.max(self.P))

    def critical_points(self) -> Array:
        """The four critical points ``I, exp(pi e_1), exp(pi e_2), exp(pi e_3)``, ``(4, 3, 3)``."""
        return np.stack([np.eye(3)] + [SO3.exp(np.pi * e) for e in np.eye(3)])

    def __repr__(self) -> str:
        return f"TraceErrorSO3(P={self.P.tolist()})"


class QuadraticErrorRn(ErrorFunction):
    """``Psi(x) = 1/2 x^T P x`` on ``R^n``, ``P = diag(p) > 0``: ``grad = P x``, ``hessvec = P w``.

    Its only critical point is 0, so ``tau_L = inf`` (every initial condition is certified).
    """

    def __init__(self, group: RnGroup, P: ArrayLike = 1.0):
        if not isinstance(group, RnGroup):
            raise TypeError(f"QuadraticErrorRn needs an RnGroup, got {group!r}")
        self.group = group
        self.P = _positive_weights(P, group.dim, "the R^n quadratic error function")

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


class CosineErrorSO2(ErrorFunction):
    """``Psi(R) = p (1 - cos t)`` on SO(2), ``p > 0``: ``grad = p sin t``, ``hessvec = p cos t w``.

    Its critical points are ``t = 0`` and ``t = pi``, where ``Psi = 2 p``: ``tau_L = 2 p``.
    """

    group = SO2

    def __init__(self, P: ArrayLike = 1.0):
        self.P = _positive_weights(P, 1, "the SO(2) cosine error function")

    def value(self, g: ArrayLike) -> Array:
        # 1 - cos t = sin^2 t / (1 + cos t) where cos t > 0: no cancellation near the identity
        g = np.asarray(g, dtype=float)
        c, s = g[..., 0, 0], g[..., 1, 0]
        near = c > 0.0
        return self.P[0] * np.where(near, s * s / np.where(near, 1.0 + c, 1.0), 1.0 - c)

    def grad(self, g: ArrayLike) -> Array:
        return self.P * np.asarray(g, dtype=float)[..., 1, 0][..., None]

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        return self.P * np.asarray(g, dtype=float)[..., 0, 0][..., None] * np.asarray(w, dtype=float)

    @property
    def tau_L(self) -> float:
        return float(2 * self.P[0])

    def __repr__(self) -> str:
        return f"CosineErrorSO2(P={self.P.tolist()})"


def _scalar_position_weight(k) -> float:
    k_arr = np.array(k, dtype=float).reshape(-1)
    if k_arr.size > 1 and not np.all(k_arr == k_arr[0]):
        raise ValueError(f"the position weight must be one number, got {k_arr.tolist()}: an anisotropic weight "
                         "breaks Psi(g^-1) = Psi(g), which the paper's error functions need")
    value = float(k_arr[0])
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"the position weight must be positive, got {value}")
    return value


class _PoseError(ErrorFunction):
    """A rotation part plus ``k/2 |p|^2`` on SE(k), twists ``(v, omega)``: the position term's
    gradient is ``k R^T p`` and its Hessian along ``w`` is ``k (w_v - omega_w x R^T p)`` (the body
    position turns against the rotation); ``tau_L`` is the rotation part's (``p = 0`` there)."""

    k_dim: int  #: translation components

    def __init__(self, rotation: ErrorFunction, k: ArrayLike):
        self.rotation = rotation
        self.P = rotation.P
        self.k = _scalar_position_weight(k)

    def _parts(self, g: ArrayLike) -> tuple[Array, Array]:
        g = np.asarray(g, dtype=float)
        k = self.k_dim
        return g[..., :k, :k], g[..., :k, k]

    def _turn(self, w_omega: Array, body_p: Array) -> Array:
        """``omega_w x R^T p`` in the plane or in space."""
        raise NotImplementedError

    def value(self, g: ArrayLike) -> Array:
        R, p = self._parts(g)
        return self.rotation.value(R) + 0.5 * self.k * np.sum(p * p, axis=-1)

    def grad(self, g: ArrayLike) -> Array:
        R, p = self._parts(g)
        body_p = np.einsum("...ji,...j->...i", R, p)  # R^T p
        return np.concatenate([self.k * body_p, self.rotation.grad(R)], axis=-1)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        R, p = self._parts(g)
        w = np.asarray(w, dtype=float)
        k = self.k_dim
        body_p = np.einsum("...ji,...j->...i", R, p)
        top = self.k * (w[..., :k] - self._turn(w[..., k:], body_p))
        return np.concatenate([top, self.rotation.hessvec(R, w[..., k:])], axis=-1)

    @property
    def tau_L(self) -> float:
        return self.rotation.tau_L

    def __repr__(self) -> str:
        return f"{type(self).__name__}(P={self.P.tolist()}, k={self.k:g})"


class PoseErrorSE3(_PoseError):
    """``Psi(R, p) = 1/2 tr(P (I - R)) + k/2 |p|^2`` on SE(3), twists ``(v, omega)``.

    ``grad = (k R^T p, vee(skew(P R)))``, ``hessvec(w) = (k (w_v + R^T p x w_omega), 1/2 (tr(P R) I - (P R)^T) w_omega)``.
    Critical points: ``p = 0`` and ``R`` critical for the trace part, so ``tau_L`` is the trace
    part's (the smallest sum of two weights). ``k`` is one number: ``Psi(g^-1) = Psi(g)`` needs it.
    """

    group = SE3
    k_dim = 3

    def __init__(self, P: ArrayLike = (1.0, 1.0, 1.0), k: ArrayLike = 1.0):
        super().__init__(TraceErrorSO3(P), k)

    def _turn(self, w_omega, body_p):
        return np.cross(w_omega, body_p)


class PoseErrorSE2(_PoseError):
    """``Psi(R, p) = q (1 - cos t) + k/2 |p|^2`` on SE(2), twists ``(v_x, v_y, omega)``.

    ``grad = (k R^T p, q sin t)``, ``hessvec(w) = (k (w_v - w_omega J R^T p), q cos t w_omega)``;
    ``tau_L = 2 q`` (the critical point ``p = 0``, ``t = pi``).
    """

    group = SE2
    k_dim = 2

    def __init__(self, P: ArrayLike = 1.0, k: ArrayLike = 1.0):
        super().__init__(CosineErrorSO2(P), k)

    def _turn(self, w_omega, body_p):
        return w_omega * np.stack([-body_p[..., 1], body_p[..., 0]], axis=-1)  # omega J R^T p


def default_error_function(group: MatrixLieGroup, P: ArrayLike | None = None, position_weight: float = 1.0) -> ErrorFunction:
    """The error function lcons uses on ``group``: trace on SO(3), cosine on SO(2), their pose
    versions (``position_weight`` k) on SE(3) and SE(2), quadratic on R^n."""
    if isinstance(group, RnGroup):
        return QuadraticErrorRn(group, 1.0 if P is None else P)
    if group == SO3:
        return TraceErrorSO3((1.0, 1.0, 1.0) if P is None else P)
    if group == SO2:
        return CosineErrorSO2(1.0 if P is None else P)
    if group == SE3:
        return PoseErrorSE3((1.0, 1.0, 1.0) if P is None else P, position_weight)
    if group == SE2:
        return PoseErrorSE2(1.0 if P is None else P, position_weight)
    raise ValueError(f"no error function is known for {group!r}")
