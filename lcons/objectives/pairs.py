"""Pair errors along every edge at once, and sums of per-edge terms into the receiving agents.

For edge ``(i, j)`` (``i`` receives from ``j``): ``g_ij = g_j^{-1} g_i``, ``grad_ij = grad(g_ij)``,
the transported neighbour velocity ``Ad(g_i^{-1} g_j) v_j`` and the velocity error
``w_ij = v_i - Ad(g_i^{-1} g_j) v_j``, which is the body velocity of ``g_ij`` (docs/design.md#pair-errors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..error_functions import ErrorFunction
from ..graphs import CommunicationGraph
from ..groups.base import Array


@dataclass(frozen=True)
class PairErrors:
    """Per-edge quantities, each with the edge axis at ``-2`` (``-3`` for elements).

    ``transported`` and ``w`` are None when velocities were not asked for (objective I).
    """

    g_rel: Array  #: (..., E, d, d)   g_ij = g_j^{-1} g_i
    g_back: Array  #: (..., E, d, d)   g_ij^{-1} = g_i^{-1} g_j, whose Ad transports j's vectors to i
    grad: Array  #: (..., E, m)   grad(g_ij)
    transported: Array | None = None  #: (..., E, m)   Ad(g_i^{-1} g_j) v_j
    w: Array | None = None  #: (..., E, m)   w_ij = v_i - Ad(g_i^{-1} g_j) v_j


#: the most edges for which :meth:`EdgeKernel.to_receivers` sums with ``np.add.at`` (2.5 us at 6 edges
#: against scipy.sparse's 5 us, which wins past a few tens: 4.2 against 8.6 us at 64, measured)
ADD_AT_MAX_EDGES = 32


class EdgeKernel:
    """Evaluates pair errors on a graph's edge list and sums them per receiver, in O(E)."""

    def __init__(self, graph: CommunicationGraph, psi: ErrorFunction, members: int = 1):
        self.graph = graph
        #: members side by side (ConsensusLaw.union): each holds the same number of edges, in blocks
        self.members = members
        self.psi = psi
        self.group = psi.group
        self.receiver = graph.receiver
        self.sender = graph.sender
        # Each agent's sum runs over its edges in edge order from zero, however the graph is summed:
        # np.add.at (unbuffered, in index order) for few edges, no sparse matrix to build (0.5 ms a
        # graph: a switching run builds one per topology), else scipy.sparse's CSR product, which
        # sums each row in that order too. So a member of a union sums as its solo run does whatever
        # the union's size. numpy's reduceat, used before for small graphs, associates otherwise, and
        # a union past its edge limit took the sparse product: 47 of 64 star members differed by ulps.
        self._few = graph.n_edges <= ADD_AT_MAX_EDGES

    #: what each receiver sees of its links (lcons.plant.communication.LinkEnds), set by a loop
    #: with delays, sampling or noise for the duration of one evaluation; None: the nodes' own states
    links = None

    def relative(self, g: Array, edges: Array | None = None) -> Array:
        """``g_ij = g_j^{-1} g_i`` per edge (or per edge of ``edges``), ``(..., E, d, d)``."""
        e = slice(None) if edges is None else edges
        if self.links is not None:
            return self.group.between(self.links.g_recv[e], self.links.g_send[e])
        return self.group.between(g[..., self.receiver[e], :, :], g[..., self.sender[e], :, :])

    def pairs(self, g: Array, v: Array | None = None) -> PairErrors:
        """Pair errors for nodes ``g (..., N, d, d)``, ``v (..., N, m)`` (N includes the reference);
        without ``v`` only the position errors."""
        G = self.group
        g_rel = self.relative(g)
        g_back = G.inverse(g_rel)
        grad = self.psi.grad(g_rel)
        if v is None:
            return PairErrors(g_rel=g_rel, g_back=g_back, grad=grad)
        links = self.links
        v_send = v[..., self.sender, :] if links is None else links.v_send
        v_recv = v[..., self.receiver, :] if links is None else links.v_recv
        transported = G.act(g_back, v_send)
        w = v_recv - transported
        return PairErrors(g_rel=g_rel, g_back=g_back, grad=grad, transported=transported, w=w)

    def to_receivers(self, per_edge: Array) -> Array:
        """``sum_j a_ij x_ij`` for per-edge ``x (..., E, k)``: result ``(..., n, k)``."""
        if self._few:  # no edges at all (every link down): zeros
            out = np.zeros(per_edge.shape[:-2] + (self.graph.n_agents, per_edge.shape[-1]))
            np.add.at(out, (Ellipsis, self.receiver, slice(None)), per_edge)
            return out
        x = np.moveaxis(per_edge, -2, 0)
        flat = x.reshape(x.shape[0], -1)
        out = self.graph.receiver_sum @ flat  # built on first use: np.add.at needs none
        return np.moveaxis(out.reshape((self.graph.n_agents,) + x.shape[1:]), 0, -2)

    def transport(self, pairs: PairErrors, a: Array) -> Array:
        """``sum_j a_ij Ad(g_i^{-1} g_j) a_j`` for node vectors ``a (..., N, m)``."""
        return self.to_receivers(self.group.act(pairs.g_back, a[..., self.sender, :]))

    def potential(self, pairs: PairErrors | Array) -> Array:
        """``Psi(g_ij)`` per edge, ``(..., E)``, from the pair errors or the ``g_ij`` alone."""
        return self.psi.value(pairs.g_rel if isinstance(pairs, PairErrors) else pairs)

    def disagreement(self, pairs: PairErrors | Array) -> Array:
        """Largest geodesic distance ``|log(g_j^{-1} g_i)|`` over the edges, ``(...)``; per member,
        ``(..., B)``, for a union of members."""
        distance = self.group.log_norm(pairs.g_rel if isinstance(pairs, PairErrors) else pairs)
        if self.members > 1:
            distance = distance.reshape(distance.shape[:-1] + (self.members, -1))
        # initial=0: a graph with no edges (every link of a switching graph down) disagrees on nothing
        return np.max(distance, axis=-1, initial=0.0)
