"""Running a scenario end to end: build, simulate, write the trace with its run record, summarise.

This is the library behind ``lcons run`` and ``lcons validate``; the command line only parses
arguments and prints.
"""

from __future__ import annotations

import datetime as _dt
import platform
import signal
import socket
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .interrupts import deferred, signal_of
from .objectives.certificates import Certificate, certificate, certificate_terms
from .scenario import BuiltScenario
from .simulate import SimulationResult, simulate
from .trace import TraceWriter
from .trace.variables import trace_coordinates, trace_units

__all__ = ["Certificate", "RunSummary", "certificate", "certificate_terms", "run", "run_record", "settle_time",
           "validation_rows"]

#: agreement threshold the run summary reports the settling time for
AGREEMENT_DEG = 0.1


def _no_result(law) -> str:
    """Why no theorem line: a built-in law's source covers other graphs; a user's law has none known."""
    from .objectives import FAMILIES

    if law.law_name in FAMILIES:
        return "no result of its source covers this graph"
    return "a law of your own: lcons knows no published result for it"


def utc_now() -> str:
    """Now, ISO 8601 UTC to the second (the trace's time stamps)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def git_commit() -> str | None:
    """The commit of the lcons source tree, ``-dirty`` if it has local changes; None if unknown."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no", "--", "."],
            capture_output=True, text=True, timeout=5,
        )
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def default_output_dir(built: BuiltScenario, root: Path = Path("results")) -> Path:
    return root / built.scenario.name


@dataclass
class RunSummary:
    """What ``lcons run`` prints at the end."""

    status: str
    message: str
    final_disagreement: float  #: rad (SO(3)) or the group's unit
    settle_time: float | None  #: first time after which disagreement stays below AGREEMENT_DEG
    wall_time_s: float
    trace: Path | None  #: None when nothing was recorded (and so nothing written)
    angular: bool
    backend: str = "numpy"  #: "compiled" or "numpy"
    interrupt_signal: str | None = None  #: "SIGINT", "SIGTERM", ... when status is interrupted
    kernel_load_s: float = 0.0  #: loading (or compiling) the compiled kernels, outside wall_time_s
    stopped_by: str | None = None  #: a stop signal that came while the finished trace was saved
    in_memory: bool = False  #: the trace was read into memory and its file removed (lcons.run without output)

    def lines(self) -> list[str]:
        if self.angular:
            final = f"{np.rad2deg(self.final_disagreement):.3g} deg"
            settle = (f"within {AGREEMENT_DEG:g} deg from t = {self.settle_time:.3g} s" if self.settle_time is not None
                      else f"never within {AGREEMENT_DEG:g} deg")
        else:
            final = f"{self.final_disagreement:.3g}"
            settle = (f"within {np.deg2rad(AGREEMENT_DEG):.3g} from t = {self.settle_time:.3g} s" if self.settle_time is not None
                      else "never settled")
        return [
            f"{self.status}: {self.message}",
            f"final disagreement {final}; {settle}",
            f"integration {self.wall_time_s:.2f} s wall ({self.backend} backend"
            + (f", kernels loaded in {self.kernel_load_s:.2f} s" if self.backend == "compiled" else "") + "); "
            + (f"trace {self.trace}" if self.trace is not None else "trace in memory, no file kept" if self.in_memory
               else "no trace written: nothing was recorded"),
        ]


def settle_time(time: np.ndarray, disagreement: np.ndarray, threshold: float) -> float | None:
    """First recorded time from which ``disagreement`` stays below ``threshold`` to the end."""
    above = np.flatnonzero(~(disagreement < threshold))
    if above.size == 0:
        return float(time[0])
    if above[-1] == len(time) - 1:
        return None
    return float(time[above[-1] + 1])


def run_record(built: BuiltScenario, result: SimulationResult, started: str, finished: str, scenario_file: str) -> dict:
    """Root attributes of the trace (docs/design.md#trace-layout: the run's facts and provenance)."""
    import h5py
    import scipy

    record = {
        "config": built.resolved_yaml,
        "scenario_file": scenario_file,
        "name": built.scenario.name,
        "lcons_version": __version__,
        "created": started,
        "started_utc": started,
        "finished_utc": finished,
        "git_commit": git_commit(),
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "scipy_version": scipy.__version__,
        "h5py_version": h5py.__version__,
        "host": socket.gethostname(),
        "wall_time_s": float(result.wall_time_s),
        "status": result.status,
        "message": result.message,
    }
    record.update(result.attrs)  # group, objective, integrator, backend, dt, theorem, step counts
    if result.attrs.get("backend") == "compiled":
        import numba

        record["numba_version"] = numba.__version__
    return record


