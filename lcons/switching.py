"""A consensus law on a graph schedule, integrated across its switches (issue #12).

:class:`SwitchedLaw` builds the law once per topology of a :class:`~lcons.schedule.GraphSchedule`
(objective II's ``L^+`` is factorised once per distinct edge set). :func:`switched_fixed` and
:func:`switched_adaptive` step across the switches: fixed steps land on every switch time (the
step over a switch is cut there), adaptive runs stop at each switch and restart (a new first
step, no FSAL stage and no dense output across it); on the compiled backend a stretch of segments
restarts inside one compiled call (``loops.segments_run``), the same steps as the Python restarts.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import cached_property

import numpy as np

from .graphs import CommunicationGraph
from .integrators.rkmk import Records, State, StepGrid, cut_steps, record
from .objectives.base import ConsensusLaw
from .objectives.pairs import EdgeKernel
from .schedule import GraphSchedule

#: laws (and their steppers) kept built: a periodic schedule revisits a few topologies, which stay;
#: random failures make thousands, each used once, which must not all stay in memory
KEPT_LAWS = 8
#: segment laws kept with a small base law for every run on it (ConsensusLaw.remembered: a sweep's
#: members of one point share their point's law, and a small graph's failures make a few of its
#: 2^links topologies over and over)
SHARED_LAWS = 64


def _kept(cache: dict, key, make, most: int | None = None):
    """``cache[key]``, made on a miss; the oldest entry goes past ``most`` (KEPT_LAWS)."""
    if key not in cache:
        if len(cache) >= (KEPT_LAWS if most is None else most):
            cache.pop(next(iter(cache)))
        cache[key] = make()
    return cache[key]


class SwitchedLaw:
    """``law``'s objective, agents, error function, gains and reference on each topology of ``schedule``."""

    def __init__(self, law: ConsensusLaw, schedule: GraphSchedule):
        if schedule.n_agents != law.agents.n:
            raise ValueError(f"the schedule has {schedule.n_agents} agents, the law {law.agents.n}")
        self.base = law
        self.schedule = schedule
        self._laws: dict[int, ConsensusLaw] = {}
        self._cut_off: dict[int, np.ndarray] = {}

    def law(self, topology: int) -> ConsensusLaw:
        def make():
            graph = self.schedule.graph(topology)
            return self.base if np.array_equal(graph.edges(), self.base.graph.edges()) else self.base.on_graph(graph)

        def shared():
            # one law per topology for every run on a small base law, kept with it (with its compiled
            # form: CompiledLaw.of); a large, hybrid or user's law's are each run's own (a new dict)
            laws = self.base.remembered(SwitchedLaw, dict)
            return _kept(laws, self.schedule.topology_key(topology), make, SHARED_LAWS)

        return _kept(self._laws, topology, shared)

    def topology_at(self, t: float) -> int:
        return int(self.schedule.topology_of[self.schedule.segment_at(t)])

    def topologies_at(self, times) -> np.ndarray:
        """:meth:`topology_at` of each of ``times``, at once."""
        return self.schedule.topology_of[self.schedule.segments_at(times)]

    def law_at(self, t: float) -> ConsensusLaw:
        """The law holding at ``t`` (right-continuous: at a switch, the new graph's)."""
        return self.law(self.topology_at(t))

    def disagreement(self, t: float, state: State) -> float:
        """Largest ``|log(g_j^{-1} g_i)|`` over the *union* graph's edges: the disagreement of the
        whole network, which the edges up at ``t`` alone would hide (two components that drift
        apart, or no edge at all)."""
        g_nodes, _ = self.base.nodes(t, state)
        return self.disagreement_of(g_nodes)

    def disagreement_of(self, g_nodes: np.ndarray) -> np.ndarray:
        """:meth:`disagreement` of the nodes ``(..., N, d, d)``, over leading axes."""
        return self._union.disagreement(self._union.relative(g_nodes))

    @cached_property
    def _union(self) -> EdgeKernel:
        return EdgeKernel(self.schedule.union(), self.base.psi)

    def cut_off(self, t: float) -> np.ndarray:
        """``(n,)``: which agents the reference cannot reach at ``t`` (objective III's graph)."""
        def make():
            cut = np.zeros(self.schedule.n_agents, dtype=bool)
            cut[self.schedule.connectivity(k)[1]] = True
            return cut

        k = self.topology_at(t)
        return _kept(self._cut_off, k, make)

    def active_links(self, t: float) -> int:
        return int(self.schedule.masks[self.schedule.segment_at(t)].sum())

    def active_links_at(self, times) -> np.ndarray:
        """:meth:`active_links` at each of ``times``, at once."""
        return self.schedule.masks[self.schedule.segments_at(times)].sum(axis=-1)

    def switches(self, t0: float, t_final: float) -> np.ndarray:
        s = self.schedule.switch_times()
        return s[(s > t0) & (s < t_final)]


