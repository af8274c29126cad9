"""What lcons's local Dask workers do as they start (Dask's ``preload``), so that a worker's first
task does not pay for it: import the sweep's code and load the compiled kernels from numba's cache.

Local workers are forked from a server that imported this module once (lcons.sweep.engine.
start_worker_server), so their preload finds it loaded. Workers of an existing cluster can do the
same: ``dask worker ADDRESS --preload lcons.sweep.worker``.
"""

import logging

from . import members  # noqa: F401 - imports lcons, numpy, scipy, pydantic: about a second


class SchedulerGone(logging.Filter):
    """Drops a worker's records of a closed connection (a heartbeat to a scheduler that has gone):
    when lcons stops a sweep its scheduler closes first, and the worker's complaint, printed on the
    sweep's stderr, would read as lcons crashing. Task failures still reach lcons through their
    futures (failure rows)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        while exc is not None:
            if type(exc).__name__ in ("CommClosedError", "StreamClosedError"):
                return False
            exc = exc.__cause__ or exc.__context__
        return True


logging.getLogger("distributed.worker").addFilter(SchedulerGone())


def load_kernels() -> None:
    """Call every kernel a sweep calls once, on two agents (their signatures depend on the group,
    not on the scenario), which loads them from numba's cache: SO(3)'s (compiling them the first
    time), SE(3)'s only if cached (an SO(3) sweep must not wait for SE(3)'s compilation)."""
    import numpy as np

    from .. import kernels
    from ..error_functions import default_error_function
    from ..graphs import path
    from ..groups import SE3, SO3
    from ..integrators.rkmk import State
    from ..integrators.tableau import get_tableau
    from ..kernels.law import CompiledLaw
    from ..kernels.stepper import FusedRKMK
    from ..mechanics import Agents
    from ..objectives import Gains, PositionConsensus

    for G in (SO3, SE3):
        if G is not SO3 and not kernels.cache_is_warm(True, G.dim):
            continue
        law = PositionConsensus(Agents.build(G, 2, np.ones(G.dim)), path(2), default_error_function(G),
                                Gains.build(G.dim, 1.0, 1.0))
        state = State(G.identity((2,)), np.zeros((2, G.dim)))
        # a switching graph's segments where cached (a link-failure study's members call them)
        FusedRKMK(CompiledLaw(law), get_tableau("dop853")).warm_up(
            state, adaptive=True, switching=kernels.cache_is_warm(True, G.dim, switching=True) is True)


try:
    load_kernels()
except Exception:  # noqa: BLE001 - no numba, or no cache: members run on numpy, or load it on first use
    pass
