"""The Laplacian pseudo-inverse ``y = L^+ x`` on a graph, per connected component, in O(n) on trees.

Each component is grounded at one node; the grounded Laplacian is non-singular and factorised
once (sparse LU). ``L^+ x`` is then: remove each component's mean from ``x`` (project onto the
range of ``L``), solve the grounded system, and remove each component's mean from the result
(the minimum-norm solution is orthogonal to the null space of constants).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from ..graphs import CommunicationGraph
from ..groups.base import Array


class LaplacianPseudoInverse:
    """``L^+`` for the (undirected) graph's Laplacian ``L = diag(delta) - A``, applied node-wise."""

    def __init__(self, graph: CommunicationGraph):
        if graph.directed:
            raise ValueError("the Laplacian pseudo-inverse is for undirected graphs")
        n = graph.n_agents
        A = sp.csr_matrix((np.ones(graph.n_edges), (graph.receiver, graph.sender)), shape=(n, n))
        L = (sp.diags(graph.degree) - A).tocsc()
        self.n = n
        self.n_components, self.labels = csgraph.connected_components(A, directed=False)
        #: nodes per connected component
        self.sizes = np.bincount(self.labels, minlength=self.n_components).astype(float)
        # (k, n) averaging operator over components
        self._mean = sp.csr_matrix((1.0 / self.sizes[self.labels], (self.labels, np.arange(n))), shape=(self.n_components, n))
        self._spread = sp.csr_matrix((np.ones(n), (np.arange(n), self.labels)), shape=(n, self.n_components))
        keep = np.ones(n, dtype=bool)  # one node per component is grounded (dropped)
        _, first = np.unique(self.labels, return_index=True)
        keep[first] = False
        #: the nodes of the grounded system, and its sparse LU (None when nothing is kept);
        #: public because the compiled kernels reuse the factorisation (lcons.kernels.law)
        self.kept = np.flatnonzero(keep)
        self.lu = spla.splu(L[self.kept][:, self.kept].tocsc()) if self.kept.size else None

    def center(self, x: Array) -> Array:
        """``x`` minus its mean over each connected component; ``x`` is ``(n, k)``."""
        return x - self._spread @ (self._mean @ x)

    def solve(self, x: Array) -> Array:
        """``L^+ x`` for node vectors ``x (..., n, m)``, every batch entry and component at once."""
        moved = np.moveaxis(np.asarray(x, dtype=float), -2, 0)
        flat = moved.reshape(self.n, -1)
        rhs = self.center(flat)
        y = np.zeros_like(flat)
        if self.lu is not None:
            y[self.kept] = self.lu.solve(np.ascontiguousarray(rhs[self.kept]))
        y = self.center(y)
        return np.moveaxis(y.reshape(moved.shape), 0, -2)
