"""Simple mechanical systems on a Lie group: inertia, Euler–Poincaré dynamics, torque from acceleration.

An agent obeys ``I v' = ad*_v (I v) + u`` with ``ad*_v mu = ad(v)^T mu`` (docs/design.md#mechanics); on
SO(3) that is ``J w' = -w x (J w) + u``. The controllers prescribe ``v'``; the torque that
realises it is ``u = I v' - ad*_v (I v)`` (SO(3): ``J w' + w x J w``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from .groups.base import Array, MatrixLieGroup


def _as_inertia(inertia: ArrayLike, n: int, m: int) -> Array:
    """``(n, m, m)`` from a diagonal ``(m,)``, a matrix ``(m, m)``, or one of either per agent."""
    I = np.asarray(inertia, dtype=float)
    if I.shape == (m,):
        I = np.diag(I)
    if I.shape == (m, m):
        I = np.broadcast_to(I, (n, m, m))
    elif I.shape == (n, m):
        I = I[:, :, None] * np.eye(m)
    if I.shape != (n, m, m):
        raise ValueError(f"inertia must be ({m},), ({m}, {m}), ({n}, {m}) or ({n}, {m}, {m}); got {I.shape}")
    if not np.all(np.isfinite(I)):
        raise ValueError("inertia has non-finite entries")
    asym = np.max(np.abs(I - np.swapaxes(I, -1, -2)), axis=(-2, -1))
    scale = np.max(np.abs(I), axis=(-2, -1))
    bad = np.flatnonzero(asym > 1e-12 * scale)
    if bad.size:
        raise ValueError(f"inertia of agent {bad[0] + 1} is not symmetric")
    eig_min = np.linalg.eigvalsh(I)[:, 0]
    bad = np.flatnonzero(eig_min <= 0)
    if bad.size:
        raise ValueError(f"inertia of agent {bad[0] + 1} is not positive definite (eigenvalue {eig_min[bad[0]]:g})")
    return np.ascontiguousarray(I)


@dataclass(frozen=True)
class Agents:
    """``n`` agents on ``group``: inertia ``I_i`` (SPD, ``m x m``) and Lyapunov weights ``alpha_i``."""

    group: MatrixLieGroup
    inertia: Array  #: (n, m, m), kg m^2 on SO(3)
    alpha: Array  #: (n,)
    inertia_inv: Array  #: (n, m, m)

    @classmethod
    def build(cls, group: MatrixLieGroup, n: int, inertia: ArrayLike, alpha: ArrayLike = 1.0) -> "Agents":
        I = _as_inertia(inertia, n, group.dim)
        a = np.broadcast_to(np.asarray(alpha, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError("alpha must be positive")
        return cls(group=group, inertia=I, alpha=a, inertia_inv=np.linalg.inv(I))

    @property
    def n(self) -> int:
        return int(self.alpha.size)

    def copies(self, count: int) -> "Agents":
        """These agents repeated ``count`` times (agent ``b n + i`` is agent ``i``), for a batch of
        members integrated as one problem (lcons.ensemble); already validated, so not checked again."""
        if count == 1:
            return self
        def tile(x: Array) -> Array:
            return np.ascontiguousarray(np.tile(x, (count,) + (1,) * (x.ndim - 1)))

        return Agents(group=self.group, inertia=tile(self.inertia), alpha=tile(self.alpha), inertia_inv=tile(self.inertia_inv))

    @classmethod
    def union(cls, members: "list[Agents]") -> "Agents":
        """``members``' agents one after the other (member ``b``'s agent ``i`` is agent ``b n + i``), for
        members integrated as one problem (lcons.ensemble); already validated, so not checked again."""
        def stack(name: str) -> Array:
            return np.ascontiguousarray(np.concatenate([getattr(a, name) for a in members]))

        return cls(group=members[0].group, inertia=stack("inertia"), alpha=stack("alpha"), inertia_inv=stack("inertia_inv"))

    @cached_property
    def _diagonal(self) -> tuple[Array, Array] | None:
        """``(diag I, diag I^{-1})`` as ``(n, m)`` when every inertia is diagonal (the usual case)."""
        I = self.inertia
        d = np.diagonal(I, axis1=-2, axis2=-1)
        if np.array_equal(I, d[..., :, None] * np.eye(I.shape[-1])):
            return np.ascontiguousarray(d), 1.0 / d
        return None

    def apply_inertia(self, v: ArrayLike) -> Array:
        """``I_i v_i`` for ``v`` of shape ``(..., n, m)``."""
        if self._diagonal is not None:
            return np.asarray(v, dtype=float) * self._diagonal[0]
        return np.matmul(self.inertia, np.asarray(v, dtype=float)[..., None])[..., 0]

    def apply_inverse(self, mu: ArrayLike) -> Array:
        """``I_i^{-1} mu_i``."""
        if self._diagonal is not None:
            return np.asarray(mu, dtype=float) * self._diagonal[1]
        return np.matmul(self.inertia_inv, np.asarray(mu, dtype=float)[..., None])[..., 0]

    def coadjoint_term(self, v: ArrayLike) -> Array:
        """``ad*_v (I v) = ad(v)^T I v`` (SO(3): ``(J w) x w``)."""
        v = np.asarray(v, dtype=float)
        return np.matmul(self.apply_inertia(v)[..., None, :], self.group.ad(v))[..., 0, :]

    def torque(self, v: ArrayLike, v_dot: ArrayLike) -> Array:
        """The input ``u = I v' - ad*_v (I v)`` that produces acceleration ``v_dot``."""
        return self.apply_inertia(v_dot) - self.coadjoint_term(v)

    def acceleration(self, v: ArrayLike, u: ArrayLike) -> Array:
        """Euler–Poincaré: ``v' = I^{-1} (ad*_v (I v) + u)``."""
        return self.apply_inverse(self.coadjoint_term(v) + np.asarray(u, dtype=float))

    def kinetic_energy(self, v: ArrayLike) -> Array:
        """``1/2 alpha_i v_i . I_i v_i`` per agent, ``(..., n)`` (the weighted term of ``V1``)."""
        v = np.asarray(v, dtype=float)
        return 0.5 * self.alpha * np.sum(v * self.apply_inertia(v), axis=-1)
