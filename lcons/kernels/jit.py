"""The compilation options every kernel shares, in one place, and where their compiled code is kept.

``error_model="numpy"``: a division by zero gives inf/nan as in the numpy path (which then
reports the run as diverged) instead of raising inside compiled code. No ``fastmath``: it would
let the compiler reorder sums, and the two paths must agree. ``nogil=True``: blocks of agents run
on Python threads at once (``integrator.threads``).

``cache=True``, in a directory named by a hash of the kernel sources (:func:`cache_directory`).
numba checks a cached function against its own file only, and a kernel's compiled code includes
the kernels it calls from other files: with the cache beside the sources, a change to
``stages.py`` alone left ``loops.advance`` running the old stages (found while breaking the code
on purpose to see tests fail). A new hash is a new directory, so every kernel compiles afresh.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

from numba import config, njit

#: cache directories of other kernel sources are removed once this old (seconds): another process
#: of the same tree may still be using one that was current a moment ago
STALE_CACHE_SECONDS = 3600.0


def sources_digest(directory: Path) -> str:
    """A hash of the kernel sources in ``directory``: this file and every file that compiles with it
    (names and contents; the Python around the kernels, law.py or stepper.py, compiles nothing)."""
    digest = hashlib.sha256()
    for source in sorted(directory.glob("*.py")):
        text = source.read_bytes()
        if source.name == "jit.py" or b"from .jit import" in text:
            digest.update(source.name.encode())
            digest.update(text)
    return digest.hexdigest()[:16]


def cache_directory(directory: Path = Path(__file__).parent) -> str | None:
    """Where the kernels' compiled code goes: ``lcons-kernels-<hash>`` under ``NUMBA_CACHE_DIR`` when
    set, else the package's ``__pycache__``, else the user's cache (``$XDG_CACHE_HOME`` or
    ``~/.cache``): the first writable. None if none is (numba's own places are then used)."""
    name = f"lcons-kernels-{sources_digest(directory)}"
    env = os.environ.get("NUMBA_CACHE_DIR")
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lcons"
    for base in ([Path(env)] if env else [directory / "__pycache__", user]):
        path = base / name
        try:
            path.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=path):
                pass
        except OSError:
            continue
        _remove_stale(base, name)
        return str(path)
    return None


def _remove_stale(base: Path, current: str) -> None:
    """Other sources' cache directories (tens of MB each) once none has been written for an hour."""
    now = time.time()
    for other in base.glob("lcons-kernels-*"):
        try:
            if other.name != current and now - other.stat().st_mtime > STALE_CACHE_SECONDS:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass


CACHE_DIRECTORY = cache_directory()


def _compiled(**options):
    """``njit(cache=True, **options)`` kept in :data:`CACHE_DIRECTORY`: numba reads its cache directory
    when a function is decorated, so it is set for the decoration alone (a user's own numba
    functions keep theirs)."""
    def decorate(function):
        saved = config.CACHE_DIR
        config.CACHE_DIR = CACHE_DIRECTORY or saved
        try:
            return njit(cache=True, **options)(function)
        finally:
            config.CACHE_DIR = saved

    return decorate


kernel = _compiled(error_model="numpy", nogil=True)
#: small per-element functions, inlined into the loops that call them
inline_kernel = _compiled(inline="always", error_model="numpy", nogil=True)
