#!/usr/bin/env python
"""Sweep throughput: `lcons sweep` on the issue's Monte Carlo against a loop of scipy solve_ivp.

The study: the paper's objective-I agents on the path graph, Haar attitudes up to 90 deg at
rest, 10 s, DOP853 at rtol 1e-8 (records every 0.1 s). lcons: `lcons sweep` in a subprocess,
start-up included, on 2 and on 1 local workers (scaling). The peer: a Python loop of scipy
`solve_ivp` (DOP853, rtol 1e-8) on the vectorised numpy closed loop, over the first
`--scipy-members` members, scaled to the whole sweep. Peak memory: the sweep process's own
(VmHWM) and each worker's, as `lcons sweep` reports them.
The machine's speed drifts by 10-20 % over a minute (a shared VM): the scipy loop is timed before
and after the sweeps and averaged, and each sweep is run `--repeat` times (median reported).

`--study gains`: the issue's gains grid instead, an N x N `Kp x KD` grid (logspace 0.25-16 each;
objective I, the paper's agents and Table I states, DOP853 at rtol 1e-8, 40 s, records every 0.1 s),
whose members differ in their gains and run as unions of their laws; the scipy loop is timed on
`--scipy-members` members spread evenly over the grid (cost varies with the gains).
`--study configs`: `lcons sweep` of configs/sweeps/gains-obj2.yaml and link-failures-obj1.yaml as the
command runs them by default (no `--workers`), here and with the lcons of `--peer CHECKOUT` (another
revision's source tree) in the same session; `--studies outage` adds a study of members that switch
together (OUTAGE).

Usage: python scripts/bench_sweep.py [--members 10000] [--scipy-members 200] [--repeat 3]
       python scripts/bench_sweep.py --study gains [--grid 100] [--scipy-members 40] [--repeat 1]
       python scripts/bench_sweep.py --study configs [--peer /tmp/old-lcons] [--repeat 1]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

SWEEP = """\
name: bench-sweep
base: {base}
set: {{integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, integrator.t_final: 10,
      output.every: null, output.dt: 0.1}}
monte_carlo:
  count: {members}
  seed: 0
  initial: {{distribution: haar, max_angle_deg: 90}}
"""


GAINS = """\
name: bench-gains
base: {base}
set: {{integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, integrator.t_final: 40,
      output.every: null, output.dt: 0.1}}
grid:
  controller.Kp: {{logspace: [0.25, 16, {size}]}}
  controller.KD: {{logspace: [0.25, 16, {size}]}}
"""


def lcons_sweep(path: Path, out: Path, workers: int | None, source: Path = ROOT) -> tuple[float, str, float]:
    """``lcons sweep`` in a fresh process: on ``workers`` local workers, or as the command starts by
    default (None: in its own process, then a local cluster of one worker per core if the rest is long)."""
    code = ("import sys; from lcons.cli import entry; sys.argv = ['lcons'] + sys.argv[1:]\n"
            "try:\n entry()\nexcept SystemExit: pass\n"
            "print('MAXRSS', [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM:')][0])")
    start = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(source)}  # the lcons of another checkout, for --peer
    flags = [] if workers is None else ["--workers", str(workers)]
    done = subprocess.run([sys.executable, "-c", code, "sweep", str(path), "-o", str(out), *flags],
                          capture_output=True, text=True, cwd=source, env=env)
    wall = time.perf_counter() - start
    if "members have rows" not in done.stdout:
        raise RuntimeError(done.stdout[-500:] + done.stderr[-500:])
    rss = float(done.stdout.split("MAXRSS")[-1].split()[0]) / 1024
    summary = [line for line in done.stdout.splitlines() if "members have rows" in line or "peak memory" in line]
    return wall, " / ".join(summary), rss


#: a study of members that switch together (``--studies outage``): the §V.1 agents on the path whose link
#: 2-3 is down from 0.5 s for 0..8 s, 200 Haar-random members per outage, each outage's members batched
OUTAGE = """\
name: outage-obj2
base: {base}
set: {{integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, integrator.t_final: 30,
      output.every: null, output.dt: 0.1}}
grid:
  graph.schedule:
    - [{{at: 0, kind: path}}]
""" + "".join(f"    - [{{{{at: 0, kind: path}}}}, {{{{at: 0.5, kind: edges, edges: [[1, 2], [3, 4]]}}}}, "
              f"{{{{at: {0.5 + outage}, kind: path}}}}]\n" for outage in (1, 2, 4, 8)) + """\
