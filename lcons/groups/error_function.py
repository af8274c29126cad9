"""What an error function ``Psi_G`` is: value, left-trivialised gradient, its derivative along a
velocity, and ``tau_L``; each group's own error function lives in the group's file.

``grad(g)`` is defined by ``d/ds Psi(g exp(s xi)) = grad(g) . xi`` and
``hessvec(g, w) = d/ds grad(g exp(s w))`` (docs/design.md#error-functions). Along a pair error
``g_ij = g_j^{-1} g_i`` this gives ``d/dt grad(g_ij) = hessvec(g_ij, w_ij)``, which the
objective II/III controllers need.
"""

from __future__ import annotations

import abc
import copy

import numpy as np
from numpy.typing import ArrayLike

from .base import Array, MatrixLieGroup


def positive_weights(P: ArrayLike, size: int, what: str) -> Array:
    P = np.array(P, dtype=float).reshape(-1)
    if P.size == 1:
        P = np.full(size, float(P[0]))
    if P.shape != (size,) or not np.all(np.isfinite(P)) or np.any(P <= 0):
        raise ValueError(f"{what} needs {size} positive weights, got {P.tolist()}")
    return P


class ErrorFunction(abc.ABC):
    """A proper, non-negative ``Psi_G`` with ``Psi(e) = 0`` and a positive-definite Hessian at ``e``."""

    group: MatrixLieGroup
    #: the names of the weights (attributes) that may be one per edge (:meth:`on_edges`), declared by the
    #: class itself: a subclass (a user's) inherits none, since its formulas may read them as one number
    edge_weights: tuple[str, ...] = ()

    @classmethod
    def weights_per_edge(cls) -> tuple[str, ...]:
        """The weights this very class takes one per edge (its own :attr:`edge_weights`, not inherited)."""
        return cls.__dict__.get("edge_weights", ())

    def on_edges(self, functions: "list[ErrorFunction]", edges: int) -> "ErrorFunction | None":
        """One function for the disjoint union of members' graphs (``ConsensusLaw.union``): member
        ``b``'s weights on the ``b``-th block of ``edges`` edges, each edge's terms computed as its
        member's function computes them; None unless every function is of this very class on this
        group and the class declares :attr:`edge_weights` (then the members run apart)."""
        names = self.weights_per_edge()
        if not names or any(type(f) is not type(self) or f.group != self.group for f in functions):
            return None
        united = copy.copy(self)
        for name in names:
            values = [getattr(f, name) for f in functions]
            if isinstance(values[0], ErrorFunction):  # a part of the function (a pose's rotation)
                part = values[0].on_edges(values, edges)
                if part is None:
                    return None
                setattr(united, name, part)
            else:
                setattr(united, name, np.repeat(np.stack([np.asarray(v, dtype=float) for v in values]), edges, axis=0))
        return united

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


def scalar_position_weight(k) -> float:
    k_arr = np.array(k, dtype=float).reshape(-1)
    if k_arr.size > 1 and not np.all(k_arr == k_arr[0]):
        raise ValueError(f"the position weight must be one number, got {k_arr.tolist()}: an anisotropic weight "
                         "breaks Psi(g^-1) = Psi(g), which the paper's error functions need")
    value = float(k_arr[0])
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"the position weight must be positive, got {value}")
    return value
