"""The quaternion (vector-part) baseline in the style of Ren (2007, 2010), SO(3) only, with its lifting.

Each edge's relative attitude ``R_ij = R_j^T R_i`` is a unit quaternion ``p = (p0, p_v)``, known up
to sign; the torque couples through its vector part, ``grad Phi = 2 p_v`` for
``Phi = 4 (1 - p0)`` (the factor 4 matches the gains: ``2 p_v ~ theta axis``, docs/laws.md). Which
sign is used is the *lifting*:

- ``memoryless``: ``p0 >= 0``, the shortest rotation, discontinuous at a half-turn (``p0 = 0``);
- ``hysteresis`` (Mayhew, Sanfelice, Teel 2011): ``p`` is carried continuously along the run and
  flipped only when ``p0 < -delta``, one memory per link, shared by its two ends (both decide the
  same jump from the same relative attitude); a hybrid law (lcons.integrators' ``Memory``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..groups.base import Array, MatrixLieGroup
from ..groups.error_function import ErrorFunction
from ..groups.so3 import SO3Group, quaternion_from_matrix
from ..integrators.rkmk import State
from .gradient import AtRest, GradientLaw, RelativeDamping, Tracking
from .pairs import PairErrors

LIFTINGS = ("memoryless", "hysteresis")


def _nearest(q: Array, carried: Array) -> Array:
    """``q`` or ``-q``, whichever is nearer the carried quaternion (the continuous lifting)."""
    return np.where(np.sum(q * carried, axis=-1, keepdims=True) < 0.0, -q, q)


class QuaternionError(ErrorFunction):
    """``Phi(R) = 4 (1 - |q0|)``: the memoryless lifting's potential, ``grad = 2 sign(q0) q_v``,
    ``hessvec(R, w) = |q0| w + sign(q0) q_v x w`` (from ``d/ds q(R exp(s w)) = q (0, w/2)``).
    ``tau_L = 4``: its only non-identity critical set is the half-turns, where it is not smooth."""

    def __init__(self, group: MatrixLieGroup):
        self.group = group

    def value(self, g: ArrayLike) -> Array:
        return 4.0 * (1.0 - quaternion_from_matrix(g)[..., 0])  # q0 >= 0 already

    def grad(self, g: ArrayLike) -> Array:
        return 2.0 * quaternion_from_matrix(g)[..., 1:]

    def hessvec(self, g: ArrayLike, w: ArrayLike) -> Array:
        q = quaternion_from_matrix(g)
        w = np.asarray(w, dtype=float)
        return q[..., :1] * w + np.cross(q[..., 1:], w)

    @property
    def tau_L(self) -> float:
        return 4.0

    def __repr__(self) -> str:
        return "QuaternionError()"


class _Quaternion(GradientLaw):
    """The vector-part coupling, with the lifting ``lifting`` (and ``delta`` for ``hysteresis``)."""

    law_name = "quaternion"
    source = "Ren 2007, 2010 (quaternion consensus)"
    title = "quaternion (Ren 2007)"
    option_keys = ("lifting", "delta")

    @classmethod
    def refusal(cls, group: MatrixLieGroup) -> str | None:
        if not isinstance(group, SO3Group):
            return "the quaternion law is for attitudes, SO(3) only (chordal and geodesic run on every group)"
        return None

    @classmethod
    def potential(cls, group: MatrixLieGroup, P: ArrayLike | None = None, position_weight: float | None = None):
        reason = cls.refusal(group)
        if reason is not None:
            raise ValueError(reason)
        cls.refuse_weights(P, position_weight)
        return QuaternionError(group)

    def configure(self, lifting: str | None = None, delta: float | None = None) -> None:
        lifting = lifting or "memoryless"
        if lifting not in LIFTINGS:
            raise ValueError(f"lifting must be one of {', '.join(LIFTINGS)}, got {lifting!r}")
        if lifting == "memoryless" and delta is not None:
            raise ValueError("delta is the hysteresis width of lifting: hysteresis (memoryless has none)")
        self.lifting = lifting
        self.delta = 0.0 if delta is None else float(delta)
        if lifting == "hysteresis" and delta is None:
            raise ValueError("lifting: hysteresis needs delta, its width in the quaternion's scalar part, in (0, 1)")
        if lifting == "hysteresis" and not (0.0 < self.delta < 1.0):
            raise ValueError(f"delta must be in (0, 1) (a width in the quaternion's scalar part), got {delta}")
        self.hybrid = lifting == "hysteresis"
        if self.hybrid:
            # one memory per link: the directed edges (i, j) and (j, i) share the unordered pair's
            # quaternion, stored for R_ab (a < b); the edge (b, a) sees its conjugate
            r, s = self.graph.receiver, self.graph.sender
            nodes = self.graph.n_nodes
            if self.graph.directed:  # only the receiver measures: one memory per edge
                self._pair_of_edge = np.arange(r.size)
                self._orient = np.ones((r.size, 1))
                self._representative = np.arange(r.size)
                codes = r * nodes + s
            else:
                low, high = np.minimum(r, s), np.maximum(r, s)
                codes, self._pair_of_edge = np.unique(low * nodes + high, return_inverse=True)
                self._orient = np.where(r < s, 1.0, -1.0)[:, None]  # sign of the vector part, per edge
                self._representative = np.flatnonzero(r < s)[np.argsort(self._pair_of_edge[r < s])]
            self._codes = np.asarray(codes, dtype=np.int64)  #: each link's name, (receiver or lower end, other end)
            self._use(LinkMemory())
            self.information = type(self).information + (
                "the link's lifting memory (both ends jump together, on the same relative attitude)",)
        # exact measurements, memoryless: the gradient is the potential's own, which the pair errors hold
        self._own_gradient = not self.hybrid and type(self).measure is _Quaternion.measure

    # -- the lifting ---------------------------------------------------------------------------
    def measure(self, g_rel: Array, edges: Array | None = None) -> Array:
        """The relative attitudes of ``edges`` (default: every edge, in order) as the agents measure
        them: exact here; the lifting decides on them, in flow and in jumps alike (a noisy
        measurement is a subclass's)."""
        return g_rel

    def _use(self, memory: "LinkMemory") -> None:
        """Keep this law's links in ``memory`` (shared by the segments of a switching graph)."""
        self._memory = memory
        self._slots = memory.slots(self._codes)

    def _carried(self, g_rel: Array) -> Array:
        """Each edge's quaternion, lifted: ``q0 >= 0`` (memoryless) or the sign nearest the carried one."""
        q = quaternion_from_matrix(self.measure(g_rel))
        if not self.hybrid:
            return q
        lift = self._memory.read(self._slots)[..., self._pair_of_edge, :]
        return _nearest(q, np.concatenate([lift[..., :1], lift[..., 1:] * self._orient], axis=-1))

    def edge_gradient(self, pairs: PairErrors) -> Array:
        if self._own_gradient:
            return pairs.grad
        return 2.0 * self._carried(pairs.g_rel)[..., 1:]

    def edge_potential(self, pairs: PairErrors | Array) -> Array:
        g_rel = pairs.g_rel if isinstance(pairs, PairErrors) else pairs
        return 4.0 * (1.0 - self._carried(g_rel)[..., 0])

    def _links(self, t: float, state: State) -> Array:
        """The measured quaternion of each link's ``R_ab`` (``a < b``; each edge of a directed graph)."""
        g = self.nodes(t, state)[0]
        edges = self._representative
        g_rel = self.kernel.relative(g, edges)
        return quaternion_from_matrix(self.measure(g_rel, edges))

    def start(self, t: float, state: State) -> None:
        if self.hybrid:
            self._memory.clear()
            self._memory.write(self._slots, self._links(t, state))

    def resume(self, t: float, state: State) -> None:
        """A segment of a switching graph begins: its links never seen before are set from ``state``
        (``p0 >= 0``); the others, frozen while down, are carried to ``state`` and flipped if they
        left the flow set meanwhile (the jump map, applied at once)."""
        if self.hybrid:
            new = ~self._memory.known(self._slots)
            if np.any(new):
                self._memory.write(self._slots[new], self._links(t, state)[..., new, :])
            self.jump(t, state)

    def jump(self, t: float, state: State) -> bool:
        """Carry each link's quaternion to the new state, then flip it where ``p0 < -delta``."""
        if not self.hybrid:
            return False
        q = _nearest(self._links(t, state), self._memory.read(self._slots))
        flip = q[..., :1] < -self.delta
        self._memory.write(self._slots, np.where(flip, -q, q))
        return bool(np.any(flip))

    def on_graph(self, graph):
        law = super().on_graph(graph)
        if self.hybrid:  # another topology of the same run: the same links' memory (copies keep their own)
            law._use(self._memory)
        return law



class QuaternionPosition(_Quaternion, AtRest):
    """Objective I with the quaternion coupling (:class:`~lcons.objectives.gradient.AtRest`)."""

    compiled_form = True  # memoryless lifting

    def claim(self) -> str:
        if self.hybrid:
            return ("Mayhew, Sanfelice, Teel 2011 (hysteretic lifting, stated for one body: global, robust to "
                    "measurement noise below delta); here on a network: synchronisation at rest, local on a connected "
                    "undirected graph (docs/laws.md#quaternion)")
        return f"{self.source}: synchronisation at rest, local on a connected undirected graph (discontinuous at a half-turn)"


class QuaternionVelocity(_Quaternion, RelativeDamping):
    """Objective II with the quaternion coupling (:class:`~lcons.objectives.gradient.RelativeDamping`)."""

    compiled_form = True  # memoryless lifting

    def claim(self) -> str:
        return f"{self.source}, with relative damping: synchronised motion, local on a connected undirected graph"


class QuaternionTracking(_Quaternion, Tracking):
    """Objective III with the quaternion coupling (:class:`~lcons.objectives.gradient.Tracking`);
    with ``lifting: hysteresis`` the informed agents' law is Mayhew, Sanfelice and Teel's tracking law."""

    @property
    def informed_claim(self) -> str:
        if self.hybrid:
            return "Mayhew, Sanfelice, Teel 2011: global tracking, robust to measurement noise below delta"
        return "Lee, Leok, McClamroch 2010's structure with the quaternion coupling: tracking, discontinuous at a half-turn"


class LinkMemory:
    """The carried quaternion of every link a run has seen, by link name: one store for every
    segment of a switching graph, so a link's memory outlives the topologies it is part of."""

    def __init__(self):
        self._slot: dict[int, int] = {}
        self._lift: Array | None = None  #: (..., links, 4)
        self._known = np.zeros(0, dtype=bool)

    def slots(self, codes: Array) -> Array:
        """The slots of links ``codes``, new ones appended (unset until written)."""
        for code in codes.tolist():
            self._slot.setdefault(code, len(self._slot))
        return np.array([self._slot[c] for c in codes.tolist()], dtype=np.int64)

    def clear(self) -> None:
        self._lift = None
        self._known = np.zeros(len(self._slot), dtype=bool)

    def known(self, slots: Array) -> Array:
        known = np.zeros(len(self._slot), dtype=bool)
        known[: self._known.size] = self._known
        return known[slots]

    def write(self, slots: Array, lift: Array) -> None:
        size = len(self._slot)
        if self._lift is None or self._lift.shape[-2] < size or self._lift.shape[:-2] != lift.shape[:-2]:
            grown = np.full(lift.shape[:-2] + (size, 4), np.nan)
            if self._lift is not None and self._lift.shape[:-2] == lift.shape[:-2]:
                grown[..., : self._lift.shape[-2], :] = self._lift
            self._lift = grown
        self._lift[..., slots, :] = lift
        known = np.zeros(size, dtype=bool)
        known[: self._known.size] = self._known
        known[slots] = True
        self._known = known

    def read(self, slots: Array) -> Array:
        if self._lift is None or not np.all(self.known(slots)):
            raise RuntimeError("a hysteretic law's memory is set by start() (or resume()) before it is evaluated")
        return self._lift[..., slots, :]
