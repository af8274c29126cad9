"""Communication graphs as edge lists ``(i, j)``: agent ``i`` receives from ``j`` (``a_ij = 1``).

Agents are ``0 .. n-1``; a directed graph for objective III has the reference as node ``n``.
Undirected graphs store both directions. ``check`` says, as data, what the graph is and which
of the paper's theorems covers it; graphs outside the theorems still run.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import operator
import random
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import networkx as nx
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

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
    #: reference nodes ``n_agents ..`` when directed: one, or a union's members' own (UnionGraph)
    references = 1

    def __post_init__(self) -> None:
        n_nodes = self.n_nodes
        for name in ("receiver", "sender"):
            arr = getattr(self, name)
            if arr.ndim != 1 or arr.dtype.kind not in "iu":
                raise ValueError(f"{name} must be a 1-D integer array")
            if arr.size and (arr.min() < 0 or arr.max() >= n_nodes):
                raise ValueError(f"{name} has a node outside 0..{n_nodes - 1}")
        if np.any(self.receiver >= self.n_agents):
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

    @staticmethod
    def union(graphs: "list[CommunicationGraph]", own_references: bool = False) -> "CommunicationGraph":
        """The disjoint union of graphs of one agent count (member ``b`` holds agents ``b n .. b n + n - 1``
        and the ``b``-th block of edges), sharing the reference node (``B n``) when directed, or with
        ``own_references`` each member following its own (node ``B n + b``): members that differ in
        their graphs or references integrated as one problem (lcons.ensemble)."""
        if len(graphs) == 1:
            return graphs[0]
        return UnionGraph(graphs, own_references)

    # -- derived ----------------------------------------------------------------------------
    @property
    def n_edges(self) -> int:
        return int(self.receiver.size)

    @property
    def reference(self) -> int | None:
        return self.n_agents if self.directed else None

    @property
    def n_nodes(self) -> int:
        """Agents and reference nodes."""
        return self.n_agents + (self.references if self.directed else 0)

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
        G.add_nodes_from(range(self.n_nodes))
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
        agents = [g[g < self.n_agents] for g in gens]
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


# -- graphs the comparisons need (issue #18): not trees, so no theorem of the paper covers them ---
#
# The paper's Theorems 1-3 are for trees; ``check`` decides from the structure, so every graph
# below with a cycle gets ``theorem = None`` and, in ``problems``, "Theorem k needs an undirected
# connected tree" (objectives I, II) or "objective 3 needs a directed graph". They still run.
# The random ones are drawn in O(n + E) and resampled until connected: a disconnected graph cannot
# run (``GraphCheck.runnable``).


def _count(name: str, value, minimum: int) -> int:
    """``value`` as an int ``>= minimum`` (numpy integers too; not bool, not float)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if v < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {v}")
    return v


def _probability(name: str, value) -> float:
    try:
        p = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}") from None
    if not 0.0 <= p <= 1.0:  # NaN too
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return p


def _components(n: int, pairs: np.ndarray) -> np.ndarray:
    """Component label of each agent of the undirected graph ``pairs`` (E, 2), in O(n + E)."""
    A = sp.coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(A, directed=False)[1]


def _is_connected(n: int, pairs: np.ndarray) -> bool:
    return n <= 1 or int(_components(n, pairs).max()) == 0


def _nx_pairs(G: nx.Graph) -> np.ndarray:
    """The edges of a networkx graph on ``0 .. n-1`` as an ``(E, 2)`` int64 array."""
    E = G.number_of_edges()
    return np.fromiter(itertools.chain.from_iterable(G.edges()), dtype=np.int64, count=2 * E).reshape(E, 2)


def _disconnected_draws(pairs: np.ndarray, n: int) -> str:
    """What the last rejected draw looked like: its components and isolated agents."""
    labels = _components(n, pairs)
    isolated = int(np.count_nonzero(np.bincount(pairs.ravel(), minlength=n) == 0))
    return f"the last had {int(labels.max()) + 1} components, {isolated} isolated agents"


def cycle(n: int) -> CommunicationGraph:
    """The ring ``0 - 1 - ... - n-1 - 0`` (undirected, n >= 3, every degree 2, n edges).

    Not a tree: no theorem covers it (``check(1)``: theorem None, "Theorem 1 needs an undirected
    connected tree").
    """
    n = _count("a cycle's n", n, 3)
    i = np.arange(n, dtype=np.int64)
    return CommunicationGraph.undirected(n, np.stack([i, (i + 1) % n], axis=1))


