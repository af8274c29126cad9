"""SO(3), the rotation group: closed-form exp, log, Ad, ad and dexpinv, safe near 0 and pi.

Elements are rotation matrices ``R`` (body to inertial), algebra coordinates angular
velocities ``w`` with ``hat(w) v = w x v``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .error_function import ErrorFunction, positive_weights
from .parts import DISTRIBUTIONS, GroupParts, RandomSettings
from .vocabulary import Vocabulary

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
    title = "SO(3)"
    #: body axes of the angular velocity
    component_names = ("x", "y", "z")
    injectivity_radius = np.pi
    parts = GroupParts("euler_deg", 0, 3)
    vocabulary = Vocabulary.rotational(3)

    def random_states(self, rng: np.random.Generator, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Rotations by ``settings.distribution`` up to ``max_angle_deg``, body velocities uniform in
        ``[-max_omega_deg_s, max_omega_deg_s]`` per axis (rad/s)."""
        g = random_rotations(rng, count, np.deg2rad(settings.max_angle_deg), settings.distribution)
        return g, np.deg2rad(settings.max_omega_deg_s) * rng.uniform(-1, 1, (count, 3))

    def random_states_batch(self, seeds, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Haar draws of many seeds in one pass (each seed's numbers in :meth:`random_states`' order)."""
        if settings.distribution != "haar":
            return super().random_states_batch(seeds, count, settings)
        seeds = list(seeds)
        max_angle = np.deg2rad(settings.max_angle_deg)
        if not 0 <= max_angle <= np.pi:
            raise ValueError(f"max_angle must be in [0, pi], got {max_angle}")
        B = len(seeds)
        axes, uniforms, omega = np.empty((B, count, 3)), np.empty((B, count)), np.empty((B, count, 3))
        for b, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            axes[b] = rng.normal(size=(count, 3))
            uniforms[b] = rng.uniform(0.0, 1.0, count)
            omega[b] = rng.uniform(-1, 1, (count, 3))
        axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
        angles = _invert_haar_cdf(uniforms * (max_angle - np.sin(max_angle)), max_angle)
        return self.exp(axes * angles[..., None]), np.deg2rad(settings.max_omega_deg_s) * omega

    def error_function(self, P: ArrayLike | None = None) -> "TraceErrorSO3":
        return TraceErrorSO3((1.0, 1.0, 1.0) if P is None else P, group=self)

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
        """``w + 1/2 u x w + c(|u|) u x (u x w)``, ``c(t) = (1 - (t/2) cot(t/2)) / t^2`` (docs/design.md#dexpinv)."""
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


# -- random rotations ----------------------------------------------------------------------------
# Two distributions: ``uniform_angle`` (uniform axis, angle uniform in [0, max_angle]: *not*
# uniform on SO(3), it crowds small rotations) and ``haar`` (the Haar measure restricted to
# rotations of at most max_angle: uniform axis, angle density (1 - cos t) / pi, drawn by
# inverting its CDF (t - sin t) / pi).


def haar_angles(rng: np.random.Generator, count: int, max_angle: float) -> Array:
    """Rotation angles of Haar-distributed rotations conditioned on ``angle <= max_angle`` (rad)."""
    if not 0 <= max_angle <= np.pi:
        raise ValueError(f"max_angle must be in [0, pi], got {max_angle}")
    return _invert_haar_cdf(rng.uniform(0.0, 1.0, count) * (max_angle - np.sin(max_angle)), max_angle)


def _invert_haar_cdf(target: Array, max_angle: float) -> Array:
    """``t`` with ``t - sin t = target``, elementwise, ``t`` in ``[0, max_angle]``."""
    lo, hi = np.zeros(target.shape), np.full(target.shape, float(max_angle))
    for _ in range(60):  # bisection: t - sin t is increasing; 60 halvings of [0, pi] reach 3e-18
        mid = 0.5 * (lo + hi)
        below = mid - np.sin(mid) < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def random_rotations(rng: np.random.Generator, count: int, max_angle: float, distribution: str) -> Array:
    """``count`` rotations ``(count, 3, 3)`` of angle at most ``max_angle`` (rad)."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    if distribution == "haar":
        angles = haar_angles(rng, count, max_angle)
    else:
        angles = max_angle * rng.uniform(0, 1, count)
    return SO3.exp(axes * angles[:, None])


# -- the error function --------------------------------------------------------------------------


_OFF_DIAGONAL = 1.0 - np.eye(3)


class TraceErrorSO3(ErrorFunction):
    """``Psi(R) = 1/2 tr(P (I - R))`` with ``P = diag(p1, p2, p3) > 0`` (paper, Section IV).

    ``grad(R) = vee(skew(P R))``; ``hessvec(R, w) = 1/2 (tr(R^T P) I - R^T P) w``.
    Its critical points are ``I`` and the rotations by pi about the axes ``e_k``, where
    ``Psi`` equals the sum of the weights other than ``p_k``.
    """

    group = SO3
    edge_weights = ("P",)  #: ``P`` may be ``(E, 3)``, one row per edge (a union of members)

    def __init__(self, P: ArrayLike = (1.0, 1.0, 1.0), group: SO3Group | None = None):
        self.P = positive_weights(P, 3, "the SO(3) trace error function")
        if group is not None:  # a subclass of SO3Group (a user's): the function is on it
            self.group = group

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
        return SO3.vee(self.P[..., :, None] * g)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        w = np.asarray(w, dtype=float)
        A = self.P[..., :, None] * g  # P R
        trace = np.trace(A, axis1=-2, axis2=-1)[..., None]
        # vee(skew(A hat(w))) = 1/2 (tr(A) I - A^T) w, with A = P R
        return 0.5 * (trace * w - np.einsum("...ji,...j->...i", A, w))

    @property
    def tau_L(self) -> float:
        return float(np.min(np.sum(self.P, axis=-1) - np.max(self.P, axis=-1)))  # per edge: the smallest

    def critical_points(self) -> Array:
        """The four critical points ``I, exp(pi e_1), exp(pi e_2), exp(pi e_3)``, ``(4, 3, 3)``."""
        return np.stack([np.eye(3)] + [SO3.exp(np.pi * e) for e in np.eye(3)])

    def __repr__(self) -> str:
        return f"TraceErrorSO3(P={self.P.tolist()})"
