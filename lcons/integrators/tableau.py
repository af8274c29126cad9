"""Explicit Butcher tableaux, the only thing that distinguishes one RKMK method from another.

A tableau may carry embedded solutions (for step-size control) and a continuous extension
(dense output). The Dormand–Prince 5(4) weights are written out as fractions; the DOP853
coefficients (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.10) are taken from scipy's
``DOP853`` class, which holds them as data, rather than transcribed by hand (that tableau and
Dormand–Prince's, whose dense output is scipy's too, are built when first looked up: a fixed-step
run does not import scipy.integrate); every tableau is checked against the order conditions and by
measured convergence orders in the tests.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from fractions import Fraction as F
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class DenseOutput:
    """A continuous extension ``u(t_n + s h) = h sum_i b_i(s) k_i``.

    ``kind = "polynomial"``: ``b_i(s) = sum_j P[i, j] s^(j+1)`` (Dormand–Prince 5(4), order 4).
    ``kind = "dop853"``: Hairer's order-7 interpolant, which needs ``extra`` stages (rows of
    ``A_extra``, times ``c_extra``) and the coefficients ``D``.
    """

    kind: str
    order: int
    P: np.ndarray | None = None
    A_extra: np.ndarray | None = None
    c_extra: np.ndarray | None = None
    D: np.ndarray | None = None


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge–Kutta method: ``c``, strictly lower-triangular ``A``, weights ``b``.

    ``embedded`` lists ``(weights, order)`` of the embedded solutions; ``error_kind`` says how
    their differences from ``b`` make one error norm: ``"embedded"`` (one solution, the usual
    RMS) or ``"dop853"`` (Hairer's 5th/3rd-order blend). When the last stage is evaluated at the
    step's end point (last row of ``A`` equals ``b``, ``c = 1``) the method is FSAL: that
    evaluation is the next step's first.
    """

    name: str
    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int
    embedded: tuple[tuple[np.ndarray, int], ...] = ()
    error_kind: str = "embedded"
    dense: DenseOutput | None = None
    aliases: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        s = len(self.b)
        if self.A.shape != (s, s) or self.c.shape != (s,):
            raise ValueError(f"{self.name}: A must be {s}x{s} and c of length {s}")
        if np.any(np.triu(self.A) != 0):
            raise ValueError(f"{self.name}: only explicit methods (strictly lower-triangular A)")
        # Row-sum condition c_i = sum_j a_ij: the stage times must match the stage increments.
        if not np.allclose(self.A.sum(axis=1), self.c, rtol=0, atol=1e-14):
            raise ValueError(f"{self.name}: c is not the row sums of A")
        if abs(self.b.sum() - 1.0) > 1e-14:
            raise ValueError(f"{self.name}: weights b do not sum to 1")
        for w, _ in self.embedded:
            if w.shape != (s,) or abs(w.sum() - 1.0) > 1e-13:
                raise ValueError(f"{self.name}: embedded weights must be {s} numbers summing to 1")
        if self.error_kind not in ("embedded", "dop853"):
            raise ValueError(f"{self.name}: unknown error_kind {self.error_kind!r}")

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def is_embedded(self) -> bool:
        return bool(self.embedded)

    @property
    def error_order(self) -> int:
        """Order ``q`` in the step-size law ``h ~ err^(-1/(q+1))``: the highest embedded order."""
        return max(order for _, order in self.embedded)

    @property
    def fsal(self) -> bool:
        return bool(self.c[-1] == 1.0 and np.array_equal(self.A[-1], self.b) and self.b[-1] == 0.0)

    @property
    def error_vectors(self) -> tuple[np.ndarray, ...]:
        """``b - b_embedded`` for each embedded solution."""
        return tuple(self.b - w for w, _ in self.embedded)

    @cached_property
    def dense_factors(self) -> np.ndarray:
        """The rows :meth:`dense_weights` nests, over the stages (DOP853's extra stages included).

        ``"polynomial"``: row ``j`` is ``P[:, j]``, the weights' ``s^(j+1)`` coefficients.
        ``"dop853"``: Hairer's ``F0 = b``, ``F1 = e_1 - b``, ``F2 = 2 b - (e_1 + e_last)``,
        ``F_{3+r} = D_r``, of ``y = F0 + s(F1 + (1-s)(F2 + s(F3 + (1-s)(...))))`` with each
        ``F`` over the extended stages (``delta = h b . k`` is ``F0``'s combination).
        """
        d, q = self.dense, self.stages
        if d is None:
            raise ValueError(f"{self.name} has no dense output")
        if d.kind == "polynomial":
            return np.ascontiguousarray(np.asarray(d.P, dtype=float).T)
        width = q + len(d.A_extra)
        b = np.zeros(width)
        b[:q] = self.b
        first, last = np.zeros(width), np.zeros(width)
        first[0], last[q - 1] = 1.0, 1.0
        rows = [b, first - b, 2 * b - (last + first)] + [np.asarray(row, dtype=float)[:width] for row in d.D]
        return np.ascontiguousarray(np.stack(rows))

    def dense_weights(self, s) -> np.ndarray:
        """``w(s)`` with ``y(s) - y_n = h sum_i w_i(s) k_i``, ``s`` in ``[0, 1]`` (a number, or an
        array: weights along a new last axis): the nesting of :attr:`dense_factors` by elementwise
        products and sums only, which the compiled loop repeats operation for operation
        (lcons.kernels.loops.dense_weights); many ``s`` at once give each one's numbers exactly."""
        rows = self.dense_factors
        s = np.asarray(s, dtype=float)[..., None]
        if self.dense.kind == "polynomial":  # Horner: s (P0 + s (P1 + s (P2 + ...)))
            w = np.broadcast_to(rows[-1], s.shape[:-1] + rows.shape[1:])
            for row in rows[-2::-1]:
                w = w * s + row
            return w * s
        w = np.zeros(s.shape[:-1] + rows.shape[1:])
        for i, row in enumerate(rows[::-1]):
            w = (w + row) * (s if i % 2 == 0 else 1.0 - s)
        return w


