"""Regression: the shipped configs against the decimated reference traces in tests/reference/.

Tolerances: the same code on another machine or numpy version differs only by the order of
floating-point operations (~1 ulp each), which the contracting closed loops do not amplify
beyond ~1e-12 relative over 10^4 steps; rtol = 1e-8 leaves four decades of margin and still
catches any change to a formula (a 1e-4 change of Kp puts obj2 thousands of tolerances off).
atol = 1e-10 covers quantities that sit at round-off (disagreement, residuals and Lyapunov
values of ~1e-13 after convergence), whose relative differences mean nothing.
The references were made by the numpy path; both backends must reproduce them (the compiled
kernels change the order of floating-point operations only, see above).
Rebuild the references with scripts/regen_references.py only when numbers are meant to change.
"""

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from lcons.cli import app
from lcons.trace import compare_traces, read_trace

ROOT = Path(__file__).resolve().parent.parent
RTOL, ATOL = 1e-8, 1e-10


def _scenario(config: str) -> dict:
    """The recorded scenario without the backend, which selects an implementation, not a run."""
    s = yaml.safe_load(config)
    s["integrator"].pop("backend", None)
    return s


#: Adaptive configs (rtol 1e-8): a round-off change anywhere can flip a step's acceptance at the
#: margin, after which two equally valid runs differ by up to their global error, ~rtol (measured:
#: 1.4e-8 on se3-obj2's torques after reordering SE(3)'s Q products). 100x rtol, absolute and
#: relative, still catches a changed formula (a 1e-4 change of Kp moves torques by ~1e-5).
ADAPTIVE_RTOL, ADAPTIVE_ATOL = 1e-6, 1e-6

#: config -> its decimating override (as scripts/regen_references.py made the reference), backend, tolerances
EVERY_CASE = [(name, "output.every=100", backend, RTOL, ATOL)
              for name in ("obj1", "obj2", "obj3") for backend in ("numpy", "compiled")]
EVERY_CASE += [("switching-obj2", "output.every=100", backend, RTOL, ATOL) for backend in ("numpy", "compiled")]
EVERY_CASE += [("so2-obj1", "output.every=100", "numpy", RTOL, ATOL),
               ("se3-obj2", "output.dt=0.5", "numpy", ADAPTIVE_RTOL, ADAPTIVE_ATOL),
               ("se2-obj3", "output.dt=0.5", "numpy", ADAPTIVE_RTOL, ADAPTIVE_ATOL)]
#: the suite's: every compiled case, objective I on numpy, and what only numpy runs; the numpy runs of
#: obj2, obj3 and switching-obj2 (10-49 s each on 2 cores) are in scripts/check_references.py, which
#: runs EVERY_CASE: their formulas are the compiled cases' (the kernels are tested against the numpy
#: laws at random states, tests/test_kernels.py) and their records the numpy law's in both
NUMPY_IN_SCRIPT = ("obj2", "obj3", "switching-obj2")
CASES = [c for c in EVERY_CASE if not (c[2] == "numpy" and c[0] in NUMPY_IN_SCRIPT)]

#: the numpy runs are slow (0.6-13 s each on 2 cores), the compiled ones ~0.5 s
@pytest.mark.parametrize("name, decimate, backend, rtol, atol", [
    pytest.param(*c, id=f"{c[0]}-{c[2]}", marks=pytest.mark.slow if c[2] == "numpy" else ()) for c in CASES])
def test_shipped_config_matches_its_reference_trace(name, decimate, backend, rtol, atol, tmp_path):
    check_reference(name, decimate, backend, rtol, atol, tmp_path)


def check_reference(name, decimate, backend, rtol, atol, tmp_path):
    """``lcons run`` of the shipped config into ``tmp_path``, its trace against the reference."""
    args = ["run", str(ROOT / "configs" / f"{name}.yaml"), "-o", str(tmp_path), "--set", decimate,
            "--set", f"integrator.backend={backend}"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.stderr
    trace = read_trace(tmp_path / "trace.h5")
    reference = read_trace(ROOT / "tests" / "reference" / f"{name}.h5")
    comparisons = compare_traces(trace, reference, rtol, atol)
    assert len(comparisons) >= 10
    bad = [c for c in comparisons if not c.ok]
    assert not bad, "\n".join(f"{c.name}: {c.max_abs:.3g} at {c.where} {c.note}" for c in bad)
    assert _scenario(trace.attrs["config"]) == _scenario(reference.attrs["config"])
    assert trace.attrs["backend"] == backend
