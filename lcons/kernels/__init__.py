"""Compiled (numba) kernels for SO(3): the closed loops and the fused RKMK stages.

The numpy code in ``lcons.groups``/``lcons.objectives``/``lcons.integrators`` is the
definition; these kernels compute the same formulas agent by agent, in one pass, and are
tested against it (tests/test_kernels.py). ``available()`` is False when numba is missing;
callers then use the numpy path.
"""

from __future__ import annotations

try:  # numba is a dependency, but a broken or missing install must not break lcons
    import numba  # noqa: F401

    _IMPORT_ERROR: str | None = None
except Exception as exc:  # pragma: no cover - exercised only without numba
    _IMPORT_ERROR = f"numba is not importable ({exc})"


def available() -> bool:
    """Whether the compiled kernels can be used."""
    return _IMPORT_ERROR is None
