"""The geodesic (Riemannian) baseline: each edge's potential is a function of its geodesic length.

``Phi(g) = f(|log g|)``: ``f(theta) = theta^2 / 2`` (the squared Riemannian distance, as in the
intrinsic consensus of Tron, Afsari and Vidal, TAC 2013), or, with ``reshape: {rho_rad}``, the
same out to ``rho`` and a slope tapering to zero at the injectivity radius, so that far
neighbours pull less and the torque is continuous at the cut locus (docs/laws.md#geodesic says
why this shape). Written once for every group: the gradient ``f'(theta)/theta J(x)^T x`` uses the
group's ``dexpinv`` (``J(x) xi = dexpinv(x, xi)``, ``x = log g``), which on SO(n) and R^n is ``x``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..groups.base import Array, MatrixLieGroup
from ..groups.error_function import ErrorFunction
from .gradient import AtRest, GradientLaw, RelativeDamping, Tracking

#: the step of the five-point difference of hessvec (the laws use no Hessian; the harness checks it)
_HESS_STEP = 1e-3


@dataclass(frozen=True)
class Reshaping:
    """``f(theta)`` and its slope ``f'(theta)``: ``theta^2/2`` out to ``rho``; beyond, a slope
    ``rho cos^2(pi/2 (theta - rho) / (R - rho))`` falling to 0 at ``R`` (the injectivity radius),
    so that ``f`` is C^1 and flat at the cut locus. ``rho = inf``: no reshaping."""

    rho: float = math.inf
    radius: float = math.inf

    def __post_init__(self):
        if not (self.rho > 0):
            raise ValueError(f"reshape.rho_rad must be positive, got {self.rho}")
        if math.isfinite(self.rho) and not (self.rho < self.radius):
            raise ValueError(f"reshape.rho_rad must be below the injectivity radius {self.radius:.6g}, got {self.rho}")

    @property
    def active(self) -> bool:
        return math.isfinite(self.rho)

    def _phase(self, theta: Array) -> Array:
        return 0.5 * math.pi * np.clip((theta - self.rho) / (self.radius - self.rho), 0.0, 1.0)

    def slope_over_theta(self, theta: Array) -> Array:
        """``f'(theta) / theta`` (1 inside ``rho``: no division at the identity)."""
        if not self.active:
            return np.ones_like(theta)
        far = theta > self.rho
        out = np.ones_like(theta)
        out[far] = self.rho * np.cos(self._phase(theta[far])) ** 2 / theta[far]
        return out

    def value(self, theta: Array) -> Array:
        """``f(theta)``: the integral of the slope (in closed form: ``cos^2 = (1 + cos 2u) / 2``)."""
        if not self.active:
            return 0.5 * theta**2
        near = 0.5 * np.minimum(theta, self.rho) ** 2
        width = self.radius - self.rho
        u = self._phase(theta)
        return near + self.rho * (u + 0.5 * np.sin(2.0 * u)) * width / math.pi


class GeodesicError(ErrorFunction):
    """``Phi(g) = f(|log g|)`` on any group with a principal log; ``grad = f'/theta J(x)^T x``.

    At the cut locus (``|log g|`` = the injectivity radius) the principal log chooses one of the
    shortest geodesics, as the group's ``log`` defines it, and the unreshaped gradient jumps
    between them (magnitude ``pi`` on SO(3)); reshaped, it is zero there. ``hessvec`` is a
    five-point difference of ``grad`` (no law here uses it). ``tau_L`` is ``f`` at the cut locus,
    the lowest value where the potential is not smooth (it has no other critical point).
    """

    def __init__(self, group: MatrixLieGroup, reshape: Reshaping | None = None):
        self.group = group
        self.shape = reshape or Reshaping(radius=group.injectivity_radius)
        # J(x)^T is a series in ad(x)^T; where every ad is skew (SO(n), R^n) that is -ad(x), and
        # ad(x) x = 0, so J(x)^T x = x exactly: the log itself, without the m dexpinv products
        ad = group.ad(np.eye(group.dim))
        self._skew = bool(np.all(ad == -np.swapaxes(ad, -1, -2)))

    def value(self, g: ArrayLike) -> Array:
        return self.shape.value(self.group.log_norm(g))

    def grad(self, g: ArrayLike) -> Array:
        G = self.group
        x = G.log(g)
        m = G.dim
        if self._skew:
            grad = x
        else:  # J(x)^T x, row k = x . dexpinv(x, e_k)
            J = G.dexpinv(np.broadcast_to(x[..., None, :], x.shape[:-1] + (m, m)), np.eye(m))
            grad = np.einsum("...kj,...j->...k", J, x)
        return self.shape.slope_over_theta(np.linalg.norm(x, axis=-1))[..., None] * grad

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        G, h = self.group, _HESS_STEP
        w = np.asarray(w, dtype=float)

        def grad_at(s):
            return self.grad(G.compose(g, G.exp(s * w)))

        return (8.0 * (grad_at(h) - grad_at(-h)) - (grad_at(2 * h) - grad_at(-2 * h))) / (12.0 * h)

    @property
    def tau_L(self) -> float:
        r = self.group.injectivity_radius
        return float(self.shape.value(np.array([r]))[0]) if math.isfinite(r) else math.inf

    def __repr__(self) -> str:
        rho = f", rho_rad={self.shape.rho}" if self.shape.active else ""
        return f"GeodesicError({self.group!r}{rho})"


class _Geodesic(GradientLaw):
    """The geodesic potential on every edge, reshaped with ``reshape: {rho_rad}``."""

    law_name = "geodesic"
    source = "Tron, Afsari, Vidal 2013"
    title = "geodesic (Tron et al. 2013)"
    option_keys = ("reshape",)

    @classmethod
    def potential(cls, group: MatrixLieGroup, P: ArrayLike | None = None, position_weight: float | None = None):
        cls.refuse_weights(P, position_weight)
        return GeodesicError(group)

    def configure(self, reshape: dict | None = None) -> None:
        if reshape is not None:
            # the taper ends at the cut locus: only where |log g| is bounded by the injectivity radius
            # (rotations alone; with translations, as on SE(n), |log g| mixes metres in and is unbounded)
            if not math.isfinite(self.group.injectivity_radius) or self.group.parts.translation != 0:
                raise ValueError("reshape tapers the pull to zero at the cut locus, where |log g| reaches the "
                                 "injectivity radius; on this group |log g| is not bounded by one (it has "
                                 "translations), so there is nothing to reshape towards")
            self.psi = GeodesicError(self.group, Reshaping(float(reshape["rho_rad"]), self.group.injectivity_radius))
            self.kernel = type(self.kernel)(self.graph, self.psi, self.members)


class GeodesicPosition(_Geodesic, AtRest):
    """Objective I with the geodesic potential (:class:`~lcons.objectives.gradient.AtRest`)."""

    compiled_form = True  # on SO(3)

    def claim(self) -> str:
        return (f"{self.source} (the Riemannian gradient flow, here with inertia and damping): consensus at rest, "
                "local on a connected undirected graph (within a convex ball)")


class GeodesicVelocity(_Geodesic, RelativeDamping):
    """Objective II with the geodesic potential (:class:`~lcons.objectives.gradient.RelativeDamping`)."""

    compiled_form = True  # on SO(3)

    def claim(self) -> str:
        return f"{self.source}, with relative damping: synchronised motion, local on a connected undirected graph"


class GeodesicTracking(_Geodesic, Tracking):
    """Objective III with the geodesic potential (:class:`~lcons.objectives.gradient.Tracking`)."""
