"""Communication graphs that change in time: piecewise-constant schedules of edge sets (issue #12).

A :class:`GraphSchedule` is a sequence of segments ``[t_k, t_{k+1})``, each holding a subset of
a fixed list of *links* (the union graph's undirected edges, or its arcs when directed), stored as
one boolean mask per segment; equal masks are one *topology*, built once (objective II's ``L^+``
is factorised per topology). Builders: explicit schedules, periodic switching between listed
graphs, and random link failures, each link a two-state Markov process (up -> down at
``rate_hz``, down -> up at ``1 / mean_outage_s``) drawn from a seed.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from .graphs import CommunicationGraph


def _links(graph: CommunicationGraph) -> np.ndarray:
    """``(L, 2)`` links of a graph: undirected edges ``(i, j)`` with ``i < j``, or arcs ``(sender, receiver)``."""
    if graph.directed:
        return np.stack([graph.sender, graph.receiver], axis=1)
    keep = graph.receiver < graph.sender
    return np.stack([graph.receiver[keep], graph.sender[keep]], axis=1)


@dataclass(frozen=True)
class SegmentCheck:
    """What one segment's graph is: when it holds, its links, and the objective's connectivity."""

    start: float
    end: float
    active_links: int
    connected: bool  #: undirected: connected; directed: every agent reachable from the reference
    #: directed: the first SHOWN_UNREACHED agents (0-based) with no path from the reference
    unreached: tuple[int, ...]
    n_unreached: int = 0  #: how many there are


#: unreached agents a segment's check names (thousands of segments x thousands of agents must not be held)
SHOWN_UNREACHED = 20


@dataclass(frozen=True)
class ScheduleCheck:
    """Per segment, and for the union over the whole run (joint connectivity)."""

    segments: tuple[SegmentCheck, ...]
    jointly_connected: bool  #: the union of the segments' graphs is connected (reaches every agent)

    @property
    def disconnected(self) -> tuple[SegmentCheck, ...]:
        return tuple(s for s in self.segments if not s.connected)


class GraphSchedule:
    """Segments ``[starts[k], starts[k + 1])`` (the last to the end of the run) over ``links``.

    ``masks[k]`` says which links are up in segment ``k``; consecutive segments differ (equal
    neighbours are merged), so every start after the first is a switch.
    """

    def __init__(self, n_agents: int, directed: bool, links: np.ndarray, starts: np.ndarray, masks: np.ndarray):
        links = np.asarray(links, dtype=np.int64).reshape(-1, 2)
        starts = np.asarray(starts, dtype=float)
        masks = np.asarray(masks, dtype=bool).reshape(starts.size, links.shape[0])
        if starts.size == 0 or np.any(np.diff(starts) <= 0) or not np.all(np.isfinite(starts)):
            raise ValueError("segment starts must be finite and increasing")
        keep = np.concatenate([[True], np.any(masks[1:] != masks[:-1], axis=1)])
        self.n_agents, self.directed, self.links = int(n_agents), bool(directed), links
        self.starts, self.masks = starts[keep], masks[keep]
        # topologies: distinct masks, numbered in order of first appearance (a hash of each row's
        # bytes: O(S L), where sorting the rows cost seconds at 10^4 links)
        index: dict[bytes, int] = {}
        self.topology_of = np.array([index.setdefault(row.tobytes(), len(index)) for row in self.masks], dtype=np.int64)
        first = np.unique(self.topology_of, return_index=True)[1]
        self._topology_masks = self.masks[first]
        self._graph_cache: dict[int, CommunicationGraph] = {}
        self._start_list = self.starts.tolist()  # segment_at's bisection: a record reads it (~0.3 us, not 5)

    # -- builders ----------------------------------------------------------------------------
    @classmethod
    def static(cls, graph: CommunicationGraph, t0: float = 0.0) -> "GraphSchedule":
        return cls.piecewise([(t0, graph)])

    @classmethod
    def piecewise(cls, entries) -> "GraphSchedule":
        """From ``[(at, graph), ...]``: each graph holds from its ``at`` to the next one's."""
        if not entries:
            raise ValueError("a schedule needs at least one entry")
        graphs = [g for _, g in entries]
        n, directed = graphs[0].n_agents, graphs[0].directed
        if any(g.n_agents != n or g.directed != directed for g in graphs):
            raise ValueError("every graph of a schedule must have the same agents and be all directed or all undirected")
        per_graph = [_links(g) for g in graphs]
        links = np.unique(np.concatenate(per_graph), axis=0)
        index = {tuple(x): k for k, x in enumerate(links.tolist())}
        masks = np.zeros((len(graphs), links.shape[0]), dtype=bool)
        for row, ls in zip(masks, per_graph):
            row[[index[tuple(x)] for x in ls.tolist()]] = True
        return cls(n, directed, links, [float(at) for at, _ in entries], masks)

    @classmethod
    def periodic(cls, graphs, period_s: float, t0: float, t_final: float) -> "GraphSchedule":
        """``graphs[0]`` on ``[t0, t0 + period_s)``, ``graphs[1]`` on the next period, ..., cyclically."""
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be positive, got {period_s}")
        count = max(1, math.ceil((t_final - t0) / period_s - 1e-9))
        return cls.piecewise([(t0 + k * period_s, graphs[k % len(graphs)]) for k in range(count)])

    @classmethod
    def link_failures(cls, base: CommunicationGraph, rate_hz: float, mean_outage_s: float, seed, t0: float,
                      t_final: float) -> "GraphSchedule":
        """Each link of ``base`` fails at rate ``rate_hz`` and is repaired after an exponential
        outage of mean ``mean_outage_s``; every link is up at ``t0`` (the network starts as
        designed). Link ``l`` draws from its own stream (``seed``, ``l``), so adding links or
        lengthening the run does not change the others' histories; ``seed`` is a number or a
        tuple of them (a sweep member's: the scenario's seed and the member's)."""
        if not (rate_hz >= 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be non-negative, got {rate_hz}")
        if not (mean_outage_s > 0 and math.isfinite(mean_outage_s)):
            raise ValueError(f"mean_outage_s must be positive, got {mean_outage_s}")
        links = _links(base)
        events: list[tuple[float, int, bool]] = []  # (time, link, up after it)
        for l in range(links.shape[0]):
            if rate_hz == 0:
                break
            rng = np.random.default_rng([*np.atleast_1d(seed).tolist(), l])
            t, up = t0, True
            while True:
                t += rng.exponential(1.0 / rate_hz if up else mean_outage_s)
                if t >= t_final:
                    break
                up = not up
                events.append((t, l, up))
        events.sort()
        mask = np.ones(links.shape[0], dtype=bool)
        starts, masks = [t0], [mask.copy()]
        for t, l, up in events:
            mask[l] = up
            if t == starts[-1]:
                masks[-1] = mask.copy()
            else:
                starts.append(t)
                masks.append(mask.copy())
        return cls(base.n_agents, base.directed, links, starts, masks)

    # -- reading ---------------------------------------------------------------------------------
    @property
    def n_segments(self) -> int:
        return int(self.starts.size)

    @property
    def n_topologies(self) -> int:
        return int(self._topology_masks.shape[0])

    def switch_times(self) -> np.ndarray:
        """The times at which the graph changes (every segment start but the first)."""
        return self.starts[1:]

    def segment_at(self, t: float) -> int:
        """The segment holding at ``t`` (right-continuous: at a switch, the new segment)."""
        # np.searchsorted(side="right")'s, compared as float64 (a float32 time would compare otherwise)
        return max(bisect.bisect_right(self._start_list, float(t)) - 1, 0)

    def segments_at(self, times) -> np.ndarray:
        """:meth:`segment_at` of each of ``times``, at once."""
        return np.maximum(np.searchsorted(self.starts, np.asarray(times, dtype=np.float64), side="right") - 1, 0)

    def topology_key(self, topology: int) -> tuple:
        """What makes a topology's graph, hashable: equal keys, equal graphs (of any schedule)."""
        return self.n_agents, self.directed, self.links[self._topology_masks[topology]].tobytes()

    def graph(self, topology: int) -> CommunicationGraph:
        """The communication graph of a topology (built on demand; the last few are kept: random
        failures make thousands of topologies, each visited once)."""
        cache = self._graph_cache
        if topology not in cache:
            if len(cache) >= _KEPT_GRAPHS:
                cache.pop(next(iter(cache)))
            up = self.links[self._topology_masks[topology]]
            cache[topology] = (CommunicationGraph.directed_from_arcs(self.n_agents, up) if self.directed
                               else CommunicationGraph.undirected(self.n_agents, up))
        return cache[topology]

    def graph_at(self, t: float) -> CommunicationGraph:
        return self.graph(int(self.topology_of[self.segment_at(t)]))

    def union(self) -> CommunicationGraph:
        """Every link that is up in some segment."""
        up = self.links[np.any(self.masks, axis=0)]
        if self.directed:
            return CommunicationGraph.directed_from_arcs(self.n_agents, up)
        return CommunicationGraph.undirected(self.n_agents, up)

    def segment_bounds(self, t_final: float) -> np.ndarray:
        """``(S, 2)`` start and end of each segment within a run ending at ``t_final``."""
        ends = np.append(self.starts[1:], max(t_final, self.starts[-1]))
        return np.stack([self.starts, ends], axis=1)

    def up_fraction(self, t_final: float) -> np.ndarray:
        """``(L,)`` fraction of ``[starts[0], t_final]`` each link is up."""
        bounds = np.clip(self.segment_bounds(t_final), None, t_final)
        span = t_final - self.starts[0]
        return (np.diff(bounds, axis=1)[:, 0] @ self.masks) / span if span > 0 else self.masks[0].astype(float)

    def up_intervals(self, t_final: float) -> np.ndarray:
        """``(K, 3)`` rows ``(link, from, to)``: every maximal interval a link is up. The compact
        layout of a schedule (a trace's ``/graph/schedule``): ``K`` grows with the failures, not
        with links x segments."""
        bounds = self.segment_bounds(t_final)
        rows = []
        for l in range(self.links.shape[0]):
            up = self.masks[:, l]
            edges = np.flatnonzero(np.diff(np.concatenate([[False], up, [False]]).astype(np.int8)))
            for a, b in zip(edges[::2], edges[1::2]):
                rows.append((l, bounds[a, 0], bounds[b - 1, 1]))
        return np.array(rows, dtype=float).reshape(-1, 3)

    def connectivity(self, topology: int) -> tuple[bool, np.ndarray]:
        """Whether a topology is connected (directed: reaches every agent from the reference), and
        the agents it leaves unreached; O(n + E) in scipy's graph routines."""
        return _connectivity(self.n_agents, self.directed, self.links[self._topology_masks[topology]])

    def check(self, t_final: float) -> ScheduleCheck:
        """Each segment's connectivity (reachability from the reference when directed) and the
        union's; memoised (building a scenario warns from it, ``lcons validate`` then lists it)."""
        cache = self.__dict__.setdefault("_checks", {})
        if t_final not in cache:
            cache[t_final] = self._check(t_final)
        return cache[t_final]

    def _check(self, t_final: float) -> ScheduleCheck:
        segments, seen = [], {}
        for (a, b), k in zip(self.segment_bounds(t_final), self.topology_of):
            if k not in seen:  # a recurring topology is looked at once
                connected, unreached = self.connectivity(int(k))
                seen[k] = (connected, tuple(int(i) for i in unreached[:SHOWN_UNREACHED]), int(unreached.size))
            connected, shown, count = seen[k]
            segments.append(SegmentCheck(float(a), float(b), int(self._topology_masks[k].sum()), connected, shown, count))
        joint, _ = _connectivity(self.n_agents, self.directed, self.links[np.any(self.masks, axis=0)])
        return ScheduleCheck(tuple(segments), joint)


#: communication graphs of topologies kept built at once
_KEPT_GRAPHS = 8


def _connectivity(n: int, directed: bool, links: np.ndarray) -> tuple[bool, np.ndarray]:
    """``(connected, unreached)`` of the graph on ``n`` agents (and the reference ``n`` when
    directed) with these links: undirected, one component; directed, every agent reached from ``n``."""
    nodes = n + (1 if directed else 0)
    A = sp.csr_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(nodes, nodes))
    if directed:
        reached = np.zeros(nodes, dtype=bool)
        reached[csgraph.breadth_first_order(A, n, directed=True, return_predecessors=False)] = True
        unreached = np.flatnonzero(~reached[:n])
        return unreached.size == 0, unreached
    return n == 1 or csgraph.connected_components(A, directed=False)[0] == 1, np.zeros(0, dtype=np.int64)