class SwitchedUnion(SwitchedLaw):
    """Members' switched laws side by side (lcons.ensemble), when they switch together: their schedules
    have the same segments and the same links up in each, each over its own graph's links. Topology
    ``k``'s law is the union of the members' laws on their topology ``k`` (ConsensusLaw.union: their
    own gains, inertias and weights), so each member's accelerations are its solo run's; the schedule
    read for times and topologies is the first member's, which is every member's."""

    def __init__(self, members: list[SwitchedLaw]):
        first = members[0].schedule
        for member in members[1:]:
            s = member.schedule
            if not (s.links.shape == first.links.shape and np.array_equal(s.starts, first.starts)
                    and np.array_equal(s.masks, first.masks)):
                raise ValueError("members of a switching union share their schedule's segments and the links up in each")
        self.parts = list(members)
        self.base = ConsensusLaw.union([m.base for m in members])
        self.schedule = first
        self._laws = {}
        self._cut_off = {}

    def law(self, topology: int) -> ConsensusLaw:
        def make():
            laws = [m.law(topology) for m in self.parts]
            if all(law is m.base for law, m in zip(laws, self.parts)):
                return self.base  # the graph at t0: the law the run's stepper was loaded for
            return ConsensusLaw.union(laws)

        return _kept(self._laws, topology, make)

    @cached_property
    def _union(self) -> EdgeKernel:
        """Each member's links ever up, side by side: disagreements per member, ``(..., B)``. A kernel,
        not a law: objective III's links ever up may hold a directed cycle (2 -> 3 in one segment,
        3 -> 2 in another), which a law's solve order refuses and a distance needs no order for."""
        ref = self.base.reference
        graph = CommunicationGraph.union([m.schedule.union() for m in self.parts], ref is not None and ref.count > 1)
        return EdgeKernel(graph, self.base.psi, len(self.parts))

    def cut_off(self, t: float) -> np.ndarray:
        return np.concatenate([m.cut_off(t) for m in self.parts])


#: ``stepper_for(law) -> (stepper, rhs)``, on the run's backend
StepperFactory = Callable[[ConsensusLaw], tuple]


class _Steppers:
    """One stepper per topology, made on first use."""

    def __init__(self, switched: SwitchedLaw, factory: StepperFactory):
        self.switched, self.factory, self._made = switched, factory, {}

    def at(self, t: float) -> tuple:
        k = self.switched.topology_at(t)
        return _kept(self._made, k, lambda: self.factory(self.switched.law(k)))


class _Segment:
    """A hybrid law's memory over one segment: resumed (links first seen get theirs), not restarted."""

    def __init__(self, law: ConsensusLaw):
        self.law = law

    def start(self, t: float, state: State) -> None:
        self.law.resume(t, state)

    def jump(self, t: float, state: State) -> bool:
        return self.law.jump(t, state)


def switched_fixed(switched: SwitchedLaw, factory: StepperFactory, state: State, grid: StepGrid, every: int,
                   driven_velocity=None, blocks: bool = False) -> Iterator[tuple[int, float, State]] | Iterator[Records]:
    """Fixed steps on ``grid``, each step containing a switch cut at it; records at every
    ``every``-th grid step and the last, as :func:`lcons.integrators.rkmk.iterate` (``blocks``: as
    :class:`~lcons.integrators.rkmk.Records` of one). A hybrid law's memory starts at ``t0``,
    resumes as each topology takes over and jumps after every step."""
    steppers = _Steppers(switched, factory)
    switches = switched.switches(grid.t0, grid.t_final)
    hybrid = switched.base.hybrid
    current = None

    def step(t: float, h: float, state: State) -> State:
        nonlocal current
        mid = t + 0.5 * h
        stepper, rhs = steppers.at(mid)
        if hybrid:
            law = switched.law_at(mid)
            if law is not current:
                law.resume(t, state)
                current = law
        state = stepper.step(rhs, t, h, state, driven_velocity)
        if hybrid:
            current.jump(t + h, state)
            after = switched.law_at(t + h)  # at a switch the next topology's law records the state: resumed now
            if after is not current:
                after.resume(t + h, state)
                current = after
        return state

    if hybrid:
        current = switched.law_at(grid.t0)
        current.start(grid.t0, state)
    last = len(grid) - 1
    emit = Records.one if blocks else record
    yield emit(0, grid.t0, state)
    for n, t, h, ends in cut_steps(grid, switches):
        state = step(t, h, state)
        if ends and ((n + 1) % every == 0 or n + 1 == last):
            yield emit(n + 1, grid[n + 1], state)


