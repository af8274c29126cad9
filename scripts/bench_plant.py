#!/usr/bin/env python
"""What real links cost: a delayed run against the undelayed one, a sampled run against the continuous one.

The paper's objective I scenario (configs/obj1.yaml: four bodies, Kp = 1, KD = 2, path graph), on
numpy (where real loops run), timed in this process, interleaved and repeated, the ratio of each
pair's integration times (``wall_time_s``) reported as the median over ``--repeat`` rounds:

- delayed (0.3 s on every link, relative model) against undelayed, adaptive DOP853 at rtol 1e-8
  over 20 s, and fixed RK4 at dt = 10 ms;
- sampled every 10 ms against continuous, RK4 at dt = 10 ms over 40 s (the issue's setting), and
  with noise at the samples.
Usage: python scripts/bench_plant.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

ADAPTIVE = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8", "integrator.t_final=20",
            "output.every=null", "output.dt=0.5", "integrator.backend=numpy"]
FIXED = ["integrator.dt=0.01", "integrator.backend=numpy", "output.every=10"]
PAIRS = {
    "delay 0.3 s, DOP853 rtol 1e-8, 20 s": (ADAPTIVE, ADAPTIVE + ["communication.delay.seconds=0.3"]),
    "delay 0.3 s, RK4 dt 10 ms, 20 s": (FIXED + ["integrator.t_final=20"],
                                        FIXED + ["integrator.t_final=20", "communication.delay.seconds=0.3"]),
    "sampled 10 ms, RK4 dt 10 ms, 40 s": (FIXED + ["integrator.t_final=40"],
                                          FIXED + ["integrator.t_final=40", "communication.sample_period_s=0.01"]),
    "sampled 10 ms + noise, RK4 dt 10 ms, 40 s": (FIXED + ["integrator.t_final=40"],
                                                  FIXED + ["integrator.t_final=40", "communication.sample_period_s=0.01",
                                                           "communication.noise.attitude_deg=0.1",
                                                           "communication.noise.seed=0"]),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    from lcons.scenario import load_scenario
    from lcons.simulate import simulate

    config = ROOT / "configs" / "obj1.yaml"
    problems = {name: tuple(load_scenario(config, o).problem for o in pair) for name, pair in PAIRS.items()}
    for base, real in problems.values():  # warm caches (imports, first allocations)
        simulate(base)
        simulate(real)
    ratios: dict[str, list[float]] = {name: [] for name in problems}
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in problems}
    evaluations: dict[str, tuple] = {}
    for _ in range(args.repeat):
        for name, (base, real) in problems.items():
            a, b = simulate(base), simulate(real)
            ratios[name].append(b.wall_time_s / a.wall_time_s)
            times[name].append((a.wall_time_s, b.wall_time_s))
            evaluations[name] = (a.attrs.get("rhs_evaluations"), b.attrs.get("rhs_evaluations"))
    print(f"machine: {platform.processor() or platform.machine()}, {platform.system()}, python {platform.python_version()}")
    for name in problems:
        a, b = np.median(np.array(times[name]), axis=0)
        r = np.array(ratios[name])
        print(f"{name:45s} ideal {a * 1e3:7.1f} ms  real {b * 1e3:7.1f} ms  ratio median {np.median(r):.2f} "
              f"(range {r.min():.2f}-{r.max():.2f})")
        ea, eb = evaluations[name]
        if ea:  # adaptive: how much of the ratio is the delayed solution's own steps, how much each evaluation
            print(f"{'':45s} field evaluations {ea} and {eb} ({eb / ea:.2f}x); per evaluation {np.median(r) * ea / eb:.2f}x")


if __name__ == "__main__":
    main()
