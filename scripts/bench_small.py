#!/usr/bin/env python
"""Small runs end to end: `lcons run` of the shipped scenarios in a fresh process each, the trace's
`wall_time_s` (the integration with its records; loading the kernels excluded), here and in another
checkout (`--peer`, e.g. a clone at an earlier revision) in the same session.

Each run is repeated (`--repeat`, default 3) and the fastest kept: the 2-core VM's speed drifts.
`--adaptive` adds objective I on DOP853 at rtol 1e-6 (final error ~1e-9, the matched-error point of
scripts/bench.py's obj1 case), on each backend.

Usage: python scripts/bench_small.py [--peer /tmp/old-lcons] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parent.parent
CASES = {
    "obj1 (RKMK4, 1 ms, 10 s)": ("obj1", []),
    "obj2, §V.1 (RKMK4, 1 ms, 10 s)": ("obj2", []),
    "obj3 (RKMK4, 1 ms, 10 s)": ("obj3", []),
    "se3-obj2 (DOP853, 20 s)": ("se3-obj2", []),
    "so2-obj1 (numpy only)": ("so2-obj1", []),
}
ADAPTIVE = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-6"]


def wall(tree: Path, config: str, changes: list[str], repeat: int) -> tuple[float, str]:
    best, backend = float("inf"), ""
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            sets = [arg for change in changes for arg in ("--set", change)]
            subprocess.run([sys.executable, "-m", "lcons", "run", f"configs/{config}.yaml", "-o", out, *sets], cwd=tree,
                           env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, check=True)
            with h5py.File(Path(out) / "trace.h5") as f:
                if float(f.attrs["wall_time_s"]) < best:
                    best, backend = float(f.attrs["wall_time_s"]), str(f.attrs["backend"])
    return best, backend


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", type=Path, default=None)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    cases = dict(CASES)
    cases["obj1 adaptive, auto backend"] = ("obj1", ADAPTIVE)
    cases["obj1 adaptive, compiled"] = ("obj1", [*ADAPTIVE, "integrator.backend=compiled"])
    trees = {"this checkout": ROOT, **({"peer": args.peer.resolve()} if args.peer else {})}
    for tree in trees.values():  # kernels compiled and cached before anything is timed
        wall(tree, "obj1", [], 1)
        wall(tree, "se3-obj2", ["integrator.t_final=0.1"], 1)
    print(f"machine: {os.cpu_count()} cores; fastest of {args.repeat}; wall_time_s in ms (backend)\n")
    print("| run | " + " | ".join(trees) + (" | peer / this |" if args.peer else " |"))
    print("| --- |" + " --- |" * (len(trees) + (1 if args.peer else 0)))
    for name, (config, changes) in cases.items():
        walls = [wall(tree, config, changes, args.repeat) for tree in trees.values()]
        ratio = f" {walls[1][0] / walls[0][0]:.1f} |" if args.peer else ""
        print(f"| {name} | " + " | ".join(f"{1e3 * w:.1f} ({b})" for w, b in walls) + " |" + ratio)
    return 0


if __name__ == "__main__":
    sys.exit(main())
