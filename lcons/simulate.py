"""The library entry point: a fully built problem in, the recorded arrays of the trace out.

``simulate`` integrates a consensus law with a fixed-step or adaptive RKMK method, evaluates
the law's diagnostics at every recorded time, and hands each record, named as in the trace
layout (lcons.trace.variables), to a recorder: memory by default, or a streaming HDF5 writer.
It stops early, marking the run ``diverged``, on a non-finite state or a group constraint error
above ``1e-6``; what was recorded up to then is kept.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import time as _time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np

from .effort import Effort
from .groups.base import Array
from .integrators.adaptive import AdaptiveRKMK, StepSizeTooSmall, default_atol
from .integrators.rkmk import RKMK, Records, State, StepGrid, iterate, record_stride, step_times
from .integrators.tableau import get_tableau
from .interrupts import deferred, signal_of
from .objectives.base import ConsensusLaw
from .plant import Loop, adaptive_steps, fixed_steps
from .schedule import GraphSchedule
from .switching import KEPT_LAWS, SwitchedLaw, switched_adaptive, switched_fixed
from .trace.variables import SUMMARY_KEYS, schedule_datasets, trace_coordinates, trace_units

__all__ = ["Problem", "SimulationResult", "simulate", "trace_units", "trace_coordinates", "schedule_datasets"]

#: values of ``Problem.backend``
BACKENDS = ("auto", "numpy", "compiled")
#: constraint error above which a run is declared diverged (far above round-off, ~1e-14)
CONSTRAINT_LIMIT = 1e-6


@dataclass(frozen=True)
class Problem:
    """Everything a run needs: the law (group, agents, graph, gains, reference) and the run.

    Fixed step: ``method`` any tableau, step ``dt``. Adaptive: ``rtol`` set, ``method`` an
    embedded pair (``dopri5``, ``dop853``), ``dt`` unused. Records: every ``record_every``-th
    (accepted) step, or at ``t0 + k output_dt`` when ``output_dt`` is set (dense output when
    adaptive; a multiple of ``dt`` when fixed).
    """

    law: ConsensusLaw
    g0: Array  #: (n, d, d) initial positions
    v0: Array  #: (n, m) initial body velocities
    method: str = "rk4"
    dt: float = 1e-3
    t_final: float = 10.0
    record_every: int = 10
    t0: float = 0.0
    output_dt: float | None = None
    rtol: float | None = None
    atol: float | None = None  #: None: lcons.integrators.adaptive.default_atol(rtol)
    max_step: float = math.inf
    #: "auto" (compiled kernels where the law has them, else numpy), "numpy" or "compiled"
    backend: str = "auto"
    #: threads of the compiled kernels (None: every core on a large run, else one: lcons.kernels.stepper.threads_for);
    #: the numbers are the same for any count
    threads: int | None = None
    #: a graph that changes in time; ``law`` is then the law on its graph at ``t0`` (lcons.switching)
    schedule: GraphSchedule | None = None
    #: the law closed through real links and actuators (lcons.plant); None: the ideal closed loop
    loop: Loop | None = None

    @property
    def adaptive(self) -> bool:
        return self.rtol is not None

    @cached_property
    def switched(self) -> SwitchedLaw | None:
        """The law on every topology of ``schedule`` (built once per topology), or None."""
        return None if self.schedule is None else SwitchedLaw(self.law, self.schedule)

    def output_times(self) -> np.ndarray | None:
        """Record times for ``output_dt`` (ending exactly at ``t_final``), else None."""
        if self.output_dt is None:
            return None
        return step_times(self.t0, self.t_final, self.output_dt)


@dataclass
class SimulationResult:
    """Arrays keyed by trace path (``"agents/g"``, ``"metrics/lyapunov"``, ...) and run facts.

    With a streaming recorder only ``time`` and the scalar metrics are kept in memory.
    """

    datasets: dict[str, np.ndarray]
    units: dict[str, str]
    status: str  #: "completed" | "diverged" | "interrupted"
    message: str
    wall_time_s: float
    attrs: dict[str, object] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.datasets[key]


class Recorder(Protocol):
    """Where records go: :class:`MemoryRecorder`, or a streaming :class:`lcons.trace.TraceWriter`."""

    def write_static(self, key: str, value: np.ndarray) -> None: ...

    def append(self, record: dict[str, np.ndarray]) -> None: ...


class MemoryRecorder:
    """Keeps every record in memory (the default of :func:`simulate`)."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {}
        self.static: dict[str, np.ndarray] = {}

    def write_static(self, key: str, value: np.ndarray) -> None:
        self.static[key] = np.asarray(value)

    def append(self, record: dict[str, np.ndarray]) -> None:
        for key, value in record.items():
            self.rows.setdefault(key, []).append(value)

    def append_records(self, columns: dict[str, np.ndarray]) -> None:
        """Many records at once (the record axis first): as many :meth:`append` calls of the rows."""
        for key, column in columns.items():
            self.rows.setdefault(key, []).extend(column)

    def arrays(self) -> dict[str, np.ndarray]:
        return {**{k: np.asarray(v) for k, v in self.rows.items()}, **self.static}