def _floats(xs) -> np.ndarray:
    return np.array([float(x) for x in xs])


def _tableau(name, A, b, c, order, embedded=(), aliases=(), **kwargs):
    """Build a tableau from exact fractions (rows of A may be ragged: the lower triangle)."""
    s = len(b)
    full = np.zeros((s, s))
    for i, row in enumerate(A):
        full[i, : len(row)] = [float(x) for x in row]
    return ButcherTableau(
        name=name,
        A=full,
        b=_floats(b),
        c=_floats(c),
        order=order,
        embedded=tuple((_floats(w), q) for w, q in embedded),
        aliases=tuple(aliases),
        **kwargs,
    )


LIE_EULER = _tableau("lie-euler", [[]], [1], [0], 1, aliases=("euler", "rkmk1"))

HEUN = _tableau("heun", [[], [1]], [F(1, 2), F(1, 2)], [0, 1], 2, aliases=("rkmk2",))

KUTTA3 = _tableau(
    "kutta3",
    [[], [F(1, 2)], [-1, 2]],
    [F(1, 6), F(2, 3), F(1, 6)],
    [0, F(1, 2), 1],
    3,
    aliases=("rkmk3",),
)

RK4 = _tableau(
    "rk4",
    [[], [F(1, 2)], [0, F(1, 2)], [0, 0, 1]],
    [F(1, 6), F(1, 3), F(1, 3), F(1, 6)],
    [0, F(1, 2), F(1, 2), 1],
    4,
    aliases=("rkmk4",),
)


def _dopri5_dense() -> DenseOutput:
    # Dormand–Prince's continuous extension (order 4); scipy's RK45 keeps the same numbers.
    from scipy.integrate import RK45

    return DenseOutput(kind="polynomial", order=4, P=np.array(RK45.P, dtype=float))


