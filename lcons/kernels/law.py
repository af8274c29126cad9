"""A consensus law's data laid out for the compiled kernels, and the law as a compiled vector field.

:class:`CompiledLaw` wraps a built :class:`~lcons.objectives.base.ConsensusLaw` (which stays
the definition: diagnostics, torques and Lyapunov functions come from it) and evaluates its
accelerations with ``closed_loops.acceleration``. :func:`unsupported` says why a law has no
compiled form (then the numpy path is used).
"""

from __future__ import annotations

import numpy as np

from ..error_functions import PoseErrorSE3, TraceErrorSO3
from ..groups.so3 import SO3Group
from ..integrators.rkmk import State
from ..objectives.base import ConsensusLaw
from ..objectives.chordal import ChordalError, ChordalPosition, ChordalVelocity
from ..objectives.geodesic import GeodesicError, GeodesicPosition, GeodesicVelocity
from ..objectives.position import PositionConsensus
from ..objectives.quaternion import QuaternionError, QuaternionPosition, QuaternionVelocity
from ..objectives.tracking import ReferenceTracking
from ..objectives.velocity import VelocityConsensus
from ..reference import ConstantVelocity, SinusoidVelocity, StackedVelocity
from . import COMPILED_GROUPS, closed_loops


def _profiles(velocity) -> list | None:
    """The constant and sinusoidal pieces of a reference velocity, side by side (a stacked twist
    ``(v(t), omega(t))`` is two), or None if some piece is neither."""
    parts = list(velocity.parts) if isinstance(velocity, StackedVelocity) else [velocity]
    return parts if all(isinstance(p, (ConstantVelocity, SinusoidVelocity)) for p in parts) else None


#: the compiled loop of each law class (closed_loops.acceleration's ``law[0]``), by exact class: a
#: subclass (a user's) may change the law
LOOPS = {PositionConsensus: 1, VelocityConsensus: 2, ReferenceTracking: 3, ChordalPosition: 4, ChordalVelocity: 5,
         GeodesicPosition: 4, GeodesicVelocity: 5, QuaternionPosition: 4, QuaternionVelocity: 5}
#: the edge potential of a baseline's loop (closed_loops.gradient_law): 0 the group's own error function
POTENTIALS = {GeodesicError: 1, QuaternionError: 2}


def _potential(law: ConsensusLaw) -> tuple[int, float, float]:
    """``(code, rho, radius)`` of the law's edge potential for the kernels (rho = inf: no reshaping)."""
    code = POTENTIALS.get(type(law.psi), 0)
    shape = getattr(law.psi, "shape", None) if code == 1 else None
    return code, (float(shape.rho) if shape is not None else np.inf), float(law.group.injectivity_radius)


def _kernel_error_function(law: ConsensusLaw):
    """The error function the kernels evaluate: the law's own, or the group's own one that the chordal
    potential equals (ChordalError.own), whose closed forms the kernels have."""
    own = getattr(law.psi, "own", None) if isinstance(law.psi, ChordalError) else None
    return own if own is not None else law.psi


def unsupported(law: ConsensusLaw) -> str | None:
    """Why ``law`` cannot run compiled, or None if it can."""
    if type(law) not in LOOPS:
        return (f"compiled kernels are the paper's laws and the baselines' for objectives I and II; law "
                f"{law.law_name} (objective {law.objective}) runs on numpy")
    if law.hybrid:
        return f"law {law.law_name} keeps a memory (lifting: hysteresis), which runs on numpy"
    if type(law.group) not in COMPILED_GROUPS:  # exactly: a subclass (a user's) may change what the kernels assume
        return f"compiled kernels are for SO(3) and SE(3); {law.group.name} ({type(law.group).__name__}) uses numpy"
    if type(law.psi) in POTENTIALS:
        if not isinstance(law.group, SO3Group):
            return f"compiled kernels know the {law.law_name} potential on SO(3) only; {law.group.name} uses numpy"
        return _reference_unsupported(law)
    known = TraceErrorSO3 if isinstance(law.group, SO3Group) else PoseErrorSE3
    if type(_kernel_error_function(law)) is not known:
        return f"compiled kernels know the {known.__name__} error function on {law.group.name}, not {law.psi!r}"
    return _reference_unsupported(law)


def _reference_unsupported(law: ConsensusLaw) -> str | None:
    if law.reference is not None and _profiles(law.reference.velocity) is None:
        return "compiled kernels know constant and sinusoidal reference velocities (or twists of them) only"
    return None


