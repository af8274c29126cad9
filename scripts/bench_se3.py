#!/usr/bin/env python
"""SE(3) objective I against scipy: lcons's adaptive RKMK on the numpy backend (SE(3) has no
compiled kernels) and scipy ``solve_ivp`` DOP853 on the flattened state (``g`` as its 12 moving
entries, ``R`` and ``p``, then the 6-component twists), whose right-hand side calls the same numpy
law. Errors at ``t_final`` against a converged lcons run (DOP853, rtol 1e-12), as the largest over
agents of ``||g - g_ref||_F + ||v - v_ref||``; the ratio lcons/scipy is taken at matched error
1e-8 by log-log interpolation; both run in this process, fastest of up to three repeats.

Agents: the paper's inertia for the rotation (J = diag(0.23, 0.28, 0.35) kg m^2), mass 2 kg
(our choice), random attitudes up to 60 deg, positions in a 1 m box, twists up to 5 deg/s and
0.1 m/s; a random tree; Kp = 1, KD = 2, position weight 1; 10 s.

    python scripts/bench_se3.py            # n = 4 and n = 10^4 (about 10 minutes on 2 cores)
    python scripts/bench_se3.py --quick    # n = 4 only
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from bench import best_of, final_error, lcons_adaptive, matched_time, MATCHED_ERROR  # noqa: E402

from lcons import graphs  # noqa: E402
from lcons.error_functions import PoseErrorSE3  # noqa: E402
from lcons.groups import SE3, SO3  # noqa: E402
from lcons.integrators import State  # noqa: E402
from lcons.mechanics import Agents  # noqa: E402
from lcons.objectives import Gains, PositionConsensus  # noqa: E402
from lcons.sampling import random_states  # noqa: E402
from lcons.simulate import Problem  # noqa: E402


def problem(n: int, t_final: float = 10.0) -> Problem:
    inertia = np.array([2.0, 2.0, 2.0, 0.23, 0.28, 0.35])
    law = PositionConsensus(Agents.build(SE3, n, inertia), graphs.random_tree(n, 11), PoseErrorSE3(), Gains.build(6, 1.0, 2.0))
    R, w = random_states(SO3, n, 7, distribution="uniform_angle", max_angle_deg=60, max_omega_deg_s=5)
    rng = np.random.default_rng(8)
    g0 = SE3.identity((n,))
    g0[:, :3, :3], g0[:, :3, 3] = R, rng.uniform(-1, 1, (n, 3))
    v0 = np.concatenate([rng.uniform(-0.1, 0.1, (n, 3)), w], axis=-1)
    return Problem(law, g0, v0, t_final=t_final, backend="numpy")


def scipy_se3(p: Problem, method: str, rtol: float):
    """solve_ivp on (R (9), p (3) per agent, then twists (6) per agent), the numpy law inside."""
    n, law = p.law.agents.n, p.law

    def rhs(t, y):
        gp = y[: 12 * n].reshape(n, 12)
        g = SE3.identity((n,))
        g[:, :3, :3], g[:, :3, 3] = gp[:, :9].reshape(n, 3, 3), gp[:, 9:]
        v = y[12 * n:].reshape(n, 6)
        acc = law.acceleration(t, State(g, v))
        dg = g @ SE3.hat(v)  # g' = g hat(v)
        return np.concatenate([np.concatenate([dg[:, :3, :3].reshape(n, 9), dg[:, :3, 3]], axis=1).reshape(-1), acc.reshape(-1)])

    y0 = np.concatenate([np.concatenate([p.g0[:, :3, :3].reshape(n, 9), p.g0[:, :3, 3]], axis=1).reshape(-1), p.v0.reshape(-1)])
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, p.t_final), y0, method=method, rtol=rtol, atol=1e-3 * rtol, t_eval=[p.t_final])
    wall = time.perf_counter() - t0
    y = sol.y[:, -1]
    gp = y[: 12 * n].reshape(n, 12)
    g = SE3.identity((n,))
    g[:, :3, :3], g[:, :3, 3] = gp[:, :9].reshape(n, 3, 3), gp[:, 9:]
    return wall, State(g, y[12 * n:].reshape(n, 6)), sol.nfev


def case(n: int, rtols) -> None:
    p = problem(n)
    _, ref, _ = lcons_adaptive(p, "dop853", 1e-12, backend="numpy")
    ref = (ref.g, ref.v)
    rows = {"lcons dop853 (numpy)": [], "scipy DOP853": []}
    print(f"\n## SE(3) objective I, n = {n}, t_final = {p.t_final:g} s\n")
    print("| run | rtol | wall [s] | final error | rhs evals | constraint |")
    print("| --- | --- | --- | --- | --- | --- |")
    for rtol in rtols:
        for name, run in (("lcons dop853 (numpy)", lambda r: lcons_adaptive(p, "dop853", r, backend="numpy")),
                          ("scipy DOP853", lambda r: scipy_se3(p, "DOP853", r))):
            wall, s, evals = best_of(run, rtol)
            err = final_error(s.g, s.v, ref)
            rows[name].append((wall, err, evals))
            print(f"| {name} | {rtol:g} | {wall:.3f} | {err:.2e} | {evals} | {float(np.max(SE3.constraint_error(s.g))):.1e} |")
    a, b = matched_time(rows["lcons dop853 (numpy)"]), matched_time(rows["scipy DOP853"])
    ratio = "n/a (an error of 1e-8 is not bracketed)" if a is None or b is None else f"{a / b:.2f}"
    print(f"\nlcons / scipy at matched error {MATCHED_ERROR:g}: {ratio}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; numpy {np.__version__}, "
          f"scipy {scipy.__version__}")
    case(4, [1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10])
    if not args.quick:
        case(10_000, [1e-6, 1e-8, 1e-10])
    return 0


if __name__ == "__main__":
    sys.exit(main())
