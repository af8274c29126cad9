"""Compiled (numba) kernels for SO(3): the closed loops and the fused RKMK stages.

The numpy code in ``lcons.groups``/``lcons.objectives``/``lcons.integrators`` is the
definition; these kernels compute the same formulas agent by agent, in one pass, and are
tested against it (tests/test_kernels.py). ``unavailable_reason()`` says why when numba is
missing or broken; ``backend: auto`` then uses the numpy path.
"""

from __future__ import annotations

try:  # numba is a dependency, but a broken or missing install must not break lcons
    import numba  # noqa: F401

    _IMPORT_ERROR: str | None = None
except Exception as exc:  # pragma: no cover - exercised only without numba
    _IMPORT_ERROR = f"numba is not importable ({exc})"


def unavailable_reason() -> str | None:
    """Why the compiled kernels cannot be used, or None when they can."""
    return _IMPORT_ERROR