def _dopri5(aliases: tuple[str, ...]) -> ButcherTableau:
    """Dormand & Prince (1980), the 5(4) pair with the first-same-as-last property."""
    return _tableau(
        "dopri5",
        [
            [],
            [F(1, 5)],
            [F(3, 40), F(9, 40)],
            [F(44, 45), F(-56, 15), F(32, 9)],
            [F(19372, 6561), F(-25360, 2187), F(64448, 6561), F(-212, 729)],
            [F(9017, 3168), F(-355, 33), F(46732, 5247), F(49, 176), F(-5103, 18656)],
            [F(35, 384), 0, F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84)],
        ],
        [F(35, 384), 0, F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84), 0],
        [0, F(1, 5), F(3, 10), F(4, 5), F(8, 9), 1, 1],
        5,
        embedded=[([F(5179, 57600), 0, F(7571, 16695), F(393, 640), F(-92097, 339200), F(187, 2100), F(1, 40)], 4)],
        dense=_dopri5_dense(),
        aliases=aliases,
    )


def _dop853(aliases: tuple[str, ...]) -> ButcherTableau:
    """DOP853 as a 13-stage FSAL tableau (the 13th stage is the end point) with its 5th- and
    3rd-order embedded solutions and order-7 dense output."""
    from scipy.integrate import DOP853 as S

    s = S.n_stages  # 12
    A = np.zeros((s + 1, s + 1))
    A[:s, :s] = S.A
    A[s, :s] = S.B
    b = np.append(np.asarray(S.B, dtype=float), 0.0)
    c = np.append(np.asarray(S.C, dtype=float), 1.0)
    E5, E3 = np.asarray(S.E5, dtype=float), np.asarray(S.E3, dtype=float)
    dense = DenseOutput(
        kind="dop853",
        order=7,
        A_extra=np.asarray(S.A_EXTRA, dtype=float),
        c_extra=np.asarray(S.C_EXTRA, dtype=float),
        D=np.asarray(S.D, dtype=float),
    )
    return ButcherTableau(
        name="dop853",
        A=A,
        b=b,
        c=c,
        order=8,
        embedded=((b - E5, 5), (b - E3, 3)),
        error_kind="dop853",
        dense=dense,
        aliases=aliases,
    )


class _Methods(Mapping[str, ButcherTableau]):
    """The methods by name (:data:`TABLEAUX`). Those whose numbers come from scipy (Dormand–Prince's
    dense output, DOP853's coefficients) are built when first looked up, with the aliases given
    here: scipy.integrate costs a process ~0.3 s to import, and a fixed-step run never needs it."""

    def __init__(self, ready: tuple[ButcherTableau, ...],
                 later: dict[str, tuple[tuple[str, ...], Callable[[tuple[str, ...]], ButcherTableau]]]):
        self._built = {t.name: t for t in ready}
        self._later = later
        self._aliases = {**{t.name: t.aliases for t in ready}, **{name: a for name, (a, _) in later.items()}}

    def __getitem__(self, name: str) -> ButcherTableau:
        if name not in self._built:
            aliases, build = self._later[name]  # KeyError for an unknown name, as a dict
            self._built.setdefault(name, build(aliases))
        return self._built[name]

    def __contains__(self, name: object) -> bool:  # without building (Mapping's would look it up)
        return name in self._aliases

    def __iter__(self) -> Iterator[str]:
        return iter(self._aliases)

    def __len__(self) -> int:
        return len(self._aliases)

    def aliases(self, name: str) -> tuple[str, ...]:
        """A method's other names, without building it."""
        return self._aliases[name]


TABLEAUX: _Methods = _Methods(
    (LIE_EULER, HEUN, KUTTA3, RK4),
    {"dopri5": (("dp54", "rkmk-dp54"), _dopri5), "dop853": (("rkmk-dop853", "rkmk8"), _dop853)})


def __getattr__(name: str) -> ButcherTableau:
    """``DOPRI5`` and ``DOP853``, built on first use (:class:`_Methods`)."""
    if name in ("DOPRI5", "DOP853"):
        return TABLEAUX[name.lower()]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), "DOPRI5", "DOP853"])


def get_tableau(name: str) -> ButcherTableau:
    """Look a method up by name or alias (``"rk4"``, ``"rkmk4"``, ``"heun"``, ...)."""
    key = name.strip().lower()
    for method in TABLEAUX:
        if key == method or key in TABLEAUX.aliases(method):
            return TABLEAUX[method]
    known = ", ".join(sorted(n for m in TABLEAUX for n in (m, *TABLEAUX.aliases(m))))
    raise KeyError(f"unknown integration method {name!r}; known: {known}")
