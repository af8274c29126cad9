"""What every consensus law shares: gains, the evaluation record, and the RKMK vector field.

A law maps a (batched) state to body accelerations ``v'`` (the closed loops of docs/design.md#closed-loops);
torques follow from the mechanics, never from the paper's printed input formulas.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from ..error_functions import ErrorFunction
from ..graphs import CommunicationGraph, GraphCheck
from ..groups.base import Array
from ..integrators.rkmk import State
from ..mechanics import Agents
from ..reference import Reference
from .pairs import EdgeKernel, PairErrors


@dataclass(frozen=True)
class Gains:
    """``Kp``, ``KD`` and the dissipation ``R_diss`` (``m x m``, symmetric PSD; default ``KD I``).

    The gains of a union of members (:meth:`union`, lcons.ensemble) hold one value per member:
    ``Kp``, ``KD`` ``(B,)`` and ``R_diss`` ``(B, m, m)``, ``per_member`` agents each. The laws
    read them through :meth:`agentwise` and :meth:`dissipate`, which give each agent its member's
    value, so every per-agent number is the member's solo number; ``Kp`` itself then multiplies
    per-member totals (``ConsensusLaw.member_total``).
    """

    Kp: float | Array
    KD: float | Array
    R_diss: Array
    #: agents per member in a union of members; 0: the gains of one scenario
    per_member: int = 0

    @classmethod
    def build(cls, m: int, Kp: float, KD: float, R_diss: ArrayLike | None = None) -> "Gains":
        if not (np.isfinite(Kp) and Kp > 0):
            raise ValueError(f"Kp must be positive, got {Kp}")
        if not (np.isfinite(KD) and KD >= 0):
            raise ValueError(f"KD must be non-negative, got {KD}")
        R = KD * np.eye(m) if R_diss is None else np.asarray(R_diss, dtype=float)
        if R.shape != (m, m) or not np.allclose(R, R.T) or np.linalg.eigvalsh(R)[0] < -1e-12:
            raise ValueError(f"R_diss must be a symmetric positive semi-definite {m}x{m} matrix")
        return cls(float(Kp), float(KD), R)

    @classmethod
    def union(cls, gains: "list[Gains]", per_member: int) -> "Gains":
        """The gains of members side by side, each member ``per_member`` agents (already validated)."""
        return cls(np.array([g.Kp for g in gains], dtype=float), np.array([g.KD for g in gains], dtype=float),
                   np.stack([g.R_diss for g in gains]), per_member)

    def agentwise(self, value, trailing: int = 0):
        """A gain (or a number made of gains, ``Kp**2``) as each agent's: itself for one scenario;
        in a union, each member's value repeated over its agents, ``(n,)`` plus ``trailing`` unit axes
        (1 to multiply per-agent vectors ``(..., n, m)``)."""
        if not self.per_member:
            return value
        return self._repeat(value).reshape((-1,) + (1,) * trailing)

    def _repeat(self, value) -> Array:
        return np.repeat(np.asarray(value, dtype=float), self.per_member, axis=0)

    def dissipate(self, x: Array) -> Array:
        """``R_diss x`` for per-agent ``x (..., n, m)`` (or ``(..., m)`` for one scenario): ``sum_j R_ij x_j``
        in the order of ``j``, elementwise, for one scenario and a union alike. A matrix product
        (one scenario) and an einsum (a union, each agent's member's matrix) rounded differently, so
        a full ``R_diss`` put a union's rows an ulp off its members' solo rows."""
        R = self._R_agents if self.per_member else self.R_diss
        x = np.asarray(x, dtype=float)
        out = x[..., 0, None] * R[..., :, 0]
        for j in range(1, x.shape[-1]):
            out = out + x[..., j, None] * R[..., :, j]
        return out

    @cached_property
    def _R_agents(self) -> Array:
        return np.ascontiguousarray(self._repeat(self.R_diss))

    def dissipation_per_agent(self, n: int) -> Array:
        """Each of ``n`` agents' ``R_diss``, ``(n, m, m)`` (what the compiled kernels take)."""
        if self.per_member:
            return self._R_agents
        return np.ascontiguousarray(np.broadcast_to(self.R_diss, (n,) + self.R_diss.shape), dtype=float)


