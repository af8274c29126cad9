"""What lcons's local Dask workers do as they start (Dask's ``preload``), so that a worker's first
task does not pay for it: import the sweep's code and load the compiled kernels from numba's cache.

Local workers are forked from a server that imported this module once (lcons.sweep.engine.
start_worker_server), so their preload finds it loaded. Workers of an existing cluster can do the
same: ``dask worker ADDRESS --preload lcons.sweep.worker``.
"""

import logging
import os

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


try:  # the kernels of the sweep's first point's kind where the fork server was told it, else the default
    from ..kernels.warm import SWEEP_KINDS, decode_kinds, load_for_sweep

    load_for_sweep(decode_kinds(os.environ.get(SWEEP_KINDS)))
except Exception:  # noqa: BLE001 - no numba, or no cache: members run on numpy, or load it on first use
    pass