def _check_initial_state(law: ConsensusLaw, state: State) -> None:
    n, G = law.agents.n, law.group
    if state.g.shape != (n, G.matrix_dim, G.matrix_dim) or state.v.shape != (n, G.dim):
        raise ValueError(
            f"initial state must be g {(n, G.matrix_dim, G.matrix_dim)} and v {(n, G.dim)}, "
            f"got {state.g.shape} and {state.v.shape}"
        )
    elements = state.g if state.g_driven is None else np.concatenate([state.g, state.g_driven.reshape((-1,) + state.g.shape[1:])])
    if not (np.all(np.isfinite(elements)) and np.all(np.isfinite(state.v))):
        raise ValueError("initial state has non-finite entries")
    off = np.flatnonzero(G.constraint_error(elements) > CONSTRAINT_LIMIT)
    if off.size:
        who = "the reference" if off[0] >= n else f"agent {off[0] + 1}"
        raise ValueError(f"initial element of {who} is not in {G.name} (constraint error > {CONSTRAINT_LIMIT:g})")


#: ``backend: auto`` runs numpy when the numpy integration is estimated to take less than this (s):
#: loading the compiled kernels costs about 0.6 s per process (importing numba and the kernels,
#: reading numba's cache), more than they save on so short a run (measured: docs/decisions.md)
SMALL_RUN_S = 0.5


def _adaptive_integrator(problem: Problem, tableau, stepper=None, members: int = 1) -> AdaptiveRKMK:
    return AdaptiveRKMK(problem.law.group, tableau, rtol=problem.rtol, atol=default_atol(problem.rtol, problem.atol),
                        max_step=problem.max_step, stepper=stepper, members=members)


#: accepted steps of the numpy pilot that estimates an adaptive run's length, and the most agents
#: it is run for (beyond, ~0.5 s of numpy is too few steps to be worth a pilot)
PILOT_STEPS, PILOT_MAX_AGENTS = 20, 100


def numpy_seconds_estimate(problem: Problem, state: State) -> float:
    """What the numpy path would take: stage evaluations x (100 us + 1 us per agent).

    The per-stage cost is the smallest measured (objective I; II and III cost 2-3x more). Fixed
    steps count their evaluations exactly; an adaptive run is extrapolated from a numpy pilot of
    its first ``PILOT_STEPS`` steps (counted, not timed, so the choice is the same every run),
    whose steps are usually shorter than the later ones (measured within 0.5-2.5x of the truth on
    the shipped configs). A wrong guess costs at most the kernels' loading (~0.6 s) one way, or a
    run that was short anyway the other.
    """
    law, tableau = problem.law, get_tableau(problem.method)
    per_stage = 1e-4 + 1e-6 * law.agents.n
    span = problem.t_final - problem.t0
    if not problem.adaptive:
        return span / problem.dt * tableau.stages * per_stage
    if law.agents.n > PILOT_MAX_AGENTS:
        return math.inf
    integ = _adaptive_integrator(problem, tableau)
    driven = None if law.reference is None else law.reference.velocity.value
    t = problem.t0
    try:
        with np.errstate(all="ignore"):
            for _, t, _ in integ.iterate(law.rhs, state, problem.t0, problem.t_final, None, driven, every=1,  # noqa: B007 - t is read after the loop
                                         memory=law if law.hybrid else None):
                if integ.stats.accepted >= PILOT_STEPS:
                    break
    except (StepSizeTooSmall, FloatingPointError, OverflowError):
        return math.inf  # the run will say what is wrong; do not guess its length
    if t <= problem.t0:
        return math.inf
    return integ.stats.evaluations * span / (t - problem.t0) * per_stage