@dataclass(frozen=True)
class Evaluation:
    """The closed loop at a batch of states, with its diagnostics (names as in the trace)."""

    acceleration: Array  #: (..., n, m) v'
    torque: Array  #: (..., n, m) u = I v' - ad*_v (I v)
    lyapunov: Array  #: (...) V1 (objective I) or sum of per-agent V2
    lyapunov_agent: Array | None  #: (..., n) per-agent V2 (objectives II, III)
    disagreement: Array  #: (...) max over edges of |log(g_j^{-1} g_i)|
    coupling_residual: Array | None  #: (...) ||M v' - b|| (objective II)
    #: dV/dt where the theory gives it in closed form: (...) for V1, (..., n) per agent for V2
    lyapunov_rate: Array | None = None


#: the most agents for which a law keeps what is built from it (ConsensusLaw.remembered)
MEMO_MAX_AGENTS = 64


class ConsensusLaw(abc.ABC):
    """A closed loop on ``G^n x g^n`` for one objective, written once for every group.

    The one base class of every law (the paper's, the literature's baselines, a user's): batched
    over leading member axes, it gives accelerations (``rhs``), an :class:`Evaluation` with the
    torques and its energy function where it has one, and says what it is (``law_name``), which
    result covers it (:meth:`result`) and what each agent must know (``information``).
    """

    objective: int
    #: the name scenarios select it by (``controller.law``)
    law_name = "paper"
    #: how legends name it: the law and its source, short (empty: its law_name)
    title = "paper (CDC 2025)"
    #: what each agent must know to apply it, in words (lcons validate prints them)
    information: tuple[str, ...] = ()
    #: the optional diagnostics its evaluations record (names of Evaluation fields, trace metrics)
    diagnostics: tuple[str, ...] = ()
    #: whether lcons.kernels has this law compiled (the paper's three laws)
    compiled_form = False
    #: whether the law weighs agents by ``alpha_i`` (the paper's Lyapunov weights)
    uses_alpha = True
    #: the ``controller`` keys of its own it takes (``reshape``, ``lifting``, ...), as ``options``
    option_keys: tuple[str, ...] = ()
    #: whether it keeps a discrete memory along the run (:meth:`start`, :meth:`jump`: a hybrid law)
    hybrid = False
    #: a user's law (set when a scenario loads one): it claims no published result, whatever its base
    user = False
    #: whether it uses relative states only, so that a common left motion of every element (the
    #: reference's too) leaves every body acceleration unchanged (lcons.testing.check_law checks it)
    left_invariant = False

    def __init__(
        self,
        agents: Agents,
        graph: CommunicationGraph,
        psi: ErrorFunction,
        gains: Gains,
        reference: Reference | None = None,
        *,
        segment: bool = False,
        options: dict | None = None,
        members: int = 1,
    ):
        if psi.group != agents.group:
            raise ValueError(f"error function is on {psi.group!r}, agents on {agents.group!r}")
        if graph.n_agents != agents.n:
            raise ValueError(f"graph has {graph.n_agents} agents, {agents.n} agents given")
        # One segment of a switching graph may be disconnected (lcons.switching): the laws are
        # defined there, per component; only a directed cycle leaves objective III's loop open, and
        # objective III's solve order refuses one. The theorem check (networkx, ~0.15 s at 10^4
        # agents) is then left to whoever asks for graph_check: a random-failure run builds a law
        # per segment, thousands of them.
        if not segment:
            check = graph.check(self.objective)
            if not check.runnable:
                raise ValueError("; ".join(check.problems))
        self.segment = segment
        #: members side by side (:func:`union`): agents ``b n .. b n + n - 1`` and the ``b``-th block of
        #: edges are member ``b``'s, and Lyapunov functions and disagreements are per member, ``(..., B)``
        self.members = members
        self.agents = agents
        self.graph = graph
        self.psi = psi
        self.group = psi.group
        self.gains = gains
        self.reference = reference
        self.kernel = EdgeKernel(graph, psi, members)
        self.options = dict(options or {})
        unknown = sorted(set(self.options) - set(self.option_keys))
        if unknown:
            raise ValueError(f"law {self.law_name} takes no {', '.join(unknown)}")
        self.configure(**self.options)

    def configure(self, **options) -> None:
        """Take the law's own settings (``option_keys``; ValueError, a message for the user, on a bad one)."""
        return None

    @property
    def graph_check(self) -> GraphCheck:
        """What the graph is for this objective, and the theorem that covers it (memoised by the graph)."""
        return self.graph.check(self.objective)

    @classmethod
    def refusal(cls, group) -> str | None:
        """Why the law cannot run on ``group`` (a message for the user), or None."""
        return None

    @classmethod
    def potential(cls, group, P: ArrayLike | None = None, position_weight: float | None = None) -> ErrorFunction:
        """The error function this law couples agents with, from the scenario's ``controller.P`` and
        ``position_weight`` (None: not given): the paper's laws take the group's own."""
        P = np.ones(group.parts.rotation_weights or group.dim) if P is None else P
        return group.error_function(P) if position_weight is None else group.error_function(P, position_weight=position_weight)

    def result(self) -> str | None:
        """The published result that covers this law on its graph (source, graph class, local or
        almost global), or None; the paper's laws: the theorem the graph check names."""
        theorem = self.graph_check.theorem
        if theorem is None or self.user:  # a user's subclass is not the paper's law
            return None
        graphs = "out-trees from the reference" if self.objective == 3 else "undirected trees"
        return f"{theorem} of the paper: {graphs}, local (initial states in {self.certified_set})"

    def copies(self, count: int) -> "ConsensusLaw":
        """The same law on ``count`` disjoint copies of its agents and graph, sharing the reference:
        ``count`` independent members as one problem of ``count * n`` agents (lcons.ensemble)."""
        if count == 1:
            return self
        return self._remade(self.agents.copies(count), self.graph.copies(count), self.segment)

    @classmethod
    def union(cls, laws: "list[ConsensusLaw]") -> "ConsensusLaw":
        """Members that differ only in numbers side by side: the same law on the disjoint union of their
        agents and graphs (each graph its own edges, the same count), with their own gains, inertias,
        weights and error-function weights (``P``, ``position_weight``: one per edge, ErrorFunction.on_edges),
        and references (Reference.union: the one they share, or each member's own). What else they
        share (law, error function, options) must be equal: the caller groups them so (lcons.sweep.members)."""
        first = laws[0]
        if len(laws) == 1:
            return first
        n, E = first.agents.n, first.graph.n_edges
        for law in laws[1:]:
            if type(law) is not type(first) or law.options != first.options:
                raise ValueError("members of a union share their law, its options and its error function")
            if law.agents.n != n or law.graph.n_edges != E or law.graph.directed != first.graph.directed:
                raise ValueError(f"members of a union have {n} agents and {E} edges each")
            if (law.reference is None) != (first.reference is None):
                raise ValueError("members of a union all have a reference or none has")
        if first.hybrid or first.user:  # a memory per link, or a user's code that may read gains as numbers
            raise ValueError(f"law {first.law_name} runs each member on its own")
        psi = first.psi
        if any(repr(m.psi) != repr(psi) for m in laws[1:]):  # weights per member (P, position_weight): per edge
            psi = psi.on_edges([m.psi for m in laws], E)
            if psi is None:
                raise ValueError("members of a union share their law, its options and its error function")
        reference = None if first.reference is None else Reference.union([m.reference for m in laws])
        own = reference is not None and reference.count > 1  # each member follows its own: node B n + b
        law = type(first)(Agents.union([m.agents for m in laws]), CommunicationGraph.union([m.graph for m in laws], own),
                          psi, Gains.union([m.gains for m in laws], n), reference, segment=True,
                          options=first.options, members=len(laws))
        law.law_name = first.law_name
        return law

    def remembered(self, key, make):
        """``make()``, kept with this law under ``key`` when the law is small (at most MEMO_MAX_AGENTS
        agents) and has no memory of its own (not hybrid, not a user's): what other modules build
        from a law once, as its compiled layout (lcons.kernels.law.CompiledLaw.of) and its laws on a
        switching graph's topologies (lcons.switching), which a sweep's members of one point share. A
        law is not changed once built. A large law's builds are a small part of its run and large
        themselves (~10 MB laid out at 10^4 agents, and a sweep keeps dozens of points' laws): made
        each time."""
        if self.hybrid or self.user or self.agents.n > MEMO_MAX_AGENTS:
            return make()
        memo = self.__dict__.setdefault("_memo", {})
        if key not in memo:
            memo[key] = make()
        return memo[key]

    def on_graph(self, graph: CommunicationGraph) -> "ConsensusLaw":
        """The same law on another graph of the same agents, which may be disconnected: one
        segment of a switching graph (lcons.switching)."""
        return self._remade(self.agents, graph, True)

    def _remade(self, agents: Agents, graph: CommunicationGraph, segment: bool) -> "ConsensusLaw":
        law = type(self)(agents, graph, self.psi, self.gains, self.reference, segment=segment, options=self.options)
        law.law_name, law.user = self.law_name, self.user  # a user's law is named by its scenario's python path
        return law

    # -- hybrid laws: a discrete memory, flowing with the state and jumping between steps -------
    def start(self, t: float, state: State) -> None:
        """Set the memory from the initial state (a hybrid law; the integrators call it once)."""
        return None

    def resume(self, t: float, state: State) -> None:
        """A segment of a switching graph begins on this law's topology: set the memory of links not
        seen before (a hybrid law; the switching integrators call it)."""
        return None

    def jump(self, t: float, state: State) -> bool:
        """Apply the jump map after an accepted step; True when the memory changed (the vector
        field then differs from the step's last stage, which may not be reused)."""
        return False

    # -- the two ways to use a law -----------------------------------------------------------
    def rhs(self, t: float, state: State) -> tuple[Array, Array]:
        """RKMK vector field ``(v, v')``."""
        return state.v, self.acceleration(t, state)

    def acceleration(self, t: float, state: State) -> Array:
        """Body accelerations ``(..., n, m)``."""
        return self._solve(t, state)[0]

    @abc.abstractmethod
    def evaluate(self, t: float, state: State) -> Evaluation:
        """Accelerations, torques, Lyapunov terms and diagnostics at ``state``."""

    def lyapunov_and_disagreement(self, t: float, state: State) -> tuple[Array, Array]:
        """``evaluate``'s ``lyapunov`` and ``disagreement`` without solving the closed loop (what a
        batch of sweep members records; lcons.ensemble)."""
        g_nodes, v_nodes = self.nodes(t, state)
        pairs = self.kernel.pairs(g_nodes, v_nodes)
        _, sigma = self.sigma(pairs)
        return self.member_total(self.v2_per_agent(pairs, sigma)), self.kernel.disagreement(pairs)

    @abc.abstractmethod
    def _solve(self, t: float, state: State) -> tuple[Array, PairErrors, dict]:
        """``(v', pair errors, intermediate terms)``; the intermediates feed ``evaluate``."""

    # -- shared pieces -------------------------------------------------------------------------
    def nodes(self, t: float, state: State) -> tuple[Array, Array]:
        """Positions and velocities of the graph's nodes (agents, then the reference if any)."""
        return state.g, state.v

    def reference_nodes(self, t, state: State) -> tuple[Array, Array]:
        """The agents' and the reference's (node ``n``; a union's: ``n + b``) positions and velocities:
        objective III's nodes (``t``: a time, or each record's along the state's leading axis)."""
        if state.g_driven is None:
            raise ValueError("objective 3 integrates the reference: the state needs g_driven")
        # a union's members' own references are nodes n .. n + B - 1, g_driven (..., B, d, d)
        R = self.reference.count
        g_r = state.g_driven if R > 1 else state.g_driven[..., None, :, :]
        v_r = np.broadcast_to(self.reference.velocity_at(t, state.v.ndim - 2), state.v.shape[:-2] + (R, self.group.dim))
        return np.concatenate([state.g, g_r], axis=-3), np.concatenate([state.v, v_r], axis=-2)

    def member_total(self, x: Array, axes: int = 1) -> Array:
        """The sum of ``x`` over its last ``axes`` axes (agents or edges, and components), per member:
        ``(...)`` for one scenario, ``(..., B)`` for a union (each member's block summed as its solo
        run sums it)."""
        # contiguous first: a per-edge array of many records at once (simulate's chunks) comes out of
        # fancy indexing with the record axis innermost, and numpy sums a strided axis left to right,
        # a contiguous one pairwise (the one record's order); a contiguous array is not copied
        x = np.ascontiguousarray(x)
        if self.members == 1:
            return np.sum(x, axis=tuple(range(-axes, 0)))
        lead = x.shape[:x.ndim - axes]
        return np.sum(x.reshape(lead + (self.members, -1)), axis=-1)

    def sigma(self, pairs: PairErrors) -> tuple[Array, Array]:
        """``(sum_j a_ij grad_ij, sigma_i)`` with ``sigma_i = sum_j a_ij w_ij + Kp I^{-1} sum_j a_ij grad_ij``."""
        grad_sum = self.kernel.to_receivers(pairs.grad)
        sigma = self.kernel.to_receivers(pairs.w) + self.gains.agentwise(self.gains.Kp, 1) * self.agents.apply_inverse(grad_sum)
        return grad_sum, sigma

    def sigma_target(self, grad_sum: Array, sigma: Array) -> Array:
        """The prescribed ``sigma_i' = -(1/alpha_i) I^{-1} (Kp sum_j a_ij grad_ij + R_diss sigma_i)``."""
        force = self.gains.agentwise(self.gains.Kp, 1) * grad_sum + self.gains.dissipate(sigma)
        return -self.agents.apply_inverse(force) / self.agents.alpha[:, None]

    def sigma_rhs(self, state: State, pairs: PairErrors, target: Array) -> Array:
        """``b_i`` of ``delta_i v_i' - sum_j a_ij Ad(g_i^{-1} g_j) v_j' = b_i`` (docs/design.md#objective-ii).

        ``b_i = target_i - ad(v_i) sum_j a_ij Ad(g_i^{-1} g_j) v_j - Kp I^{-1} sum_j a_ij hessvec(g_ij, w_ij)``;
        ``v_i`` is common to the edges of ``i``, so ``ad(v_i)`` is applied once to the sum.
        """
        transported_sum = self.kernel.to_receivers(pairs.transported)
        gyro = np.einsum("...ij,...j->...i", self.group.ad(state.v), transported_sum)
        hess_sum = self.kernel.to_receivers(self.psi.hessvec(pairs.g_rel, pairs.w))
        return target - gyro - self.gains.agentwise(self.gains.Kp, 1) * self.agents.apply_inverse(hess_sum)

    def sigma_evaluation(self, state: State, acc: Array, pairs: PairErrors, sigma: Array, **diagnostics) -> Evaluation:
        """The :class:`Evaluation` of a ``sigma``-based law (II, III), per-agent ``V2`` included."""
        v2 = self.v2_per_agent(pairs, sigma)
        return Evaluation(
            acceleration=acc,
            torque=self.agents.torque(state.v, acc),
            lyapunov=self.member_total(v2),
            lyapunov_agent=v2,
            disagreement=self.kernel.disagreement(pairs),
            coupling_residual=diagnostics.pop("coupling_residual", None),
            **diagnostics,
        )

    # -- theory: the paper's certified set (docs/design.md#certified-sets) ---------------------------
    #: the name of the set of initial states the theorem of this objective certifies
    certified_set = "S^2"

    def certificate_terms(self, g0: Array, v0: Array) -> tuple[Array, float]:
        """The certified set's quantity at initial states with any leading batch axes, and its bound:
        here (``S^2``, ``S^3``) per edge ``Kp Psi_ij + 1/2 alpha_i sigma_i . I sigma_i``, shape
        ``(..., E)``, against ``tau_L``."""
        ref = self.reference
        g_ref = None if ref is None else np.broadcast_to(ref.g0, np.shape(g0)[:-3] + np.shape(ref.g0))
        g_nodes, v_nodes = self.nodes(0.0, State(g0, v0, g_ref))
        pairs = self.kernel.pairs(g_nodes, v_nodes)
        _, sigma = self.sigma(pairs)
        kp = self.gains.agentwise(self.gains.Kp)
        kp = kp[self.graph.receiver] if np.ndim(kp) else kp
        terms = kp * self.kernel.potential(pairs) + self.agents.kinetic_energy(sigma)[..., self.graph.receiver]
        return terms, self.psi.tau_L

    def v2_per_agent(self, pairs: PairErrors, sigma: Array) -> Array:
        """``V2_i = Kp sum_j a_ij Psi(g_j^{-1} g_i) + 1/2 alpha_i sigma_i . I_i sigma_i``, ``(..., n)``."""
        potential = self.kernel.to_receivers(self.kernel.potential(pairs)[..., None])[..., 0]
        return self.gains.agentwise(self.gains.Kp) * potential + self.agents.kinetic_energy(sigma)