def run(built: BuiltScenario, out_dir: Path, scenario_file: str, on_record: Callable[[float], None] | None = None,
        overwrite: bool = False, notify: Callable[[str], None] | None = None) -> RunSummary:
    """Simulate ``built``, streaming ``out_dir/trace.h5``; the trace is complete or absent.

    Raises :class:`~lcons.trace.OutputConflict` before any work when the trace is taken (an
    existing one without ``overwrite``, or a live run writing it), and OSError
    (:class:`~lcons.trace.TraceWriteError`) when it cannot be written; nothing is left behind.
    """
    law = built.problem.law
    started = utc_now()
    units = trace_units(law, built.problem.schedule, built.problem.loop)
    writer = TraceWriter(out_dir / "trace.h5", units, trace_coordinates(law),
                         overwrite=overwrite)
    stopped_by = None
    with writer:
        result = simulate(built.problem, on_record=on_record, recorder=writer, notify=notify)
        try:
            with deferred():  # a finished run is saved whole: a stop signal now waits for the trace
                if len(result["time"]):
                    path = writer.finish(run_record(built, result, started, utc_now(), scenario_file))
                else:  # diverged evaluating the initial state: a trace without records would be no trace
                    writer.abort()
                    path = None
        except KeyboardInterrupt as exc:
            if not writer.placed:
                raise
            stopped_by = signal.Signals(signal_of(exc)).name
    d = result["metrics/disagreement"]
    return RunSummary(
        status=result.status,
        message=result.message,
        final_disagreement=float(d[-1]) if len(d) else float("nan"),
        settle_time=settle_time(result["time"], d, np.deg2rad(AGREEMENT_DEG)) if len(d) else None,
        wall_time_s=result.wall_time_s,
        trace=path,
        angular=law.group.parts.angular_distance,
        backend=str(result.attrs.get("backend", "numpy")),
        interrupt_signal=result.attrs.get("interrupt_signal"),
        kernel_load_s=float(result.attrs.get("kernel_load_s", 0.0)),
        stopped_by=stopped_by,
    )


# -- validate: the theorem conditions -----------------------------------------------------------


def _integrator_row(p) -> str:
    steps = f"rtol = {p.rtol:g}, atol = {p.atol:g} (adaptive)" if p.adaptive else f"dt = {p.dt:g} s"
    records = f"record every {p.output_dt:g} s" if p.output_dt is not None else f"record every {p.record_every} steps"
    return f"rkmk-{p.method}, {steps}, t_final = {p.t_final:g} s, {records}"


def validation_rows(built: BuiltScenario) -> list[tuple[str, str]]:
    """The rows ``lcons validate`` prints: graph, theorem, tau_L, certified set."""
    law = built.problem.law
    check = law.graph_check
    kind = "directed" if check.directed else "undirected"
    shape = ("out-tree" if check.directed else "tree") if check.tree else ("DAG" if check.directed and check.acyclic else "graph")
    cert = certificate(law, built.problem.g0, built.problem.v0)
    graph_row = (f"{kind} {shape}, {law.graph.n_edges // (1 if check.directed else 2)} edges, "
                 f"{'connected' if check.connected else 'not connected'}; in-degrees {list(check.in_degrees)}")
    schedule = built.problem.schedule
    result = None if law.user else law.result()
    if cert is None:
        cert_row = ("certified set", f"none: law {law.law_name} has no certified set of the paper's")
    else:
        cert_row = (f"initial state in {cert.set_name}",
                    f"{'yes' if cert.inside else 'no'}: {cert.value:.6g} <= {cert.bound:.6g} ({cert.detail})"
                    if cert.inside else f"no: {cert.value:.6g} > {cert.bound:.6g} ({cert.detail})")
    loop = built.problem.loop
    name = law.law_name + (f": the paper's objective {law.objective} law" if law.law_name == "paper" else "")
    if law.options:
        name += " (" + ", ".join(f"{k} {v}" for k, v in law.options.items()) + ")"
    rows = [
        ("scenario", f"{built.scenario.name} (objective {law.objective}, {law.group.name}, {law.agents.n} agents)"),
        ("law", name),
        ("information", "; ".join(law.information)),
        ("graph", graph_row if schedule is None else f"switching; at t = 0: {graph_row}"),
        *(schedule_rows(schedule, built.problem.t_final, law.objective) if schedule is not None else []),
        *(loop.settings() if loop is not None else []),
        ("theorem", "none (no theorem covers a switching graph)" if schedule is not None
         else f"none ({loop.assumption_broken()})" if loop is not None
         else result or f"none ({'; '.join(check.problems) or _no_result(law)})"),
        ("tau_L", f"{law.psi.tau_L:.6g}"),
        cert_row,
        ("integrator", _integrator_row(built.problem)),
    ]
    return rows


#: a schedule with more segments is summarised, not listed
LISTED_SEGMENTS = 12


def schedule_rows(schedule, t_final: float, objective: int) -> list[tuple[str, str]]:
    """Per segment its links and connectivity (reachability from the reference for objective
    III), and the union's: what ``lcons validate`` says of a switching graph."""
    sc = schedule.check(t_final)
    links = schedule.links.shape[0]

    def state(seg) -> str:
        if seg.connected:
            return "every agent reached from the reference" if objective == 3 else "connected"
        if objective == 3:
            more = f" and {seg.n_unreached - len(seg.unreached)} more" if seg.n_unreached > len(seg.unreached) else ""
            return "not reached from the reference: agents " + ", ".join(str(i + 1) for i in seg.unreached) + more
        return "not connected"

    rows = [("schedule", f"{schedule.n_segments} segments, {schedule.n_topologies} distinct graphs over {links} links; "
                         f"union {'connected' if sc.jointly_connected else 'NOT connected'}"
                         f"{' (reaches every agent)' if objective == 3 and sc.jointly_connected else ''}")]
    if schedule.n_segments <= LISTED_SEGMENTS:
        for k, seg in enumerate(sc.segments):
            rows.append((f"  segment {k + 1}", f"[{seg.start:g}, {seg.end:g}) s: {seg.active_links} links, {state(seg)}"))
    else:
        broken = sc.disconnected
        first = f", the first from t = {broken[0].start:.6g} s" if broken else ""
        up = schedule.up_fraction(t_final)
        rows.append(("  segments", f"{len(broken)} not {'reached' if objective == 3 else 'connected'}{first}; "
                                   f"links up {np.mean(up):.1%} of the time on average (least {np.min(up):.1%})"))
    return rows