def grid(rows: int, cols: int) -> CommunicationGraph:
    """The ``rows x cols`` 4-neighbour lattice (undirected), agent ``r cols + c`` at row ``r``,
    column ``c`` (row-major), linked to its right and lower neighbours: ``2 rows cols - rows - cols``
    edges, degrees 2 (corners) to 4 (interior).

    A grid with one row or one column is a path, a tree: Theorems 1 and 2 cover it. Any other grid
    has a cycle and no theorem covers it.
    """
    rows, cols = _count("rows", rows, 1), _count("cols", cols, 1)
    k = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    right = np.stack([k[:, :-1].ravel(), k[:, 1:].ravel()], axis=1)
    down = np.stack([k[:-1, :].ravel(), k[1:, :].ravel()], axis=1)
    return CommunicationGraph.undirected(rows * cols, np.concatenate([right, down]))


def _gnp_pairs(n: int, p: float, rng: np.random.Generator) -> np.ndarray:
    """One draw of G(n, p) as ``(E, 2)`` pairs ``(v, w)``, ``w < v``, in O(E) numpy work.

    The pairs are numbered ``m = v (v - 1) / 2 + w`` (``0 .. n(n-1)/2 - 1``) and the gaps between
    successive present pairs are independent geometric(p) variables — Batagelj and Brandes' skipping,
    the algorithm of networkx's ``fast_gnp_random_graph``, vectorised (networkx's Python loop takes
    about 2 s per draw at 10^5 agents, 4 10^5 edges).
    """
    N = n * (n - 1) // 2
    if N == 0 or p == 0.0:
        return np.empty((0, 2), dtype=np.int64)
    if p == 1.0:
        m = np.arange(N, dtype=np.int64)
    else:
        mean = N * p
        chunk = int(mean + 6.0 * math.sqrt(mean) + 16)
        parts, last = [], -1
        while last < N:
            pos = last + np.cumsum(rng.geometric(p, size=chunk))
            parts.append(pos)
            last = int(pos[-1])
        m = np.concatenate(parts)
        m = m[m < N]
    return _pair_of(m)


