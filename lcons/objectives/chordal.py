"""The chordal (energy-shaping) baseline of Sarlette, Sepulchre and Leonard (Automatica 2009), on any matrix group.

Each edge carries the chordal potential ``Phi(g_ij) = 1/2 sum_c d_c |(g_ij - I) e_c|^2``: the
squared Frobenius distance of the embedding, its columns weighted (``d_c``) so that its Hessian
at the identity is the identity. On SO(3) that is ``1/4 |R_i - R_j|_F^2 = 1/2 tr(I - R_ij)``,
whose gradient goes as ``sin(theta)``: ``Kp`` means at the linearisation what it means for the
paper's law, whatever multiple of ``|R_i - R_j|^2`` the source writes (docs/laws.md#chordal). The
torque is the source's: the potential's gradient plus damping, applied as it is (nothing cancels
the gyroscopic term).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..groups.base import Array, MatrixLieGroup
from ..groups.error_function import ErrorFunction
from .gradient import AtRest, GradientLaw, RelativeDamping, Tracking

#: how far the column weights may miss an identity Hessian before the chordal distance is refused
_WEIGHT_TOLERANCE = 1e-12


class ChordalError(ErrorFunction):
    """``Phi(g) = 1/2 sum_c d_c |(g - I) e_c|^2`` on a matrix group, Hessian ``I`` at the identity.

    ``grad_k = <(g - I) D, g E_k>_F`` (``E_k = hat(e_k)``, ``D = diag(d)``) and
    ``hessvec(g, w)_k = <g hat(w) D, g E_k>_F + <(g - I) D, g hat(w) E_k>_F``: the derivatives of
    ``Phi(g exp(s xi))``, in closed form for any group. ValueError when no column weights give the
    identity Hessian (the gains could not be matched). Where it is the group's own error function with
    unit weights (every built-in group: checked on samples), that function's closed forms evaluate it
    (``closed_form=False``: the generic formulas always).
    """

    def __init__(self, group: MatrixLieGroup, closed_form: bool = True):
        self.group = group
        m, d = group.dim, group.matrix_dim
        basis = group.hat(np.eye(m))  # (m, d, d)
        gram = np.einsum("kac,lac->klc", basis, basis).reshape(m * m, d)  # column c's share of <E_k, E_l>
        weights, *_ = np.linalg.lstsq(gram, np.eye(m).reshape(-1), rcond=None)
        miss = np.max(np.abs(gram @ weights - np.eye(m).reshape(-1)))
        if not (miss <= _WEIGHT_TOLERANCE and np.all(weights >= -_WEIGHT_TOLERANCE)):
            raise ValueError(f"the chordal distance cannot be matched to the gains on {group.name}: no column weights "
                             f"make its Hessian at the identity the identity (off by {miss:.3g})")
        self.weights = np.clip(weights, 0.0, None)
        self._basis = basis
        self._own = None  #: the group's own error function, where it is this one
        # on samples (a fixed seed, so the same every run): symmetric, and perhaps the group's own error function
        x = np.random.default_rng(0).normal(size=(16, m))
        x *= min(1.0, 0.9 * group.injectivity_radius / 3.0)
        g = group.exp(x)
        value = self.value(g)
        scale = 1.0 + np.abs(value)
        if np.max(np.abs(self.value(group.inverse(g)) - value) / scale) > 1e-12:
            raise ValueError(f"the chordal distance is not symmetric on {group.name} (Phi(g^-1) != Phi(g)): "
                             "its energy would not decrease")
        self._tau = math.nan
        try:
            own = group.error_function(np.ones(group.parts.rotation_weights or m))
            same = (np.max(np.abs(own.value(g) - value) / scale) <= 1e-12
                    and np.max(np.abs(own.grad(g) - self.grad(g))) <= 1e-12 * np.max(scale))
        except Exception:  # noqa: BLE001 - a group without a comparable error function: tau_L unknown
            same = False
        if same:
            self._tau = float(own.tau_L)  # the same function: the same critical points
            self._own = own if closed_form else None

    def value(self, g: ArrayLike) -> Array:
        if self._own is not None:
            return self._own.value(g)
        D = np.asarray(g, dtype=float) - np.eye(self.group.matrix_dim)
        return 0.5 * np.sum(self.weights * np.sum(D * D, axis=-2), axis=-1)

    def grad(self, g: ArrayLike) -> Array:
        if self._own is not None:
            return self._own.grad(g)
        g = np.asarray(g, dtype=float)
        A = (g - np.eye(self.group.matrix_dim)) * self.weights
        return np.einsum("...ab,...kab->...k", A, g[..., None, :, :] @ self._basis)

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        if self._own is not None:
            return self._own.hessvec(g, w)
        g = np.asarray(g, dtype=float)
        gw = g @ self.group.hat(np.asarray(w, dtype=float))
        A = (g - np.eye(self.group.matrix_dim)) * self.weights
        first = np.einsum("...ab,...kab->...k", gw * self.weights, g[..., None, :, :] @ self._basis)
        return first + np.einsum("...ab,...kab->...k", A, gw[..., None, :, :] @ self._basis)

    @property
    def own(self) -> ErrorFunction | None:
        """The group's own error function, where it is this one and evaluates it (else None)."""
        return self._own

    @property
    def tau_L(self) -> float:
        """The smallest value at a critical point other than the identity: the group's own error
        function's where the two are the same function (on every built-in group, with unit
        weights), else not known (NaN)."""
        return self._tau

    def __repr__(self) -> str:
        return f"ChordalError({self.group!r})"


class _Chordal(GradientLaw):
    """The chordal potential on every edge."""

    law_name = "chordal"
    source = "Sarlette, Sepulchre, Leonard 2009"
    title = "chordal (Sarlette et al. 2009)"

    @classmethod
    def potential(cls, group: MatrixLieGroup, P: ArrayLike | None = None, position_weight: float | None = None):
        cls.refuse_weights(P, position_weight)
        return ChordalError(group)


class ChordalPosition(_Chordal, AtRest):
    """Objective I with the chordal potential (:class:`~lcons.objectives.gradient.AtRest`)."""

    compiled_form = True

    def claim(self) -> str:
        return (f"{self.source}: synchronisation at rest, local on a connected undirected graph"
                + ("; almost global on a tree (docs/laws.md#chordal)" if self.graph_check.tree else ""))


class ChordalVelocity(_Chordal, RelativeDamping):
    """Objective II with the chordal potential (:class:`~lcons.objectives.gradient.RelativeDamping`)."""

    compiled_form = True

    def claim(self) -> str:
        return f"{self.source} (relative damping): synchronised motion, local on a connected undirected graph"


class ChordalTracking(_Chordal, Tracking):
    """Objective III with the chordal potential (:class:`~lcons.objectives.gradient.Tracking`): on
    SO(3) the informed agents' law is Lee, Leok and McClamroch's, ``e_R = grad Phi``."""

    informed_claim = "Lee, Leok, McClamroch 2010: almost global tracking (exponential away from half-turns)"
