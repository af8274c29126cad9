"""Compile (or load from the cache) every kernel entry point a group's runs call, ahead of use.

``python -m lcons.kernels.warm`` compiles every compiled group's kernels, one process per group at
once (``python -m lcons.kernels.warm K``: the ``K``-th of :data:`GROUPS` alone); the test suite runs
it before its workers start, which otherwise each compiled the same kernels (a fresh clone spent
minutes of every worker doing so).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterable

import numpy as np

from ..groups import SE3, SO3

#: the groups the kernels compute (lcons.kernels.COMPILED_GROUPS), one instance each
GROUPS = (SO3, SE3)


def warm(G) -> None:
    """One small law per compiled loop (objectives I, II and III: the baselines share objective I's and
    II's argument types, tests/test_kernels.py), each on the fixed-step loop, the adaptive loop and
    a switching graph's segments, on one thread and on two."""
    from ..graphs import path
    from ..integrators import State, get_tableau
    from ..mechanics import Agents
    from ..objectives import PositionConsensus, ReferenceTracking, VelocityConsensus
    from ..objectives.base import Gains
    from ..reference import Reference, sinusoid
    from .law import CompiledLaw
    from .stepper import FusedRKMK

    n, m = 3, G.dim
    rng = np.random.default_rng(0)
    reference = Reference(np.eye(G.matrix_dim), sinusoid(np.full(m, 0.1), np.full(m, 0.2)))
    for cls, graph in ((PositionConsensus, path(n)), (VelocityConsensus, path(n)), (ReferenceTracking, path(n, True))):
        law = cls(Agents.build(G, n, np.eye(m)), graph, cls.potential(G), Gains.build(m, 1.0, 1.0),
                  reference if cls is ReferenceTracking else None)
        state = State(G.exp(0.1 * rng.normal(size=(n, m))), 0.1 * rng.normal(size=(n, m)),
                      np.eye(G.matrix_dim) if law.reference is not None else None)
        for threads in (1, 2):  # on threads the stages run in parallel kernels: entry points of their own
            FusedRKMK(CompiledLaw(law), get_tableau("rk4"), threads).warm_up(state, adaptive=False)
            FusedRKMK(CompiledLaw(law), get_tableau("dop853"), threads).warm_up(state, adaptive=True, switching=True)


#: the environment variable that tells a sweep's process which groups' kernels to load as it starts
#: (:func:`load_for_sweep`; comma-separated dimensions, empty for none): the local workers' fork server
#: is given its sweep's (lcons.sweep.engine.start_worker_server)
SWEEP_DIMS = "LCONS_SWEEP_KERNEL_DIMS"


def load_for_sweep(dims: Iterable[int] | None = None) -> None:
    """Call every kernel a sweep's members call once, on two agents (their signatures depend on the
    group, not on the scenario), which loads them from numba's cache: those of the compiled groups of
    dimensions ``dims`` (a sweep's own: an SO(3) sweep's process spent 0.3-0.5 s loading SE(3)'s), or by
    default SO(3)'s (compiling them the first time) and the others' only if cached (an SO(3) sweep must
    not wait for SE(3)'s compilation)."""
    from .. import kernels
    from ..error_functions import default_error_function
    from ..graphs import path
    from ..integrators.rkmk import State
    from ..integrators.tableau import get_tableau
    from ..mechanics import Agents
    from ..objectives import Gains, PositionConsensus
    from .law import CompiledLaw
    from .stepper import FusedRKMK

    chosen = set(dims) if dims is not None else None
    for G in GROUPS:
        if chosen is not None and G.dim not in chosen:
            continue
        if chosen is None and G is not GROUPS[0] and not kernels.cache_is_warm(True, G.dim):
            continue
        law = PositionConsensus(Agents.build(G, 2, np.ones(G.dim)), path(2), default_error_function(G),
                                Gains.build(G.dim, 1.0, 1.0))
        state = State(G.identity((2,)), np.zeros((2, G.dim)))
        # a switching graph's segments where cached (a link-failure study's members call them)
        FusedRKMK(CompiledLaw(law), get_tableau("dop853")).warm_up(
            state, adaptive=True, switching=kernels.cache_is_warm(True, G.dim, switching=True) is True)


def sweep_dims(value: str | None) -> tuple[int, ...] | None:
    """The dimensions :data:`SWEEP_DIMS` names (None when it is unset: every group's, as by default)."""
    if value is None:
        return None
    return tuple(int(x) for x in value.split(",") if x.strip())


def warm_in_parallel() -> None:
    """:func:`warm` for each of :data:`GROUPS` in a process of its own, all at once (numba compiles on one core)."""
    procs = [subprocess.Popen([sys.executable, "-m", "lcons.kernels.warm", str(k)]) for k in range(len(GROUPS))]
    for proc in procs:
        proc.wait()


if __name__ == "__main__":
    if len(sys.argv) > 1:
        warm(GROUPS[int(sys.argv[1])])
    else:
        warm_in_parallel()
