"""SE(2), planar poses ``[[R, t], [0, 1]]``, with body twists ordered ``(v_x, v_y, omega)``.

Closed forms with ``th = omega``: ``exp`` has ``t = V v``, ``V = a I + b J`` (``J`` the rotation
by 90 deg, ``a = sin th / th``, ``b = (1 - cos th) / th``, both through ``sinc``, exact at 0);
``log`` inverts it with ``V^-1 = alpha I - (th/2) J``, ``alpha = (th/2) cot(th/2)``;
``Ad = [[R, -J t], [0, 1]]``, ``ad(v, w) = [[w J, -J v], [0, 0]]``. ``dexpinv`` is
``f(-ad_u)`` with ``f(z) = z / (e^z - 1)``, in closed form because ``ad_u`` is block triangular
with a rotation generator on its diagonal (docs/decisions.md); its one coefficient that cancels
near 0, ``(alpha - 1) / th``, is a Taylor series below ``|th| = 0.5``.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup
from .parts import GroupParts, RandomSettings
from .rigid import PoseError, random_poses, rigid_constraint_error, rigid_inverse
from .so2 import CosineErrorSO2, random_headings
from .vocabulary import Vocabulary

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _cot_series() -> np.ndarray:
    """Coefficients ``c_k`` of ``(x/2) cot(x/2) - 1 = sum_{k>=1} c_k x^(2k)``, k = 1..8."""
    import math

    B = [Fraction(1)]
    for m in range(1, 17):
        B.append(-sum(math.comb(m + 1, k) * B[k] for k in range(m)) / (m + 1))
    return np.array([float((-1) ** k * B[2 * k] / math.factorial(2 * k)) for k in range(1, 9)])


#: (x/2) cot(x/2) = 1 + sum c_k x^(2k): -1/12, -1/720, -1/30240, ... (Bernoulli numbers B_2k)
_COT = _cot_series()
#: below this |omega| the coefficient (alpha - 1)/omega is its series (truncation ~1e-20 there)
_SERIES_BELOW = 0.5


def _alpha(th: Array) -> Array:
    """``(th/2) cot(th/2)``: ``cos(th/2) / sinc(th / 2 pi)``, exact at 0, finite up to ``|th| < 2 pi``."""
    return np.cos(0.5 * th) / np.sinc(th / (2 * np.pi))


def _alpha_minus_one_over(th: Array) -> Array:
    """``(alpha(th) - 1) / th`` without cancellation near 0."""
    small = np.abs(th) < _SERIES_BELOW
    safe = np.where(small, 1.0, th)
    t2 = th * th
    series = th * np.polyval(_COT[::-1], t2)  # sum c_k th^(2k-1), Horner in th^2
    return np.where(small, series, (_alpha(safe) - 1.0) / safe)


class SE2Group(MatrixLieGroup):
    """Planar rigid motions as ``3 x 3`` homogeneous matrices; twists ``(v_x, v_y, omega)``."""

    matrix_dim = 3
    dim = 3
    name = "SE2"
    title = "SE(2)"
    #: exp is injective on |omega| < pi whatever v, so on the ball of twists of norm < pi
    injectivity_radius = np.pi
    parts = GroupParts("heading_deg", 2, 1)
    vocabulary = Vocabulary.rigid(("x", "y"), ("z",))

    def random_states(self, rng: np.random.Generator, count: int, settings: RandomSettings) -> tuple[Array, Array]:
        """Headings as SO(2)'s, then velocities and positions as :func:`lcons.groups.rigid.random_poses` draws them."""
        return random_poses(self, random_headings(rng, count, settings.max_angle_deg), rng, settings)

    def error_function(self, P: ArrayLike | None = None, position_weight: float = 1.0) -> "PoseErrorSE2":
        return PoseErrorSE2(1.0 if P is None else P, position_weight, group=self)

    @property
    def component_names(self) -> tuple[str, ...]:
        return ("vx", "vy", "omega")

    def hat(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        X = np.zeros(xi.shape[:-1] + (3, 3))
        X[..., 0, 1] = -xi[..., 2]
        X[..., 1, 0] = xi[..., 2]
        X[..., :2, 2] = xi[..., :2]
        return X

    def vee(self, X: ArrayLike) -> Array:
        X = np.asarray(X, dtype=float)
        return np.stack([X[..., 0, 2], X[..., 1, 2], 0.5 * (X[..., 1, 0] - X[..., 0, 1])], axis=-1)

    def ad(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        A = np.zeros(xi.shape[:-1] + (3, 3))
        A[..., 0, 1] = -xi[..., 2]
        A[..., 1, 0] = xi[..., 2]
        A[..., 0, 2] = xi[..., 1]
        A[..., 1, 2] = -xi[..., 0]
        return A

    def exp(self, xi: ArrayLike) -> Array:
        xi = np.asarray(xi, dtype=float)
        th = xi[..., 2]
        c, s = np.cos(th), np.sin(th)
        a = np.sinc(th / np.pi)
        b = 0.5 * th * np.sinc(th / (2 * np.pi)) ** 2  # (1 - cos th) / th = 2 sin^2(th/2) / th
        vx, vy = xi[..., 0], xi[..., 1]
        g = np.zeros(xi.shape[:-1] + (3, 3))
        g[..., 0, 0], g[..., 0, 1], g[..., 1, 0], g[..., 1, 1] = c, -s, s, c
        g[..., 0, 2] = a * vx - b * vy
        g[..., 1, 2] = b * vx + a * vy
        g[..., 2, 2] = 1.0
        return g

    def log(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        th = np.arctan2(g[..., 1, 0], g[..., 0, 0])
        al = _alpha(th)
        tx, ty = g[..., 0, 2], g[..., 1, 2]
        return np.stack([al * tx + 0.5 * th * ty, -0.5 * th * tx + al * ty, th], axis=-1)

    def inverse(self, g: ArrayLike) -> Array:
        return rigid_inverse(g)

    def Ad(self, g: ArrayLike) -> Array:
        g = np.asarray(g, dtype=float)
        A = np.zeros(g.shape[:-2] + (3, 3))
        A[..., :2, :2] = g[..., :2, :2]
        A[..., 0, 2] = g[..., 1, 2]
        A[..., 1, 2] = -g[..., 0, 2]
        A[..., 2, 2] = 1.0
        return A

    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        """``f(-ad_u) w``, ``f(z) = z / (e^z - 1)``: with ``-ad_u = [[M, c], [0, 0]]``,
        ``M = -omega J``, ``c = J v``, it is ``[[f(M), g(M) c], [0, 1]]``, ``g(z) = (f(z) - 1)/z``,
        and on rotation generators ``f(-omega J) = alpha I + (omega/2) J``,
        ``g(-omega J) = -1/2 I + ((alpha - 1)/omega) J``."""
        u, w = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(w, dtype=float))
        th = u[..., 2]
        al, q = _alpha(th), _alpha_minus_one_over(th)
        wv, ww = w[..., :2], w[..., 2]
        Jv = np.stack([-u[..., 1], u[..., 0]], axis=-1)
        Jwv = np.stack([-wv[..., 1], wv[..., 0]], axis=-1)
        JJv = -u[..., :2]
        top = al[..., None] * wv + 0.5 * th[..., None] * Jwv + ww[..., None] * (-0.5 * Jv + q[..., None] * JJv)
        return np.concatenate([top, ww[..., None]], axis=-1)

    def constraint_error(self, g: ArrayLike) -> Array:
        """Frobenius norm of ``R^T R - I``, or the last row's deviation from ``(0, ..., 0, 1)`` if larger."""
        return rigid_constraint_error(g)

    def __repr__(self) -> str:
        return "SE2"


SE2 = SE2Group()


class PoseErrorSE2(PoseError):
    """``Psi(R, p) = q (1 - cos t) + k/2 |p|^2`` on SE(2), twists ``(v_x, v_y, omega)``.

    ``grad = (k R^T p, q sin t)``, ``hessvec(w) = (k (w_v - w_omega J R^T p), q cos t w_omega)``;
    ``tau_L = 2 q`` (the critical point ``p = 0``, ``t = pi``).
    """

    group = SE2
    k_dim = 2
    edge_weights = ("rotation", "k")  #: one rotation weight and position weight per edge (a union of members)

    def __init__(self, P: ArrayLike = 1.0, k: ArrayLike = 1.0, group: SE2Group | None = None):
        super().__init__(CosineErrorSO2(P), k, group)

    def _turn(self, w_omega, body_p):
        return w_omega * np.stack([-body_p[..., 1], body_p[..., 0]], axis=-1)  # omega J R^T p