def _reference_parameters(law: ConsensusLaw) -> np.ndarray:
    """``(R, 4, m)``: per reference (one, or a union's members' own) offset ``c``, amplitude ``A``,
    angular frequency ``omega``, phase."""
    count = 1 if law.reference is None else law.reference.count
    out = np.zeros((count, 4, law.group.dim))
    if law.reference is None:
        return out
    start = 0
    for prof in _profiles(law.reference.velocity):
        size = np.shape(prof.value(0.0))[-1]
        cols = slice(start, start + size)
        if isinstance(prof, ConstantVelocity):
            out[:, 0, cols] = prof.velocity
        else:
            out[:, 1, cols] = prof.amplitude
            out[:, 2, cols] = 2 * np.pi * np.asarray(prof.frequency_hz)  # as SinusoidVelocity computes it
            out[:, 3, cols] = prof.phase
        start += size
    if start != law.group.dim:
        raise ValueError(f"the reference velocity has {start} components, the group {law.group.dim}")
    return out


def _csc_without_diagonal(M):
    """``(indptr, indices, data, diagonal)`` of a square CSC matrix, diagonal held apart."""
    M = M.tocsc()
    M.sort_indices()
    n = M.shape[0]
    cols = np.repeat(np.arange(n), np.diff(M.indptr))
    off = M.indices != cols
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols[off], minlength=n))]).astype(np.int64)
    return indptr, M.indices[off].astype(np.int64), M.data[off].astype(float), M.diagonal().astype(float)


def _laplacian_factors(law: ConsensusLaw) -> tuple:
    """Fields 11..23 of the parameter tuple: components and the grounded Laplacian's LU."""
    n = law.agents.n
    lap = getattr(law, "laplacian", None)
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    if lap is None:
        return (np.zeros(n, dtype=np.int64), np.ones(1), empty_i, np.zeros(1, dtype=np.int64), empty_i, empty_f,
                empty_f, np.zeros(1, dtype=np.int64), empty_i, empty_f, empty_f, empty_i, empty_i)
    keep = np.asarray(lap.kept, dtype=np.int64)
    if lap.lu is None:
        Lf = (np.zeros(1, dtype=np.int64), empty_i, empty_f, empty_f)
        Uf, perm_r, perm_c = Lf, empty_i, empty_i
    else:
        Lf = _csc_without_diagonal(lap.lu.L)
        Uf = _csc_without_diagonal(lap.lu.U)
        perm_r = lap.lu.perm_r.astype(np.int64)
        perm_c = lap.lu.perm_c.astype(np.int64)
    return (lap.labels.astype(np.int64), 1.0 / lap.sizes, keep, *Lf, *Uf, perm_r, perm_c)


def _per_edge(weights, shape: tuple, order: np.ndarray) -> np.ndarray:
    """An error function's weights per edge in the kernels' (receiver-sorted) order: one scenario's
    repeated, a union's (``ErrorFunction.on_edges``: one per edge already) reordered."""
    weights = np.asarray(weights, dtype=float)
    if weights.shape == shape:
        return np.ascontiguousarray(weights[order])
    return np.ascontiguousarray(np.broadcast_to(weights, shape))


def _owned(params: tuple) -> tuple:
    """``params`` with every array its own writable C-contiguous copy where it is not one already.
    Numba compiles one specialisation per argument type, and a read-only array is another type: a
    union's per-agent gains (a broadcast view of an array already the right shape) or one edge's
    weights (a broadcast of one row) compiled a second set of kernels, in every worker of a sweep."""
    return tuple(np.require(x, requirements=("C", "W")) if isinstance(x, np.ndarray) else x for x in params)


def driven_elements(g_driven, count: int) -> np.ndarray:
    """A state's driven elements as the kernels take them, ``(R, d, d)``: one (``(d, d)``), or a
    union's members' own (``(R, d, d)`` already); ``count`` the law's references (the kernels index
    them by node, unchecked)."""
    g_driven = np.ascontiguousarray(g_driven, dtype=float)
    out = g_driven.reshape((-1,) + g_driven.shape[-2:])
    if out.shape[0] != count:
        raise ValueError(f"the state has {out.shape[0]} driven elements, the law {count} references")
    return out


