"""What lcons's local Dask workers do as they start (Dask's ``preload``), so that a worker's first
task does not pay for it: import the sweep's code and load the compiled kernels from numba's cache.

Workers of an existing cluster can do the same: ``dask worker ADDRESS --preload lcons.sweep.worker``.
"""

from . import members  # noqa: F401 - imports lcons, numpy, scipy, pydantic: about a second


def load_kernels() -> None:
    """Call every kernel a sweep calls once, on two agents (their signatures do not depend on the
    scenario), which loads them from numba's cache (or compiles them, the first time)."""
    import numpy as np

    from ..error_functions import TraceErrorSO3
    from ..graphs import path
    from ..groups import SO3
    from ..integrators.rkmk import State
    from ..integrators.tableau import get_tableau
    from ..kernels.law import CompiledLaw
    from ..kernels.stepper import FusedRKMK
    from ..mechanics import Agents
    from ..objectives import Gains, PositionConsensus

    law = PositionConsensus(Agents.build(SO3, 2, [1.0, 1.0, 1.0]), path(2), TraceErrorSO3(), Gains.build(3, 1.0, 1.0))
    state = State(np.stack([np.eye(3)] * 2), np.zeros((2, 3)))
    FusedRKMK(CompiledLaw(law), get_tableau("dop853")).warm_up(state, adaptive=True)


try:
    load_kernels()
except Exception:  # noqa: BLE001 - no numba, or no cache: members run on numpy, or load it on first use
    pass
