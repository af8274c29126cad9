"""What each link's receiver knows of its neighbour: late (a delay), held (sampled data), noisy.

A law computes its pair errors from the two ends of each edge (lcons.objectives.pairs); here the
ends are the states at ``t - tau`` (delay, from the run's :class:`~lcons.plant.history.History`),
or those of the last delivered sample (zero-order hold), with the measured relative element the
true one times ``exp`` of a Gaussian algebra element (noise on the group). The ``relative``
model delays or samples both ends; ``received`` only the neighbour's (docs/design.md#communication).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..groups.base import Array, MatrixLieGroup

MODELS = ("relative", "received")
#: times closer than this (relative to max(1, |t|)) are one instant: breaks, samples and their deliveries
BREAK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class LinkEnds:
    """The ends of every edge as its receiver sees them: ``g_ij = g_send^{-1} g_recv``."""

    g_recv: Array  #: (E, d, d)
    g_send: Array  #: (E, d, d)
    v_recv: Array  #: (E, m)
    v_send: Array  #: (E, m)


@dataclass(frozen=True)
class Noise:
    """Gaussian measurement noise drawn at each sample, per link: on the relative element's algebra
    coordinates (rad on rotation components, m on translations) and on the neighbour's velocity."""

    element_std: Array  #: (m,), or (E, m): one per edge (members side by side with their own, :meth:`union`)
    velocity_std: Array  #: likewise
    seed: int | list
    #: a batch of members (lcons.plant.Loop.copies): one seed per member, each drawing for its own block
    #: of edges what it would draw alone; None: one stream, ``seed``
    blocks: tuple | None = None

    @classmethod
    def union(cls, members: "list[Noise]", edges_per_member: int, seeds: tuple) -> "Noise":
        """Members' noise side by side: each member's standard deviations on its block of edges, and its
        own stream (``seeds``: one per member, as :meth:`lcons.plant.Loop.copies` gives them)."""
        def per_edge(name: str) -> Array:
            return np.concatenate([np.broadcast_to(getattr(m, name), (edges_per_member, getattr(m, name).shape[-1]))
                                   for m in members])

        return cls(element_std=per_edge("element_std"), velocity_std=per_edge("velocity_std"), seed=members[0].seed,
                   blocks=tuple(seeds))

    def streams(self) -> list[np.random.Generator]:
        return [np.random.default_rng(s) for s in (self.blocks if self.blocks is not None else [self.seed])]

    def draw(self, rngs: list[np.random.Generator], edges: int, owners: Array | None = None) -> tuple[Array, Array]:
        """``(xi, eta)``, ``(edges, m)`` each: every stream draws for its block of edges, as alone; with
        ``owners`` (one flag per stream) only the streams whose sample it is (the others' blocks zero:
        their links hold samples of their own)."""
        m, per = self.element_std.shape[-1], edges // len(rngs)
        zeros = np.zeros((per, m))
        draws = [(rng.standard_normal((per, m)), rng.standard_normal((per, m))) if owners is None or owners[b]
                 else (zeros, zeros) for b, rng in enumerate(rngs)]
        xi = np.concatenate([d[0] for d in draws]) if len(draws) > 1 else draws[0][0]
        eta = np.concatenate([d[1] for d in draws]) if len(draws) > 1 else draws[0][1]
        return xi * self.element_std, eta * self.velocity_std