def choose_backend(problem: Problem, state: State) -> tuple[str, str]:
    """The backend ``problem`` runs on, and why when ``auto`` took numpy for a short run."""
    from .kernels import COMPILED_GROUPS  # imports no numba

    law = problem.law
    if problem.loop is not None:
        return "numpy", "real links and actuators (lcons.plant) run on numpy"
    compilable = type(law.group) in COMPILED_GROUPS and law.compiled_form and not law.hybrid  # else numpy only
    if problem.backend == "auto" and compilable:
        estimate = numpy_seconds_estimate(problem, state)
        if estimate < SMALL_RUN_S:
            return "numpy", f"auto: a short run (about {estimate:.2g} s on numpy, less than loading the compiled kernels)"
    return resolve_backend(problem.law, problem.backend), ""


def resolve_backend(law: ConsensusLaw, backend: str = "auto") -> str:
    """``"compiled"`` or ``"numpy"``: what ``backend`` means for ``law``; raises ValueError when
    ``"compiled"`` is asked for and cannot be had."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "numpy":
        return "numpy"
    from . import kernels

    reason = kernels.unavailable_reason()
    if reason is None:
        try:  # e.g. no writable cache directory for numba: fall back rather than fail
            from .kernels.law import unsupported
        except Exception as exc:  # noqa: BLE001
            reason = f"the compiled kernels did not load ({type(exc).__name__}: {exc})"
        else:
            reason = unsupported(law)
    if reason is None:
        return "compiled"
    if backend == "compiled":
        raise ValueError(f"backend 'compiled' is not available: {reason}")
    return "numpy"


def stepper_for(law: ConsensusLaw, tableau, backend: str, threads: int | None = 1) -> tuple[RKMK, Callable]:
    """The RKMK stepper and vector field of ``law`` on the resolved ``backend`` (``threads``: the
    compiled kernels', :attr:`Problem.threads`)."""
    if backend == "compiled":
        from .kernels.law import CompiledLaw
        from .kernels.stepper import FusedRKMK

        compiled = CompiledLaw.of(law)
        return FusedRKMK(compiled, tableau, threads), compiled.rhs
    return RKMK(law.group, tableau), law.rhs


def load_stepper(problem: Problem, state: State, backend: str, notify: Callable[[str], None] | None = None):
    """The stepper and vector field, with compiled kernels loaded (compiled first if need be).

    Loading is kept out of the integration's wall time: it is a per-process cost (about 0.1 s
    from numba's cache, 10-20 s to compile once), not a cost of the run.
    """
    tableau = get_tableau(problem.method)
    stepper, rhs = stepper_for(problem.law, tableau, backend, problem.threads)
    if backend == "compiled":
        from .kernels import cache_is_warm

        switching = problem.schedule is not None
        threaded = getattr(stepper, "threads", 1) > 1
        if notify is not None and cache_is_warm(problem.adaptive, problem.law.group.dim, switching, threaded) is False:
            notify("compiling kernels, once, about 15 s (cached for later runs)")
        stepper.warm_up(state, problem.adaptive, switching)
    return stepper, rhs


def trajectory(problem: Problem, state: State, stats: dict, stepper, rhs, members: int = 1,
               loop: Loop | None = None, switched: SwitchedLaw | None = None,
               blocks: bool = False) -> Iterator[tuple[int, float, State]] | Iterator[Records]:
    """The recorded states of the run: fixed-step or adaptive, as the problem says (``members``:
    independent members in ``state``, each with its own error norm; lcons.ensemble); through
    ``loop`` (this run's own, ``problem.loop.for_run()``) when the problem has one; on ``switched``
    (members that switch together, lcons.switching.SwitchedUnion) instead of the problem's schedule.
    ``(step, t, state)`` per record, or with ``blocks`` :class:`~lcons.integrators.rkmk.Records`
    (a compiled call's records in one; a loop's one by one)."""
    law = problem.law
    tableau = get_tableau(problem.method)
    driven_velocity = None if law.reference is None else law.reference.velocity.value
    outs = problem.output_times()
    switched = problem.switched if switched is None else switched
    memory = law if law.hybrid else None
    if switched is not None:  # a hybrid law's memory is the switching integrators' to carry
        if switched.base.members != members:
            raise ValueError(f"a switching graph of {switched.base.members} members runs as many, not {members}")
        backend = stats.get("backend", "numpy")

        def factory(segment_law):  # the run's own stepper for the law at t0, which is loaded already
            return (stepper, rhs) if segment_law is law else stepper_for(segment_law, tableau, backend, problem.threads)

    if problem.adaptive:
        integ = _adaptive_integrator(problem, tableau, stepper, members)
        stats["integrator"] = integ
        every = None if outs is not None else problem.record_every
        if loop is not None:
            steps = adaptive_steps(loop, integ, state, problem.t0, problem.t_final, outs, every, driven_velocity)
            yield from (Records.one(*item) for item in steps) if blocks else steps
            return
        if switched is not None:
            yield from switched_adaptive(switched, factory, integ, state, problem.t0, problem.t_final, outs, every,
                                         driven_velocity, blocks)
            return
        yield from integ.iterate(rhs, state, problem.t0, problem.t_final, outs, driven_velocity, every=every,
                                 memory=memory, blocks=blocks)
        return
    every = problem.record_every if outs is None else record_stride(problem.output_dt, problem.dt)
    grid = StepGrid(problem.t0, problem.t_final, problem.dt)
    if loop is not None:
        steps = fixed_steps(loop, stepper, state, grid, every, driven_velocity)
        yield from (Records.one(*item) for item in steps) if blocks else steps
        return
    if switched is not None:
        yield from switched_fixed(switched, factory, state, grid, every, driven_velocity, blocks)
        return
    yield from iterate(stepper, rhs, state, grid, every, driven_velocity, memory, blocks)


def simulate(
    problem: Problem,
    on_record: Callable[[float], None] | None = None,
    recorder: Recorder | None = None,
    notify: Callable[[str], None] | None = None,
) -> SimulationResult:
    """Run ``problem``; ``on_record(t)`` is called at each recorded time (for progress bars).

    Records go to ``recorder`` (default: memory, returned in the result's ``datasets``); a
    streaming recorder keeps memory flat in the horizon. ``notify(message)`` hears of slow
    one-off work before it starts (compiling the kernels). ``wall_time_s`` is the integration
    only; loading the kernels is ``attrs["kernel_load_s"]``.
    """
    law = problem.law
    tableau = get_tableau(problem.method)
    if problem.adaptive and not tableau.is_embedded:
        raise ValueError(f"adaptive steps (rtol) need an embedded pair (dopri5, dop853), not {tableau.name}")
    ref = law.reference
    state = State(
        g=np.asarray(problem.g0, dtype=float),
        v=np.asarray(problem.v0, dtype=float),
        g_driven=None if ref is None else np.asarray(ref.g0, dtype=float),
    )
    _check_initial_state(law, state)
    loop = None if problem.loop is None else problem.loop.for_run(problem.schedule)
    units = trace_units(law, problem.schedule, loop)
    memory = recorder is None
    sink: Recorder = MemoryRecorder() if memory else recorder
    schedule = problem.schedule
    sink.write_static("graph/edges", (law.graph if schedule is None else schedule.union()).edges().astype(np.int64))
    if schedule is not None:
        for key, value in schedule_datasets(schedule, problem.t_final).items():
            sink.write_static(key, value)
    if loop is not None and loop.delayed:  # per row of graph/edges (a switching graph: its union)
        sink.write_static("graph/delay", np.asarray(loop.communication.delays, dtype=float))
    summary: dict[str, list] = {k: [] for k in SUMMARY_KEYS if k in units}
    backend, why = choose_backend(problem, state)
    stats: dict = {"backend": backend}
    effort = Effort(law.group)
    start, kernel_load = _time.perf_counter(), 0.0
    try:
        stepper, rhs = load_stepper(problem, state, stats["backend"], notify)
        stats["threads"] = getattr(stepper, "threads", 1)
        if backend == "compiled":
            kernel_load = _time.perf_counter() - start
        start = _time.perf_counter()
        # Overflow on the way to divergence is reported as a status, not as numpy warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            records = trajectory(problem, state, stats, stepper, rhs, loop=loop,
                                 blocks=chunkable(law, problem.switched, loop, True))
            status, message = _run(law, records, sink, summary, on_record, problem.switched, effort, loop)
    except KeyboardInterrupt as exc:
        if not summary["time"]:
            raise  # nothing recorded: nothing to save
        stats["interrupt_signal"] = signal.Signals(signal_of(exc)).name
        status, message = "interrupted", f"interrupted ({stats['interrupt_signal']}) after t = {summary['time'][-1]:.6g} s"
    except (StepSizeTooSmall, FloatingPointError) as exc:
        status, message = "diverged", str(exc)
    except OverflowError as exc:  # Python float arithmetic (x ** 2 of a huge gain) raises where numpy gives inf
        t_last = f" after t = {summary['time'][-1]:.6g} s" if summary["time"] else " at the start"
        status, message = "diverged", f"numerical overflow{t_last} ({exc.args[-1] if exc.args else exc})"
    wall = _time.perf_counter() - start

    datasets = sink.arrays() if memory else {k: np.asarray(v, dtype=float) for k, v in summary.items()}
    attrs: dict[str, object] = {
        "group": law.group.name,
        "objective": law.objective,
        "law": law.law_name,
        "integrator": f"rkmk-{tableau.name}",  # RKMK on the named tableau
        "theorem": "none" if problem.schedule is not None else law.graph_check.theorem or "none",
        "n_records": len(summary["time"]),
        "backend": stats["backend"],
        "kernel_load_s": float(kernel_load),
        "threads": int(stats.get("threads", 1)),
        **{key: float(value) for key, value in effort.values().items()},
    }
    if why:
        attrs["backend_choice"] = why
    if loop is not None:
        attrs["theorem"] = "none"
        attrs.update(loop.attributes())
    if "interrupt_signal" in stats:
        attrs["interrupt_signal"] = stats["interrupt_signal"]
    integ = stats.get("integrator")
    if integ is not None:
        span = (summary["time"][-1] if summary["time"] else problem.t0) - problem.t0
        attrs.update(
            adaptive=1, rtol=integ.rtol, atol=integ.atol, steps_accepted=integ.stats.accepted,
            steps_rejected=integ.stats.rejected, rhs_evaluations=integ.stats.evaluations,
            dt=span / max(integ.stats.accepted, 1),  # mean accepted step
        )
    else:
        attrs.update(adaptive=0, dt=float(problem.dt))
    return SimulationResult(datasets=datasets, units=units, status=status, message=message, wall_time_s=wall, attrs=attrs)


