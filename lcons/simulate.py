"""The library entry point: a fully built problem in, the recorded arrays of the trace out.

``simulate`` integrates a consensus law with a fixed-step RKMK method, evaluates the law's
diagnostics at every recorded step, and returns arrays named as in the trace layout (SPEC
section 6). It stops early, marking the run ``diverged``, on a non-finite state or a group
constraint error above ``1e-6``; what was recorded up to then is kept.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .groups.base import Array
from .groups.euler import euler_deg_from_matrix
from .groups.so3 import SO3Group
from .integrators.rkmk import RKMK, State, iterate, step_times
from .integrators.tableau import get_tableau
from .objectives.base import ConsensusLaw

#: constraint error above which a run is declared diverged (far above round-off, ~1e-14)
CONSTRAINT_LIMIT = 1e-6


@dataclass(frozen=True)
class Problem:
    """Everything a run needs: the law (group, agents, graph, gains, reference) and the run."""

    law: ConsensusLaw
    g0: Array  #: (n, d, d) initial positions
    v0: Array  #: (n, m) initial body velocities
    method: str = "rk4"
    dt: float = 1e-3
    t_final: float = 10.0
    record_every: int = 10
    t0: float = 0.0


@dataclass
class SimulationResult:
    """Arrays keyed by trace path (``"agents/g"``, ``"metrics/lyapunov"``, ...) and run facts."""

    datasets: dict[str, np.ndarray]
    units: dict[str, str]
    status: str  #: "completed" | "diverged"
    message: str
    wall_time_s: float
    attrs: dict[str, object] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.datasets[key]


def _units(law: ConsensusLaw) -> dict[str, str]:
    rot = isinstance(law.group, SO3Group)
    vel, inp, dist = ("rad/s", "N m", "rad") if rot else ("1/s", "1", "1")
    units = {
        "time": "s",
        "agents/g": "1",
        "agents/v": vel,
        "agents/u": inp,
        "metrics/lyapunov": "J" if rot else "1",
        "metrics/disagreement": dist,
        "metrics/constraint": "1",
        "graph/edges": "1",
    }
    if law.objective in (2, 3):
        units["metrics/lyapunov_agent"] = units["metrics/lyapunov"]
    if law.objective in (1, 3):
        units["metrics/lyapunov_rate"] = "W" if rot else "1/s"
    if law.objective == 2:
        units["metrics/coupling_residual"] = "rad/s^2" if rot else "1/s^2"
    if rot:
        units["agents/euler_deg"] = "deg"
    if law.reference is not None:
        units["reference/g"] = "1"
        units["reference/v"] = vel
        if rot:
            units["reference/euler_deg"] = "deg"
    return units


def simulate(problem: Problem, on_record: Callable[[float], None] | None = None) -> SimulationResult:
    """Run ``problem``; ``on_record(t)`` is called at each recorded time (for progress bars)."""
    law = problem.law
    G = law.group
    stepper = RKMK(G, get_tableau(problem.method))
    ref = law.reference
    state = State(
        g=np.asarray(problem.g0, dtype=float),
        v=np.asarray(problem.v0, dtype=float),
        g_driven=None if ref is None else np.asarray(ref.g0, dtype=float),
    )
    times = step_times(problem.t0, problem.t_final, problem.dt)
    driven_velocity = None if ref is None else ref.velocity.value

    rec: dict[str, list] = {k: [] for k in _units(law)}
    rec.pop("graph/edges")
    status, message = "completed", f"reached t = {problem.t_final:g} s"
    start = _time.perf_counter()
    for _, t, s in iterate(stepper, law.rhs, state, times, problem.record_every, driven_velocity):
        constraint = float(np.max(G.constraint_error(s.g)))
        finite = np.all(np.isfinite(s.g)) and np.all(np.isfinite(s.v))
        if not finite or not constraint <= CONSTRAINT_LIMIT:
            status = "diverged"
            message = (
                f"non-finite state at t = {t:.6g} s"
                if not finite
                else f"group constraint error {constraint:.3g} > {CONSTRAINT_LIMIT:g} at t = {t:.6g} s"
            )
            break
        ev = law.evaluate(t, s)
        rec["time"].append(t)
        rec["agents/g"].append(s.g)
        rec["agents/v"].append(s.v)
        rec["agents/u"].append(ev.torque)
        rec["metrics/lyapunov"].append(ev.lyapunov)
        rec["metrics/disagreement"].append(ev.disagreement)
        rec["metrics/constraint"].append(constraint)
        if "metrics/lyapunov_agent" in rec:
            rec["metrics/lyapunov_agent"].append(ev.lyapunov_agent)
        if "metrics/lyapunov_rate" in rec:
            rec["metrics/lyapunov_rate"].append(ev.lyapunov_rate)
        if "metrics/coupling_residual" in rec:
            rec["metrics/coupling_residual"].append(ev.coupling_residual)
        if ref is not None:
            rec["reference/g"].append(s.g_driven)
            rec["reference/v"].append(ref.velocity.value(t))
        if on_record is not None:
            on_record(t)
    wall = _time.perf_counter() - start

    data = {k: np.asarray(v, dtype=float) for k, v in rec.items() if not k.endswith("euler_deg")}
    if "agents/euler_deg" in rec:
        data["agents/euler_deg"] = euler_deg_from_matrix(data["agents/g"])
    if "reference/euler_deg" in rec:
        data["reference/euler_deg"] = euler_deg_from_matrix(data["reference/g"])
    data["graph/edges"] = law.graph.edges().astype(np.int64)
    return SimulationResult(
        datasets=data,
        units=_units(law),
        status=status,
        message=message,
        wall_time_s=wall,
        attrs={
            "group": G.name,
            "objective": law.objective,
            "integrator": stepper.tableau.name,
            "dt": float(problem.dt),
            "theorem": law.graph_check.theorem or "none",
        },
    )
