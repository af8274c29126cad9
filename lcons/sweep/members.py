"""Running sweep members and summarising each as one result row: the plain function a sweep maps.

:func:`run_members` is what every task runs, wherever it runs (a local worker process or a
cluster's): it builds each grid point once per process, simulates the members, and returns one
row per member. A member that diverges or raises is a row with its status and message.
"""

from __future__ import annotations

import math
import time
import traceback
from pathlib import Path

import numpy as np

from ..groups.so3 import SO3Group
from ..integrators.tableau import get_tableau
from ..runner import certificate, run_record, settle_time, utc_now
from ..simulate import simulate, trace_coordinates, trace_units
from ..trace import TraceWriter
from .plan import Member, Plan

#: result columns, in order, after ``member``, ``uid`` and the swept keys
COLUMNS = ("seed", "status", "message", "converged", "final_disagreement_deg", "final_disagreement", "settle_time_s",
           "initial_spread_deg", "lyapunov_initial", "lyapunov_final", "certified", "certificate_value", "tau_L",
           "max_constraint", "rhs_evaluations", "wall_time_s", "backend")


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
    """Simulate members ``indices`` of ``plan``; one row each."""
    return [run_member(plan, plan.member(i), traces_dir) for i in indices]


def run_member(plan: Plan, member: Member, traces_dir: str | None = None) -> dict:
    row = base_row(plan, member)
    start = time.perf_counter()
    try:
        built = plan.build_point(member.point)
        row["uid"] = plan.uid(member, built)
        problem = plan.member_problem(member, built)
        law = problem.law
        angular = isinstance(law.group, SO3Group)
        keep = plan.spec.keep_traces
        writer = None
        if traces_dir is not None and keep:
            writer = TraceWriter(Path(traces_dir) / f"member-{member.index:07d}" / "trace.h5", trace_units(law),
                                 trace_coordinates(law), overwrite=True)
        try:
            with np.errstate(all="ignore"):
                started = utc_now()
                result = simulate(problem, recorder=writer)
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
        row.update(certified=bool(cert.inside), certificate_value=float(cert.value), tau_L=float(law.psi.tau_L))
    except Exception as exc:  # noqa: BLE001 - a member's failure is a row, never the end of the sweep
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({Path(last.filename).name}:{last.lineno})" if last else ""
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}{where}", converged=False)
    row.setdefault("wall_time_s", time.perf_counter() - start)
    return {key: row.get(key) for key in ("member", "uid", *plan.axes, *COLUMNS)}


def summarise(result, problem, threshold: float, angular: bool) -> dict:
    """The row's numbers from a simulation result (the same ones ``lcons run`` prints)."""
    d = np.asarray(result["metrics/disagreement"], dtype=float)
    lyap = np.asarray(result["metrics/lyapunov"], dtype=float)
    final = float(d[-1]) if d.size else math.nan
    completed = result.status == "completed"
    settle = settle_time(result["time"], d, threshold) if d.size and completed else None
    attrs = result.attrs
    evaluations = attrs.get("rhs_evaluations")
    if evaluations is None:  # fixed steps: stages x the steps up to the last record
        reached = float(result["time"][-1]) if d.size else problem.t0
        steps = math.ceil((reached - problem.t0) / problem.dt - 1e-9) if reached > problem.t0 else 0
        evaluations = get_tableau(problem.method).stages * steps
    return {
        "status": result.status,
        "message": result.message,
        "converged": bool(completed and final < threshold),
        "final_disagreement_deg": math.degrees(final) if angular else math.nan,
        "final_disagreement": final,
        "settle_time_s": math.nan if settle is None else float(settle),
        "initial_spread_deg": (math.degrees(float(d[0])) if angular else float(d[0])) if d.size else math.nan,
        "lyapunov_initial": float(lyap[0]) if lyap.size else math.nan,
        "lyapunov_final": float(lyap[-1]) if lyap.size else math.nan,
        "max_constraint": float(np.max(result["metrics/constraint"])) if d.size else math.nan,
        "rhs_evaluations": int(evaluations),
        "wall_time_s": float(result.wall_time_s),
        "backend": str(attrs.get("backend", "")),
    }