class CompiledLaw:
    """``law`` evaluated by the compiled kernels: a :data:`~lcons.integrators.rkmk.VectorField`.

    The parameter tuple ``params`` holds, in order: the loop (:data:`LOOPS`), ``Kp`` (n,), ``P`` (E, 3)
    (the trace weights of the rotation, per receiver-sorted edge: one scenario's repeated, a union's
    each edge's member's), ``R_diss`` (n, m, m), ``I^{-1}`` (n, m, m), ``alpha`` (n,), in-degree
    (n,), receiver offsets (n + 1,) and senders (E,) of the receiver-sorted edge list, the solve
    order of the agents (n,), the reference velocities (R, 4, m) (one, or a union's members' own);
    then, for objective II, component labels, inverse component sizes, grounded nodes and the grounded Laplacian's LU factors (CSC
    without diagonal, diagonal, for L and U) and permutations; last, the pose error's position
    weight ``k`` per sorted edge (E,) (SE(3); 0 on SO(3)) and the dimension marker, an empty array of
    ``m`` dimensions (shape ``(0,) * m``), ``m`` = 3 on SO(3), 6 on SE(3): its ``ndim`` is a compile-time
    constant to numba, so every group gets its own compiled loops with ``m`` known (unrolled, the
    other group's branches removed) from one source, and the marker's type selects them at each
    call (an array, not a tuple ``(0,) * m``: numba's ``prange`` cannot hand a tuple of integers to a
    parallel loop, ``kernels.stages.stage_range_threads``); after it, the inertia ``I`` (n, m, m) (the
    baselines' gyroscopic term) and the baselines' edge potential: its code (:data:`POTENTIALS`),
    the reshaping's ``rho`` (inf: none) and the injectivity radius.
    """

    def __init__(self, law: ConsensusLaw):
        reason = unsupported(law)
        if reason:
            raise ValueError(reason)
        self.law = law
        self.group = law.group
        self.objective = law.objective
        graph, n = law.graph, law.agents.n
        order = np.argsort(graph.receiver, kind="stable")
        offsets = np.concatenate([[0], np.cumsum(np.bincount(graph.receiver, minlength=n))]).astype(np.int64)
        if law.objective == 3:
            solve_order = np.concatenate(graph.generations).astype(np.int64)
            if solve_order.size != n:
                raise ValueError("objective 3: some agent is not reachable from the reference")
        else:
            solve_order = np.arange(n, dtype=np.int64)
        psi = _kernel_error_function(law)
        self.params = _owned((
            LOOPS[type(law)],
            # Kp and R_diss per agent: one scenario's repeated, a union's each agent's member's (exact copies)
            np.ascontiguousarray(np.broadcast_to(law.gains.agentwise(law.gains.Kp), (n,)), dtype=float),
            _per_edge(getattr(psi, "P", np.ones(3)), (graph.n_edges, 3), order),  # the baselines' potentials: unused
            np.ascontiguousarray(law.gains.dissipation_per_agent(n), dtype=float),
            np.ascontiguousarray(law.agents.inertia_inv, dtype=float),
            np.ascontiguousarray(law.agents.alpha, dtype=float),
            np.ascontiguousarray(graph.degree, dtype=float),
            offsets,
            np.ascontiguousarray(graph.sender[order], dtype=np.int64),
            solve_order,
            _reference_parameters(law),
            *_laplacian_factors(law),
            _per_edge(getattr(psi, "k", 0.0), (graph.n_edges,), order),
            np.zeros((0,) * law.group.dim),
            np.ascontiguousarray(law.agents.inertia, dtype=float),
            *_potential(law),
        ))
        self._no_driven = np.eye(law.group.matrix_dim)[None]

    @classmethod
    def of(cls, law: ConsensusLaw) -> "CompiledLaw":
        """``CompiledLaw(law)``, built once per small law (``ConsensusLaw.remembered``): the segment
        laws a sweep's link-failure members share (lcons.switching) are laid out once."""
        return law.remembered(cls, lambda: cls(law))

    @property
    def driven_velocity(self):
        return None if self.law.reference is None else self.law.reference.velocity.value

    def acceleration(self, t: float, state: State) -> np.ndarray:
        """Body accelerations ``(n, 3)`` at ``state`` (no leading batch axes)."""
        g = np.ascontiguousarray(state.g, dtype=float)
        v = np.ascontiguousarray(state.v, dtype=float)
        if g.ndim != 3:
            raise ValueError("compiled kernels take one scenario at a time: g must be (n, d, d)")
        gd = self._no_driven if state.g_driven is None else driven_elements(state.g_driven, self.params[10].shape[0])
        acc = np.empty_like(v)
        closed_loops.acceleration(float(t), g, v, gd, self.params, acc)
        return acc

    def rhs(self, t: float, state: State) -> tuple[np.ndarray, np.ndarray]:
        """RKMK vector field ``(v, v')``, as :meth:`ConsensusLaw.rhs`."""
        return state.v, self.acceleration(t, state)

    def __call__(self, t: float, state: State):
        return self.rhs(t, state)
