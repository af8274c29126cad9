#!/usr/bin/env python
"""What a switching graph costs: the same objective I run on a fixed random tree and under random
link failures, in this process, on the compiled backend (fixed RKMK4 steps, dt = 10 ms, 10 s).

The failing run cuts a step at every switch and builds a law per topology (random failures make
a new one at nearly every switch); the overhead per switch is (switched - static) / switches.
Also timed: building and checking the schedule (what ``lcons validate`` does), and peak memory.

    python scripts/bench_switching.py              # n = 10^4, rates 0.01 and 0.05 Hz (about 2 minutes)
    python scripts/bench_switching.py --n 1000
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lcons.scenario import parse_source  # noqa: E402
from lcons.scenario.build import build  # noqa: E402
from lcons.schedule import GraphSchedule  # noqa: E402
from lcons.simulate import simulate  # noqa: E402

SCENARIO = """
name: bench-switching
group: SO3
objective: 1
agents:
  count: {n}
  inertia: [0.23, 0.28, 0.35]
  initial: {{random: {{seed: 7, max_angle_deg: 60, max_omega_deg_s: 5}}}}
graph: {{kind: random_tree, seed: 11}}
controller: {{Kp: 1.0, KD: 2.0}}
integrator: {{method: rkmk4, dt: 1.0e-2, t_final: 10.0, backend: compiled}}
output: {{every: 10}}
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--rates", type=float, nargs="*", default=[0.01, 0.05])
    args = ap.parse_args()
    print(f"# {platform.node()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    static = build(parse_source(SCENARIO.format(n=args.n))).problem
    simulate(dataclasses.replace(static, t_final=0.1))  # loads the kernels
    base = simulate(static).wall_time_s
    print(f"\nn = {args.n}, objective I, RKMK4 dt = 10 ms, 10 s: static run {base:.2f} s\n")
    print("| rate [Hz] | switches | topologies | schedule built [s] | checked [s] | run [s] | per switch [ms] |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for rate in args.rates:
        t0 = time.perf_counter()
        schedule = GraphSchedule.link_failures(static.law.graph, rate, 1.0, 3, 0.0, static.t_final)
        t1 = time.perf_counter()
        schedule.check(static.t_final)
        t2 = time.perf_counter()
        run = simulate(dataclasses.replace(static, law=static.law.on_graph(static.law.graph), schedule=schedule))
        switches = schedule.n_segments - 1
        print(f"| {rate:g} | {switches} | {schedule.n_topologies} | {t1 - t0:.2f} | {t2 - t1:.2f} | {run.wall_time_s:.2f} | "
              f"{(run.wall_time_s - base) / max(switches, 1) * 1e3:.1f} |", flush=True)
    print(f"\npeak resident memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