@dataclass(frozen=True)
class Communication:
    """The links' settings: delays (s) per edge, the sampling instants and the noise."""

    model: str = "relative"
    #: (E,) s, per edge of the graph (a switching graph: of its union, ``GraphSchedule.union()``)
    delays: Array = field(default_factory=lambda: np.zeros(0))
    sample_period: float | None = None  #: s; None: continuous
    jitter: float = 0.0  #: s, each sample instant late by U(0, jitter)
    jitter_seed: int = 0
    noise: Noise | None = None
    #: members side by side with sample periods of their own (lcons.plant.Loop.union), one per member,
    #: each for its block of ``delays``: a link holds its member's samples only; None: every link samples
    #: at ``sample_period``
    member_periods: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.noise is not None and self.sample_period is None:
            raise ValueError("measurement noise is drawn at samples: give a sample period")
        if self.member_periods is not None and (self.jitter > 0 or self.sample_period is None
                                                or self.delays.size % len(self.member_periods)):
            raise ValueError("members' own sample periods need sampling without jitter and a block of links each")

    @property
    def delayed(self) -> bool:
        return bool(self.delays.size) and bool(np.max(self.delays) > 0)

    @property
    def ideal(self) -> bool:
        return not self.delayed and self.sample_period is None

    def members(self) -> list["Communication"]:
        """Each member's own links' settings (its block of delays, its sample period), or ``[self]``."""
        if self.member_periods is None:
            return [self]
        per = self.delays.size // len(self.member_periods)
        return [Communication(self.model, self.delays[b * per:(b + 1) * per], T, noise=None)
                for b, T in enumerate(self.member_periods)]

    def sample_owners(self, times: Array, t0: float, t_final: float) -> Array | None:
        """``(S, B)``: which members' instants the union's sample times are (within BREAK_TOLERANCE), or
        None when every link samples at every instant."""
        if self.member_periods is None:
            return None
        tol = BREAK_TOLERANCE * np.maximum(1.0, np.abs(times))
        owners = np.zeros((times.size, len(self.member_periods)), dtype=bool)
        for b, member in enumerate(self.members()):
            own = member.sample_times(t0, t_final)  # t0 first: never empty
            at = np.searchsorted(own, times)
            below, above = own[np.clip(at - 1, 0, own.size - 1)], own[np.clip(at, 0, own.size - 1)]
            owners[:, b] = np.minimum(np.abs(below - times), np.abs(above - times)) <= tol
        return owners

    def sample_times(self, t0: float, t_final: float) -> Array:
        """``t0, t0 + T + d_1, t0 + 2T + d_2, ...`` before ``t_final``, ``d_k ~ U(0, jitter)`` (seeded);
        members with their own periods: every member's instants, one instant where they meet."""
        if self.member_periods is not None:
            return _instants(np.concatenate([m.sample_times(t0, t_final) for m in self.members()]))
        T = self.sample_period
        k = np.arange(int(math.floor((t_final - t0) / T * (1 + 1e-12))) + 1, dtype=float)
        late = np.random.default_rng(self.jitter_seed).uniform(0.0, self.jitter, k.size) if self.jitter > 0 else np.zeros(k.size)
        late[0] = 0.0
        times = t0 + k * T + late
        return times[times < t_final]

    def breaks(self, t0: float, t_final: float, order: int) -> Array:
        """Where the field loses smoothness: sample instants and their deliveries ``t_k + tau``;
        without sampling, ``t0 + j tau`` for ``j = 1..order`` (the method of steps: past the
        method's order the solution is smooth enough not to matter)."""
        if self.member_periods is not None:  # each member's samples delivered by its own links only
            return _instants(np.concatenate([m.breaks(t0, t_final, order) for m in self.members()]))
        taus = np.unique(self.delays[self.delays > 0])
        if self.sample_period is not None:
            samples = self.sample_times(t0, t_final)
            out = [samples] + [samples + tau for tau in taus]
        else:
            out = [t0 + tau * np.arange(1, order + 1) for tau in taus]
        times = np.unique(np.concatenate(out)) if out else np.empty(0)
        return times[(times > t0) & (times < t_final)]


def _instants(times: Array) -> Array:
    """``times`` sorted, those within BREAK_TOLERANCE of the one before dropped (3 x 0.1 s and 0.3 s
    differ in the last bit: one instant, the first)."""
    times = np.unique(times)
    if times.size < 2:
        return times
    return times[np.concatenate([[True], np.diff(times) > BREAK_TOLERANCE * np.maximum(1.0, np.abs(times[1:]))])]