#: records evaluated together (``_run_chunked``, and a batch's in lcons.ensemble): at most this many, of
#: at most CHUNK_VALUES values (states and per-edge terms), held at most FLUSH_S seconds
CHUNK_RECORDS, CHUNK_VALUES, FLUSH_S = 512, 1 << 18, 0.5
#: a chunk's newest state is looked at for non-finite numbers every FINITE_EVERY records: a number gone
#: non-finite stays so (each step adds to the state), the flush finds the first such record exactly,
#: and the check (~4 us) was a fifth of a small run's cost a record
FINITE_EVERY = 16


def _run(law, trajectory, sink, summary, on_record, switched: SwitchedLaw | None = None,
         effort: Effort | None = None, loop: Loop | None = None) -> tuple[str, str]:
    """Evaluate and record each state of ``trajectory`` (by the law holding at its time when the
    graph switches; :class:`~lcons.integrators.rkmk.Records` when :func:`chunkable`, else
    ``(step, t, state)`` per record); return ``(status, message)``."""
    if chunkable(law, switched, loop, True):
        return _run_chunked(law, trajectory, sink, summary, on_record, effort, switched)
    G, ref = law.group, law.reference
    parts = G.parts
    views = bool(parts.views)  # Euler angles or heading, and positions on SE(n)
    for _, t, s in trajectory:
        finite = bool(np.all(np.isfinite(s.g)) and np.all(np.isfinite(s.v)))
        if not finite:
            return "diverged", f"non-finite state at t = {t:.6g} s"
        constraint = float(np.max(G.constraint_error(s.g)))
        if not constraint <= CONSTRAINT_LIMIT:
            return "diverged", f"group constraint error {constraint:.3g} > {CONSTRAINT_LIMIT:g} at t = {t:.6g} s"
        if loop is None:
            ev, extra = (law if switched is None else switched.law_at(t)).evaluate(t, s), None
        else:
            ev, extra = loop.record(t, s)
        if effort is not None:
            effort.add(t, ev.torque, s.v)
        record = _record(_nominal_time(t), s, ev, constraint, parts.derived(s.g) if views else {})
        if extra:
            record.update(extra)
        if switched is not None:
            record["metrics/active_edges"] = np.float64(switched.active_links(t))
            record["metrics/disagreement"] = switched.disagreement(t, s)
            if law.objective == 3:
                record["metrics/cut_off"] = switched.cut_off(t).astype(float)
        if ref is not None:
            record["reference/g"] = s.g_driven
            record["reference/v"] = np.array(ref.velocity.value(t), dtype=float)  # a copy: a profile may reuse its buffer
            if views:
                record.update({f"reference/{k}": v for k, v in parts.derived(s.g_driven).items()})
        _store(record, sink, summary, on_record, t)
    return "completed", "reached t = {:g} s".format(t)