class TorqueLaw(ConsensusLaw):
    """A law stated, as the literature states its baselines, by the torque each agent applies:
    ``v' = I^{-1} (ad*_v (I v) + u)`` follows from the mechanics (nothing cancels the gyroscopic
    term unless the law's torque does). Its energy function, where it has one, is
    :meth:`energy`; it certifies no set of the paper's."""

    certified_set = None
    uses_alpha = False
    #: whether the torque uses the neighbours' velocities (the pair errors then carry w_ij)
    uses_velocities = False

    @abc.abstractmethod
    def torque(self, t: float, state: State, pairs: PairErrors) -> Array:
        """The applied input ``u (..., n, m)``."""

    def energy(self, pairs: PairErrors | Array, v: Array) -> Array:
        """The law's energy function ``(...)``; NaN where it has none."""
        return np.full(np.shape(v)[:-2], np.nan)

    def energy_rate(self, state: State, pairs: PairErrors) -> Array | None:
        """``dV/dt`` in closed form where the source gives it, else None."""
        return None

    def _pairs(self, t: float, state: State) -> PairErrors:
        g_nodes, v_nodes = self.nodes(t, state)
        return self.kernel.pairs(g_nodes, v_nodes if self.uses_velocities else None)

    def _solve(self, t, state: State):
        pairs = self._pairs(t, state)
        u = self.torque(t, state, pairs)
        return self.agents.acceleration(state.v, u), pairs, {"torque": u}

    def evaluate(self, t, state: State) -> Evaluation:
        acc, pairs, _ = self._solve(t, state)
        # the recorded input, as for every law, is the one that realises the acceleration (the applied
        # torque to round-off), so that a batch's inputs, computed from the accelerations, are the same
        return Evaluation(acceleration=acc, torque=self.agents.torque(state.v, acc), lyapunov=self.energy(pairs, state.v),
                          lyapunov_agent=None, disagreement=self.kernel.disagreement(pairs), coupling_residual=None,
                          lyapunov_rate=self.energy_rate(state, pairs))

    def lyapunov_and_disagreement(self, t, state: State):
        g_nodes, _ = self.nodes(t, state)
        g_rel = self.kernel.relative(g_nodes)
        return self.energy(g_rel, state.v), self.kernel.disagreement(g_rel)

    def certificate_terms(self, g0: Array, v0: Array):
        raise TypeError(f"law {self.law_name} has no certified set of the paper's")
