"""The abstract matrix Lie group every group in lcons implements.

A group object is stateless: it fixes the dimensions and the formulas, and its methods act on
plain numpy arrays with any leading batch axes, ``(..., d, d)`` for elements and ``(..., m)``
for algebra coordinates. Subclasses override the generic fallbacks with closed forms.

A group also describes itself to the rest of lcons (docs/design.md#groups): its named ``parts``
(scenario keys, trace views), its ``vocabulary`` (units and symbols), how it draws
``random_states`` and its default ``error_function``. The base class describes a generic group
in algebra coordinates; a group that names its parts must say how to draw them (checked when
the class is defined).
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .error_function import ErrorFunction
    from .parts import GroupParts, RandomSettings
    from .vocabulary import Vocabulary

Array = NDArray[np.float64]


class MatrixLieGroup(abc.ABC):
    """A matrix Lie group ``G`` of ``d x d`` matrices with an ``m``-dimensional algebra.

    Conventions (docs/design.md#conventions):

    * velocities are left-trivialised (body) velocities: ``g' = g hat(xi)``;
    * ``Ad(g)`` is the ``m x m`` matrix with ``Ad(g) xi = vee(g hat(xi) g^{-1})``;
    * ``ad(xi)`` is the ``m x m`` matrix with ``ad(xi) eta = vee([hat xi, hat eta])``;
    * ``dexpinv(u, w)`` is the ``u'`` for which ``t -> g0 exp(u(t))`` has body velocity ``w``,
      i.e. the inverse of ``dexp_{-u}``; this is what an RKMK stage needs.
    """

    #: matrix size ``d`` of an element
    matrix_dim: int
    #: dimension ``m`` of the Lie algebra
    dim: int
    #: short name used in scenario files and traces
    name: str
    #: how figures and reports write it (``SO(3)``); a group that sets none is written by its name
    title: str = ""
    #: radius of the ball in algebra coordinates on which ``exp`` is injective (``log`` inverts it)
    injectivity_radius: float = np.inf

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        parts = cls.__dict__.get("parts")
        if parts is not None and not parts.generic and cls.random_states is MatrixLieGroup.random_states:
            raise TypeError(f"{cls.__name__} names its parts ({', '.join(parts.keys)}) but not how to draw random "
                            "states of them: define random_states(rng, count, settings)")

    @property
    def component_names(self) -> tuple[str, ...]:
        """Names of the algebra coordinates, in order (the ``component`` coordinate of a trace)."""
        return tuple(f"e{k + 1}" for k in range(self.dim))

    # -- description: what the rest of lcons asks of a group --------------------------------------
    @property
    def parts(self) -> "GroupParts":
        """How scenarios write this group's states and traces show them (lcons.groups.parts); a
        subclass sets a class attribute. Here: algebra coordinates."""
        from .parts import GENERIC

        return GENERIC

    @property
    def vocabulary(self) -> "Vocabulary":
        """Units and symbols of velocities, inputs, distance and energy (lcons.groups.vocabulary).
        Here: none of its own (coordinates in 1)."""
        from .vocabulary import Vocabulary

        return Vocabulary.dimensionless(self.dim)

    def random_states(self, rng: np.random.Generator, count: int, settings: "RandomSettings") -> tuple[Array, Array]:
        """``count`` random ``(g, v)``, ``(count, d, d)`` and ``(count, m)``, drawn from ``rng`` as
        ``settings`` (a scenario's ``random:``) say. Here, for a group in algebra coordinates:
        ``g = exp(x)``, ``x`` and ``v`` uniform in the boxes ``max_position`` and ``max_velocity``."""
        from .parts import box

        x = box(rng, count, self.dim, settings.max_position)
        return self.exp(x), box(rng, count, self.dim, settings.max_velocity)

    def random_states_batch(self, seeds, count: int, settings: "RandomSettings") -> tuple[Array, Array]:
        """:meth:`random_states` of ``default_rng(seed)`` for each seed, stacked ``(len(seeds), count, ...)``
        (a batch of Monte Carlo members; a group may draw them in one pass, with the same numbers)."""
        pairs = [self.random_states(np.random.default_rng(seed), count, settings) for seed in seeds]
        return np.stack([g for g, _ in pairs]), np.stack([v for _, v in pairs])

    def error_function(self, P: ArrayLike | None = None) -> "ErrorFunction":
        """The error function ``Psi_G`` lcons uses on this group, weights ``P`` (the scenario's
        ``controller.P``; None: all 1). Every group must define it."""
        raise NotImplementedError(f"{type(self).__name__} defines no error_function(P)")

    # -- algebra ------------------------------------------------------------------------------
    @abc.abstractmethod
    def hat(self, xi: ArrayLike) -> Array:
        """Algebra coordinates ``(..., m)`` to algebra matrices ``(..., d, d)``."""

    @abc.abstractmethod
    def vee(self, X: ArrayLike) -> Array:
        """Algebra matrices ``(..., d, d)`` to coordinates ``(..., m)`` (inverse of ``hat``)."""

    def ad(self, xi: ArrayLike) -> Array:
        """Matrix ``(..., m, m)`` of ``eta -> [xi, eta]`` (generic: one bracket per basis vector)."""
        xi = np.asarray(xi, dtype=float)
        X = self.hat(xi)[..., None, :, :]
        E = self.hat(np.eye(self.dim))  # (m, d, d), basis of the algebra
        cols = self.vee(X @ E - E @ X)  # (..., m[column], m[row])
        return np.swapaxes(cols, -1, -2)

    # -- group --------------------------------------------------------------------------------
    def identity(self, batch_shape: tuple[int, ...] = ()) -> Array:
        """The identity element, broadcast to ``batch_shape + (d, d)``."""
        eye = np.eye(self.matrix_dim)
        return np.broadcast_to(eye, tuple(batch_shape) + eye.shape).copy()

    def compose(self, g: ArrayLike, h: ArrayLike) -> Array:
        """The product ``g h``."""
        return np.matmul(g, h)

    def inverse(self, g: ArrayLike) -> Array:
        """The inverse ``g^{-1}`` (generic: a matrix inverse; subclasses use their structure)."""
        return np.linalg.inv(g)

    def between(self, g: ArrayLike, h: ArrayLike) -> Array:
        """The relative element ``h^{-1} g`` (the pair error ``g_ij = g_j^{-1} g_i``, docs/design.md#pair-errors)."""
        return self.compose(self.inverse(h), g)

    @abc.abstractmethod
    def exp(self, xi: ArrayLike) -> Array:
        """Exponential map, coordinates ``(..., m)`` to elements ``(..., d, d)``."""

    @abc.abstractmethod
    def log(self, g: ArrayLike) -> Array:
        """Principal logarithm, elements to coordinates with ``|xi| <= injectivity_radius``."""

    def Ad(self, g: ArrayLike) -> Array:
        """Adjoint matrix ``(..., m, m)`` (generic: conjugate each basis vector)."""
        g = np.asarray(g, dtype=float)
        gi = self.inverse(g)[..., None, :, :]
        E = self.hat(np.eye(self.dim))
        cols = self.vee(g[..., None, :, :] @ E @ gi)
        return np.swapaxes(cols, -1, -2)

    @abc.abstractmethod
    def dexpinv(self, u: ArrayLike, w: ArrayLike) -> Array:
        """``u'`` such that ``g0 exp(u)`` moves with body velocity ``w`` (inverse of ``dexp_{-u}``)."""

    # -- metrics ------------------------------------------------------------------------------
    def distance(self, g: ArrayLike, h: ArrayLike) -> Array:
        """Geodesic distance ``|log(h^{-1} g)|`` (radians on SO(3))."""
        return self.log_norm(self.between(g, h))

    def log_norm(self, g: ArrayLike) -> Array:
        """``|log g|``, ``(...)``: the distance of ``g`` from the identity (subclasses: without the log)."""
        return np.linalg.norm(self.log(g), axis=-1)

    @abc.abstractmethod
    def constraint_error(self, g: ArrayLike) -> Array:
        """How far ``g`` is from the group, ``(...)``; round-off level for a faithful integrator."""

    def coordinate_scale(self, g: ArrayLike) -> Array:
        """Magnitude of positions per algebra coordinate, ``(..., m)``, for relative tolerances.

        Generic: 1 (angles on a compact group are relative to one radian); R^n: ``|x|``.
        """
        return np.ones(np.shape(g)[:-2] + (self.dim,))

    # -- helpers ------------------------------------------------------------------------------
    def act(self, g: ArrayLike, xi: ArrayLike) -> Array:
        """``Ad(g) xi`` without forming the matrix where a subclass can do better."""
        return np.matmul(self.Ad(g), np.asarray(xi, dtype=float)[..., None])[..., 0]

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.matrix_dim == other.matrix_dim  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.matrix_dim))
