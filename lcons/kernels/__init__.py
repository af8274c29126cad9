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


def cache_is_warm(adaptive: bool) -> bool | None:
    """Whether numba's cache holds the kernels a run calls, for this CPU; None if it cannot tell.

    Reads numba's cache index (not a public API: any surprise means "cannot tell"), so that the
    command line can say *before* a 10-20 s compilation that it is about to happen.
    """
    if _IMPORT_ERROR is not None:
        return None
    try:
        from . import stages

        entry_points = [stages.stage_range, stages.combine] + ([stages.error_norm] if adaptive else [])
        for dispatcher in entry_points:
            magic = dispatcher.targetctx.codegen().magic_tuple()
            index = dispatcher._cache._cache_file._load_index()
            if not any(key[1] == magic for key in index):
                return False
        return True
    except Exception:  # noqa: BLE001 - numba internals moved: say nothing rather than something wrong
        return None
