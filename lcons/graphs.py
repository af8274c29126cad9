"""Communication graphs as edge lists ``(i, j)``: agent ``i`` receives from ``j`` (``a_ij = 1``).

Agents are ``0 .. n-1``; a directed graph for objective III has the reference as node ``n``.
Undirected graphs store both directions. ``check`` says, as data, what the graph is and which
of the paper's theorems covers it; graphs outside the theorems still run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import networkx as nx
import numpy as np
import scipy.sparse as sp

# Objective number -> theorem of the paper that certifies it, and what that theorem needs.
THEOREMS = {
    1: ("Theorem 1", "an undirected connected tree"),
    2: ("Theorem 2", "an undirected connected tree"),
    3: ("Theorem 3", "a directed out-tree rooted at the reference (in-degree 1)"),
}


@dataclass(frozen=True)
class GraphCheck:
    """What a graph is, for the objective it is used with."""

    n_agents: int
    directed: bool
    connected: bool  #: undirected: connected; directed: every agent reachable from the reference
    tree: bool  #: undirected: a tree on the agents; directed: an out-tree rooted at the reference
    acyclic: bool
    in_degrees: tuple[int, ...]
    theorem: str | None  #: the theorem that covers it, or None
    problems: tuple[str, ...]  #: why no theorem covers it / why it cannot run

    @property
    def runnable(self) -> bool:
        """Whether the closed loop is well defined (connectivity; acyclicity for objective III)."""
        return self.connected and (not self.directed or self.acyclic)


@dataclass(frozen=True)
class CommunicationGraph:
    """Edge list of a communication graph, with the reference as node ``n_agents`` if present."""

    n_agents: int
    receiver: np.ndarray  #: (E,) int, ``i`` of ``a_ij``
    sender: np.ndarray  #: (E,) int, ``j`` of ``a_ij``; ``n_agents`` is the reference
    directed: bool

    def __post_init__(self) -> None:
        n_nodes = self.n_agents + (1 if self.directed else 0)
        for name in ("receiver", "sender"):
            arr = getattr(self, name)
            if arr.ndim != 1 or arr.dtype.kind not in "iu":
                raise ValueError(f"{name} must be a 1-D integer array")
            if arr.size and (arr.min() < 0 or arr.max() >= n_nodes):
                raise ValueError(f"{name} has a node outside 0..{n_nodes - 1}")
        if np.any(self.receiver == self.n_agents):
            raise ValueError("the reference receives from no one")
        if np.any(self.receiver == self.sender):
            raise ValueError("self-loops are not allowed")
        # each edge as one integer, sorted: repeats and missing reverse directions in O(E log E),
        # in numpy (a switching graph builds one graph per segment, thousands of them)
        codes = np.sort(self.receiver.astype(np.int64) * n_nodes + self.sender)
        if codes.size > 1 and np.any(codes[1:] == codes[:-1]):
            raise ValueError("repeated edge")
        if not self.directed:
            reverse = np.sort(self.sender.astype(np.int64) * n_nodes + self.receiver)
            if not np.array_equal(codes, reverse):
                raise ValueError("an undirected graph must hold both directions of every edge")

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def undirected(cls, n_agents: int, edges) -> "CommunicationGraph":
        """From pairs ``{i, j}`` of agents (0-based); both directions are stored."""
        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        r = np.concatenate([e[:, 0], e[:, 1]])
        s = np.concatenate([e[:, 1], e[:, 0]])
        order = np.lexsort((s, r))
        return cls(int(n_agents), r[order], s[order], directed=False)

    @classmethod
    def directed_from_arcs(cls, n_agents: int, arcs) -> "CommunicationGraph":
        """From arcs ``(a, b)``: information flows ``a -> b`` (``b`` receives from ``a``).

        The reference is node ``n_agents``.
        """
        e = np.asarray(arcs, dtype=np.int64).reshape(-1, 2)
        order = np.lexsort((e[:, 0], e[:, 1]))
        return cls(int(n_agents), e[order, 1].copy(), e[order, 0].copy(), directed=True)

    def copies(self, count: int) -> "CommunicationGraph":
        """``count`` disjoint copies of this graph on ``count * n`` agents (copy ``b`` holds agents
        ``b n .. b n + n - 1``), sharing the reference node (``count * n``) when directed.

        What a batch of independent members integrated as one problem runs on (lcons.ensemble):
        its edges are the copies' edge lists one after the other, so per-edge quantities reshape
        to ``(count, E)``; its check is the one copy's, since no theorem couples the copies.
        """
        if count < 1:
            raise ValueError(f"copies needs a positive count, got {count}")
        if count == 1:
            return self
        return CopiedGraph(self, count)

    # -- derived ----------------------------------------------------------------------------
    @property
    def n_edges(self) -> int:
        return int(self.receiver.size)

    @property
    def reference(self) -> int | None:
        return self.n_agents if self.directed else None

    @cached_property
    def degree(self) -> np.ndarray:
        """(In-)degree ``delta_i`` of each agent, (n,)."""
        return np.bincount(self.receiver, minlength=self.n_agents).astype(float)

    @cached_property
    def receiver_sum(self) -> sp.csr_matrix:
        """Sparse ``(n, E)`` matrix summing per-edge quantities into their receivers."""
        E = self.n_edges
        return sp.csr_matrix((np.ones(E), (self.receiver, np.arange(E))), shape=(self.n_agents, E))

    def edges(self) -> np.ndarray:
        """``(E, 2)`` rows ``(i, j)``: ``i`` receives from ``j`` (the trace's ``/graph/edges``)."""
        return np.stack([self.receiver, self.sender], axis=1)

    def to_networkx(self) -> nx.Graph | nx.DiGraph:
        """Undirected ``Graph`` on the agents, or a ``DiGraph`` with arcs sender -> receiver."""
        G = nx.DiGraph() if self.directed else nx.Graph()
        G.add_nodes_from(range(self.n_agents + (1 if self.directed else 0)))
        G.add_edges_from(zip(self.sender.tolist(), self.receiver.tolist()))
        return G

    def check(self, objective: int) -> GraphCheck:
        """Connectivity, tree structure, in-degrees and the covering theorem, for ``objective``.

        Memoised: building a scenario and constructing its law both ask, and on 10^5 agents
        the networkx checks take about a second.
        """
        cache = self.__dict__.setdefault("_checks", {})
        if objective not in cache:
            cache[objective] = self._check(objective)
        return cache[objective]

    def _check(self, objective: int) -> GraphCheck:
        G = self.to_networkx()
        problems: list[str] = []
        if self.directed:
            r = self.n_agents
            connected = len(nx.descendants(G, r)) == self.n_agents
            acyclic = nx.is_directed_acyclic_graph(G)
            tree = connected and nx.is_arborescence(G)
            if not connected:
                problems.append("not every agent is reachable from the reference")
            if not acyclic:
                problems.append("the graph has a directed cycle")
        else:
            connected = self.n_agents == 1 or nx.is_connected(G)
            acyclic = nx.is_forest(G)
            tree = connected and acyclic
            if not connected:
                problems.append("the graph is not connected")
        want_directed = objective == 3
        name, needs = THEOREMS[objective]
        if self.directed != want_directed:
            problems.append(f"objective {objective} needs {'a directed' if want_directed else 'an undirected'} graph")
        elif not tree:
            problems.append(f"{name} needs {needs}")
        in_degrees = tuple(int(d) for d in self.degree)
        return GraphCheck(
            n_agents=self.n_agents,
            directed=self.directed,
            connected=connected,
            tree=tree,
            acyclic=acyclic,
            in_degrees=in_degrees,
            theorem=None if problems else name,
            problems=tuple(problems),
        )

    @cached_property
    def generations(self) -> list[np.ndarray]:
        """Agents in topological generations from the reference (directed graphs; cycles raise)."""
        if not self.directed:
            raise ValueError("generations are defined for directed graphs only")
        G = self.to_networkx()
        if not nx.is_directed_acyclic_graph(G):
            raise ValueError("the directed graph has a cycle: no agent order can close the loop")
        gens = [np.array(sorted(g), dtype=np.int64) for g in nx.topological_generations(G)]
        agents = [g[g != self.n_agents] for g in gens]
        return [g for g in agents if g.size]


# -- builders (0-based agents) ------------------------------------------------------------------


def _oriented(n: int, tree_edges, root: int) -> CommunicationGraph:
    """A directed out-tree: the reference feeds ``root``, arcs point away from it."""
    T = nx.Graph()
    T.add_nodes_from(range(n))
    T.add_edges_from(tree_edges)
    arcs = [(n, root)] + list(nx.bfs_edges(T, root))
    return CommunicationGraph.directed_from_arcs(n, arcs)


def path(n: int, directed: bool = False) -> CommunicationGraph:
    """``0 - 1 - ... - n-1``; directed: ``r -> 0 -> 1 -> ... -> n-1``."""
    edges = [(i, i + 1) for i in range(n - 1)]
    return _oriented(n, edges, 0) if directed else CommunicationGraph.undirected(n, edges)


def star(n: int, center: int = 0, directed: bool = False) -> CommunicationGraph:
    """Every agent linked to ``center``; directed: ``r -> center -> others``."""
    edges = [(center, i) for i in range(n) if i != center]
    return _oriented(n, edges, center) if directed else CommunicationGraph.undirected(n, edges)


def complete(n: int) -> CommunicationGraph:
    """Every pair linked (undirected; not a tree for n > 2)."""
    return CommunicationGraph.undirected(n, [(i, j) for i in range(n) for j in range(i + 1, n)])


def random_tree(n: int, seed: int, directed: bool = False) -> CommunicationGraph:
    """A uniformly random labelled tree (Prüfer sequence); directed: an out-tree fed at agent 0."""
    rng = np.random.default_rng(seed)
    if n == 1:
        edges: list[tuple[int, int]] = []
    elif n == 2:
        edges = [(0, 1)]
    else:
        T = nx.from_prufer_sequence(rng.integers(0, n, size=n - 2).tolist())
        edges = list(T.edges())
    return _oriented(n, edges, 0) if directed else CommunicationGraph.undirected(n, edges)


class CopiedGraph(CommunicationGraph):
    """``count`` disjoint copies of ``base`` (see :meth:`CommunicationGraph.copies`)."""

    def __init__(self, base: CommunicationGraph, count: int):
        n = base.n_agents
        offsets = (np.arange(count, dtype=np.int64) * n)[:, None]
        receiver = (base.receiver[None, :] + offsets).ravel()
        sender = base.sender[None, :] + offsets
        if base.directed:
            sender[:, base.sender == n] = count * n  # the one reference every copy follows
        # the base graph was validated; the copies cannot add repeated edges or self-loops
        object.__setattr__(self, "n_agents", count * n)
        object.__setattr__(self, "receiver", receiver)
        object.__setattr__(self, "sender", sender.ravel())
        object.__setattr__(self, "directed", base.directed)
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "count", count)

    def _check(self, objective: int) -> GraphCheck:
        # each copy is the base graph: connected, tree and theorem are per copy
        one = self.base.check(objective)
        return dataclasses.replace(one, n_agents=self.n_agents, in_degrees=one.in_degrees * self.count)
