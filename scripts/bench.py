#!/usr/bin/env python
"""Benchmark lcons's integrators against scipy's solve_ivp on the same closed loops.

For each case: wall time and final error of lcons (fixed RKMK4 at several steps, adaptive
RKMK Dormand-Prince 5(4) and DOP853 at several tolerances, on the compiled backend; DOP853 on
the numpy backend for comparison) and of scipy ``solve_ivp`` (DOP853, RK45) on the flattened
state (SO(3): ``R`` as 9 numbers and ``w``; SE(3): the 12 moving entries of ``g`` and the twist)
whose right-hand side calls lcons's own acceleration function, the
compiled one (the strongest peer: both integrate the same closed loop at the same cost per
evaluation); scipy DOP853 is also run on the numpy law, as a user without the compiled
kernels would. Errors are measured at
``t_final`` against a converged lcons run (DOP853, rtol 1e-13) as the largest over agents of
``||g - g_ref||_F + ||v - v_ref||``. The ratio lcons/scipy is taken at matched error 1e-8 by
log-log interpolation of wall time against error; scipy is the baseline, run in the same
process. Each run is repeated, at most 3 times and while the repeats total under 2 s, and the
fastest is kept. Also: fixed-step cost per agent-step, the group constraint, and the peak memory of a
streamed n = 10^5 run (in a subprocess, from its maximum resident set size).

    python scripts/bench.py                 # every case (about 20 minutes on 2 cores)
    python scripts/bench.py --quick         # the three paper cases and n = 10^4
    python scripts/bench.py --cases obj1    # named cases only
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lcons import graphs  # noqa: E402
from lcons.error_functions import PoseErrorSE3  # noqa: E402
from lcons.groups import SE3, SO3  # noqa: E402
from lcons.integrators import RK4, AdaptiveRKMK, State, get_tableau, iterate, step_times  # noqa: E402
from lcons.kernels.law import CompiledLaw  # noqa: E402
from lcons.mechanics import Agents  # noqa: E402
from lcons.objectives import Gains, PositionConsensus  # noqa: E402
from lcons.sampling import random_states  # noqa: E402
from lcons.scenario import load_scenario, parse_source  # noqa: E402
from lcons.scenario.build import build  # noqa: E402
from lcons.simulate import Problem, stepper_for  # noqa: E402

MATCHED_ERROR = 1e-8


def random_tree_scenario(objective: int, n: int, t_final: float, kind: str = "random_tree") -> str:
    graph = "{kind: random_tree, seed: 11}" if kind == "random_tree" else f"{{kind: {kind}}}"
    return f"""
name: bench-obj{objective}-n{n}
group: SO3
objective: {objective}
agents:
  count: {n}
  inertia: [0.23, 0.28, 0.35]
  initial: {{random: {{seed: 7, max_angle_deg: 60, max_omega_deg_s: 5}}}}
