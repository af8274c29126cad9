"""A law closed through real links and actuators around bodies of their own inertia.

The law (built with the inertia it believes) sees its links through :class:`Links`; the input it
commands, ``u_c = I_law v'_law - ad*_v (I_law v)``, passes the actuators; the bodies, with the
plant's inertia, get the applied input plus the disturbance. With none of that configured a run
never builds a :class:`Loop` (today's closed loop, bit for bit).
"""

from __future__ import annotations

import numpy as np

from ..groups.base import Array
from ..integrators.rkmk import State
from ..mechanics import Agents
from ..objectives.base import ConsensusLaw, Evaluation
from ..sampling import member_seed
from .actuation import Actuation, RandomDisturbance, StackedDisturbance
from .communication import BREAK_TOLERANCE, Communication, Links
from .history import History, hermite_weights, history_start


class Loop:
    """The closed loop of ``law`` with ``plant`` bodies, ``communication`` links and ``actuation``.

    Integrators drive it through :meth:`rhs`, :meth:`start` / :meth:`jump` (its memory: samples,
    and a hybrid law's own), :meth:`begin` / :meth:`accepted` (its history) and :meth:`breaks`;
    records come from :meth:`record`.
    """

    def __init__(self, law: ConsensusLaw, plant: Agents | None = None, communication: Communication | None = None,
                 actuation: Actuation | None = None):
        self.law = law
        self.plant = law.agents if plant is None else plant
        self.communication = communication if communication is not None and not communication.ideal else None
        self.actuation = actuation or Actuation()
        self.links: Links | None = None
        self.history: History | None = None
        self._step_start = 0.0
        self._next_sample = 0
        self._samples = np.empty(0)
        self._sample_owners = None  #: (S, B): which members' instants the samples are (their own periods)
        self.switched = None  #: the law on every topology of a switching graph (set by for_run)
        self._links_only = self.plant is law.agents and self.actuation.saturation is None and not self.actuation.disturbances

    def for_run(self, schedule=None) -> "Loop":
        """A loop of its own for one run: the same settings around a copy of the law (whose kernel
        this loop sets while it evaluates), on ``schedule``'s topologies if the graph switches, with
        no history or samples yet. Runs of one problem, in turn or in threads, share nothing."""
        law = self.law._remade(self.law.agents, self.law.graph, self.law.segment)
        plant = law.agents if self.plant is self.law.agents else self.plant
        loop = Loop(law, plant, self.communication, self.actuation)
        if schedule is not None:
            if law.hybrid:
                raise ValueError("a hybrid law (a memory per link) runs with real links on a fixed graph only")
            from ..switching import SwitchedLaw  # noqa: PLC0415 - switching imports the laws, as this module does

            loop.switched = SwitchedLaw(law, schedule)
        return loop

    @property
    def batchable(self) -> bool:
        """Whether Monte Carlo members can run as one problem (:meth:`copies`): they share a sample grid
        (no jitter) and the law keeps no memory per link."""
        comm = self.communication
        return not self.law.hybrid and (comm is None or comm.jitter == 0)

    def copies(self, count: int, member_seeds: list[int]) -> "Loop":
        """The loop of ``count`` members as one problem of ``count`` disjoint copies of the agents
        (lcons.ensemble): delays repeated per copy; member ``b``'s noise and random disturbances drawn
        from the scenario's seed followed by ``member_seeds[b]``, as its solo run draws them."""
        if not self.batchable:
            raise ValueError("members with sample jitter or a hybrid law run one at a time")
        law = self.law.copies(count)
        plant = law.agents if self.plant is self.law.agents else self.plant.copies(count)
        return Loop._side_by_side([self] * count, member_seeds, law, plant)

    @staticmethod
    def union(loops: "list[Loop]", member_seeds: list[int | None]) -> "Loop":
        """Members of scenarios that differ in numbers as one problem (lcons.ensemble): the union of their
        laws (:meth:`ConsensusLaw.union`: gains, inertias, weights, graphs) and of their plants, each with
        its own saturation bounds, noise levels and delays; member ``b`` draws its noise and random
        disturbances as its solo run does (``member_seeds[b]``: its Monte Carlo seed, or None)."""
        first = loops[0]
        if not all(loop.batchable for loop in loops):
            raise ValueError("members with sample jitter or a hybrid law run one at a time")
        comms = [loop.communication for loop in loops]
        if any((c is None) != (comms[0] is None) for c in comms) or comms[0] is not None and len(
                {(c.model, c.sample_period is None, c.noise is None) for c in comms}) > 1:
            raise ValueError("members of a union share their links' model, whether they sample and whether they are noisy")
        sats = [loop.actuation.saturation for loop in loops]
        if any((x is None) != (sats[0] is None) for x in sats) or \
                any(len(loop.actuation.disturbances) != len(first.actuation.disturbances) for loop in loops):
            raise ValueError("members of a union share whether they saturate and what disturbs them")
        law = ConsensusLaw.union([loop.law for loop in loops])
        if law.reference is not None and law.reference.count > 1:  # a link's history holds one driven node
            raise ValueError("members of a union through real loops share their reference")
        mismatch = any(loop.plant is not loop.law.agents for loop in loops)
        plant = Agents.union([loop.plant for loop in loops]) if mismatch else law.agents
        return Loop._side_by_side(loops, member_seeds, law, plant)

    @staticmethod
    def _side_by_side(loops: "list[Loop]", member_seeds: list[int | None], law: ConsensusLaw, plant: Agents) -> "Loop":
        """The loop of ``loops``' members side by side around ``law`` and ``plant`` (theirs, side by side)."""
        from dataclasses import replace  # noqa: PLC0415

        def own(seed, member):  # a member's draws: the scenario's seed, then its Monte Carlo seed if it has one
            return seed if member is None else member_seed(seed, member)

        first = loops[0]
        comm = first.communication
        if comm is not None:
            noise = comm.noise
            if noise is not None:
                noises = [loop.communication.noise for loop in loops]
                seeds = tuple(own(x.seed, s) for x, s in zip(noises, member_seeds))
                if all(x is noise for x in noises):  # copies: one level for every edge
                    noise = replace(noise, blocks=seeds)
                else:
                    noise = type(noise).union(noises, first.law.graph.n_edges, seeds)
            periods = tuple(float(loop.communication.sample_period) for loop in loops) if comm.sample_period else None
            comm = replace(comm, delays=np.concatenate([loop.communication.delays for loop in loops]), noise=noise,
                           member_periods=periods if periods and len(set(periods)) > 1 else None)
        sats = [loop.actuation.saturation for loop in loops]
        saturation = sats[0] if all(x is sats[0] for x in sats) else type(sats[0]).union(sats, first.law.agents.n)
        disturbances = []
        for k, (mask, _) in enumerate(first.actuation.disturbances):
            parts = []
            for loop, s in zip(loops, member_seeds):
                d = loop.actuation.disturbances[k][1]
                parts.append(d.reseeded(own(d.seed, s)) if isinstance(d, RandomDisturbance) else d)
            disturbances.append((mask, StackedDisturbance(tuple(parts))))
        return Loop(law, plant, comm, Actuation(saturation, tuple(disturbances)))

    def law_at(self, t: float) -> ConsensusLaw:
        """The law holding at ``t`` (a switching graph: its topology's, right-continuous)."""
        return self.law if self.switched is None else self.switched.law_at(t)

    # -- what the run needs to know ------------------------------------------------------------
    @property
    def features(self) -> tuple[str, ...]:
        """What its traces add (lcons.trace.variables.TraceContent.loop)."""
        act = self.actuation
        return (("loop",) + (("saturation",) if act.saturation is not None else ())
                + (("disturbance",) if act.disturbances else ()) + (("delay",) if self.delayed else ()))

    def settings(self) -> list[tuple[str, str]]:
        """``(what, in words)`` of each departure from the ideal loop (``lcons validate`` prints them)."""
        rows = []
        comm, act = self.communication, self.actuation
        if comm is not None:
            if comm.delayed:
                taus = comm.delays
                spread = f"{taus[0]:g} s on every link" if np.all(taus == taus[0]) else \
                    f"{np.min(taus):g} to {np.max(taus):g} s per link"
                what = "the relative states are" if comm.model == "relative" else "the neighbour's state is"
                rows.append(("delay", f"{spread} ({comm.model}: {what} that old; constant history before t = 0)"))
            if comm.sample_period is not None:
                jitter = f", each instant late by up to {comm.jitter:g} s" if comm.jitter else ""
                rows.append(("sampling", f"every {comm.sample_period:g} s{jitter}; neighbour information held between samples"))
            if comm.noise is not None:
                rows.append(("noise", f"Gaussian at each sample: relative element std {_std(comm.noise.element_std)}, "
                                      f"neighbour velocity std {_std(comm.noise.velocity_std)} (SI, per component)"))
        if act.saturation is not None:
            sat = act.saturation
            limits = (("torque", sat.torque, "N m"), ("force", sat.force, "N"))
            bounds = ", ".join(f"{name} {bound:g} {unit}" for name, bound, unit in limits if np.isfinite(bound))
            how = "the norm of each block" if sat.mode == "norm" else "each component"
            rows.append(("saturation", f"{bounds} ({how})"))
        for _, d in act.disturbances:
            rows.append(("disturbance", type(d).__name__.replace("Disturbance", "").lower()))
        if self.plant is not self.law.agents:
            rows.append(("model mismatch", "the law believes controller.inertia; the bodies have agents.inertia"))
        return rows

    def assumption_broken(self) -> str:
        """Which of the theorems' assumptions (exact instant information, unbounded inputs, a known
        model, no disturbance) this loop drops, in words."""
        return "the theorems assume exact, instant information, unbounded inputs and a known model; this loop has " + \
            ", ".join(what for what, _ in self.settings())

    def attributes(self) -> dict[str, object]:
        """Trace attributes: the settings as numbers (the resolved scenario in ``config`` has them all)."""
        out: dict[str, object] = {"loop": "; ".join(f"{k}: {v}" for k, v in self.settings())}
        comm, sat = self.communication, self.actuation.saturation
        if comm is not None:
            out.update(delay_model=comm.model, delay_max_s=float(np.max(comm.delays, initial=0.0)),
                       sample_period_s=float(comm.sample_period or 0.0), jitter_s=float(comm.jitter))
        if sat is not None:
            out.update(saturation_torque_N_m=float(sat.torque), saturation_force_N=float(sat.force), saturation_mode=sat.mode)
        out["model_mismatch"] = int(self.plant is not self.law.agents)
        return out

    @property
    def delayed(self) -> bool:
        return self.communication is not None and self.communication.delayed

    @property
    def shortest_delay(self) -> float:
        return float(np.min(self.communication.delays[self.communication.delays > 0])) if self.delayed else np.inf

    def breaks(self, t0: float, t_final: float, order: int) -> Array:
        """Times steps must land on: samples, deliveries, delay breaking points, disturbance jumps."""
        parts = [self.actuation.jumps(t0, t_final)]
        if self.communication is not None:
            parts.append(self.communication.breaks(t0, t_final, order))
        if self.switched is not None:
            parts.append(self.switched.switches(t0, t_final))
        times = np.unique(np.concatenate(parts))
        times = times[(times > t0) & (times < t_final)]
        # one instant reached two ways (3 x 0.1 and 0.1 + 0.2, a sample and a delay's multiple) is one break
        keep = np.ones(times.size, dtype=bool)
        last = -np.inf
        for k, t in enumerate(times):
            if t - last <= BREAK_TOLERANCE * max(1.0, abs(t)):
                keep[k] = False
            else:
                last = t
        return times[keep]

    def prepare(self, state: State, t0: float, t_final: float, weights=None) -> None:
        """Set up the history (``weights``: the interpolant's, or None for fixed steps' Hermite) and samples."""
        comm = self.communication
        self._next_sample = 0
        if comm is None:
            return
        edges = self.law.graph if self.switched is None else self.switched.schedule.union()
        history = None
        if comm.delayed and comm.sample_period is None:
            ref = self.law.reference
            history = History(self.law.group, history_start(state), t0, float(np.max(comm.delays)),
                              hermite_weights if weights is None else weights,
                              None if ref is None else ref.velocity.value)
        self.history = history
        self.links = Links(comm, self.law.group, edges.receiver, edges.sender, history)
        if comm.sample_period is not None:
            self._samples = comm.sample_times(t0, t_final)
            self._sample_owners = comm.sample_owners(self._samples, t0, t_final)

    # -- memory: samples and a hybrid law's links ----------------------------------------------
    def _take_samples(self, t: float, state: State) -> bool:
        taken = False
        tol = BREAK_TOLERANCE * max(1.0, abs(t))
        while self._next_sample < self._samples.size and self._samples[self._next_sample] <= t + tol:
            g, v = self.law.nodes(t, state)
            owners = self._sample_owners
            self.links.sample(t, g, v, None if owners is None else owners[self._next_sample])
            self._next_sample += 1
            taken = True
        return taken

    def start(self, t: float, state: State) -> None:
        self._step_start = t
        if self.links is not None and self._samples.size:
            self._take_samples(t, state)
        if self.law.hybrid:  # its memory is set from what its links show it
            with self._seen(self.law, t, state):
                self.law.start(t, state)

    def jump(self, t: float, state: State) -> bool:
        sampled = self.links is not None and self._samples.size and self._take_samples(t, state)
        self._step_start = t
        jumped = False
        if self.law.hybrid:
            with self._seen(self.law, t, state):
                jumped = self.law.jump(t, state)
        return bool(sampled) or jumped

    # -- history -------------------------------------------------------------------------------
    def begin(self, t: float) -> None:
        self._step_start = t

    def accepted(self, integ, rhs, step, driven_velocity) -> None:
        """An adaptive step: its dense output's stages (DOP853's extra ones evaluated once) join the history."""
        if self.history is None:
            return
        integ.dense(rhs, step, [], driven_velocity)
        st = step.dense_stages or step.stages
        r, h = st.k.count, step.h
        Ud = h * st.kd.buf[:r] if st.kd else None
        self.history.append(step.t, h, step.start, h * st.k.buf[:r], h * st.l.buf[:r], Ud)

    def hermite(self, t: float, h: float, start: State, end: State, end_u: Array, first, last, driven_u=None,
                driven_velocity=None) -> None:
        """A fixed step's cubic Hermite in the chart at its start: ``end_u`` its increment, ``first``
        and ``last`` the field at its ends (``driven_u``: the driven element's increment)."""
        if self.history is None:
            return
        G = self.law.group
        U = np.stack([h * first[0], end_u, h * G.dexpinv(end_u, last[0])])
        V = np.stack([h * first[1], end.v - start.v, h * last[1]])
        Ud = None
        if driven_u is not None:
            Ud = np.stack([h * driven_velocity(t), driven_u, h * G.dexpinv(driven_u, driven_velocity(t + h))])
        self.history.append(t, h, start, U, V, Ud)

    # -- the field -----------------------------------------------------------------------------
    def _seen(self, law: ConsensusLaw, t: float, state: State):
        return _Seeing(self, law, t, state)

    def _input(self, law: ConsensusLaw, t: float, state: State) -> tuple[Array, Array, Array, Array | None, Array | None]:
        """``(law's acceleration, commanded, applied, saturated agents or None, disturbance or None)``."""
        with self._seen(law, t, state):
            acc = law.acceleration(t, state)
        u_c = law.agents.torque(state.v, acc)
        u, saturated = self.actuation.applied(u_c)
        return acc, u_c, u, saturated, self.actuation.disturbance(t, self._step_start, u.shape)

    def _acceleration(self, state: State, acc: Array, u: Array, saturated: Array | None, d: Array | None) -> Array:
        """The bodies' acceleration; where nothing stands between law and body (the agent unclipped, no
        disturbance, the model known) the law's own, bit for bit, not its torque's round trip."""
        if self.plant is self.law.agents and d is None:
            if saturated is None or not np.any(saturated):
                return acc
            return np.where(saturated[..., None], self.plant.acceleration(state.v, u), acc)
        return self.plant.acceleration(state.v, u if d is None else u + d)

    def rhs(self, t: float, state: State) -> tuple[Array, Array]:
        law = self.law_at(self._step_start)  # steps never straddle a switch: the law of the step's start
        if self._links_only:  # the law's own acceleration, from what it sees
            with self._seen(law, t, state):
                return state.v, law.acceleration(t, state)
        acc, _, u, saturated, d = self._input(law, t, state)
        return state.v, self._acceleration(state, acc, u, saturated, d)

    def applied(self, t: float, state: State) -> Array:
        """The input the bodies get at ``t`` (after the actuators, disturbance excluded)."""
        self._step_start = t
        return self._input(self.law_at(t), t, state)[2]

    def record(self, t: float, state: State) -> tuple[Evaluation, dict[str, Array]]:
        """The law's evaluation at the true state (energies, disagreement) and what the loop adds:
        the applied input replaces the law's, with the commanded one, the disturbance and the
        fraction of agents saturated beside it."""
        self._step_start = t
        law = self.law_at(t)
        ev = law.evaluate(t, state)
        acc, u_c, u, saturated, d = self._input(law, t, state)
        extra = {"agents/u_commanded": u_c}
        if saturated is not None:
            extra["metrics/saturated"] = np.float64(np.mean(saturated))
        if d is not None:
            extra["agents/disturbance"] = d
        acc = self._acceleration(state, acc, u, saturated, d)
        return Evaluation(acceleration=acc, torque=u, lyapunov=ev.lyapunov, lyapunov_agent=ev.lyapunov_agent,
                          disagreement=ev.disagreement, coupling_residual=ev.coupling_residual), extra


def _std(std: Array) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in std) + "]"


class _Seeing:
    """Sets ``law``'s kernel to the links' ends for one evaluation (no-op without communication)."""

    def __init__(self, loop: Loop, law: ConsensusLaw, t: float, state: State):
        self.loop, self.law, self.t, self.state = loop, law, t, state

    def __enter__(self):
        loop, law = self.loop, self.law
        if loop.links is not None:
            g, v = law.nodes(self.t, self.state)
            law.kernel.links = loop.links.ends(law.kernel, self.t, loop._step_start, g, v)

    def __exit__(self, *exc):
        self.law.kernel.links = None
