"""The RKMK stepper on compiled, fused stages: a drop-in :class:`~lcons.integrators.rkmk.RKMK`.

:class:`FusedRKMK` keeps the stepper's interface (``stages``, ``add_stage``, ``combine``,
``step``) and the :class:`~lcons.integrators.rkmk.Stages` record, so the fixed-step loop,
step-size control and dense output of ``lcons.integrators`` drive it unchanged; only the
arithmetic of a step runs compiled (``lcons.kernels.stages``).
"""

from __future__ import annotations

import numba
import numpy as np

from ..integrators.adaptive import AdaptiveRKMK, StepSizeTooSmall
from ..integrators.rkmk import ADVANCE_AGENT_STEPS, RKMK, Records, Slopes, Stages, State
from ..integrators.tableau import ButcherTableau
from . import loops
from . import stages as kernels
from .law import CompiledLaw, driven_elements


def _slopes(buf: np.ndarray, count: int) -> Slopes:
    s = Slopes(buf.shape[0])
    s.buf, s.count = buf, count
    return s


#: from this many agents a run's default is every core (numba's threads, ``NUMBA_NUM_THREADS``): a
#: parallel region costs ~8 us on the 2-core VM (~36 a DOP853 step), and 2 threads measured as fast as
#: one at 4000 agents, 1.1-1.6x faster at 10^4, 1.25x at 3 x 10^4 (docs/benchmarks.md)
THREADS_FROM = 8192


#: the kinds of arguments whose kernels this process has loaded (FusedRKMK.warm_up): numba's types of
#: the state's and the law's arrays, and what of the run decides which kernels it calls
_WARM: set = set()


def _argument_kind(x) -> tuple:
    """What numba's type of ``x`` depends on (an array's dtype, dimensions, layout, writability;
    else its Python type): numba.typeof itself takes ~0.3 ms for a law's arrays."""
    if isinstance(x, np.ndarray):
        return x.dtype.str, x.ndim, x.flags.c_contiguous, x.flags.f_contiguous, x.flags.writeable
    return (type(x),)


def threads_for(threads: int | None, agents: int) -> int:
    """The threads a run of ``agents`` agents uses: ``threads`` when given (at most one per agent),
    else every core from :data:`THREADS_FROM` agents and one below."""
    if threads is None:
        return numba.config.NUMBA_NUM_THREADS if agents >= THREADS_FROM else 1
    return max(1, min(int(threads), agents))


def _on_threads(kernel, *args, threads: int) -> None:
    """``kernel(*args, threads)`` (``threads`` blocks of agents) on numba's threads: ``threads``, at
    most the machine's (``NUMBA_NUM_THREADS``); the calling thread's own count is restored after."""
    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        kernel(*args, threads)
    finally:
        numba.set_num_threads(before)