monte_carlo: {{count: 200, seed: 0, initial: {{distribution: haar, max_angle_deg: 90, max_omega_deg_s: 0}}}}
converged: {{disagreement_deg: 0.1}}
"""


def warm_kernels(tree: Path, tmp: Path) -> None:
    """Compile and cache ``tree``'s kernels before anything is timed (a fresh checkout's first sweep would
    compile them in every worker: a minute, and ~200 MiB more per worker): the fixed-step ones and the
    adaptive ones (DOP853), each on a graph that switches and one that does not."""
    adaptive = ["--set", "integrator.method=rkmk-dop853", "--set", "integrator.dt=null", "--set", "integrator.rtol=1e-8",
                "--set", "output.every=null", "--set", "output.dt=0.5"]
    for k, changes in enumerate(([], adaptive)):
        for config in ("configs/obj1.yaml", "configs/switching-obj2.yaml"):
            # compiled, not auto: auto runs these short runs on numpy and would compile nothing
            subprocess.run([sys.executable, "-m", "lcons", "run", config, *changes, "--set", "integrator.backend=compiled",
                            "-o", str(tmp / f"warm-{tree.name}-{k}-{Path(config).stem}")],
                           cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, check=True)


def scipy_loop(path: Path, count: int) -> tuple[float, float]:
    """The scipy loop's wall time over ``count`` members spread evenly over the plan, and its evaluations per member."""
    from bench import scipy_run  # the peer of scripts/bench.py: solve_ivp on lcons's closed loop

    from lcons.sweep import load_plan

    plan = load_plan(path)
    picked = np.linspace(0, len(plan) - 1, count).round().astype(int)
    problems = [plan.member_problem(plan.member(int(i)), plan.build_point(plan.member(int(i)).point)) for i in picked]
    start = time.perf_counter()
    evaluations = 0
    for p in problems:
        _, _, nfev = scipy_run(p, "DOP853", 1e-8, compiled=False)
        evaluations += nfev
    return time.perf_counter() - start, evaluations / count


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", choices=("monte-carlo", "gains", "configs"), default="monte-carlo")
    parser.add_argument("--members", type=int, default=10_000)
    parser.add_argument("--grid", type=int, default=100, help="--study gains: the grid is N x N")
    parser.add_argument("--scipy-members", type=int, default=None, help="default 200 (monte-carlo), 40 (gains)")
    parser.add_argument("--repeat", type=int, default=None, help="default 3 (monte-carlo), 1 otherwise")
    parser.add_argument("--peer", type=Path, default=None, help="--study configs: another checkout to time too")
    parser.add_argument("--studies", nargs="+", default=["gains-obj2", "link-failures-obj1"],
                        help="--study configs: the shipped sweeps to time (configs/sweeps/NAME.yaml), or "
                             "outage (members that switch together, OUTAGE)")
    args = parser.parse_args()
    repeat = args.repeat or (3 if args.study == "monte-carlo" else 1)
    if args.study == "configs":
        return configs(args.peer, repeat, args.studies)
    scipy_members = args.scipy_members or (200 if args.study == "monte-carlo" else 40)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench-sweep.yaml"
        if args.study == "gains":
            members = args.grid ** 2
            path.write_text(GAINS.format(base=ROOT / "configs" / "obj1.yaml", size=args.grid))
        else:
            members = args.members
            path.write_text(SWEEP.format(base=ROOT / "configs" / "obj1.yaml", members=members))
        warm_kernels(ROOT, Path(tmp))
        before, scipy_evals = scipy_loop(path, scipy_members)
        runs: dict[int, list] = {2: [], 1: []}
        for r in range(repeat):
            for workers in (2, 1):
                runs[workers].append(lcons_sweep(path, Path(tmp) / f"out-{workers}-{r}", workers))
        after, _ = scipy_loop(path, scipy_members)
    scipy_wall = 0.5 * (before + after)
    scipy_total = scipy_wall / scipy_members * members
    print(f"machine: {os.cpu_count()} cores; {args.study}: {members} members\n")
    print(f"scipy loop: {before:.2f} s before and {after:.2f} s after the sweeps for {scipy_members} members "
          f"({1e3 * scipy_wall / scipy_members:.1f} ms each, {scipy_evals:.0f} evaluations each): "
          f"{scipy_total:.0f} s scaled to {members}\n")
    print("| lcons sweep | wall [s], median (all) | ms per member | scipy loop / lcons | sweep process peak [MiB] | summary |")
    print("| --- | --- | --- | --- | --- | --- |")
    median = {}
    for workers, results in runs.items():
        walls = sorted(w for w, _, _ in results)
        median[workers] = walls[len(walls) // 2]
        wall, summary, rss = next(r for r in results if r[0] == median[workers])
        print(f"| {workers} worker{'s' if workers > 1 else ''} | {wall:.1f} ({', '.join(f'{w:.1f}' for w, _, _ in results)}) | "
              f"{1e3 * wall / members:.2f} | {scipy_total / wall:.1f} | {rss:.0f} | {summary} |")
    print(f"\nscaling, 2 workers against 1 (medians): {median[1] / median[2]:.2f}x")
    return 0


def configs(peer: Path | None, repeat: int, studies: list[str]) -> int:
    """``lcons sweep`` of the shipped gains and link-failure studies as the command runs them by default
    (a peer before the sweep could start in its own process: a local cluster of one worker per core),
    here and in ``peer``."""
    trees = {"this checkout": ROOT, **({f"peer {peer}": peer.resolve()} if peer is not None else {})}
    print(f"machine: {os.cpu_count()} cores; lcons sweep as it runs by default, start-up included, median of {repeat}\n")
    print("| study | " + " | ".join(f"{name} [s]" for name in trees) + (" | peer / this |" if peer else " |"))
    print("| --- |" + " --- |" * (len(trees) + (1 if peer else 0)))
    with tempfile.TemporaryDirectory() as tmp:
        for tree in trees.values():
            warm_kernels(tree, Path(tmp))
        for study in studies:
            times: list[list[float]] = [[] for _ in trees]
            for r in range(repeat):  # the trees alternate: the VM's speed drifts between runs
                for t, tree in enumerate(trees.values()):
                    path = ROOT / "configs" / "sweeps" / f"{study}.yaml"
                    if study == "outage":
                        path = Path(tmp) / "outage-obj2.yaml"
                        path.write_text(OUTAGE.format(base=ROOT / "configs" / "switching-obj2.yaml"))
                    times[t].append(lcons_sweep(path, Path(tmp) / f"{study}-{t}-{r}", None, tree)[0])
            walls = [sorted(x)[len(x) // 2] for x in times]
            ratio = f" {walls[1] / walls[0]:.1f} |" if peer else ""
            print(f"| {study} | " + " | ".join(f"{w:.1f}" for w in walls) + " |" + ratio)
    return 0


if __name__ == "__main__":
    sys.exit(main())
