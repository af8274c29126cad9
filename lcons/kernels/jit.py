"""The compilation options every kernel shares, in one place.

``error_model="numpy"``: a division by zero gives inf/nan as in the numpy path (which then
reports the run as diverged) instead of raising inside compiled code. ``cache=True``: compiled
code is kept next to the source (or in the user cache), so only the first run compiles.
No ``fastmath``: it would let the compiler reorder sums, and the two paths must agree.
``nogil=True``: blocks of agents run on Python threads at once (``integrator.threads``).
"""

from __future__ import annotations

from numba import njit

kernel = njit(cache=True, error_model="numpy", nogil=True)
#: small per-element functions, inlined into the loops that call them
inline_kernel = njit(cache=True, inline="always", error_model="numpy", nogil=True)