graph: {graph}
controller: {{Kp: 1.0, KD: 2.0}}
integrator: {{method: rkmk4, dt: 1.0e-3, t_final: {t_final}}}
"""


def se3_problem(n: int, t_final: float = 10.0) -> Problem:
    """Objective I on SE(3): the paper's rotational inertia J = diag(0.23, 0.28, 0.35) kg m^2 and
    2 kg (our choice), random attitudes up to 60 deg, positions in a 1 m box, twists up to 5 deg/s
    and 0.1 m/s; a random tree; Kp = 1, KD = 2, position weight 1."""
    inertia = np.array([2.0, 2.0, 2.0, 0.23, 0.28, 0.35])
    law = PositionConsensus(Agents.build(SE3, n, inertia), graphs.random_tree(n, 11), PoseErrorSE3(), Gains.build(6, 1.0, 2.0))
    R, w = random_states(SO3, n, 7, distribution="uniform_angle", max_angle_deg=60, max_omega_deg_s=5)
    rng = np.random.default_rng(8)
    g0 = SE3.identity((n,))
    g0[:, :3, :3], g0[:, :3, 3] = R, rng.uniform(-1, 1, (n, 3))
    v0 = np.concatenate([rng.uniform(-0.1, 0.1, (n, 3)), w], axis=-1)
    return Problem(law, g0, v0, t_final=t_final)


@dataclass
class Case:
    name: str
    problem: object
    rk4_dts: list[float]
    rtols: list[float]
    #: also run the numpy backend and scipy on the numpy law (skipped where they take minutes)
    numpy_peers: bool = True


def cases(quick: bool) -> list[Case]:
    out = []
    for name in ("obj1", "obj2", "obj3"):
        p = load_scenario(ROOT / "configs" / f"{name}.yaml").problem
        out.append(Case(name, p, [5e-2, 2e-2, 1e-2, 5e-3], [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-10]))
    # Objective II on large random trees is stiff and, from random states, extremely sensitive:
    # its least-squares acceleration applies L^+ (norm 1/lambda_2, and lambda_2 of this random
    # tree on 10^4 nodes is 4.5e-6) to a D b that is not Laplacian-structured away from
    # consensus; max |v'| at t = 0 is 2e4 rad/s^2 (docs/errata.md). Its random-tree cases are
    # kept short (they measure cost, not a meaningful accuracy race); a star (lambda_2 = 1)
    # gives a well-conditioned large objective II case.
    large = [
        ("obj1-tree-n10000", 1, "random_tree", 10_000, 10.0, [5e-2, 2e-2, 1e-2], [1e-3, 1e-4, 1e-5, 1e-6, 1e-8]),
        ("obj2-star-n10000", 2, "star", 10_000, 1.0, [1e-2, 5e-3], [1e-4, 1e-6, 1e-8]),
        ("obj2-tree-n10000", 2, "random_tree", 10_000, 0.05, [1e-4], [1e-6]),
        ("obj1-tree-n100000", 1, "random_tree", 100_000, 1.0, [2e-2, 1e-2], [1e-4, 1e-6, 1e-8]),
        ("obj2-tree-n100000", 2, "random_tree", 100_000, 0.005, [1e-4], [1e-6]),
    ]
    for name, obj, kind, n, T, dts, rtols in large[:1] if quick else large:
        p = build(parse_source(random_tree_scenario(obj, n, T, kind))).problem
        out.append(Case(name, p, dts, rtols, numpy_peers=n <= 10_000 and not name.startswith("obj2-tree")))
    out.append(Case("se3-obj1-tree-n4", se3_problem(4), [5e-2, 2e-2, 1e-2, 5e-3], [1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]))
    if not quick:
        out.append(Case("se3-obj1-tree-n10000", se3_problem(10_000), [5e-2, 2e-2, 1e-2], [1e-4, 1e-6, 1e-8, 1e-10]))
    return out


def final_error(g, v, ref):
    g_ref, v_ref = ref
    return float(np.max(np.linalg.norm(g - g_ref, axis=(-2, -1)) + np.linalg.norm(v - v_ref, axis=-1)))


def initial_state(p):
    ref = p.law.reference
    return State(np.asarray(p.g0), np.asarray(p.v0), None if ref is None else np.asarray(ref.g0))


def lcons_adaptive(p, method, rtol, backend="compiled"):
    law = p.law
    driven = None if law.reference is None else law.reference.velocity.value
    tableau = get_tableau(method)
    stepper, rhs = stepper_for(law, tableau, backend)
    integ = AdaptiveRKMK(law.group, tableau, rtol=rtol, atol=1e-3 * rtol, stepper=stepper)
    t0 = time.perf_counter()
    *_, (_, _, s) = integ.iterate(rhs, initial_state(p), 0.0, p.t_final, np.array([0.0, p.t_final]), driven)
    return time.perf_counter() - t0, s, integ.stats.evaluations


def lcons_fixed(p, dt, backend="compiled"):
    law = p.law
    driven = None if law.reference is None else law.reference.velocity.value
    times = step_times(0.0, p.t_final, dt)
    stepper, rhs = stepper_for(law, RK4, backend)
    t0 = time.perf_counter()
    *_, (_, _, s) = iterate(stepper, rhs, initial_state(p), times, len(times), driven)
    return time.perf_counter() - t0, s, 4 * (len(times) - 1)


def moving_rows(G) -> int:
    """Rows of an element that move: all of a rotation, all but the constant ``(0, .., 0, 1)`` of a pose."""
    return G.matrix_dim - 1 if G.name in ("SE2", "SE3") else G.matrix_dim


def scipy_run(p, method, rtol, compiled=True):
    """solve_ivp on (g_1..g_n by their moving rows, [g_r], v_1..v_n), lcons's acceleration inside
    (the compiled one, or with ``compiled=False`` the numpy law)."""
    law = CompiledLaw(p.law) if compiled else p.law
    G = p.law.group
    d, m, k = G.matrix_dim, G.dim, moving_rows(G)
    n = p.law.agents.n
    ref = p.law.reference
    nr = 0 if ref is None else 1
    size = k * d * (n + nr)

    def rhs(t, y):
        g = G.identity((n + nr,))
        g[:, :k] = y[:size].reshape(n + nr, k, d)
        v = y[size:].reshape(n, m)
        state = State(g[:n], v, g[n] if nr else None)
        acc = law.acceleration(t, state)
        rates = np.concatenate([v, ref.velocity.value(t)[None]]) if nr else v
        return np.concatenate([(g @ G.hat(rates))[:, :k].reshape(-1), acc.reshape(-1)])

    s0 = initial_state(p)
    nodes = np.concatenate([s0.g] + ([s0.g_driven[None]] if nr else []))
    y0 = np.concatenate([nodes[:, :k].reshape(-1), s0.v.reshape(-1)])
    t0 = time.perf_counter()
    # t_eval: keep the final state only (otherwise every step's y is held: GBs at n = 10^5)
    sol = solve_ivp(rhs, (0.0, p.t_final), y0, method=method, rtol=rtol, atol=1e-3 * rtol, t_eval=[p.t_final])
    wall = time.perf_counter() - t0
    y = sol.y[:, -1]
    g = G.identity((n,))
    g[:, :k] = y[: k * d * n].reshape(n, k, d)
    return wall, State(g, y[size:].reshape(n, m)), sol.nfev


def best_of(run, *args, budget=2.0, repeats=3, **kwargs):
    """``run(*args)`` repeated (up to ``repeats`` times while under ``budget`` seconds in all),
    keeping the fastest: short runs are otherwise at the mercy of a busy second core."""
    best = run(*args, **kwargs)
    spent = best[0]
    for _ in range(repeats - 1):
        if spent > budget:
            break
        again = run(*args, **kwargs)
        spent += again[0]
        if again[0] < best[0]:
            best = again
    return best


def matched_time(rows, target=MATCHED_ERROR):
    """Wall time at error ``target``, interpolated in log-log between the bracketing runs."""
    pts = sorted((e, w) for w, e, _ in rows if e > 0 and np.isfinite(e))
    for (e1, w1), (e2, w2) in zip(pts, pts[1:]):
        if e1 <= target <= e2:
            f = (np.log(target) - np.log(e1)) / (np.log(e2) - np.log(e1))
            return float(np.exp(np.log(w1) + f * (np.log(w2) - np.log(w1))))
    return None


def peak_memory_mb(n: int, t_final: float) -> tuple[float, float]:
    """Peak resident memory of ``lcons run`` (objective I) on an n-agent random tree, and the trace size."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "big.yaml"
        cfg.write_text(random_tree_scenario(1, n, t_final) + "output: {every: 10}\n")
        # VmHWM is this process's own high-water mark; ru_maxrss is not: Linux carries the
        # parent's peak across fork and exec (it read 10 GB here after the scipy runs at n = 10^5)
        code = (
            "import sys; from lcons.cli import entry; sys.argv = ['lcons', 'run', sys.argv[1], '-o', sys.argv[2]];\n"
            "try:\n entry()\nexcept SystemExit: pass\n"
            "hwm = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM:')]\n"
            "print('MAXRSS', hwm[0])"
        )
        out = subprocess.run([sys.executable, "-c", code, str(cfg), tmp], capture_output=True, text=True, cwd=ROOT)
        rss = [line for line in out.stdout.splitlines() if line.startswith("MAXRSS")]
        size = (Path(tmp) / "trace.h5").stat().st_size if (Path(tmp) / "trace.h5").exists() else 0
        if "completed" not in out.stdout:
            raise RuntimeError(f"the memory run did not complete: {out.stdout[-300:]} {out.stderr[-300:]}")
        return (int(rss[0].split()[1]) / 1024 if rss else float("nan")), size / 2**20