def switched_adaptive(switched: SwitchedLaw, factory: StepperFactory, integ, state: State, t0: float, t_final: float,
                      outs: np.ndarray | None, every: int | None, driven_velocity=None,
                      blocks: bool = False) -> Iterator[tuple[int, float, State]] | Iterator[Records]:
    """``integ`` (an :class:`~lcons.integrators.adaptive.AdaptiveRKMK`) run segment by segment,
    restarted at each switch on the new topology's stepper; records at ``outs`` (or every
    ``every``-th accepted step of a segment and at its end), each yielded once (``blocks``: as
    :class:`~lcons.integrators.rkmk.Records`, a compiled stretch's in one)."""
    steppers = _Steppers(switched, factory)
    bounds = np.concatenate([[t0], switched.switches(t0, t_final), [t_final]])
    steps = 0
    hybrid = switched.base.hybrid
    emit = Records.one if blocks else record
    compiled = None if hybrid else getattr(steppers.at(t0)[0], "segments_loop", None)
    if compiled is not None:
        pending = 0 if outs is None else int(np.searchsorted(outs, t0, side="right"))
        runner = compiled(integ, t0, state, outs, pending, every)
        if runner is not None:
            for _ in range(pending if outs is not None else 1):  # the records at t0, as iterate yields them first
                yield emit(0, float(t0), state)
            yield from _compiled_segments(switched, steppers, runner, bounds, blocks)
            return
    if hybrid:
        switched.law_at(t0).start(t0, state)
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        a, b = float(a), float(b)
        stepper, rhs = steppers.at(0.5 * (a + b))
        memory = _Segment(switched.law_at(0.5 * (a + b))) if hybrid else None
        integ.stepper = stepper
        if outs is not None:
            lo = np.searchsorted(outs, a, side="left" if k == 0 else "right")
            inside = outs[lo:np.searchsorted(outs, b, side="right")]
            seg_outs = inside if inside.size and inside[-1] == b else np.append(inside, b)
            wanted = set(inside.tolist())
            for n, t, s in integ.iterate(rhs, state, a, b, seg_outs, driven_velocity, memory=memory):
                state = s
                if hybrid and t == b:  # recorded by the next topology's law (right-continuous): resumed first
                    switched.law_at(b).resume(b, s)
                if t in wanted:
                    yield emit(steps + n, t, s)
        else:
            for n, t, s in integ.iterate(rhs, state, a, b, None, driven_velocity, every=every, memory=memory):
                state = s
                if hybrid and t == b:
                    switched.law_at(b).resume(b, s)
                if n > 0 or k == 0:
                    yield emit(steps + n, t, s)
        steps = integ.stats.accepted


def _compiled_segments(switched: SwitchedLaw, steppers: _Steppers, runner, bounds: np.ndarray, blocks: bool):
    """The segments between ``bounds`` on ``runner`` (a :class:`~lcons.kernels.stepper.CompiledSegments`)
    in stretches of as many topologies as a call takes (and a run keeps built), each stretch's
    parameter tuples handed over at once."""
    most = min(KEPT_LAWS, runner.capacity)
    k0, count = 0, bounds.size - 1
    while k0 < count:
        slot_of: dict[int, int] = {}
        params, slots = [], []
        k = k0
        while k < count:
            mid = 0.5 * (bounds[k] + bounds[k + 1])
            topology = switched.topology_at(mid)
            if topology not in slot_of:
                if len(slot_of) == most:
                    break
                slot_of[topology] = len(params)
                params.append(steppers.at(mid)[0].law.params)
            slots.append(slot_of[topology])
            k += 1
        yield from runner.run(bounds[k0:k + 1], np.array(slots, dtype=np.int64), params, blocks)
        k0 = k