class FusedRKMK(RKMK):
    """RKMK on ``tableau`` whose stages evaluate ``law`` inside the compiled kernel.

    Its vector field is fixed: ``rhs`` arguments must be ``law.rhs`` (they are checked, so a
    caller cannot believe it is integrating another field).
    """

    def __init__(self, law: CompiledLaw, tableau: ButcherTableau, threads: int = 1):
        super().__init__(law.group, tableau)
        self.law = law
        # one block of agents per thread: each agent's arithmetic is the same in any block, so the
        # numbers do not depend on the threads (kernels.stages)
        self.threads = threads_for(threads, law.law.agents.n)
        s = tableau.stages
        extra = 0 if tableau.dense is None or tableau.dense.A_extra is None else len(tableau.dense.A_extra)
        self.capacity = s + extra  # room for DOP853's dense-output stages
        self._A = np.ascontiguousarray(tableau.A, dtype=float)
        self._c = np.asarray(tableau.c, dtype=float)
        self._fixed_tables = (self._A[:s, :s].copy(), self._c[:s].copy(), np.ascontiguousarray(tableau.b, dtype=float))
        self._E = np.array(tableau.error_vectors, dtype=float).reshape(-1, s) if tableau.is_embedded else np.zeros((1, s))
        self._no_driven = np.eye(law.group.matrix_dim)[None]  # the kernels' driven elements are (R, d, d)
        self._m = law.group.dim

    def warm_up(self, state: State, adaptive: bool, switching: bool = False) -> None:
        """Load (or compile) every kernel a run calls, on ``state`` (``switching``: an adaptive run's
        segments too), once a process for each kind of argument; nothing is kept."""
        driven, _ = self._driven(state)
        kind = (adaptive, switching, self.threads > 1, driven, self.tableau.name, np.ndim(state.g),
                *map(_argument_kind, self.law.params))
        if kind in _WARM:  # a sweep's members of one kind: loaded by the first (~0.5 ms a member)
            return
        self._warm_up(state, adaptive, switching)
        _WARM.add(kind)

    def _warm_up(self, state: State, adaptive: bool, switching: bool) -> None:
        h = 1e-9
        st = self.stages(self.law.rhs, 0.0, h, state)
        end = self.combine(state, h, self.tableau.b, st)
        first = self.law.rhs(0.0, state)  # the adaptive loop's first slope, and every record's input on a union
        if adaptive:
            self.error_norm(h, state, end, st, 1e-6, 1e-9, 1)
            integ = AdaptiveRKMK(self.group, self.tableau, stepper=self)
            self.initial_step(integ, self.law.rhs, 0.0, state, first)
            if self.threads > 1:  # the compiled loop is not used on threads: not loaded (nor compiled)
                return
            loop = CompiledAdaptiveLoop(self, integ, 0.0, state, first, h, np.array([h]), 0, None)
            loop.counts[7] = 1  # one attempted step, whatever becomes of it (a stiff law may reject it)
            loop.call(h, False, h)
            if switching:
                segments = CompiledSegments(self, integ, 0.0, state, np.array([h]), 0, None)
                segments.counts[7] = 1
                for _ in segments.run(np.array([0.0, h]), np.zeros(1, dtype=np.int64), [self.law.params]):
                    pass
        else:
            self.advance(self.law.rhs, np.array([0.0, h]), state)

    def _stage_range(self, rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v) -> None:
        """``kernels.stage_range``; on threads, ``kernels.stage_range_threads``."""
        if self.threads == 1:
            kernels.stage_range(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v)
            return
        _on_threads(kernels.stage_range_threads, rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v,
                    threads=self.threads)

    def _combine(self, weights, h, g0, v0, gd0, driven, K, L, KD, g, v, gd, dim) -> None:
        if self.threads == 1:
            kernels.combine(weights, h, g0, v0, gd0, driven, K, L, KD, g, v, gd, dim)
            return
        _on_threads(kernels.combine_threads, weights, h, g0, v0, gd0, driven, K, L, KD, g, v, gd, dim, threads=self.threads)

    def _field(self, rhs) -> None:
        if rhs != self.law.rhs and rhs is not self.law:
            raise TypeError("FusedRKMK integrates its own compiled law: pass law.rhs as the vector field")

    def _driven(self, state: State) -> tuple[bool, np.ndarray]:
        if state.g_driven is None:
            return False, self._no_driven
        return True, driven_elements(state.g_driven, self.law.params[10].shape[0])

    def stages(self, rhs, t, h, state: State, driven_velocity=None, first=None) -> Stages:
        self._field(rhs)
        g0 = np.ascontiguousarray(state.g, dtype=float)
        v0 = np.ascontiguousarray(state.v, dtype=float)
        if g0.ndim != 3:
            raise ValueError("compiled kernels take one scenario at a time: g must be (n, d, d)")
        driven, gd0 = self._driven(state)
        cap, n = self.capacity, v0.shape[0]
        m = self._m
        K, L, KD = np.empty((cap, n, m)), np.empty((cap, n, m)), np.zeros((cap, gd0.shape[0], m))
        i0 = 0
        if first is not None:
            K[0], L[0] = first
            if driven:
                KD[0] = np.reshape(self.law.driven_velocity(t), KD.shape[1:])
            i0 = 1
        s = self.tableau.stages
        last_v = np.empty_like(v0)
        self._stage_range(self._A[i0:], t + self._c[i0:] * h, i0, float(h), g0, v0, gd0, driven, K, L, KD,
                          self.law.params, last_v)
        st = Stages(driven=driven, capacity=cap, k=_slopes(K, s), l=_slopes(L, s), kd=_slopes(KD, s if driven else 0))
        st.last = (last_v, L[s - 1])
        st.evaluations = s - i0
        return st

    def add_stage(self, rhs, ti, h, state: State, row, st: Stages, driven_velocity=None, raw=None) -> None:
        """One more stage (DOP853's dense-output stages), into ``st``'s buffers."""
        self._field(rhs)
        if raw is not None:
            raise ValueError("FusedRKMK.add_stage evaluates the stage itself")
        driven, gd0 = self._driven(state)
        i = st.l.count
        kd = st.kd.buf if st.kd.buf is not None else np.zeros((st.l.buf.shape[0], 1, self._m))
        last_v = np.empty_like(np.asarray(state.v, dtype=float))
        self._stage_range(np.asarray(row, dtype=float)[None, :i], np.array([float(ti)]), i, float(h),
                          np.ascontiguousarray(state.g, dtype=float), np.ascontiguousarray(state.v, dtype=float),
                          gd0, driven, st.k.buf, st.l.buf, kd, self.law.params, last_v)
        st.k.count = st.l.count = i + 1
        if driven:
            st.kd.count = i + 1
        st.last = (last_v, st.l.buf[i])
        st.evaluations += 1

    def combine(self, state: State, h, weights, st: Stages) -> State:
        driven, gd0 = self._driven(state)
        g0 = np.ascontiguousarray(state.g, dtype=float)
        v0 = np.ascontiguousarray(state.v, dtype=float)
        g, v, gd = np.empty_like(g0), np.empty_like(v0), np.empty_like(gd0)
        kd = st.kd.buf if st.kd.buf is not None else np.zeros((st.l.buf.shape[0], 1, self._m))
        self._combine(np.ascontiguousarray(weights, dtype=float), float(h), g0, v0, gd0, driven and bool(st.kd),
                      st.k.buf, st.l.buf, kd, g, v, gd, self.law.params[25])
        return State(g=g, v=v, g_driven=gd.reshape(np.shape(state.g_driven)) if driven and st.kd else state.g_driven)

    def advance(self, rhs, times: np.ndarray, state: State) -> State:
        """``state`` stepped along ``times`` (fixed steps), every step as :meth:`step` takes it, in one
        compiled call: a small problem's steps then cost microseconds, not Python's tens (on threads,
        a large problem's steps run one call each: Python's share is small there)."""
        return self.advance_recording(rhs, times, state, np.zeros(0, dtype=np.int64))[1]

    def record_capacity(self, state: State) -> int:
        """The most records one :meth:`advance_recording` call is given (``lcons.integrators.rkmk.iterate``):
        :data:`RECORDS_PER_CALL`, fewer when they would hold over :data:`RECORD_VALUES` values."""
        return max(1, min(RECORDS_PER_CALL, RECORD_VALUES // max(1, np.size(state.g) + np.size(state.v))))

    def advance_recording(self, rhs, times: np.ndarray, state: State, marks: np.ndarray) -> tuple[State, State]:
        """:meth:`advance`, and the states after steps ``marks`` (increasing, 1 .. ``len(times) - 1``)
        copied out on the way, stacked along a leading axis (``g (len(marks), n, d, d)``): a run's
        records between two calls cost no call each."""
        self._field(rhs)
        marks = np.ascontiguousarray(marks, dtype=np.int64)
        if self.threads > 1:
            states, j = [], 0
            for q in range(len(times) - 1):
                state = self.step(rhs, float(times[q]), float(times[q + 1] - times[q]), state,
                                  self.law.driven_velocity)
                if j < marks.size and marks[j] == q + 1:
                    states.append(state)
                    j += 1
            return _stacked(states, state), state
        driven, gd0 = self._driven(state)
        g = np.array(state.g, dtype=float)
        v = np.array(state.v, dtype=float)
        gd = np.array(gd0, dtype=float)
        cap, n, count = self.capacity, v.shape[0], marks.size
        K, L, KD = np.empty((cap, n, self._m)), np.empty((cap, n, self._m)), np.zeros((cap, gd.shape[0], self._m))
        out_g, out_v, out_gd = np.empty((count,) + g.shape), np.empty((count,) + v.shape), np.empty((count,) + gd.shape)
        loops.advance(*self._fixed_tables, np.ascontiguousarray(times, dtype=float), marks, g, v, gd, driven, K, L, KD,
                      self.law.params, out_g, out_v, out_gd)
        shape = np.shape(state.g_driven)
        if not driven:
            return State(out_g, out_v, None), State(g, v, None)
        return State(out_g, out_v, out_gd.reshape((count,) + shape)), State(g, v, gd.reshape(shape))

    def initial_step(self, integ, rhs, t0: float, state: State, first) -> float:
        """``integ``'s starting step from the field ``first`` at ``t0`` (``AdaptiveRKMK.initial_step``),
        compiled: a switching graph restarts at every switch, where numpy's took ~25 us of Python."""
        self._field(rhs)
        driven, gd0 = self._driven(state)
        return float(loops.initial_step(
            float(t0), np.ascontiguousarray(state.g, dtype=float), np.ascontiguousarray(state.v, dtype=float), gd0,
            driven, self.law.params, np.ascontiguousarray(first[0], dtype=float),
            np.ascontiguousarray(first[1], dtype=float), integ.rtol, integ.atol, float(integ.max_step),
            int(self.tableau.error_order), integ.members))

    def adaptive_loop(self, integ, rhs, t0: float, state: State, first, h: float, outs, pending: int,
                      every: int | None):
        """``integ``'s step loop from ``state`` compiled (:class:`CompiledAdaptiveLoop`), or None on
        threads (the parallel kernels are called from Python a step at a time: where threads pay, a
        step costs milliseconds) and for records between
        steps of a tableau without dense output (the Python loop says what is wrong)."""
        self._field(rhs)
        if self.threads > 1 or (outs is not None and self.tableau.dense is None):
            return None
        return CompiledAdaptiveLoop(self, integ, t0, state, first, h, outs, pending, every)

    def segments_loop(self, integ, t0: float, state: State, outs, pending: int, every: int | None):
        """A switching graph's segments compiled (:class:`CompiledSegments`), on the conditions of
        :meth:`adaptive_loop`, or None."""
        if self.threads > 1 or (outs is not None and self.tableau.dense is None):
            return None
        return CompiledSegments(self, integ, t0, state, outs, pending, every)

    def error_norm(self, h, start: State, end: State, st: Stages, rtol: float, atol: float, members: int = 1) -> float:
        """``AdaptiveRKMK.error_norm``, compiled: the largest over ``members`` equal blocks of agents."""
        if start.v.shape[0] % members:
            raise ValueError(f"{start.v.shape[0]} agents do not split into {members} equal members")
        driven = start.g_driven is not None and end.g_driven is not None and bool(st.kd)
        kd = st.kd.buf if st.kd.buf is not None else np.zeros((st.l.buf.shape[0], 1, self._m))
        return float(kernels.error_norm(self._E, self.tableau.error_kind == "dop853", float(h),
                                        np.ascontiguousarray(start.v), np.ascontiguousarray(end.v),
                                        st.k.buf, st.l.buf, kd, driven, float(rtol), float(atol), int(members)))


def _stacked(states: list[State], like: State) -> State:
    """``states`` along a new leading axis (none: empty arrays shaped as ``like``'s)."""
    if not states:
        states_g, states_v = np.empty((0,) + np.shape(like.g)), np.empty((0,) + np.shape(like.v))
        gd = None if like.g_driven is None else np.empty((0,) + np.shape(like.g_driven))
        return State(states_g, states_v, gd)
    gd = None if like.g_driven is None else np.stack([s.g_driven for s in states])
    return State(np.stack([s.g for s in states]), np.stack([s.v for s in states]), gd)


#: the most records one compiled adaptive call holds (and at most RECORD_VALUES values of them)
RECORDS_PER_CALL, RECORD_VALUES = 256, 1 << 18


class CompiledAdaptiveLoop:
    """:meth:`AdaptiveRKMK.iterate`'s loop of steps, records and step-size control run in compiled
    stretches (``loops.adaptive_run``): a small problem's step then costs the kernels' microseconds,
    not Python's tens. Python keeps what happens once a run or once a break (the first step's size,
    the breaks themselves) and hands each stretch's records on. A call is bounded in steps (a stop
    signal waits ~0.1 s at most) and in records held."""

    def __init__(self, stepper: FusedRKMK, integ, t0: float, state: State, first, h: float, outs, pending: int,
                 every: int | None):
        tab = stepper.tableau
        self.stepper, self.integ = stepper, integ
        self.every = 0 if every is None or outs is not None else int(every)  # output times first, as iterate
        self.outs = np.zeros(0) if outs is None else np.ascontiguousarray(outs, dtype=float)
        self.driven, gd0 = stepper._driven(state)
        self.driven_shape = np.shape(state.g_driven)  # (d, d), or a union's members' own (R, d, d)
        self.g = np.array(state.g, dtype=float)
        if self.g.ndim != 3:
            raise ValueError("compiled kernels take one scenario at a time: g must be (n, d, d)")
        self.v = np.array(state.v, dtype=float)
        self.gd = np.array(gd0, dtype=float)
        n, m, cap = self.v.shape[0], stepper._m, stepper.capacity
        self.K, self.L, self.KD = np.empty((cap, n, m)), np.empty((cap, n, m)), np.zeros((cap, gd0.shape[0], m))
        self.first_xi = np.array(first[0], dtype=float)
        self.first_acc = np.array(first[1], dtype=float)
        dense = tab.dense
        self.polynomial = dense is None or dense.kind == "polynomial"
        self.dense_rows = np.zeros((1, 1)) if dense is None else tab.dense_factors
        extra = dense is not None and dense.A_extra is not None
        self.A_extra = np.ascontiguousarray(dense.A_extra, dtype=float) if extra else np.zeros((0, cap))
        self.c_extra = np.ascontiguousarray(dense.c_extra, dtype=float) if extra else np.zeros(0)
        s = tab.stages
        self.tables = (stepper._A[:s, :s].copy(), stepper._c[:s].copy(), np.ascontiguousarray(tab.b, dtype=float),
                       stepper._E, tab.error_kind == "dop853", tab.fsal)
        self.control = np.array([integ.rtol, integ.atol, integ.safety, integ.min_factor, integ.max_factor,
                                 integ.max_step, integ.exponent, 0.0, 0.0, 0.0])
        self.clock = np.array([float(t0), float(h)])
        stats = integ.stats
        budget = max(1, 4 * ADVANCE_AGENT_STEPS // (n * s))
        self.counts = np.array([0, stats.accepted, stats.rejected, stats.evaluations, 0, 1, integ.members, budget,
                                int(pending), 0], dtype=np.int64)
        per_record = n * (self.g.shape[-1] ** 2 + m)
        self._buffers(max(1, min(RECORDS_PER_CALL, RECORD_VALUES // per_record)))

    def _buffers(self, size: int) -> None:
        n, d, m = self.g.shape[0], self.g.shape[-1], self.v.shape[-1]
        self.out_g, self.out_v = np.empty((size, n, d, d)), np.empty((size, n, m))
        self.out_gd = np.empty((size,) + self.gd.shape)
        self.out_n, self.out_t = np.empty(size, dtype=np.int64), np.empty(size)
        self.out_counts = np.empty((size, 3), dtype=np.int64)

    @property
    def t(self) -> float:
        return float(self.clock[0])

    def call(self, stop: float, at_break: bool, t_final: float) -> tuple[int, int]:
        """One compiled call towards ``stop``: ``(records written, status)``; the stats follow."""
        c = self.control
        c[7], c[8], c[9] = float(stop), float(t_final), 1.0 if at_break else 0.0
        written, status = loops.adaptive_run(
            *self.tables, self.polynomial, self.dense_rows, self.A_extra, self.c_extra, c, self.clock, self.counts,
            self.g, self.v, self.gd, self.driven, self.K, self.L, self.KD, self.first_xi, self.first_acc,
            self.stepper.law.params, self.outs, self.every, self.out_g, self.out_v, self.out_gd, self.out_n, self.out_t,
            self.out_counts)
        self._count(self.counts[1:4])
        return written, status

    def _count(self, counts) -> None:
        stats = self.integ.stats
        stats.accepted, stats.rejected, stats.evaluations = (int(x) for x in counts)

    def to(self, stop: float, at_break: bool, t_final: float, blocks: bool = False):
        """Steps until ``stop`` (a break when ``at_break``, else ``t_final``), yielding ``(n, t, state)``
        at each record as ``AdaptiveRKMK.iterate`` does (with ``blocks``, each call's as one
        :class:`~lcons.integrators.rkmk.Records`)."""
        while True:
            written, status = self.call(stop, at_break, t_final)
            yield from self._hand_on(written, status, self.out_n, blocks)
            if status == loops.REACHED:
                return

    def _hand_on(self, written: int, status: int, steps: np.ndarray, blocks: bool):
        """Yield a call's ``written`` records (step numbers ``steps[:written]``), then raise what its
        ``status`` says went wrong, or make room for a step whose records did not fit."""
        final = self.counts[1:4].copy()
        if written and blocks:
            counts = self.out_counts[:written].copy()
            self._count(counts[-1])  # a caller that stops within the block says where (Records.seen)
            yield Records(steps[:written].tolist(), self.out_t[:written].tolist(), State(
                g=self.out_g[:written].copy(), v=self.out_v[:written].copy(),
                g_driven=self.out_gd[:written].reshape((written,) + self.driven_shape).copy() if self.driven else None),
                seen=lambda j: self._count(counts[j]))
        for j in range(0 if blocks else written):
            # a caller that stops at this record (an interrupt, a diverged state) sees the counts
            # the Python loop would have then, not the call's last step's
            self._count(self.out_counts[j])
            yield int(steps[j]), float(self.out_t[j]), State(
                g=self.out_g[j].copy(), v=self.out_v[j].copy(),
                g_driven=self.out_gd[j].reshape(self.driven_shape).copy() if self.driven else None)
        self._count(final)
        t, h = self.t, float(self.clock[1])
        if status == loops.FULL and int(self.counts[9]) > self.out_v.shape[0]:
            self._buffers(int(self.counts[9]))  # one step makes more records than the buffer holds
        elif status == loops.NON_FINITE:
            raise FloatingPointError(f"non-finite error estimate at t = {t:.6g} s")
        elif status == loops.TOO_SMALL:
            raise StepSizeTooSmall(f"step size {h:.3g} s at t = {t:.6g} s is below round-off")
        elif status == loops.NO_START:
            raise StepSizeTooSmall(f"no starting step at t = {t:.6g} s: the field there is too large to take one")


class CompiledSegments(CompiledAdaptiveLoop):
    """``lcons.switching.switched_adaptive``'s restarts and steps over a switching graph's segments in
    compiled stretches (``loops.segments_run``): each segment's law is one of a few parameter tuples
    handed over once a stretch, so a run of a hundred short segments is a few calls, not a hundred
    Python restarts (each its loop's buffers, its first field and its starting step)."""

    #: the parameter tuples a call takes (a stretch's topologies; padded to this many: one compiled form)
    capacity = 8

    def __init__(self, stepper: FusedRKMK, integ, t0: float, state: State, outs, pending: int, every: int | None):
        zeros = np.zeros(np.shape(state.v))
        super().__init__(stepper, integ, t0, state, (zeros, zeros), 0.0, outs, pending, every)
        self.segment = np.array([0, 1], dtype=np.int64)
        self.order = int(stepper.tableau.error_order)
        self.first_step = 0.0 if integ.first_step is None else float(integ.first_step)

    def run(self, bounds: np.ndarray, slots: np.ndarray, laws: list, blocks: bool = False):
        """Segments ``[bounds[k], bounds[k + 1])`` on the parameters ``laws[slots[k]]`` (at most
        :attr:`capacity` tuples), each restarted, yielding ``(n, t, state)`` at each record as
        ``switched_adaptive`` does (``n``: the run's accepted steps; with ``blocks``, each call's
        records as one :class:`~lcons.integrators.rkmk.Records`)."""
        if not 0 < len(laws) <= self.capacity:
            raise ValueError(f"a call takes 1 to {self.capacity} laws, got {len(laws)}")
        laws = tuple(laws) + (laws[0],) * (self.capacity - len(laws))
        bounds = np.ascontiguousarray(bounds, dtype=float)
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        self.segment[:] = 0, 1
        while True:
            written, status = loops.segments_run(
                *self.tables, self.polynomial, self.dense_rows, self.A_extra, self.c_extra, self.control, self.clock,
                self.counts, self.segment, bounds, slots, self.first_step, self.order, self.g, self.v, self.gd,
                self.driven, self.K, self.L, self.KD, self.first_xi, self.first_acc, laws, self.outs, self.every,
                self.out_g, self.out_v, self.out_gd, self.out_n, self.out_t, self.out_counts)
            yield from self._hand_on(written, status, self.out_counts[:, 0], blocks)
            if status == loops.REACHED:
                return
