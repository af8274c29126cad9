"""Runge–Kutta–Munthe-Kaas on ``G^n x R^{nm}``: one stepper, any explicit Butcher tableau.

The group part is advanced in the algebra (``g exp(u)``) and the velocity part as an ordinary
RK method, in the same stages (docs/design.md#integrators). An optional *driven* element, whose body
velocity is a known function of time (the reference of objective III), is advanced in the
same stages, so that every stage sees a consistent reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..groups.base import Array, MatrixLieGroup
from .tableau import ButcherTableau


@dataclass(frozen=True)
class State:
    """Positions ``g (..., n, d, d)``, body velocities ``v (..., n, m)``, optional driven element.

    ``g_driven`` has shape ``(..., d, d)``, one per leading batch index.
    """

    g: Array
    v: Array
    g_driven: Array | None = None


@dataclass(frozen=True)
class Records:
    """Consecutive records of a run handed on together (a compiled call's): one step number and one
    time per record, and ``states``, a :class:`State` whose arrays hold the records along a new
    leading axis (``g (k, ..., n, d, d)``; ``g_driven`` None when the run drives none). A stream of
    them (``iterate(..., blocks=True)``) spares a small run a Python object per record."""

    steps: list[int]
    times: list[float]
    states: State
    #: a consumer that stops within the block calls ``seen(j)``, ``j`` the last record it took: the
    #: stepper's counters are then the ones at that record, as when records come one by one (None:
    #: nothing to set)
    seen: Callable[[int], None] | None = None

    @classmethod
    def one(cls, step: int, t: float, state: State) -> Records:
        """The single record ``(step, t, state)``."""
        gd = state.g_driven
        return cls([step], [t], State(state.g[None], state.v[None], None if gd is None else np.asarray(gd)[None]))

    def __len__(self) -> int:
        return len(self.times)

    def each(self) -> Iterator[tuple[int, float, State]]:
        """``(step, t, state)`` of each record, as the per-record stream yields them."""
        s = self.states
        for j, (step, t) in enumerate(zip(self.steps, self.times)):
            yield step, t, State(s.g[j], s.v[j], None if s.g_driven is None else s.g_driven[j])


def record(step: int, t: float, state: State) -> tuple[int, float, State]:
    """A per-record stream's item (what ``Records.one`` is to a stream of blocks)."""
    return step, t, state


#: ``rhs(t, state) -> (xi, vdot)``: body velocity of every ``g`` (``(..., n, m)``) and the
#: acceleration of ``v``. For a mechanical system ``xi`` is ``state.v``.
VectorField = Callable[[float, State], tuple[Array, Array]]
#: ``velocity(t) -> xi`` of the driven element, ``(..., m)``.
DrivenVelocity = Callable[[float], Array]


class Memory(Protocol):
    """A hybrid closed loop's discrete memory: set at the start, jumping between steps (never
    within one, so that each step integrates a smooth field)."""

    def start(self, t: float, state: State) -> None: ...

    def jump(self, t: float, state: State) -> bool: ...


class Slopes:
    """Stage slopes of one kind, stacked in one buffer (a combination: :func:`weighted_sum` over it)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.buf: np.ndarray | None = None
        self.count = 0

    def append(self, x) -> None:
        x = np.asarray(x, dtype=float)
        if self.buf is None:
            self.buf = np.empty((self.capacity,) + x.shape)
        self.buf[self.count] = x
        self.count += 1

    def __getitem__(self, i: int) -> np.ndarray:
        if not -self.count <= i < self.count:
            raise IndexError(i)
        return self.buf[i % self.count]

    def __len__(self) -> int:
        return self.count

    def __bool__(self) -> bool:
        return self.count > 0

    def combination(self, coefficients: np.ndarray) -> np.ndarray:
        """``sum_i c_i x_i`` over the first ``len(coefficients)`` slopes: :func:`weighted_sum`."""
        return weighted_sum(coefficients, self.buf)

    def extended(self, capacity: int) -> "Slopes":
        """A copy with room for more slopes (DOP853's dense-output stages)."""
        out = Slopes(capacity)
        if self.buf is not None:
            out.buf = np.empty((capacity,) + self.buf.shape[1:])
            out.buf[: self.count] = self.buf[: self.count]
            out.count = self.count
        return out


#: values (terms x vector size) up to which :func:`weighted_sum` forms every product at once
WEIGHTED_SUM_AT_ONCE = 1 << 20


def weighted_sum(coefficients, vectors: np.ndarray) -> np.ndarray:
    """``sum_i c_i vectors[i]`` over ``i < len(coefficients)``: ``c_0 x_0 + c_1 x_1 + ...`` in the order of
    ``i``, by elementwise products and sums (zero terms add exactly, to finite sums: the compiled
    kernels' order, lcons.kernels.stages._combination, which skips them, but for a zero's sign). Not a
    matrix product: BLAS associates a product's sums by the array's width (its tail columns apart),
    so a member's numbers changed, by an ulp, with the members integrated beside it. Small sums form
    the products at once and accumulate them along the first axis, term after term by definition
    (numpy's reduce is pairwise along an axis it makes the inner loop); large ones add term by term,
    with no array of every product."""
    c = np.asarray(coefficients, dtype=float)
    r = c.size
    if r == 0:
        return np.zeros(vectors.shape[1:])
    if r * vectors[0].size <= WEIGHTED_SUM_AT_ONCE:
        # accumulate, not reduce: a reduction whose axis numpy makes the inner loop (a 1-wide member) is pairwise
        return np.add.accumulate(c.reshape((r,) + (1,) * (vectors.ndim - 1)) * vectors[:r], axis=0)[-1]
    total = c[0] * vectors[0]
    for i in range(1, r):
        total += c[i] * vectors[i]
    return total


@dataclass
class Stages:
    """Slopes of one step's stages in the algebra chart at the step's start.

    ``k`` (group part, ``dexpinv(u_i, xi_i)``), ``l`` (accelerations), ``kd`` (driven element);
    ``last`` is the raw field ``(xi, v')`` of the final stage, the next step's first when the
    method is FSAL.
    """

    driven: bool
    capacity: int
    k: Slopes = None  # type: ignore[assignment]
    l: Slopes = None  # type: ignore[assignment]
    kd: Slopes = None  # type: ignore[assignment]
    last: tuple | None = None
    evaluations: int = 0

    def __post_init__(self) -> None:
        for name in ("k", "l", "kd"):
            if getattr(self, name) is None:
                setattr(self, name, Slopes(self.capacity))

    def extended(self, capacity: int) -> "Stages":
        return Stages(self.driven, capacity, self.k.extended(capacity), self.l.extended(capacity), self.kd.extended(capacity))


class RKMK:
    """Fixed-step RKMK method built from ``tableau`` on ``group``.

    Each stage ``i`` forms ``u_i = h sum_j a_ij k_j``, evaluates the field at
    ``(t + c_i h, g exp(u_i), v + h sum_j a_ij l_j)`` and stores
    ``k_i = dexpinv(u_i, xi_i)``, ``l_i = vdot_i``; the step is ``g exp(h sum_i b_i k_i)``.
    With the exact ``dexpinv`` the method keeps the classical order of its tableau.
    """

    def __init__(self, group: MatrixLieGroup, tableau: ButcherTableau):
        self.group = group
        self.tableau = tableau
        # Nonzero entries only: the zero pattern of A is structural (e.g. RK4's 0 in row 3).
        # Rows of A as coefficient vectors over the earlier stages (empty for the first stage).
        self._rows = [tableau.A[i, :i].copy() for i in range(tableau.stages)]

    @property
    def order(self) -> int:
        return self.tableau.order

    def stages(
        self,
        rhs: VectorField,
        t: float,
        h: float,
        state: State,
        driven_velocity: DrivenVelocity | None = None,
        first: tuple[Array, Array] | None = None,
    ) -> "Stages":
        """The stage slopes of one step; ``first`` is the field at ``(t, state)`` if known (FSAL)."""
        st = Stages(driven=state.g_driven is not None and driven_velocity is not None, capacity=self.tableau.stages)
        for i, row in enumerate(self._rows):
            raw = first if (i == 0 and first is not None) else None
            self.add_stage(rhs, t + float(self.tableau.c[i]) * h, h, state, row, st, driven_velocity, raw)
        return st

    def add_stage(self, rhs, ti: float, h: float, state: State, row: np.ndarray, st: Stages, driven_velocity, raw=None) -> None:
        """Evaluate one stage with coefficients ``row`` (``a_ij`` over the earlier stages)."""
        G = self.group
        if np.any(row != 0.0):
            u = h * st.k.combination(row)
            g_driven = state.g_driven
            if st.driven:
                ud = h * st.kd.combination(row)
                g_driven = G.compose(state.g_driven, G.exp(ud))
            Yi = State(g=G.compose(state.g, G.exp(u)), v=state.v + h * st.l.combination(row), g_driven=g_driven)
            xi, vdot = rhs(ti, Yi)
            st.k.append(G.dexpinv(u, xi))
            if st.driven:
                st.kd.append(G.dexpinv(ud, driven_velocity(ti)))
        else:
            # u_i = 0, where dexpinv is the identity.
            xi, vdot = rhs(ti, state) if raw is None else raw
            st.k.append(xi)
            if st.driven:
                st.kd.append(driven_velocity(ti))
        st.l.append(vdot)
        st.last = (np.asarray(xi, dtype=float), st.l[-1])
        st.evaluations += 0 if raw is not None else 1

    def combine(self, state: State, h: float, weights: np.ndarray, st: Stages) -> State:
        """The state ``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` for stage weights ``w``."""
        G = self.group
        g = G.compose(state.g, G.exp(h * st.k.combination(weights)))
        v = state.v + h * st.l.combination(weights)
        g_driven = state.g_driven
        if st.kd:
            g_driven = G.compose(state.g_driven, G.exp(h * st.kd.combination(weights)))
        return State(g=g, v=v, g_driven=g_driven)

    def step(
        self,
        rhs: VectorField,
        t: float,
        h: float,
        state: State,
        driven_velocity: DrivenVelocity | None = None,
    ) -> State:
        """Advance ``state`` from ``t`` to ``t + h``."""
        return self.combine(state, h, self.tableau.b, self.stages(rhs, t, h, state, driven_velocity))


class StepGrid(Sequence):
    """The times of :func:`step_times`, computed on demand: memory does not grow with the steps."""

    def __init__(self, t0: float, t_final: float, dt: float):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        if not t_final > t0:
            raise ValueError(f"t_final ({t_final}) must be after t0 ({t0})")
        self.t0, self.t_final, self.dt = float(t0), float(t_final), float(dt)
        self.steps = max(1, math.ceil((t_final - t0) / dt - 1e-9))

    def __len__(self) -> int:
        return self.steps + 1

    def __getitem__(self, k):
        if isinstance(k, slice):
            return np.array([self[i] for i in range(*k.indices(len(self)))])
        if k < 0:
            k += len(self)
        if not 0 <= k <= self.steps:
            raise IndexError(k)
        # the same operations as t0 + dt * arange(...): the grids agree bit for bit
        return self.t_final if k == self.steps else float(np.float64(self.t0) + np.float64(self.dt) * np.float64(k))

    def span(self, first: int, last: int) -> np.ndarray:
        """``[self[first], ..., self[last]]`` as one array, by the same operations."""
        times = np.float64(self.t0) + np.float64(self.dt) * np.arange(first, last + 1, dtype=np.float64)
        if last == self.steps:
            times[-1] = self.t_final
        return times


#: a cut within this fraction of a step of a grid point is that grid point (no sliver of a step)
SNAP = 1e-9


def cuts_inside(grid: StepGrid, cuts: np.ndarray) -> np.ndarray:
    """The ``cuts`` that :func:`cut_steps` cuts a step at: those inside a step, farther than its
    ``SNAP`` from both its ends (the others land on grid points, and leave the steps as they are).
    Vectorised: a sampled run has a break per sample and per delivery."""
    cuts = np.asarray(cuts, dtype=float)
    cuts = cuts[(cuts > grid.t0) & (cuts < grid.t_final)]
    if not cuts.size:
        return cuts

    def time(k):  # the grid's times by StepGrid's operations
        return np.where(k == grid.steps, grid.t_final, np.float64(grid.t0) + np.float64(grid.dt) * k.astype(np.float64))

    # the step holding each cut (a <= cut < b), then cut_steps' test with that step's own tolerance
    m = np.clip(np.floor((cuts - grid.t0) / grid.dt).astype(np.int64), 0, grid.steps - 1)
    m = np.clip(m - (cuts < time(m)) + (cuts >= time(m + 1)), 0, grid.steps - 1)
    a, b = time(m), time(m + 1)
    tol = SNAP * (b - a)
    return cuts[(cuts > a + tol) & (cuts < b - tol)]


def cut_steps(grid: StepGrid, cuts: np.ndarray) -> Iterator[tuple[int, float, float, bool]]:
    """The steps of ``grid`` cut at ``cuts`` (increasing times where the field changes: switches,
    samples, a delay's breaking points): ``(n, t, h, last)`` per piece, ``n`` the grid step it
    belongs to, ``last`` whether it ends on that step's grid point."""
    q = 0
    for n in range(len(grid) - 1):
        a, b = grid[n], grid[n + 1]
        tol = SNAP * (b - a)
        while q < cuts.size and cuts[q] <= a + tol:
            q += 1
        t = a
        while q < cuts.size and cuts[q] < b - tol:
            s = float(cuts[q])
            yield n, t, s - t, False
            t = s
            q += 1
        yield n, t, b - t, True


def record_stride(output_dt: float, dt: float) -> int:
    """How many fixed steps of ``dt`` there are between records ``output_dt`` apart; ValueError
    unless ``output_dt`` is a whole multiple of ``dt`` (to 1e-9 relative)."""
    ratio = output_dt / dt
    every = int(round(ratio))
    if every < 1 or abs(ratio - every) > 1e-9 * ratio:
        raise ValueError(f"output_dt ({output_dt:g} s) must be a multiple of dt ({dt:g} s)")
    return every


def step_times(t0: float, t_final: float, dt: float) -> np.ndarray:
    """Grid ``t0, t0 + dt, ...`` ending exactly at ``t_final`` (the last step may be shorter).

    A remainder below ``1e-9 dt`` is absorbed into the previous step rather than taken as a
    step of its own, so that ``t_final = N dt`` in floating point gives exactly ``N`` steps.
    (:class:`StepGrid` gives the same times without holding them.)
    """
    grid = StepGrid(t0, t_final, dt)
    times = t0 + dt * np.arange(len(grid), dtype=float)
    times[-1] = t_final
    return times


#: the most agent-steps of one compiled fixed-step call (``iterate``): ~0.1 s at ~1.5 us an agent-step
ADVANCE_AGENT_STEPS = 1 << 16


def iterate(
    stepper: RKMK,
    rhs: VectorField,
    state: State,
    times: Sequence[float],
    record_every: int = 1,
    driven_velocity: DrivenVelocity | None = None,
    memory: Memory | None = None,
    blocks: bool = False,
) -> Iterator[tuple[int, float, State]] | Iterator[Records]:
    """Step along ``times``, yielding ``(index, t, state)`` at ``t[0]``, every
    ``record_every``-th step and at ``t[-1]``; nothing but the current state is kept.
    ``memory`` (a hybrid law's) is started at ``t[0]`` and jumps after every step. With ``blocks``
    the items are :class:`Records`: a compiled call's records in one."""
    if record_every < 1:
        raise ValueError(f"record_every must be >= 1, got {record_every}")
    last = len(times) - 1
    emit = Records.one if blocks else record
    if memory is not None:
        memory.start(float(times[0]), state)
    yield emit(0, float(times[0]), state)
    recording = getattr(stepper, "advance_recording", None)
    if recording is not None and memory is None:  # the compiled stepper: many steps and records a call
        # a call holds the main thread, where signals are handled: at most ADVANCE_AGENT_STEPS agent-steps
        # (~0.1 s) per call keeps a stop prompt; and at most the stepper's record capacity
        most = max(1, ADVANCE_AGENT_STEPS // max(1, np.shape(state.v)[0]))
        capacity = stepper.record_capacity(state)
        n = 0
        while n < last:
            first = (n // record_every + 1) * record_every
            k = min(n + most, last, first + (capacity - 1) * record_every)  # no more marks than the capacity
            marks = list(range(first, k + 1, record_every))
            if k == last and (not marks or marks[-1] != last):
                marks.append(last)
            if len(marks) > capacity:
                del marks[capacity:]
                k = marks[-1]
            span = times.span(n, k) if isinstance(times, StepGrid) else np.array([times[i] for i in range(n, k + 1)])
            offsets = np.array(marks, dtype=np.int64) - n
            recorded, state = recording(rhs, span, state, offsets)
            n = k
            if marks:  # span's times are times[index] (the same operations)
                block = Records(marks, span[offsets].tolist(), recorded)
                if blocks:
                    yield block
                else:
                    yield from block.each()
        return
    for n in range(last):
        state = stepper.step(rhs, float(times[n]), float(times[n + 1] - times[n]), state, driven_velocity)
        if memory is not None:
            memory.jump(float(times[n + 1]), state)
        if (n + 1) % record_every == 0 or n + 1 == last:
            yield emit(n + 1, float(times[n + 1]), state)


@dataclass(frozen=True)
class Trajectory:
    """Recorded states stacked along a leading time axis."""

    time: Array
    g: Array
    v: Array
    g_driven: Array | None = None


def integrate(
    stepper: RKMK,
    rhs: VectorField,
    state: State,
    t0: float,
    t_final: float,
    dt: float,
    record_every: int = 1,
    driven_velocity: DrivenVelocity | None = None,
) -> Trajectory:
    """Integrate with fixed step ``dt`` from ``t0`` to ``t_final`` and stack the records."""
    times, gs, vs, gds = [], [], [], []
    for _, t, s in iterate(stepper, rhs, state, step_times(t0, t_final, dt), record_every, driven_velocity):
        times.append(t)
        gs.append(s.g)
        vs.append(s.v)
        if s.g_driven is not None:
            gds.append(s.g_driven)
    return Trajectory(
        time=np.array(times),
        g=np.stack(gs),
        v=np.stack(vs),
        g_driven=np.stack(gds) if gds else None,
    )
