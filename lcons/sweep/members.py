"""Running sweep members and summarising each as one result row: the plain function a sweep maps.

:func:`run_members` is what every task runs, wherever it runs (a local worker process or a
cluster's): it builds each grid point once per process, integrates the point's Monte Carlo
members together as batches (lcons.ensemble) or a member alone, and returns one row per member.
A batch that diverges is split in halves until the members at fault run alone, so a member that
diverges or raises is a row with its own run's status and message.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import traceback
from pathlib import Path

import numpy as np

from ..ensemble import settle_times, simulate_ensemble
from ..integrators.rkmk import StepGrid, cuts_inside
from ..integrators.tableau import get_tableau
from ..interrupts import interrupt_for
from ..objectives.base import ConsensusLaw
from ..objectives.certificates import certificate, certificate_terms
from ..plant import Loop
from ..reference import form as reference_form
from ..runner import run_record, settle_time, utc_now
from ..simulate import simulate
from ..switching import SwitchedUnion
from ..trace import TraceWriter
from ..trace.variables import trace_coordinates, trace_units
from .plan import SWEEP_THREADS, Member, Plan, _Recent

#: result columns, in order, after ``member``, ``uid`` and the swept keys
COLUMNS = ("seed", "status", "message", "converged", "final_disagreement_deg", "final_disagreement", "settle_time_s",
           "initial_spread_deg", "lyapunov_initial", "lyapunov_final", "certified", "certificate_value", "tau_L",
           "max_constraint", "rhs_evaluations", "wall_time_s", "backend", "batch", "law", "peak_torque", "control_effort",
           "path_length_deg")
#: row columns from lcons.effort.Effort's values
_EFFORT_COLUMNS = {"peak_input": "peak_torque", "control_effort": "control_effort", "path_length_deg": "path_length_deg"}
#: the most members and agents integrated together, and the most (record x member) values a batch keeps
MAX_BATCH_MEMBERS, MAX_BATCH_AGENTS, MAX_BATCH_VALUES = 1024, 8192, 4_000_000


def criterion(plan: Plan, angular: bool) -> float:
    """The convergence threshold in the trace's unit (rad on SO(3))."""
    c = plan.spec.converged
    if angular:
        return math.radians(c.disagreement_deg if c.disagreement_deg is not None else 0.1)
    return c.disagreement if c.disagreement is not None else math.radians(0.1)


def cell(value, kind: str):
    """A swept value as a table cell of its column's kind (``Plan.axis_kind``): JSON text for "json"."""
    if kind == "json":
        import json

        return json.dumps(value)
    return value


def base_row(plan: Plan, member: Member) -> dict:
    return {"member": member.index, "uid": "", **{k: cell(member.values.get(k), plan.axis_kind(k)) for k in plan.axes},
            "seed": member.seed}


def run_members(plan: Plan, indices: list[int], traces_dir: str | None = None) -> list[dict]:
    """Simulate members ``indices`` of ``plan``; one row each, in the order of ``indices``."""
    rows: dict[int, dict] = {}
    for batch, built in _grouped(plan, indices):
        if len(batch) == 1:
            rows[batch[0]] = run_member(plan, plan.member(batch[0]), traces_dir)
        else:
            rows.update(run_batch(plan, [plan.member(i) for i in batch], traces_dir, built))
    return [rows[i] for i in indices]


#: grid points :func:`batching` looks at (spread over the grid, first and last included)
BATCHING_PROBES = 9


