#!/usr/bin/env python
"""Rebuild tests/reference/*.h5, the decimated traces the regression test compares against.

Run it only when a change is *meant* to alter the numbers (a corrected formula, a new default),
never to make a failing regression test pass; say in the commit why the numbers moved, and
show `lcons check NEW OLD` output for the change.
Usage: python scripts/regen_references.py [NAME ...]   (default: every reference)
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: config -> the decimating override: every 100th step of the fixed-step runs (101 records over
#: 10 s at 1 ms), records every 0.5 s of the adaptive ones (shared with tests/test_regression.py)
REFERENCES = {
    "obj1": "output.every=100",
    "obj2": "output.every=100",
    "obj3": "output.every=100",
    "so2-obj1": "output.every=100",
    "se3-obj2": "output.dt=0.5",
    "se2-obj3": "output.dt=0.5",
    "switching-obj2": "output.every=100",
}


def main() -> int:
    out = ROOT / "tests" / "reference"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, decimate in (REFERENCES.items() if len(sys.argv) < 2 else [(n, REFERENCES[n]) for n in sys.argv[1:]]):
            run_dir = Path(tmp) / name
            cmd = [sys.executable, "-m", "lcons", "run", str(ROOT / "configs" / f"{name}.yaml"), "-o", str(run_dir),
                   "--set", decimate, "--set", "integrator.backend=numpy"]
            subprocess.run(cmd, check=True, cwd=ROOT)
            shutil.copyfile(run_dir / "trace.h5", out / f"{name}.h5")
            print(f"wrote {out / f'{name}.h5'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
