"""Explicit Butcher tableaux, the only thing that distinguishes one RKMK method from another."""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction as F

import numpy as np


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge–Kutta method: ``c``, strictly lower-triangular ``A``, weights ``b``.

    ``b_embedded`` (with ``embedded_order``) gives the second solution of an embedded pair,
    whose difference from the main one estimates the local error.
    """

    name: str
    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int
    b_embedded: np.ndarray | None = None
    embedded_order: int | None = None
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
        if (self.b_embedded is None) != (self.embedded_order is None):
            raise ValueError(f"{self.name}: b_embedded and embedded_order go together")

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def is_embedded(self) -> bool:
        return self.b_embedded is not None


def _tableau(name, A, b, c, order, b_embedded=None, embedded_order=None, aliases=()):
    """Build a tableau from exact fractions (rows of A may be ragged: the lower triangle)."""
    s = len(b)
    full = np.zeros((s, s))
    for i, row in enumerate(A):
        full[i, : len(row)] = [float(x) for x in row]
    return ButcherTableau(
        name=name,
        A=full,
        b=np.array([float(x) for x in b]),
        c=np.array([float(x) for x in c]),
        order=order,
        b_embedded=None if b_embedded is None else np.array([float(x) for x in b_embedded]),
        embedded_order=embedded_order,
        aliases=tuple(aliases),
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

# Dormand & Prince (1980), the 5(4) pair with the first-same-as-last property.
DOPRI5 = _tableau(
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
    b_embedded=[F(5179, 57600), 0, F(7571, 16695), F(393, 640), F(-92097, 339200), F(187, 2100), F(1, 40)],
    embedded_order=4,
    aliases=("dp54", "rkmk-dp54"),
)

TABLEAUX: dict[str, ButcherTableau] = {t.name: t for t in (LIE_EULER, HEUN, KUTTA3, RK4, DOPRI5)}


def get_tableau(name: str) -> ButcherTableau:
    """Look a method up by name or alias (``"rk4"``, ``"rkmk4"``, ``"heun"``, ...)."""
    key = name.strip().lower()
    for tableau in TABLEAUX.values():
        if key == tableau.name or key in tableau.aliases:
            return tableau
    known = ", ".join(sorted(n for t in TABLEAUX.values() for n in (t.name, *t.aliases)))
    raise KeyError(f"unknown integration method {name!r}; known: {known}")