def chunkable(law, switched, loop, record_times: bool = False) -> bool:
    """Whether records may be evaluated many at once: the law's evaluation reads no time (no loop,
    memory or user code) but through its graph, when the graph switches (the records of each topology
    are then evaluated together, by its law), and through its reference when ``record_times`` (the
    caller hands the law each record's time: simulate's chunks, on a fixed graph)."""
    if loop is not None or law.user or law.hybrid:
        return False
    return law.reference is None or (record_times and switched is None)


def _nominal_time(t: float) -> np.float64:
    """A record's time as the trace holds it: n dt and k output_dt differ in the last bit (0.001 * 150
    is not 0.05 * 3); rounding to 1 ps makes traces of different integrators comparable exactly."""
    return np.float64(round(t, 12))


def _record(time, s: State, ev, constraint, derived: dict) -> dict:
    """One record's datasets from its state (``time``: :func:`_nominal_time`), the law's evaluation
    there and the readable views; or many records' along a leading axis, each entry's being its own."""
    record = {
        "time": time,
        "agents/g": s.g,
        "agents/v": s.v,
        "agents/u": ev.torque,
        "metrics/lyapunov": ev.lyapunov,
        "metrics/disagreement": ev.disagreement,
        "metrics/constraint": np.float64(constraint),
    }
    record.update({f"agents/{k}": v for k, v in derived.items()})
    for key, value in (
        ("metrics/lyapunov_agent", ev.lyapunov_agent),
        ("metrics/lyapunov_rate", ev.lyapunov_rate),  # None through a loop (an identity of the ideal one)
        ("metrics/coupling_residual", ev.coupling_residual),
    ):
        if value is not None:
            record[key] = value
    return record