def batching(plan: Plan) -> bool:
    """Whether the plan's members run in batches (what the engine sizes its tasks by): unless every
    trace is kept (a kept trace is the member's own run), when some point's members can share a batch
    (:func:`batch_class`): Monte Carlo members of a point, or the members of different points that
    differ only in numbers. Up to :data:`BATCHING_PROBES` points spread over the grid are looked at,
    not the first alone (a grid whose first point switches graphs may batch all the others); which
    members do share one is decided point by point."""
    if plan.spec.keep_traces is True:
        return False
    count = len(plan.points)
    probes = sorted({(count - 1) * k // (BATCHING_PROBES - 1) for k in range(BATCHING_PROBES)})
    for point in probes:
        kind = batch_class(plan, point)
        if kind is not None and (plan.spec.monte_carlo is not None or (count > 1 and kind[0] == "shared")):
            return True
    return False


#: the resolved scenario's keys that members may differ in and still run as one problem, the union of
#: theirs (ConsensusLaw.union): per-agent numbers, gains and edge lists (of one count: checked apart)
UNION_KEYS = (("name",), ("description",), ("agents", "inertia"), ("agents", "alpha"), ("agents", "initial"),
              ("graph",), ("controller", "Kp"), ("controller", "KD"), ("controller", "R_diss"))
#: and the error function's weights, where the function takes one per edge (ErrorFunction.edge_weights)
WEIGHT_KEYS = (("controller", "P"), ("controller", "position_weight"))
#: and, without a real loop (whose links' histories hold one reference), objective III's reference:
#: its initial element and its velocity's numbers, each member's own node (Reference.union)
REFERENCE_KEYS = (("reference",),)
#: and a real loop's numbers, one per agent or per edge in the union of the loops (lcons.plant.Loop.union)
LOOP_KEYS = (("actuation", "saturation", "torque"), ("actuation", "saturation", "force"), ("communication", "delay", "seconds"),
             ("communication", "sample_period_s"),
             *((("communication", "noise", key) for key in ("attitude_deg", "rate_deg_s", "position_m", "velocity_m_s"))))


def batch_class(plan: Plan, point: int) -> tuple | None:
    """Which members the members of ``point`` may run with: ``("shared", key)``, those of every
    point of the same key (their scenarios equal but for :data:`UNION_KEYS`, with as many agents and
    edges, and, through a real loop, but for :data:`LOOP_KEYS`; on a switching graph, switching at the
    same times with the same links up: :func:`_schedule_shape`); ``("point", point)``, its own Monte
    Carlo members only (a hybrid or a user's law); None, each alone (members that draw their own link
    failures, or switch through a real loop or with a hybrid or user's law; a real loop whose members
    do not share a sample grid; a bad point)."""
    return plan.__dict__.setdefault("_classes", _Recent()).get_or_make(point, lambda: _batch_class(plan, point))


def _batch_class(plan: Plan, point: int) -> tuple | None:
    try:
        built = plan.build_point(point)
    except Exception:  # noqa: BLE001 - a bad point: its members' rows say so, one by one
        return None
    problem, mc = built.problem, plan.spec.monte_carlo is not None
    if problem.loop is not None and not problem.loop.batchable:
        return None
    law = problem.law
    if problem.schedule is not None and (problem.loop is not None or law.hybrid or law.user or _own_failures(plan, built)):
        return None
    if law.hybrid or law.user:
        return ("point", point) if mc else None
    # an error function with weights per edge is described by its class (members' weights differ), any
    # other by itself (its weights included: members with other weights run apart)
    per_edge = bool(law.psi.weights_per_edge())
    reference = None if law.reference is None or problem.loop is not None else reference_form(law.reference)
    keys = (UNION_KEYS + (WEIGHT_KEYS if per_edge else ()) + (LOOP_KEYS if problem.loop is not None else ())
            + (REFERENCE_KEYS if reference is not None else ()))
    data = _without(plan.point_dump(point), keys)
    psi = f"{type(law.psi).__module__}.{type(law.psi).__qualname__}" if per_edge else repr(law.psi)
    text = json.dumps([data, law.agents.n, law.graph.n_edges, plan.backend(built), psi, _loop_shape(problem),
                       _schedule_shape(problem.schedule), reference], sort_keys=True, default=str)
    return ("shared", hashlib.sha256(text.encode()).hexdigest())


def _own_failures(plan: Plan, built) -> bool:
    """Whether each Monte Carlo member of the point draws link failures of its own (Plan.member_problem):
    members that switch at their own times would share a batch only by every one of them stopping at
    every member's switches (a step restarts at each), which costs more than they save."""
    failures = built.scenario.graph.failures
    return plan.spec.monte_carlo is not None and failures is not None and failures.rate_hz > 0


def _schedule_shape(schedule) -> list | None:
    """When a point's graph switches and which of its links are up in each segment: members of one batch
    class switch together (lcons.switching.SwitchedUnion), each on its own graph's links."""
    if schedule is None:
        return None
    return [schedule.links.shape[0], [repr(float(t)) for t in schedule.starts],
            hashlib.sha256(np.packbits(schedule.masks).tobytes()).hexdigest()]


def _loop_shape(problem) -> list | None:
    """What a point's loop is made of, which its scenario's data less the union's keys may not say (the
    builder leaves out what is ideal: no loop when the believed inertia is the bodies', no noise at
    zero levels, no delay line at zero delay): members of one batch class have loops of one shape
    (Loop.union). Their delays may differ: on adaptive steps a union lands on every member's breaks
    (within each member's tolerance); on fixed steps the breaks that cut a grid step are part of the
    shape, so that members whose breaks fall on grid points share (their steps are the grid: solo rows
    bit for bit) and the others run with those whose cuts are theirs."""
    loop = problem.loop
    if loop is None:
        return None
    comm, act = loop.communication, loop.actuation
    shape = [comm is None, comm is None or comm.noise is None, act.saturation is None, len(act.disturbances),
             loop.plant is not loop.law.agents, loop.delayed]
    if not problem.adaptive:
        grid = StepGrid(problem.t0, problem.t_final, problem.dt)
        shape.append([repr(float(t)) for t in cuts_inside(grid, loop.breaks(problem.t0, problem.t_final,
                                                                             get_tableau(problem.method).order))])
    return shape


def _without(data: dict, paths: tuple) -> dict:
    """``data`` less the keys at ``paths``, copied only along them (``data`` is left as it is)."""
    out = dict(data)
    heads: dict[str, list] = {}
    for path in paths:
        heads.setdefault(path[0], []).append(path[1:])
    for head, rests in heads.items():
        if head not in out:
            continue
        if any(not rest for rest in rests):
            del out[head]
        elif isinstance(out[head], dict):
            out[head] = _without(out[head], tuple(rests))
    return out


def batches(plan: Plan, indices: list[int]) -> list[list[int]]:
    """``indices`` in batches of members that share a :func:`batch_class`, at most :func:`batch_size`
    each (each alone when the plan is not :func:`batching`)."""
    return [batch for batch, _ in _grouped(plan, indices)]


def _grouped(plan: Plan, indices: list[int]):
    """The batches of :func:`batches` as each is complete, with their points built: a batch holds its
    own (a process keeps a few dozen points, and a batch may span a thousand)."""
    if not batching(plan):
        yield from (([i], None) for i in indices)
        return
    open_batches: dict[tuple, tuple[list[int], dict]] = {}
    for i in indices:
        point = i // plan.count
        kind = batch_class(plan, point)
        if kind is None:
            yield [i], None
            continue
        members, built = open_batches.setdefault(kind, ([], {}))
        members.append(i)
        if point not in built:
            built[point] = plan.build_point(point)  # just built by batch_class, or kept since
        if len(members) >= batch_size(plan, point):
            yield open_batches.pop(kind)
    yield from open_batches.values()


def batch_size(plan: Plan, point: int) -> int:
    """How many members of ``point`` run together: bounded in members, agents and kept values."""
    try:
        problem = plan.build_point(point).problem
        span = problem.t_final - problem.t0
        if problem.output_dt:
            records = span / problem.output_dt + 1
        elif problem.adaptive:
            records = 1e4  # records every k accepted steps: their number is unknown beforehand
        else:
            records = span / problem.dt / problem.record_every + 1
        limit = min(MAX_BATCH_MEMBERS, MAX_BATCH_AGENTS // problem.law.agents.n, MAX_BATCH_VALUES / max(records, 1.0))
    except Exception:  # noqa: BLE001 - the members' rows will say what is wrong, one by one
        return 1
    return max(1, int(limit))


def run_batch(plan: Plan, members: list[Member], traces_dir: str | None = None,
              built: dict | None = None) -> dict[int, dict]:
    """Members of one grid point integrated together, each ending with one row.

    When a batch diverges and names the members at fault, they run alone (their rows are their
    solo runs') and the others together again, once; a batch that fails again, or names no one
    (a collapsed step size, an exception), is halved. So the work stays below about
    ``B (2 + log2 B)`` member runs whatever diverges, and a failure to summarise a finished batch
    falls back to its members alone.
    """
    rows: dict[int, dict] = {}
    pending: list[tuple[list[Member], bool]] = [(members, True)]  # (members, may still name and rerun)
    while pending:
        batch, may_name = pending.pop()
        if len(batch) == 1:
            rows[batch[0].index] = run_member(plan, batch[0], traces_dir)
            continue
        done = _batch_rows(plan, batch, built)
        if isinstance(done, dict):
            rows.update(done)
            continue
        fault = done
        if may_name and fault:
            for b in sorted(fault):
                rows[batch[b].index] = run_member(plan, batch[b], traces_dir)
            rest = [m for b, m in enumerate(batch) if b not in fault]
            if rest:
                pending.append((rest, False))
            continue
        half = len(batch) // 2
        pending += [(batch[:half], False), (batch[half:], False)]
    return rows


def _batch_rows(plan: Plan, members: list[Member], built: dict | None = None) -> dict[int, dict] | set[int]:
    """The rows of ``members`` run as one batch, or, when it did not complete, the members it
    names as at fault (an empty set when it names no one); ``built``: their points, if at hand."""
    start = time.perf_counter()
    try:
        known = built or {}
        built = {p: known[p] if p in known else plan.build_point(p) for p in dict.fromkeys(m.point for m in members)}
        # the first member's problem: its settings are every member's (one batch class); a real
        # loop's seeds are the scenario's (each member's are added in the batch)
        first = built[members[0].point]
        problem = dataclasses.replace(first.problem, backend=plan.backend(first), threads=SWEEP_THREADS)
        g0, v0 = _initial_states(plan, members, built)
        with np.errstate(all="ignore"):
            seeds, loop = [m.seed for m in members], None
            switched = None
            if problem.schedule is not None:  # members that switch together: the union of their switched laws
                switched = SwitchedUnion([built[m.point].problem.switched for m in members])
                batched = switched.base
            elif len(built) == 1:  # members of one scenario: its law, on copies of its graph where compiled
                batched = plan.batched_law(members[0].point, len(members), problem.backend)
            elif any((built[p].problem.loop is None) != (problem.loop is None) for p in built):
                raise ValueError("members of a batch either all run through real loops or none does")
            elif problem.loop is not None:  # members that differ in numbers, through real loops: the union of those
                loop = Loop.union([built[m.point].problem.loop for m in members], seeds)
                batched = loop.law
            else:  # members that differ in numbers: the union of their laws
                batched = ConsensusLaw.union([built[m.point].problem.law for m in members])
            result = simulate_ensemble(problem, g0, v0, problem.backend, batched, seeds=seeds, batched_loop=loop,
                                       switched=switched)
    except Exception:  # noqa: BLE001 - alone, each member's row says what went wrong
        return set()
    if result.status != "completed":
        return set(result.at_fault.tolist())
    try:
        law = problem.law
        angular = law.group.parts.angular_distance
        threshold = criterion(plan, angular)
        cert, bound = np.full(len(members), np.nan), np.full(len(members), np.nan)
        for point, b in _by_point(members).items():  # each member against its own scenario's set
            point_law = built[point].problem.law
            if point_law.certified_set is not None:  # a baseline certifies nothing
                terms, tau = certificate_terms(point_law, g0[b], v0[b])
                cert[b], bound[b] = terms if terms.ndim == 1 else np.max(terms, axis=-1), tau
        settle = settle_times(result.time, result.metrics["disagreement"], threshold)
        share = (time.perf_counter() - start) / len(members)
        rows = {}
        for b, member in enumerate(members):
            row = base_row(plan, member)
            row["uid"] = plan.uid(member, built[member.point])
            row.update(_summary(result.time, result.metrics["disagreement"][:, b], result.metrics["lyapunov"][:, b],
                                result.metrics["constraint"][:, b], result.status, result.message, threshold, angular,
                                settle=settle[b]))
            row.update({column: float(result.effort[key][b]) for key, column in _EFFORT_COLUMNS.items()}, law=law.law_name)
            row.update(rhs_evaluations=result.attrs["rhs_evaluations"], wall_time_s=share, backend=result.attrs["backend"],
                       batch=len(members),
                       certified=bool(cert[b] <= bound[b]) and problem.loop is None and problem.schedule is None,
                       certificate_value=float(cert[b]),
                       tau_L=float(built[member.point].problem.law.psi.tau_L))  # the member's own weights
            rows[member.index] = {key: row.get(key) for key in ("member", "uid", *plan.axes, *COLUMNS)}
    except Exception:  # noqa: BLE001 - members alone then, where a failure is one member's row
        return set(range(len(members)))
    return rows


def _by_point(members: list[Member]) -> dict[int, np.ndarray]:
    """The positions in ``members`` of each point's members."""
    points = np.array([m.point for m in members])
    return {int(p): np.flatnonzero(points == p) for p in dict.fromkeys(points.tolist())}


def _initial_states(plan: Plan, members: list[Member], built: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(B, n, ...)`` initial states of ``members``: each Monte Carlo member's drawn as its solo run
    draws it (a point's together), each other member its scenario's."""
    law = built[members[0].point].problem.law
    g0 = np.empty((len(members), law.agents.n, law.group.matrix_dim, law.group.matrix_dim))
    v0 = np.empty((len(members), law.agents.n, law.group.dim))
    for point, b in _by_point(members).items():
        if members[b[0]].seed is None:
            g0[b], v0[b] = built[point].problem.g0, built[point].problem.v0
        else:
            g0[b], v0[b] = plan.member_states([members[i] for i in b], built[point])
    return g0, v0


def run_member(plan: Plan, member: Member, traces_dir: str | None = None) -> dict:
    row = base_row(plan, member)
    start = time.perf_counter()
    try:
        built = plan.build_point(member.point)
        row["uid"] = plan.uid(member, built)
        problem = plan.member_problem(member, built)
        law = problem.law
        angular = law.group.parts.angular_distance
        keep = plan.spec.keep_traces
        writer = None
        if traces_dir is not None and keep:
            writer = TraceWriter(Path(traces_dir) / f"member-{member.index:07d}" / "trace.h5",
                                 trace_units(law, problem.schedule, problem.loop), trace_coordinates(law), overwrite=True)
        try:
            with np.errstate(all="ignore"):
                started = utc_now()
                result = simulate(problem, recorder=writer)
            if result.status == "interrupted":  # a stop signal (simulate keeps what a run reached): the sweep
                raise interrupt_for(result.attrs.get("interrupt_signal"))  # stops, this member gets no row
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            if keep is True or result.status != "completed":
                record = run_record(built, result, started, utc_now(), plan.sweep_file)
                record["config"] = plan.member_yaml(member, built)
                record["name"] = f"{plan.spec.name}-{member.index}"
                if len(result["time"]):
                    writer.finish(record)
                else:
                    writer.abort()
            else:
                writer.abort()
        row.update(summarise(result, problem, criterion(plan, angular), angular))
        cert = certificate(law, problem.g0, problem.v0)
        # no theorem covers a switching graph or a real loop: the paper's certificate certifies nothing there
        row.update(certified=cert is not None and bool(cert.inside) and problem.schedule is None and problem.loop is None,
                   certificate_value=math.nan if cert is None else float(cert.value),
                   tau_L=float(law.psi.tau_L))
    except Exception as exc:  # noqa: BLE001 - a member's failure is a row, never the end of the sweep
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({Path(last.filename).name}:{last.lineno})" if last else ""
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}{where}", converged=False)
    row.setdefault("wall_time_s", time.perf_counter() - start)
    return {key: row.get(key) for key in ("member", "uid", *plan.axes, *COLUMNS)}


def summarise(result, problem, threshold: float, angular: bool) -> dict:
    """The row's numbers from a simulation result (the same ones ``lcons run`` prints)."""
    attrs = result.attrs
    evaluations = attrs.get("rhs_evaluations")
    if evaluations is None:  # fixed steps: stages x the steps up to the last record
        reached = float(result["time"][-1]) if len(result["time"]) else problem.t0
        steps = math.ceil((reached - problem.t0) / problem.dt - 1e-9) if reached > problem.t0 else 0
        evaluations = get_tableau(problem.method).stages * steps
    row = _summary(result["time"], result["metrics/disagreement"], result["metrics/lyapunov"], result["metrics/constraint"],
                   result.status, result.message, threshold, angular)
    row.update(rhs_evaluations=int(evaluations), wall_time_s=float(result.wall_time_s), backend=str(attrs.get("backend", "")),
               batch=1, law=problem.law.law_name)
    row.update({column: float(attrs.get(key, math.nan)) for key, column in _EFFORT_COLUMNS.items()})
    return row


def _summary(time_s, disagreement, lyapunov, constraint, status: str, message: str, threshold: float, angular: bool,
             settle: float | None = None) -> dict:
    """A member's numbers from its recorded series (``settle``: already computed, for a batch)."""
    d = np.asarray(disagreement, dtype=float)
    lyap = np.asarray(lyapunov, dtype=float)
    final = float(d[-1]) if d.size else math.nan
    completed = status == "completed"
    if settle is None:
        found = settle_time(time_s, d, threshold) if d.size and completed else None
        settle = math.nan if found is None else float(found)
    return {
        "status": status,
        "message": message,
        "converged": bool(completed and final < threshold),
        "final_disagreement_deg": math.degrees(final) if angular else math.nan,
        "final_disagreement": final,
        "settle_time_s": float(settle),
        "initial_spread_deg": (math.degrees(float(d[0])) if angular else float(d[0])) if d.size else math.nan,
        "lyapunov_initial": float(lyap[0]) if lyap.size else math.nan,
        "lyapunov_final": float(lyap[-1]) if lyap.size else math.nan,
        "max_constraint": float(np.max(constraint)) if d.size else math.nan,
    }
