#!/usr/bin/env python
"""Rebuild tests/reference/*.h5, the decimated traces the regression test compares against.

Run it only when a change is *meant* to alter the numbers (a corrected formula, a new default),
never to make a failing regression test pass; say in the commit why the numbers moved, and
show `lcons check NEW OLD` output for the change. Usage: python scripts/regen_references.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ["obj1", "obj2", "obj3"]
#: keep every 100th step of the 1 ms runs (101 records over 10 s)
EVERY = 100


def main() -> int:
    out = ROOT / "tests" / "reference"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in CONFIGS:
            run_dir = Path(tmp) / name
            cmd = [sys.executable, "-m", "lcons", "run", str(ROOT / "configs" / f"{name}.yaml"), "-o", str(run_dir), "--set", f"output.every={EVERY}"]
            subprocess.run(cmd, check=True, cwd=ROOT)
            shutil.copyfile(run_dir / "trace.h5", out / f"{name}.h5")
            print(f"wrote {out / f'{name}.h5'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