def _store(record: dict, sink, summary, on_record, t: float) -> None:
    # a stop signal is held until the record is in the summary and the sink both (lcons.interrupts);
    # the callback (a progress bar, or a test's interrupt) hears of it after
    with deferred():
        for key, values in summary.items():
            values.append(float(record[key]))
        sink.append({k: np.asarray(v, dtype=float) for k, v in record.items()})
    if on_record is not None:
        on_record(t)


def _store_records(columns: dict, append_records, summary) -> None:
    """The records of ``columns`` (the record axis first) in the summary and the sink at once: a stop
    signal is held until both have them all (lcons.interrupts), so the two agree."""
    with deferred():
        for key, values in summary.items():
            values.extend(columns[key].tolist())
        append_records(columns)


def _run_chunked(law, trajectory, sink, summary, on_record, effort: Effort | None,
                 switched: SwitchedLaw | None = None) -> tuple[str, str]:
    """:func:`_run` for a law that reads the time only through a switching graph or its reference (no
    loop, memory or user code; :func:`chunkable`), evaluating up to CHUNK_RECORDS records
    at once along a leading axis, those of one topology together: a small problem's records then cost
    microseconds each, not a hundred numpy calls. The laws are batched over leading axes, so each
    record's numbers are the ones evaluating it alone gives (tested); a record is stored only once
    every record before it is."""
    G = law.group
    views = bool(G.parts.views)
    # an evaluation holds a few arrays per node and per edge for each record (pair errors, gradients,
    # transported velocities): the chunk is bounded in all of them, not in the states alone
    edges = law.graph.n_edges if switched is None else switched.schedule.union().n_edges  # the largest graph
    nodes = law.agents.n + (0 if law.reference is None else law.reference.count)
    per_record = (nodes + 4 * edges) * (G.matrix_dim ** 2 + G.dim)
    size = max(1, min(CHUNK_RECORDS, CHUNK_VALUES // per_record))
    ref = law.reference
    times: list[float] = []
    blocks: list[State] = []  # the buffered records, in pieces of the trajectory's blocks
    count = 0
    record_laws: list = []  # a switching graph's: the law holding at each record
    laws: dict = {}  # the distinct ones, in order

    def flush() -> tuple[str, str] | None:
        """Record the buffered states; the run's end if one of them left the group or is not finite.
        The buffer is emptied first: an interrupt while storing loses the rest of the chunk, never
        stores a record twice; the effort takes exactly the records stored."""
        nonlocal count
        if not count:
            return None
        chunk_times, chunk, chunk_laws = list(times), list(blocks), list(record_laws)
        times.clear()
        blocks.clear()
        record_laws.clear()
        laws.clear()
        count = 0
        g = np.concatenate([s.g for s in chunk])  # copies: a record never shares memory with a run's state
        v = np.concatenate([s.v for s in chunk])
        gd = None if ref is None else np.concatenate([s.g_driven for s in chunk])
        finite = np.isfinite(g).all(axis=(-3, -2, -1)) & np.isfinite(v).all(axis=(-2, -1))
        with np.errstate(invalid="ignore"):
            constraint = np.max(G.constraint_error(g), axis=-1)
        bad = np.flatnonzero(~(finite & (constraint <= CONSTRAINT_LIMIT)))
        good = int(bad[0]) if bad.size else len(chunk_times)
        if good:
            reached = State(g[:good], v[:good], None if gd is None else gd[:good])
            ev = _evaluate_chunk(law, chunk_laws[:good] if switched is not None else None, chunk_times[:good], reached)
            torque = ev.torque
            nominal = np.array([_nominal_time(t) for t in chunk_times[:good]])
            columns = _record(nominal, reached, ev, constraint[:good], G.parts.derived(reached.g) if views else {})
            if switched is not None:
                columns.update(_switched_extras(switched, chunk_times[:good], reached.g))
            if ref is not None:  # as _run adds them, each record's reference at its time
                columns["reference/g"] = reached.g_driven
                columns["reference/v"] = ref.velocity.values(np.asarray(chunk_times[:good]))
                if views:
                    columns.update({f"reference/{k}": x for k, x in G.parts.derived(reached.g_driven).items()})
            columns = {key: np.asarray(x, dtype=float) for key, x in columns.items()}
            before = len(summary["time"])
            many = getattr(sink, "append_records", None) if on_record is None else None
            try:  # each record the chunk's columns at its index: what evaluating it alone gives (tested)
                if many is not None:  # nobody hears of each record: the chunk goes in at once, whole
                    _store_records(columns, many, summary)
                else:
                    for k in range(good):
                        _store({key: x[k] for key, x in columns.items()}, sink, summary, on_record, chunk_times[k])
            finally:  # the records stored, an interrupted write's included (_store)
                stored = len(summary["time"]) - before
                if effort is not None and stored:
                    effort.add_records(np.asarray(chunk_times[:stored]), torque[:stored], v[:stored])
        if not bad.size:
            return None
        t = chunk_times[good]
        if not finite[good]:
            return "diverged", f"non-finite state at t = {t:.6g} s"
        return "diverged", f"group constraint error {float(constraint[good]):.3g} > {CONSTRAINT_LIMIT:g} at t = {t:.6g} s"

    def take(block: Records, lo: int, hi: int) -> None:
        """Buffer the block's records ``lo .. hi - 1``."""
        nonlocal count
        s = block.states
        whole = lo == 0 and hi == len(block)
        blocks.append(s if whole else State(s.g[lo:hi], s.v[lo:hi], None if s.g_driven is None else s.g_driven[lo:hi]))
        times.extend(block.times if whole else block.times[lo:hi])
        count += hi - lo

    t = float("nan")
    flushed = _time.perf_counter()
    current, pulled = None, -1  # the block being taken, and its last record one by one would have taken
    try:
        for block in trajectory:
            current, pulled = block, -1
            lo, k = 0, len(block)
            t = block.times[-1]
            s = block.states
            while lo < k:
                # the block's records taken as one by one: up to a full chunk, up to a state gone non-finite
                # (every FINITE_EVERY-th record of a chunk is looked at: a number gone non-finite stays so,
                # and integrating on would be NaNs, up to a chunk of them), up to a record whose law would
                # be one more than KEPT_LAWS in the chunk
                hi = min(k, lo + size - count)
                first, gone = lo + (-(count + 1)) % FINITE_EVERY, False
                if first < hi:
                    looked = np.arange(first, hi, FINITE_EVERY)
                    finite = np.isfinite(s.v[looked]).all(axis=(-2, -1)) & np.isfinite(s.g[looked]).all(axis=(-3, -2, -1))
                    gone = not finite.all()
                    if gone:
                        hi = int(looked[np.argmin(finite)]) + 1
                cut = False
                if switched is not None:
                    # each record's law taken now, as one by one (the integration just used it, or a record
                    # at a switch builds the next one's), once a run of records on one topology; a chunk
                    # holds at most KEPT_LAWS of them (alive past the laws a run keeps built: at most twice
                    # as many)
                    topology = switched.topologies_at(block.times[lo:hi])
                    runs = np.flatnonzero(np.diff(topology)) + 1
                    for a, z in zip([0, *runs.tolist()], [*runs.tolist(), hi - lo]):
                        law_now = switched.law(int(topology[a]))
                        if law_now not in laws and len(laws) >= KEPT_LAWS:
                            hi, cut = lo + a, True
                            break
                        laws[law_now] = None
                        record_laws.extend([law_now] * (z - a))
                if hi > lo:
                    take(block, lo, hi)
                pulled = hi if cut else hi - 1  # one by one, the record whose law did not fit was taken too
                # sparse records are stored at least every FLUSH_S (progress, and a trace that grows)
                if cut or gone or count >= size or _time.perf_counter() - flushed > FLUSH_S:
                    stop = flush()
                    flushed = _time.perf_counter()
                    if stop is not None:
                        if block.seen is not None:
                            block.seen(pulled)
                        return stop
                lo = hi
            current = None
    except BaseException as exc:  # an interrupt or a failed step: what was reached is recorded first
        if current is not None and current.seen is not None and pulled >= 0:  # raised here, not by a step:
            current.seen(pulled)  # the counters at the record one by one would have stopped at
        try:
            stop = flush()
        except Exception:  # noqa: BLE001 - the first failure is the one to report
            stop = None
        if stop is not None and not isinstance(exc, KeyboardInterrupt):
            return stop  # a recorded state had diverged before the step failed: that is the run's end
        raise
    stop = flush()
    return stop if stop is not None else ("completed", "reached t = {:g} s".format(t))


def _evaluate_chunk(law, record_laws: list | None, times: list[float], state: State):
    """The evaluation of the records ``state`` along its leading axis: by ``law`` at once (it reads no
    time but its reference's, read at each record's), or, when the graph switches, by each record's
    law (``record_laws``), at once per law."""
    if record_laws is None:
        return law.evaluate(times[0] if law.reference is None else np.asarray(times), state)
    g, v = state.g, state.v
    columns: dict = {}
    for each in dict.fromkeys(record_laws):
        rows = np.array([k for k, x in enumerate(record_laws) if x is each])
        ev = each.evaluate(times[rows[0]], State(g[rows], v[rows], None))
        for f in dataclasses.fields(ev):
            value = getattr(ev, f.name)
            if value is None:
                columns.setdefault(f.name, None)
                continue
            if columns.get(f.name) is None:
                columns[f.name] = np.empty((len(times),) + np.shape(value)[1:])
            columns[f.name][rows] = value
    return type(ev)(**columns)


def _switched_extras(switched: SwitchedLaw, times: list[float], g: np.ndarray) -> dict[str, np.ndarray]:
    """A switching graph's own metrics per record: the links up and the disagreement over the union
    graph (SwitchedLaw.disagreement). Objective III's agents cut off from the reference need no
    chunked form: a reference is read at the record's time, so its records go one by one (_run)."""
    return {"metrics/active_edges": switched.active_links_at(times).astype(float),
            "metrics/disagreement": switched.disagreement_of(g)}


