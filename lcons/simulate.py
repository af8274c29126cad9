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
    status: str  #: "completed" | "diverged" | "interrupted"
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


def _check_initial_state(law: ConsensusLaw, state: State) -> None:
    n, G = law.agents.n, law.group
    if state.g.shape != (n, G.matrix_dim, G.matrix_dim) or state.v.shape != (n, G.dim):
        raise ValueError(
            f"initial state must be g {(n, G.matrix_dim, G.matrix_dim)} and v {(n, G.dim)}, "
            f"got {state.g.shape} and {state.v.shape}"
        )
    elements = state.g if state.g_driven is None else np.concatenate([state.g, state.g_driven[None]])
    if not (np.all(np.isfinite(elements)) and np.all(np.isfinite(state.v))):
        raise ValueError("initial state has non-finite entries")
    off = np.flatnonzero(G.constraint_error(elements) > CONSTRAINT_LIMIT)
    if off.size:
        who = "the reference" if off[0] == n else f"agent {off[0] + 1}"
        raise ValueError(f"initial element of {who} is not in {G.name} (constraint error > {CONSTRAINT_LIMIT:g})")


def simulate(problem: Problem, on_record: Callable[[float], None] | None = None) -> SimulationResult:
    """Run ``problem``; ``on_record(t)`` is called at each recorded time (for progress bars)."""
    law = problem.law
    stepper = RKMK(law.group, get_tableau(problem.method))
    ref = law.reference
    state = State(
        g=np.asarray(problem.g0, dtype=float),
        v=np.asarray(problem.v0, dtype=float),
        g_driven=None if ref is None else np.asarray(ref.g0, dtype=float),
    )
    _check_initial_state(law, state)
    times = step_times(problem.t0, problem.t_final, problem.dt)
    units = _units(law)
    rec: dict[str, list] = {k: [] for k in units if k != "graph/edges" and not k.endswith("euler_deg")}
    start = _time.perf_counter()
    # Overflow on the way to divergence is reported as a status, not as numpy warnings.
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            status, message = _run(law, stepper, state, times, problem, rec, on_record)
    except KeyboardInterrupt:
        # keep every complete record: an interrupt may land between two appends of one record
        keep = min(len(v) for v in rec.values())
        if keep == 0:
            raise  # nothing recorded: nothing to save
        for v in rec.values():
            del v[keep:]
        status, message = "interrupted", f"interrupted after t = {rec['time'][-1]:.6g} s"
    wall = _time.perf_counter() - start

    data = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    if "agents/euler_deg" in units:
        data["agents/euler_deg"] = euler_deg_from_matrix(data["agents/g"])
    if "reference/euler_deg" in units:
        data["reference/euler_deg"] = euler_deg_from_matrix(data["reference/g"])
    data["graph/edges"] = law.graph.edges().astype(np.int64)
    return SimulationResult(
        datasets=data,
        units=units,
        status=status,
        message=message,
        wall_time_s=wall,
        attrs={
            "group": law.group.name,
            "objective": law.objective,
            "integrator": f"rkmk-{stepper.tableau.name}",  # RKMK on the named tableau
            "dt": float(problem.dt),
            "theorem": law.graph_check.theorem or "none",
        },
    )


def _run(law, stepper, state, times, problem, rec, on_record) -> tuple[str, str]:
    """Step along ``times``, appending each record to ``rec``; return ``(status, message)``."""
    G, ref = law.group, law.reference
    driven_velocity = None if ref is None else ref.velocity.value
    for _, t, s in iterate(stepper, law.rhs, state, times, problem.record_every, driven_velocity):
        finite = bool(np.all(np.isfinite(s.g)) and np.all(np.isfinite(s.v)))
        if not finite:
            return "diverged", f"non-finite state at t = {t:.6g} s"
        constraint = float(np.max(G.constraint_error(s.g)))
        if not constraint <= CONSTRAINT_LIMIT:
            return "diverged", f"group constraint error {constraint:.3g} > {CONSTRAINT_LIMIT:g} at t = {t:.6g} s"
        ev = law.evaluate(t, s)
        rec["time"].append(t)
        rec["agents/g"].append(s.g)
        rec["agents/v"].append(s.v)
        rec["agents/u"].append(ev.torque)
        rec["metrics/lyapunov"].append(ev.lyapunov)
        rec["metrics/disagreement"].append(ev.disagreement)
        rec["metrics/constraint"].append(constraint)
        optional = {
            "metrics/lyapunov_agent": ev.lyapunov_agent,
            "metrics/lyapunov_rate": ev.lyapunov_rate,
            "metrics/coupling_residual": ev.coupling_residual,
        }
        for key, value in optional.items():
            if key in rec:
                rec[key].append(value)
        if ref is not None:
            rec["reference/g"].append(s.g_driven)
            rec["reference/v"].append(ref.velocity.value(t))
        if on_record is not None:
            on_record(t)
    return "completed", f"reached t = {problem.t_final:g} s"
