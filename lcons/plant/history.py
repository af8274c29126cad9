"""The past of a run on the group, for delayed information: each step's interpolant, looked up per node and time.

A step from ``(t, g, v)`` of size ``h`` is stored as ``g(t + s h) = g exp(sum_i w_i(s) U_i)`` and
``v(t + s h) = v + sum_i w_i(s) V_i``, with basis vectors ``U_i, V_i`` and weights ``w(s)`` common
to the steps: the tableau's dense output for adaptive runs (``U_i = h k_i``), a cubic Hermite in
the algebra chart for fixed steps (docs/design.md#delays). Before the first step the history is
constant, the initial state (what a delayed run assumes its agents had before it began).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..groups.base import Array, MatrixLieGroup
from ..integrators.rkmk import State, weighted_sum


def history_start(state: State) -> State:
    """The state a history starts from (copied: the integrators may reuse their arrays)."""
    return State(np.array(state.g), np.array(state.v), None if state.g_driven is None else np.array(state.g_driven))


def hermite_weights(s) -> Array:
    """``(H10, H01, H11)(s)`` of the cubic Hermite ``u(s) = H10 u'(0) + H01 u(1) + H11 u'(1)`` with ``u(0) = 0``,
    shape ``s.shape + (3,)`` (``(3,)`` for a number)."""
    s = np.asarray(s, dtype=float)[..., None]
    s2 = s * s
    return np.concatenate([s - 2.0 * s2 + s2 * s, 3.0 * s2 - 2.0 * s2 * s, s2 * s - s2], axis=-1)


def _row_weighted_sums(w: Array, basis: Array) -> Array:
    """``sum_i w[q, i] basis[q, i]`` per lookup ``q``, as :func:`~lcons.integrators.rkmk.weighted_sum`
    sums: in the order of ``i`` (accumulated: term after term by definition), elementwise, so a
    lookup's numbers do not depend on the others'."""
    extra = (None,) * (basis.ndim - 2)
    return np.add.accumulate(w[(slice(None), slice(None)) + extra] * basis, axis=1)[:, -1]


class History:
    """Steps kept while a lookup can still reach them (``span`` s behind the latest), in arrays
    (compacted when full, doubled when still full) so that a lookup of ``q`` (node, time) pairs is
    one gather, O(q) whatever the times.

    Nodes ``0..n-1`` are the agents; node ``n`` is the driven element (objective III's reference),
    whose velocity is the known ``driven_velocity(t)``.
    """

    def __init__(self, group: MatrixLieGroup, initial: State, t0: float, span: float,
                 weights: Callable[[Array], Array], driven_velocity: Callable[[float], Array] | None = None):
        self.group, self.t0, self.span, self.weights = group, float(t0), float(span), weights
        self.initial = initial
        self.driven_velocity = driven_velocity
        self.n = initial.g.shape[-3]
        self._size = 0
        self._capacity = 0
        self._t = np.empty(0)
        self._h = np.empty(0)

    def _grow(self, U: Array, V: Array, Ud: Array | None) -> None:
        """Room for more steps: drop the ones no lookup can reach, then double if still full."""
        horizon = self._t[self._size - 1] + self._h[self._size - 1] - self.span if self._size else -np.inf
        # keep one step before the horizon: a lookup exactly at it lands at that step's end
        keep = max(0, int(np.searchsorted(self._t[: self._size] + self._h[: self._size], horizon, side="left")) - 1)
        if keep:
            for name in ("_t", "_h", "_g", "_v", "_U", "_V", "_gd", "_Ud"):
                buf = getattr(self, name, None)
                if buf is not None:
                    buf[: self._size - keep] = buf[keep: self._size]
            self._size -= keep
        if self._size < self._capacity:
            return
        cap = max(16, 2 * self._capacity)

        def grown(buf, shape):
            out = np.empty((cap,) + shape)
            if buf is not None and self._size:
                out[: self._size] = buf[: self._size]
            return out

        self._t, self._h = grown(self._t, ()), grown(self._h, ())
        self._g = grown(getattr(self, "_g", None), self.initial.g.shape)
        self._v = grown(getattr(self, "_v", None), self.initial.v.shape)
        self._U = grown(getattr(self, "_U", None), U.shape)
        self._V = grown(getattr(self, "_V", None), V.shape)
        if Ud is not None:
            self._gd = grown(getattr(self, "_gd", None), self.initial.g_driven.shape)
            self._Ud = grown(getattr(self, "_Ud", None), Ud.shape)
        self._capacity = cap

    def append(self, t: float, h: float, start: State, U: Array, V: Array, Ud: Array | None = None) -> None:
        """One step: its start and basis vectors ``U (r, n, m)``, ``V (r, n, m)``, ``Ud (r, m)`` (driven)."""
        if self._size == self._capacity:
            self._grow(U, V, Ud)
        k = self._size
        self._t[k], self._h[k] = t, h
        self._g[k], self._v[k], self._U[k], self._V[k] = start.g, start.v, U, V
        if Ud is not None:
            self._gd[k], self._Ud[k] = start.g_driven, Ud
        self._size += 1

    @property
    def end(self) -> float:
        """The latest time the history reaches."""
        return self._t[self._size - 1] + self._h[self._size - 1] if self._size else self.t0

    def nodes_at(self, time: float) -> tuple[Array, Array]:
        """Every node's position ``(N, d, d)`` and velocity ``(N, m)`` at one ``time`` (one delay for all links)."""
        G, init = self.group, self.initial
        driven = init.g_driven is not None and self.driven_velocity is not None
        if time <= self.t0 or self._size == 0:
            g, v = init.g, init.v
            if driven:
                g, v = np.concatenate([g, init.g_driven[None]]), np.concatenate([v, self.driven_velocity(self.t0)[None]])
            return g, v
        k = min(int(np.searchsorted(self._t[: self._size], time, side="left")) - 1, self._size - 1)
        s = min(max((time - self._t[k]) / self._h[k], 0.0), 1.0)
        w = self.weights(s)  # one time: the interpolant's scalar path
        U, V = self._U[k], self._V[k]
        g = G.compose(self._g[k], G.exp(weighted_sum(w, U)))  # not a matrix product: rkmk.weighted_sum
        v = self._v[k] + weighted_sum(w, V)
        if driven:
            gd = G.compose(self._gd[k], G.exp(weighted_sum(w, self._Ud[k])))
            g, v = np.concatenate([g, gd[None]]), np.concatenate([v, self.driven_velocity(time)[None]])
        return g, v

    def at(self, times: Array, nodes: Array) -> tuple[Array, Array]:
        """Positions ``(q, d, d)`` and velocities ``(q, m)`` of ``nodes[k]`` at ``times[k]`` (``times <= end``)."""
        times = np.asarray(times, dtype=float)
        nodes = np.asarray(nodes)
        G, init = self.group, self.initial
        q = times.size
        d, m = init.g.shape[-1], init.v.shape[-1]
        g, v = np.empty((q, d, d)), np.empty((q, m))
        driven = nodes == self.n
        agent = ~driven
        # the constant initial history (at t0 itself the initial state; before any step, all there is)
        before = (times <= self.t0) | (self._size == 0)
        # a time at a step's end is looked up in that step (s = 1), which is complete
        k = np.searchsorted(self._t[: self._size], times, side="left") - 1
        inside = ~before
        # past the end only the integrator's starting-step probe looks (the method of steps keeps
        # every stage within one delay of a complete history): it sees the latest state
        k = np.minimum(k, self._size - 1)
        for mask, is_driven in ((agent, False), (driven, True)):
            sel = mask & before
            if np.any(sel):
                if is_driven:
                    g[sel] = init.g_driven
                    v[sel] = self.driven_velocity(self.t0)
                else:
                    g[sel], v[sel] = init.g[nodes[sel]], init.v[nodes[sel]]
            sel = np.flatnonzero(mask & inside)
            if sel.size == 0:
                continue
            ks = k[sel]
            s = np.clip((times[sel] - self._t[ks]) / self._h[ks], 0.0, 1.0)
            distinct, which = np.unique(s, return_inverse=True)  # one delay: one time for every link
            w = self.weights(distinct)[which.reshape(-1)]  # (q, r)
            if is_driven:
                u = _row_weighted_sums(w, self._Ud[ks])
                g[sel] = G.compose(self._gd[ks], G.exp(u))
                v[sel] = np.stack([self.driven_velocity(float(t)) for t in times[sel]])
            else:
                nd = nodes[sel]
                u = _row_weighted_sums(w, self._U[ks, :, nd])
                g[sel] = G.compose(self._g[ks, nd], G.exp(u))
                v[sel] = self._v[ks, nd] + _row_weighted_sums(w, self._V[ks, :, nd])
        return g, v
