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


def _small_law(G, objective: int, rng: np.random.Generator):
    """A law of objective I, II or III on three agents of ``G`` (path graphs, III's directed from a
    sinusoid reference) and a state near the identity: the argument types of every run of its kind."""
    from ..graphs import path
    from ..integrators import State
    from ..mechanics import Agents
    from ..objectives import PositionConsensus, ReferenceTracking, VelocityConsensus
    from ..objectives.base import Gains
    from ..reference import Reference, sinusoid

    n, m = 3, G.dim
    cls = {1: PositionConsensus, 2: VelocityConsensus, 3: ReferenceTracking}[objective]
    reference = Reference(np.eye(G.matrix_dim), sinusoid(np.full(m, 0.1), np.full(m, 0.2))) if objective == 3 else None
    law = cls(Agents.build(G, n, np.eye(m)), path(n, objective == 3), cls.potential(G), Gains.build(m, 1.0, 1.0),
              reference)
    state = State(G.exp(0.1 * rng.normal(size=(n, m))), 0.1 * rng.normal(size=(n, m)),
                  np.eye(G.matrix_dim) if reference is not None else None)
    return law, state


def warm(G) -> None:
    """One small law per compiled loop (objectives I, II and III: the baselines share objective I's and
    II's argument types, tests/test_kernels.py), each on the fixed-step loop, the adaptive loop and
    a switching graph's segments, on one thread and on two."""
    from ..integrators import get_tableau
    from .law import CompiledLaw
    from .stepper import FusedRKMK

    rng = np.random.default_rng(0)
    for objective in (1, 2, 3):
        law, state = _small_law(G, objective, rng)
        for threads in (1, 2):  # on threads the stages run in parallel kernels: entry points of their own
            FusedRKMK(CompiledLaw(law), get_tableau("rk4"), threads).warm_up(state, adaptive=False)
            FusedRKMK(CompiledLaw(law), get_tableau("dop853"), threads).warm_up(state, adaptive=True, switching=True)


#: a kind of run on the compiled kernels, as :func:`load_for_sweep` loads them: the group's dimension,
#: the objective (1, 2, 3), the method's name, whether its steps are adaptive and whether its graph
#: switches (an adaptive run's segments are kernels of their own)
SweepKind = tuple[int, int, str, bool, bool]
#: the environment variable that tells the local workers' fork server (and so the workers forked from
#: it) which kinds' kernels to load as it starts (:func:`encode_kinds`; lcons.sweep.worker reads it,
#: lcons.sweep.engine.start_worker_server sets it to its sweep's)
SWEEP_KINDS = "LCONS_SWEEP_KERNELS"


def sweep_kind(problem) -> SweepKind:
    """The kind of a problem's run (a sweep's first point's)."""
    from ..integrators import get_tableau

    return (problem.law.group.dim, problem.law.objective, get_tableau(problem.method).name, problem.adaptive,
            problem.switched is not None)


def load_for_sweep(kinds: Iterable[SweepKind] | None = None) -> None:
    """Call every kernel a run of each kind calls once, on three agents (their signatures depend on the
    group, the objective and the kind of loop, not on the scenario; the method decides which tableau
    is built), which loads them from numba's cache. Without ``kinds``, the adaptive DOP853 loop of
    objective I on SO(3) (compiling it the first time) and on the other groups where cached (an SO(3)
    sweep must not wait for SE(3)'s compilation), with a switching graph's segments where cached: what
    a user's workers load (``--preload lcons.sweep.worker``). Given its sweep's first point's kind, a
    sweep's process loads no other group's, objective's or method's (an SO(3) sweep had spent 0.3-0.5 s
    a process on SE(3)'s, and a fixed-step one imported scipy.integrate for DOP853's tableau, 0.34 s,
    and had to load its fixed-step loop on first use)."""
    from .. import kernels
    from ..integrators import get_tableau
    from .law import CompiledLaw
    from .stepper import FusedRKMK

    if kinds is None:
        kinds = [(G.dim, 1, "dop853", True, kernels.cache_is_warm(True, G.dim, switching=True) is True)
                 for G in GROUPS if G is GROUPS[0] or kernels.cache_is_warm(True, G.dim)]
    rng = np.random.default_rng(0)
    for dim, objective, method, adaptive, switching in kinds:
        G = next((G for G in GROUPS if G.dim == dim), None)
        if G is None:
            continue
        law, state = _small_law(G, objective, rng)
        FusedRKMK(CompiledLaw(law), get_tableau(method)).warm_up(state, adaptive=adaptive,
                                                                 switching=adaptive and switching)


def encode_kinds(kinds: Iterable[SweepKind]) -> str:
    """:data:`SWEEP_KINDS`'s value for ``kinds``: ``3:1:dop853:adaptive:switching,6:2:rk4:fixed:static``."""
    return ",".join(f"{dim}:{objective}:{method}:{'adaptive' if adaptive else 'fixed'}:"
                    f"{'switching' if switching else 'static'}" for dim, objective, method, adaptive, switching in kinds)


def decode_kinds(value: str | None) -> list[SweepKind] | None:
    """The kinds :func:`encode_kinds` wrote (None for an unset variable: the default of
    :func:`load_for_sweep`)."""
    if value is None:
        return None
    kinds = []
    for item in filter(None, value.split(",")):
        dim, objective, method, steps, graph = item.split(":")
        kinds.append((int(dim), int(objective), method, steps == "adaptive", graph == "switching"))
    return kinds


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