def report_memory() -> None:
    """Peak memory of n = 10^5 runs at two horizons: with a streamed trace it must not grow."""
    print("\n| horizon | records | trace size [MiB] | peak RSS [MiB] |\n| --- | --- | --- | --- |")
    for t_final in (0.1, 0.2):
        rss, size = peak_memory_mb(100_000, t_final)
        print(f"| {t_final:g} s | {int(round(t_final / 0.01)) + 1} | {size:.0f} | {rss:.0f} |", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="paper cases and n = 10^4 only")
    ap.add_argument("--cases", nargs="*", help="run only these case names")
    ap.add_argument("--no-memory", action="store_true", help="skip the n = 10^5 peak-memory run")
    ap.add_argument("--memory-only", action="store_true", help="only the n = 10^5 peak-memory run")
    args = ap.parse_args()
    print(f"# lcons bench — {platform.node()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}")
    summary = []
    if args.memory_only:
        report_memory()
        return 0
    for case in cases(args.quick):
        if args.cases and case.name not in args.cases:
            continue
        p = case.problem
        n = p.law.agents.n
        print(f"\n## {case.name} (n = {n}, objective {p.law.objective}, t_final = {p.t_final:g} s)\n")
        # converged reference (also warms caches up); looser where 1e-13 would take an hour
        ref_rtol = 1e-13
        if n >= 10_000:
            ref_rtol = 1e-10 if p.law.objective == 2 else 1e-12 if p.law.group == SE3 else 1e-13
        _, ref_state, _ = lcons_adaptive(p, "dop853", ref_rtol)
        ref = (ref_state.g, ref_state.v)
        print("| run | setting | wall [s] | final error | rhs evals | constraint |")
        print("| --- | --- | --- | --- | --- | --- |")
        rows = {k: [] for k in ("lcons dop853", "lcons dopri5", "lcons rk4", "lcons numpy dop853",
                                "scipy DOP853", "scipy RK45", "scipy DOP853 numpy law")}

        def report(label, setting, wall, s, evals, *, ref=ref, p=p, rows=rows):  # this case's values, bound here (B023)
            with np.errstate(all="ignore"):
                err = final_error(s.g, s.v, ref)
            err = err if np.isfinite(err) else float("inf")
            cons = float(np.max(p.law.group.constraint_error(s.g)))
            rows[label].append((wall, err, evals))
            print(f"| {label} | {setting} | {wall:.3f} | {err:.2e} | {evals} | {cons:.1e} |", flush=True)

        for dt in case.rk4_dts:
            report("lcons rk4", f"dt = {dt:g}", *best_of(lcons_fixed, p, dt))
        for method in ("dopri5", "dop853"):
            for rtol in case.rtols:
                report(f"lcons {method}", f"rtol = {rtol:g}", *best_of(lcons_adaptive, p, method, rtol))
        for method in ("DOP853", "RK45"):
            for rtol in case.rtols:
                report(f"scipy {method}", f"rtol = {rtol:g}", *best_of(scipy_run, p, method, rtol))
        if case.numpy_peers:
            for rtol in case.rtols:
                report("lcons numpy dop853", f"rtol = {rtol:g}", *best_of(lcons_adaptive, p, "dop853", rtol, backend="numpy"))
            for rtol in case.rtols:
                report("scipy DOP853 numpy law", f"rtol = {rtol:g}", *best_of(scipy_run, p, "DOP853", rtol, compiled=False))
        best = min((t for t in (matched_time(rows[k]) for k in ("lcons dop853", "lcons dopri5", "lcons rk4")) if t), default=None)

        def ratio_to(peer, *, rows=rows, best=best):
            base = matched_time(rows[peer])
            return f"{best / base:.2f}" if best and base else "n/a (no bracketing runs)"

        line = f"lcons / scipy DOP853 at error {MATCHED_ERROR:g}: {ratio_to('scipy DOP853')}"
        if case.numpy_peers:
            line += f" (scipy on the numpy law: {ratio_to('scipy DOP853 numpy law')})"
        print(f"\n{line}")
        if n >= 10_000:
            # Where the time goes: one evaluation of the (compiled) law, against the cost per
            # evaluation of each integrator at its tightest tolerance (law + integrator overhead)
            compiled, s0 = CompiledLaw(p.law), initial_state(p)
            compiled.acceleration(0.0, s0)
            t0 = time.perf_counter()
            for _ in range(10):
                compiled.acceleration(0.0, s0)
            law_ms = (time.perf_counter() - t0) / 10 * 1e3
            per = {k: rows[k][-1][0] / rows[k][-1][2] * 1e3 for k in ("lcons dop853", "scipy DOP853")}
            print(f"per evaluation: compiled law {law_ms:.2f} ms; lcons DOP853 {per['lcons dop853']:.2f} ms, "
                  f"scipy DOP853 {per['scipy DOP853']:.2f} ms (law included)")
            costs = []
            for backend in ("compiled", "numpy"):
                wall, _, evals = best_of(lcons_fixed, p, min(case.rk4_dts), backend)
                costs.append(wall / (evals // 4 * n) * 1e6)
            print(f"fixed-step RKMK4 cost: {costs[0]:.2f} us per agent-step (numpy backend: {costs[1]:.2f})")
            line += f"; RKMK4 {costs[0]:.2f} us/agent-step (numpy {costs[1]:.2f})"
        summary.append((case.name, line))
    if not args.no_memory and not args.quick and not args.cases:
        report_memory()
    print("\n## Summary\n")
    for name, line in summary:
        print(f"- {name}: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