class Links:
    """The run-time side of :class:`Communication`: its history or its samples, and the ends each
    link's receiver sees at ``t`` within a step from ``step_start``.

    ``receiver``, ``sender`` are every edge the run may use (a switching graph's union), in the
    order of ``Communication.delays`` and of the noise draws; a topology's edges are looked up in
    them (:meth:`ends` takes the kernel of the law that holds).
    """

    def __init__(self, comm: Communication, group: MatrixLieGroup, receiver: Array, sender: Array, history=None):
        self.comm, self.group = comm, group
        self.receiver, self.sender = np.asarray(receiver), np.asarray(sender)
        self.history = history
        self.tau = np.broadcast_to(comm.delays, self.receiver.shape) if comm.delays.size else np.zeros(self.receiver.size)
        self._relative = comm.model == "relative"
        self._index = {edge: k for k, edge in enumerate(zip(self.receiver.tolist(), self.sender.tolist()))}
        self._edges: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # kernel -> its edges here
        self._rng = comm.noise.streams() if comm.noise is not None else None
        self._samples: list[tuple[float, Array, Array, Array | None]] = []  # (t_k, g nodes, v nodes, noise)
        self._owners: list[Array] = []  # per kept sample, which members' instant it is (members' own periods)
        self._stacked: tuple | None = None  # the kept samples as arrays, rebuilt when a sample is taken
        members = 1 if comm.member_periods is None else len(comm.member_periods)
        #: each link's member (its block of edges), whose samples alone it holds
        self._member = np.arange(self.receiver.size) // max(1, self.receiver.size // members)

    def _of(self, kernel) -> tuple[Array, Array, Array, Array, bool]:
        """``kernel``'s receivers, senders, delays, indices among every edge, and whether one delay serves all."""
        if kernel not in self._edges:
            r, s = np.asarray(kernel.receiver), np.asarray(kernel.sender)
            try:
                idx = np.array([self._index[e] for e in zip(r.tolist(), s.tolist())], dtype=np.int64)
            except KeyError as exc:
                raise ValueError(f"edge {exc.args[0]} is not among the links the communication was set up for") from None
            tau = self.tau[idx]
            self._edges[kernel] = (r, s, tau, idx, bool(tau.size) and bool(np.all(tau == tau[0])))
        return self._edges[kernel]

    # -- sampled data --------------------------------------------------------------------------
    def sample(self, t: float, g_nodes: Array, v_nodes: Array, owners: Array | None = None) -> None:
        """Take the sample at ``t`` (every node's state, and this sample's noise draws, one per link);
        ``owners``: the members whose instant it is (members with their own periods), who alone draw."""
        noise = None
        if self._rng is not None:  # exp of each link's draw once per sample, not per evaluation
            xi, eta = self.comm.noise.draw(self._rng, self.receiver.size, owners)
            noise = (self.group.exp(xi), eta)
        self._samples.append((float(t), np.array(g_nodes), np.array(v_nodes), noise))
        self._owners.append(np.ones(1, dtype=bool) if owners is None else np.asarray(owners, dtype=bool))
        # keep what a delivery can still need: for each member, from its last sample the slowest link holds
        horizon = t - (float(np.max(self.tau)) if self.tau.size else 0.0)
        owned = np.stack(self._owners)
        times = np.array([s[0] for s in self._samples])
        held = np.where(owned & (times <= horizon)[:, None], np.arange(times.size)[:, None], -1).max(axis=0)
        first = int(held.min()) if held.size and held.min() > 0 else 0
        if first:
            del self._samples[:first], self._owners[:first]
        kept = self._samples
        self._stacked = (np.array([s[0] for s in kept]), np.stack([s[1] for s in kept]), np.stack([s[2] for s in kept]),
                         None if noise is None else (np.stack([s[3][0] for s in kept]), np.stack([s[3][1] for s in kept])),
                         np.stack(self._owners))

    def _held(self, step_start: float, tau: Array, idx: Array) -> Array:
        """Per edge (``idx`` among every link), the index (into the kept samples) of the last one of its
        member's delivered by ``step_start``."""
        tol = BREAK_TOLERANCE * max(1.0, abs(step_start))
        times, owners = self._stacked[0], self._stacked[4]
        if owners.shape[1] == 1:  # every sample every link's
            return np.maximum(np.searchsorted(times, step_start - tau + tol, side="right") - 1, 0)
        delivered = (times[:, None] <= step_start - tau + tol) & owners[:, self._member[idx]]
        return np.maximum(times.size - 1 - np.argmax(delivered[::-1], axis=0), 0) * delivered.any(axis=0)

    # -- the ends --------------------------------------------------------------------------------
    def ends(self, kernel, t: float, step_start: float, g_nodes: Array, v_nodes: Array) -> LinkEnds:
        """What each receiver of ``kernel``'s edges sees at ``t`` (current nodes ``g_nodes``, ``v_nodes``)."""
        recv, send, tau, idx, uniform = self._of(kernel)
        g_recv, v_recv = g_nodes[recv], v_nodes[recv]
        noise = None
        if self.comm.sample_period is not None:
            which = self._held(step_start, tau, idx)
            _, g_s, v_s, drawn, _ = self._stacked
            g_send, v_send = g_s[which, send], v_s[which, send]
            if self._relative:
                g_recv, v_recv = g_s[which, recv], v_s[which, recv]
            if drawn is not None:
                noise = (drawn[0][which, idx], drawn[1][which, idx])
        elif self.history is not None and uniform:  # one delay: every node at one time
            g_then, v_then = self.history.nodes_at(t - float(tau[0]))
            g_send, v_send = g_then[send], v_then[send]
            if self._relative:
                g_recv, v_recv = g_then[recv], v_then[recv]
        elif self.history is not None:
            # the delayed links' ends from the history; a link without delay sees the nodes now (the
            # history ends at the step's start: looked up there, it was a first-order scheme)
            g_send, v_send = g_nodes[send], v_nodes[send]
            late = np.flatnonzero(tau > 0)
            both = np.concatenate([send[late], recv[late]]) if self._relative else send[late]
            g_then, v_then = self.history.at(np.concatenate([t - tau[late]] * (2 if self._relative else 1)), both)
            L = late.size
            g_send[late], v_send[late] = g_then[:L], v_then[:L]
            if self._relative:
                g_recv[late], v_recv[late] = g_then[L:], v_then[L:]
        else:
            g_send, v_send = g_nodes[send], v_nodes[send]
        if noise is not None:
            g_recv = self.group.compose(g_recv, noise[0])  # g_send^-1 g_recv exp(xi): the relative element, noisy
            v_send = v_send + noise[1]
        return LinkEnds(g_recv, g_send, v_recv, v_send)
