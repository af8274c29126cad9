#!/usr/bin/env python
"""Every shipped config against its reference trace on every backend (tests/test_regression.py's
EVERY_CASE): the suite runs the compiled cases and the numpy runs that are cheap or numpy's alone;
this runs the rest too (the numpy runs of obj2, obj3 and switching-obj2, 10-49 s each on 2 cores).
Run it after a change to the numpy laws, integrators or records.

Usage: python scripts/check_references.py [NAME ...]   (exit 1 if any case fails)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_regression import EVERY_CASE, check_reference  # noqa: E402


def main(names: list[str]) -> int:
    failed = 0
    for name, decimate, backend, rtol, atol in EVERY_CASE:
        if names and name not in names:
            continue
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as out:
            try:
                check_reference(name, decimate, backend, rtol, atol, Path(out))
                verdict = "ok"
            except AssertionError as exc:
                failed += 1
                verdict = f"FAILED: {exc}"
        print(f"{name} ({backend}): {verdict} [{time.perf_counter() - start:.1f} s]", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
