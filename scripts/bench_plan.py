#!/usr/bin/env python
"""Planning at scale and hostile input (issue #20): wall time and peak memory of the commands themselves.

Each case is one `lcons` command in a fresh process, measured by GNU time (wall seconds, peak
resident KB): `lcons sweep --dry-run` of Kp x KD grids of 10^4 and 10^6 members on the paper's
objective-I scenario; `lcons validate` of a 462-byte alias bomb, of 10^5 nested brackets and of a
10^13-member typo; with `--monte-carlo N`, `lcons sweep` of N Monte Carlo members (the issue's
study: Haar attitudes up to 90 deg, 10 s, DOP853 at rtol 1e-8) on 2 workers, whose client peak is
the one reported. There is no peer to take a ratio against: the numbers before are the issue's.
Usage: python scripts/bench_plan.py [--monte-carlo 1000000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OBJ1 = ROOT / "configs" / "obj1.yaml"
sys.path.insert(0, str(ROOT / "scripts"))
from bench_sweep import SWEEP as MONTE_CARLO  # noqa: E402 - the issue's Monte Carlo study, one home

GRID = """\
name: bench-grid
base: {base}
grid:
  controller.Kp: {{linspace: [0.5, 4, {n}]}}
  controller.KD: {{linspace: [0.5, 4, {n}]}}
"""

def laughs() -> str:
    lines = ["name: x", "group: SO3", "objective: 1", "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    return "\n".join(lines) + "\n"


def measured(*args: str, cwd: Path) -> tuple[float, float, int, str]:
    """``lcons ARGS`` under GNU time: wall s, peak MB, exit code, last line of stderr."""
    out = subprocess.run(["/usr/bin/time", "-f", "TIME %e %M", sys.executable, "-m", "lcons", *args], cwd=cwd,
                         capture_output=True, text=True)
    lines = out.stderr.strip().splitlines()
    wall, kb = next(line for line in reversed(lines) if line.startswith("TIME ")).split()[1:]
    said = next((line for line in reversed(lines) if not line.startswith(("TIME ", "Command exited"))), "")
    return float(wall), int(kb) / 1024, out.returncode, said


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--monte-carlo", type=int, default=0, help="also run a Monte Carlo sweep of this many members")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        rows = []
        for n in (100, 1000):
            (d / f"grid{n}.yaml").write_text(GRID.format(base=OBJ1, n=n))
            rows.append((f"sweep --dry-run, {n} x {n} grid", *measured("sweep", f"grid{n}.yaml", "--dry-run", cwd=d)))
        (d / "laughs.yaml").write_text(laughs())
        (d / "deep.yaml").write_text("name: " + "[" * 100000 + "]" * 100000 + "\n")
        (d / "typo.yaml").write_text(GRID.format(base=OBJ1, n=100000) + "monte_carlo: {count: 1000, seed: 0}\n")
        for name in ("laughs", "deep", "typo"):
            rows.append((f"validate {name}.yaml", *measured("validate", f"{name}.yaml", cwd=d)))
        if args.monte_carlo:
            (d / "mc.yaml").write_text(MONTE_CARLO.format(base=OBJ1, members=args.monte_carlo))
            rows.append((f"sweep of {args.monte_carlo} Monte Carlo members, 2 workers",
                         *measured("sweep", "mc.yaml", "-o", "out", "--workers", "2", cwd=d)))
    print(f"{'case':<48} {'wall s':>8} {'peak MB':>8} {'exit':>4}  last line")
    for case, wall, mb, code, said in rows:
        print(f"{case:<48} {wall:8.2f} {mb:8.0f} {code:4d}  {said[:100]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