def _pair_of(m: np.ndarray) -> np.ndarray:
    """Pair number ``m = v (v - 1) / 2 + w`` (``0 <= w < v``) -> rows ``(v, w)``, exact for ``v < 2^31``."""
    v = np.floor((1.0 + np.sqrt(1.0 + 8.0 * m.astype(np.float64))) / 2.0).astype(np.int64)
    v -= v * (v - 1) // 2 > m  # floating-point rounding, at most one either way
    v += (v + 1) * v // 2 <= m
    return np.stack([v, m - v * (v - 1) // 2], axis=1)


def erdos_renyi(n: int, p: float, seed: int, max_tries: int = 100) -> CommunicationGraph:
    """A connected Erdős–Rényi graph: G(n, p), every pair linked independently with probability
    ``p``, drawn again until it is connected (undirected; about ``p n (n - 1) / 2`` edges).

    ``seed`` starts one ``numpy.random.default_rng(seed)``; each draw takes the generator's next
    numbers, so the graph (the first connected draw) is a function of ``(n, p, seed)``. A draw costs
    O(n + E) (geometric skipping over the pairs, as networkx's ``fast_gnp_random_graph``, in numpy),
    so 10^6 agents are fine. G(n, p) is connected with high probability only above the threshold
    ``n p > ln n`` (there the probability is about ``exp(-n e^{-n p})``); after ``max_tries``
    disconnected draws a ValueError says so.

    Has cycles unless a draw happens to be a tree (small n): no theorem covers it.
    """
    n = _count("n", n, 1)
    p = _probability("p", p)
    seed = _count("seed", seed, 0)
    max_tries = _count("max_tries", max_tries, 1)
    rng = np.random.default_rng(seed)
    pairs, tries = np.empty((0, 2), dtype=np.int64), 0
    while tries < max_tries:
        pairs, tries = _gnp_pairs(n, p, rng), tries + 1
        if _is_connected(n, pairs):
            return CommunicationGraph.undirected(n, pairs)
        if p == 0.0:
            break  # every draw is the same empty graph
    degree, threshold = n * p, math.log(n)
    if degree < threshold:
        why = (f"the expected degree n p = {degree:.3g} is below ln n = {threshold:.3g}, the connectivity threshold: "
               f"G(n, p) is then almost never connected; take p above ln(n)/n = {threshold / n:.3g} "
               f"(2 ln(n)/n = {2 * threshold / n:.3g} is connected with high probability)")
    else:
        chance = math.exp(-n * math.exp(-degree))
        why = (f"the expected degree n p = {degree:.3g} is above ln n = {threshold:.3g}, the connectivity threshold, "
               f"but a draw is connected only with probability about {chance:.2g}: raise p or max_tries")
    raise ValueError(f"erdos_renyi(n={n}, p={p:g}, seed={seed}): none of {tries} draws was connected "
                     f"({_disconnected_draws(pairs, n)}); {why}")


def watts_strogatz(n: int, k: int, p: float, seed: int, max_tries: int = 100) -> CommunicationGraph:
    """A connected Watts–Strogatz small world: the ring of ``n`` agents each linked to its ``k``
    nearest neighbours (``k / 2`` each side), every link then rewired with probability ``p`` to a
    uniformly random agent, drawn again until connected (undirected, ``n k / 2`` edges).

    networkx's ``watts_strogatz_graph`` driven by one ``random.Random(seed)``; each draw takes its
    next numbers, which is networkx's ``connected_watts_strogatz_graph(n, k, p, max_tries, seed)``
    (the same graph), with the connectivity test in O(n + E) and a ValueError that says what to change.
    ``k`` must be even with ``2 <= k < n``.

    Never a tree (``n k / 2 >= n`` edges): no theorem covers it.
    """
    n = _count("n", n, 3)
    k = _count("k", k, 2)
    if k % 2 or k >= n:
        raise ValueError(f"watts_strogatz needs an even k with 2 <= k < n, got k = {k}, n = {n}")
    p = _probability("p", p)
    seed = _count("seed", seed, 0)
    max_tries = _count("max_tries", max_tries, 1)
    rand = random.Random(seed)
    pairs = np.empty((0, 2), dtype=np.int64)
    for _ in range(max_tries):
        pairs = _nx_pairs(nx.watts_strogatz_graph(n, k, p, seed=rand))
        if _is_connected(n, pairs):
            return CommunicationGraph.undirected(n, pairs)
    hint = (f"at k = 2 every agent keeps one link of its own and rewiring with p = {p:g} splits the ring: lower p "
            f"or take k >= 4 (k / 2 links of its own per agent: connected with high probability)" if k == 2 else
            "at k >= 4 this is unlikely (every agent keeps k / 2 links of its own): raise max_tries or change the seed")
    raise ValueError(f"watts_strogatz(n={n}, k={k}, p={p:g}, seed={seed}): none of {max_tries} draws was connected "
                     f"({_disconnected_draws(pairs, n)}); {hint}")


def random_regular(n: int, d: int, seed: int, max_tries: int = 100) -> CommunicationGraph:
    """A connected random ``d``-regular graph: every agent has exactly ``d`` neighbours, drawn
    uniformly (asymptotically) by networkx's ``random_regular_graph`` and drawn again until
    connected (undirected, ``n d / 2`` edges; ``n d`` even, ``0 <= d < n``).

    One ``random.Random(seed)`` drives every draw, each taking its next numbers. For ``d >= 3`` a
    draw is connected with high probability; ``d = 2`` is a union of cycles (use ``cycle`` for one),
    ``d = 1`` a matching, both rarely connected. Expected cost O(n d^2) per draw (networkx).

    A tree only for ``n = 2, d = 1`` (one link: Theorems 1 and 2); otherwise no theorem covers it.
    """
    n = _count("n", n, 1)
    d = _count("d", d, 0)
    if d >= n or (n * d) % 2:
        raise ValueError(f"random_regular needs d < n and n d even, got n = {n}, d = {d}")
    seed = _count("seed", seed, 0)
    max_tries = _count("max_tries", max_tries, 1)
    rand = random.Random(seed)
    pairs, tries = np.empty((0, 2), dtype=np.int64), 0
    while tries < max_tries:
        pairs, tries = _nx_pairs(nx.random_regular_graph(d, n, seed=rand)), tries + 1
        if _is_connected(n, pairs):
            return CommunicationGraph.undirected(n, pairs)
        if d == 0:
            break  # every draw is the same empty graph
    hint = ("random d-regular graphs are connected with high probability from d = 3" if d < 3 else
            "at d >= 3 this is unlikely: raise max_tries or change the seed")
    raise ValueError(f"random_regular(n={n}, d={d}, seed={seed}): none of {tries} draws was connected "
                     f"({_disconnected_draws(pairs, n)}); {hint}")


# -- graphs from files ----------------------------------------------------------------------------

_EDGE_LIST_SUFFIXES = (".csv", ".txt", ".edges")
_HEADERS = {("a", "b"), ("source", "target")}
_AGENT_NUMBER = re.compile(r"[0-9]+")


def from_file(path, n: int | None = None, directed: bool = False) -> CommunicationGraph:
    """A graph read from an edge-list file, its agents numbered as in scenarios: **1-based**
    integers ``1 .. n`` (agent ``k`` of the file is agent ``k - 1`` of the returned graph).

    Formats, by suffix:

    - ``.csv``, ``.txt``, ``.edges``: one edge per line, ``a,b`` or ``a b`` (commas, or spaces or
      tabs); ``#`` starts a comment (whole line or the rest of one); blank lines are skipped; the
      first line may be a header ``a,b`` or ``source,target``. Read line by line here rather than
      with networkx's ``read_edgelist``, which merges repeated edges and names no line.
    - ``.graphml``: read with ``networkx.read_graphml``; node ids are the agent numbers (a graph
      written by networkx from integer nodes ``1 .. n``). Edge attributes are ignored.

    Undirected by default: a line ``a b`` (a GraphML edge) is the link ``{a, b}``, and ``b a``
    repeats it. ``directed=True`` (directed graphs from files are a later concern) reads ``a b`` as
    the arc ``a -> b``, ``b`` receives from ``a``, as a scenario's directed ``edges`` do, with ``r``
    for the reference (as a sender only); a GraphML file must then declare ``edgedefault="directed"``
    (and an undirected read refuses one that does).

    ``n`` is the number of agents; ``None``: the largest agent number in the file (for GraphML, of
    its nodes, isolated ones included). Agents that no edge mentions are isolated, and ``check``
    reports the graph disconnected.

    ValueError, naming the file and the line (edge lists) or the node (GraphML), for: an entry that
    is not an integer agent number, an agent outside ``1 .. n``, a self-loop, a repeated edge, a
    line without exactly two entries, a file with no edges, an unknown suffix. OSError if the file
    cannot be read.

    Which theorem covers it is ``check``'s answer from the structure: a tree file gets Theorems 1
    and 2 (undirected) or 3 (a directed out-tree from ``r``); anything with a cycle, none.
    """
    path = Path(path)
    if n is not None:
        n = _count("n", n, 1)
    suffix = path.suffix.lower()
    if suffix in _EDGE_LIST_SUFFIXES:
        pairs, n = _read_edge_list(path, n, directed)
    elif suffix == ".graphml":
        pairs, n = _read_graphml(path, n, directed)
    else:
        raise ValueError(f"{path}: unknown edge-list format {path.suffix!r}: "
                         f"use .csv, .txt or .edges (lines 'a,b' or 'a b') or .graphml")
    if not pairs:
        raise ValueError(f"{path}: the file has no edges")
    arr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2) - 1  # 1-based -> 0-based; the reference 0 -> -1
    if directed:
        arr[arr < 0] = n
        return CommunicationGraph.directed_from_arcs(n, arr)
    return CommunicationGraph.undirected(n, arr)


def _agent(token: str, directed: bool, sender: bool) -> int | None:
    """A file's agent number (1-based), 0 for the reference, or None if ``token`` is neither."""
    if _AGENT_NUMBER.fullmatch(token):
        return int(token)
    if directed and sender and token == "r":
        return 0
    return None


def _label_problem(token: str, value: int | None, n: int | None, directed: bool, sender: bool) -> str | None:
    """Why ``token`` is not an agent of a graph on ``n`` agents (None: it is)."""
    if value is None:
        if token == "r":
            return "the reference r sends only (it cannot receive)" if directed else "'r', the reference, is for directed graphs"
        return f"{token!r} is not an agent number (agents are the integers 1..{n if n else 'n'}, as in scenarios)"
    if value == 0 and token != "r":
        return f"agent 0 is out of range 1..{n if n else 'n'} (agents are numbered from 1, as in scenarios)"
    if n is not None and value > n:
        return f"agent {value} is out of range 1..{n}"
    return None


def _add_pair(pairs: list, seen: dict, a: int, b: int, where: str, directed: bool) -> str | None:
    """Append the edge ``(a, b)`` (1-based) found ``where``; or why not: a self-loop, a repeat."""
    if a == b:
        return f"self-loop {a} {b}: an agent cannot be its own neighbour"
    key = (a, b) if directed or a < b else (b, a)
    if key in seen:
        return f"repeated edge {a} {b} (first {seen[key]})"
    seen[key] = where
    pairs.append((a, b))
    return None


def _read_edge_list(path: Path, n: int | None, directed: bool) -> tuple[list, int]:
    pairs: list[tuple[int, int]] = []
    seen: dict[tuple[int, int], str] = {}
    largest, first = 0, True
    with open(path, encoding="utf-8-sig") as f:
        for lineno, raw in enumerate(f, start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue

            def error(message: str, lineno: int = lineno) -> ValueError:
                return ValueError(f"{path}:{lineno}: {message}")

            tokens = [t.strip() for t in line.split(",")] if "," in line else line.split()
            header, first = first and tuple(t.lower() for t in tokens) in _HEADERS, False
            if header:
                continue
            if len(tokens) != 2:
                raise error(f"an edge is two agent numbers 'a,b' or 'a b', got {line!r}")
            a, b = _agent(tokens[0], directed, True), _agent(tokens[1], directed, False)
            for token, value, sender in ((tokens[0], a, True), (tokens[1], b, False)):
                problem = _label_problem(token, value, n, directed, sender)
                if problem:
                    raise error(problem)
            problem = _add_pair(pairs, seen, a, b, f"on line {lineno}", directed)
            if problem:
                raise error(problem)
            largest = max(largest, a, b)
    return pairs, largest if n is None else n


def _read_graphml(path: Path, n: int | None, directed: bool) -> tuple[list, int]:
    try:
        G = nx.read_graphml(path)  # node ids as strings, parallel edges kept (a multigraph)
    except (nx.NetworkXError, SyntaxError) as exc:  # xml.etree's ParseError is a SyntaxError
        raise ValueError(f"{path}: not a GraphML graph networkx can read: {exc}") from None
    if G.is_directed() != directed:
        declared = "a directed" if G.is_directed() else "an undirected"
        raise ValueError(f"{path}: the file declares {declared} graph; read it with directed={G.is_directed()}")

    def error(message: str) -> ValueError:
        return ValueError(f"{path}: {message}")

    number = {}
    for node in G.nodes:
        token = str(node).strip()
        value = _agent(token, directed, True)
        problem = _label_problem(token, value, n, directed, True)
        if problem:
            raise error(f"node {node!r}: {problem}")
        number[node] = value
    pairs: list[tuple[int, int]] = []
    seen: dict[tuple[int, int], str] = {}
    for u, v in G.edges():
        if directed and number[v] == 0:
            raise error(f"node {v!r}: the reference r sends only (it cannot receive)")
        where = f"between nodes {u!r} and {v!r}"
        problem = _add_pair(pairs, seen, number[u], number[v], where, directed)
        if problem:
            raise error(f"edge {where}: {problem}")
    largest = max(number.values(), default=0)
    return pairs, largest if n is None else n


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


class UnionGraph(CommunicationGraph):
    """The disjoint union of ``members`` (see :meth:`CommunicationGraph.union`)."""

    def __init__(self, members: list[CommunicationGraph], own_references: bool = False):
        n = members[0].n_agents
        if any(g.n_agents != n or g.directed != members[0].directed or g.references != 1 for g in members):
            raise ValueError(f"a union of graphs needs one agent count ({n}), one kind and one reference each")
        count = len(members)
        receiver = np.concatenate([g.receiver + b * n for b, g in enumerate(members)])
        sender = np.concatenate([np.where(g.sender == n, count * n + (b if own_references else 0), g.sender + b * n)
                                 if g.directed else g.sender + b * n for b, g in enumerate(members)])
        object.__setattr__(self, "references", count if own_references and members[0].directed else 1)
        # the members' graphs were validated; their union cannot add repeated edges or self-loops
        object.__setattr__(self, "n_agents", count * n)
        object.__setattr__(self, "receiver", receiver.astype(np.int64))
        object.__setattr__(self, "sender", sender.astype(np.int64))
        object.__setattr__(self, "directed", members[0].directed)
        object.__setattr__(self, "members", tuple(members))

    def _check(self, objective: int) -> GraphCheck:
        # no theorem couples the members: the union is what each member is, and runnable if each is
        checks = [g.check(objective) for g in self.members]
        one = checks[0]
        return dataclasses.replace(
            one, n_agents=self.n_agents, in_degrees=sum((c.in_degrees for c in checks), ()),
            connected=all(c.connected for c in checks), tree=all(c.tree for c in checks),
            acyclic=all(c.acyclic for c in checks),
            theorem=one.theorem if all(c.theorem == one.theorem for c in checks) else None,
            problems=tuple(dict.fromkeys(p for c in checks for p in c.problems)))
