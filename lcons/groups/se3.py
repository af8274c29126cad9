"""SE(3), rigid motions ``[[R, p], [0, 1]]``, with body twists ordered ``(v, omega)``, translation first.

The order of Sophus, manif, jaxlie and pinocchio (pytransform3d and GTSAM put omega first); the
trace's component names spell it out (``vx vy vz wx wy wz``). Closed forms (Barfoot, *State
Estimation for Robotics*, 7.1): ``exp`` has ``R = exp(omega)`` and ``p = J_l(omega) v``; the left
Jacobian is ``[[J_l, Q], [0, J_l]]``, with Barfoot's ``Q(v, omega)``, and
``dexpinv(u, w) = J_r(u)^-1 w = J_l(-u)^-1 w`` follows from it. Every coefficient that cancels
near ``th = |omega| = 0`` is a Taylor series below ``th = 1.5`` (to ``th^22``: truncation below
1e-20); the series' coefficients are computed exactly at import, not typed in.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .parts import GroupParts, RandomSettings
from .rigid import PoseError, random_poses, rigid_constraint_error, rigid_inverse
from .so3 import SO3, TraceErrorSO3, random_rotations
from .vocabulary import Vocabulary

#: below this rotation angle the cancelling coefficients are their series
_SERIES_BELOW = 1.5
_TERMS = 12


def _series(offset: int, weight=lambda k: 1) -> np.ndarray:
    """Coefficients of ``sum_k (-1)^k weight(k) th^(2k) / (2k + offset)!``, k = 0.._TERMS-1,
    highest first (for Horner in th^2)."""
    return np.array([float(Fraction((-1) ** k * weight(k), math.factorial(2 * k + offset))) for k in range(_TERMS)])[::-1]


_B_SERIES = _series(3)  # (th - sin th) / th^3
_C2_SERIES = _series(4)  # (th^2/2 + cos th - 1) / th^4
_C3_SERIES = _series(5, lambda k: k + 1)  # (2 th - 3 sin th + th cos th) / (2 th^5)


def _coefficients(th: Array) -> tuple[Array, Array, Array]:
    """``(th - sin th)/th^3``, ``(th^2/2 + cos th - 1)/th^4`` and ``(2 th - 3 sin th + th cos th)/(2 th^5)``."""
    small = th < _SERIES_BELOW
    t = np.where(small, 1.0, th)
    t2 = th * th
    b = np.where(small, np.polyval(_B_SERIES, t2), (t - np.sin(t)) / t**3)
    c2 = np.where(small, np.polyval(_C2_SERIES, t2), (0.5 * t * t + np.cos(t) - 1.0) / t**4)
    c3 = np.where(small, np.polyval(_C3_SERIES, t2), (2 * t - 3 * np.sin(t) + t * np.cos(t)) / (2 * t**5))
    return b, c2, c3


def _cross(a: Array, b: Array) -> Array:
    """``a x b`` over the last axis (np.cross's moveaxis overhead is most of its cost here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _Q_apply(v: Array, w: Array, x: Array) -> Array:
    """Barfoot's ``Q(v, omega) x`` (eq. 102 of the 2014 paper; 7.86 of the book), with ``V = hat(v)``
    and ``W = hat(omega)`` applied as cross products rather than formed as matrices:
    ``1/2 V x + b (WV + VW + WVW) x + c2 (WWV + VWW - 3 WVW) x + c3 (WVWW + WWVW) x``."""
    th = np.linalg.norm(w, axis=-1)
    b, c2, c3 = (c[..., None] for c in _coefficients(th))
    Vx, Wx = _cross(v, x), _cross(w, x)
    WVx, VWx = _cross(w, Vx), _cross(v, Wx)
    WVWx = _cross(w, VWx)
    WWVx, VWWx = _cross(w, WVx), _cross(v, _cross(w, Wx))
    return (0.5 * Vx + b * (WVx + VWx + WVWx) + c2 * (WWVx + VWWx - 3.0 * WVWx)
            + c3 * (_cross(w, VWWx) + _cross(w, WVWx)))


def _left_jacobian_so3_apply(w: Array, x: Array) -> Array:
    """``J_l(omega) x = x + (1 - cos th)/th^2 omega x x + (th - sin th)/th^3 omega x (omega x x)``."""
    th = np.linalg.norm(w, axis=-1)
    a = (0.5 * np.sinc(th / (2 * np.pi)) ** 2)[..., None]  # (1 - cos th)/th^2 = 2 sin^2(th/2)/th^2
    b = _coefficients(th)[0][..., None]
    wx = _cross(w, x)
    return x + a * wx + b * _cross(w, wx)


class SE3Group(MatrixLieGroup):
    """Rigid motions as ``4 x 4`` homogeneous matrices; twists ``(v, omega)``."""

    matrix_dim = 4
    dim = 6
    name = "SE3"
    title = "SE(3)"
    #: exp is injective for |omega| < pi whatever v, so on the ball of twists of norm < pi
    injectivity_radius = np.pi
    parts = GroupParts("euler_deg", 3, 3)
    vocabulary = Vocabulary.rigid(("x", "y", "z"), ("x", "y", "z"))

    def random_states(self, rng: np.random.Generator, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Rotations as SO(3)'s (by ``distribution``), then velocities and positions as
        :func:`lcons.groups.rigid.random_poses` draws them."""
        R = random_rotations(rng, count, np.deg2rad(settings.max_angle_deg), settings.distribution)
        return random_poses(self, R, rng, settings)

    def error_function(self, P: ArrayLike | None = None, position_weight: float = 1.0) -> "PoseErrorSE3":
        return PoseErrorSE3((1.0, 1.0, 1.0) if P is None else P, position_weight, group=self)

    @property
    def component_names(self) -> tuple[str, ...]:
        return ("vx", "vy", "vz", "wx", "wy", "wz")

    def hat(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        X = np.zeros(xi.shape[:-1] + (4, 4))
        X[..., :3, :3] = SO3.hat(xi[..., 3:])
        X[..., :3, 3] = xi[..., :3]
        return X

    def vee(self, X: ArrayLike) -> Array:
        X = np.asarray(X, dtype=float)
        return np.concatenate([X[..., :3, 3], SO3.vee(X[..., :3, :3])], axis=-1)

    def ad(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        A = np.zeros(xi.shape[:-1] + (6, 6))
        W = SO3.hat(xi[..., 3:])
        A[..., :3, :3] = W
        A[..., 3:, 3:] = W
        A[..., :3, 3:] = SO3.hat(xi[..., :3])
        return A

    def exp(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        g = np.zeros(xi.shape[:-1] + (4, 4))
        g[..., :3, :3] = SO3.exp(xi[..., 3:])
        g[..., :3, 3] = _left_jacobian_so3_apply(xi[..., 3:], xi[..., :3])
        g[..., 3, 3] = 1.0
        return g

    def log(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        w = SO3.log(g[..., :3, :3])
        v = SO3.dexpinv(-w, g[..., :3, 3])  # J_l(omega)^-1 p = J_r(-omega)^-1 p
        return np.concatenate([v, w], axis=-1)

    def inverse(self, g: ArrayLike) -> Array:
        return rigid_inverse(g)

    def Ad(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        R = g[..., :3, :3]
        A = np.zeros(g.shape[:-2] + (6, 6))
        A[..., :3, :3] = R
        A[..., 3:, 3:] = R
        A[..., :3, 3:] = SO3.hat(g[..., :3, 3]) @ R
        return A

    def act(self, g: ArrayLike, xi: ArrayLike) -> Array:
        g, xi = np.asarray(g, dtype=float), np.asarray(xi, dtype=float)
        R, p = g[..., :3, :3], g[..., :3, 3]
        w = np.einsum("...ij,...j->...i", R, xi[..., 3:])
        v = np.einsum("...ij,...j->...i", R, xi[..., :3]) + _cross(p, w)
        return np.concatenate([v, w], axis=-1)

    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        """``J_r(u)^-1 w = J_l(-u)^-1 w``: with ``A = J_l(-omega)^-1`` (SO(3)'s ``dexpinv(omega, .)``),
        ``J_l(-u)^-1 = [[A, -A Q(-v, -omega) A], [0, A]]``."""
        u, w = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(w, dtype=float))
        v, om = u[..., :3], u[..., 3:]
        rot = SO3.dexpinv(om, w[..., 3:])
        q = _Q_apply(-v, -om, rot)
        return np.concatenate([SO3.dexpinv(om, w[..., :3] - q), rot], axis=-1)

    def constraint_error(self, g: ArrayLike) -> Array:
        """Frobenius norm of ``R^T R - I``, or the last row's deviation from ``(0, ..., 0, 1)`` if larger."""
        return rigid_constraint_error(g)

    def __repr__(self) -> str:
        return "SE3"


SE3 = SE3Group()


class PoseErrorSE3(PoseError):
    """``Psi(R, p) = 1/2 tr(P (I - R)) + k/2 |p|^2`` on SE(3), twists ``(v, omega)``.

    ``grad = (k R^T p, vee(skew(P R)))``, ``hessvec(w) = (k (w_v + R^T p x w_omega), 1/2 (tr(P R) I - (P R)^T) w_omega)``.
    Critical points: ``p = 0`` and ``R`` critical for the trace part, so ``tau_L`` is the trace
    part's (the smallest sum of two weights). ``k`` is one number: ``Psi(g^-1) = Psi(g)`` needs it.
    """

    group = SE3
    k_dim = 3
    edge_weights = ("rotation", "k")  #: one rotation weight and position weight per edge (a union of members)

    def __init__(self, P: ArrayLike = (1.0, 1.0, 1.0), k: ArrayLike = 1.0, group: SE3Group | None = None):
        super().__init__(TraceErrorSO3(P), k, group)

    def _turn(self, w_omega, body_p):
        return np.cross(w_omega, body_p)
