"""RKMK stages, combinations and error norms on SO(3) and SE(3), compiled and fused with the closed loop.

One call evaluates a run of stages: for stage ``i``, ``u = h sum_j a_ij k_j``, the stage state
``(g exp(u), v + h sum_j a_ij l_j)``, the law's accelerations there, and ``k_i = dexpinv(u, v)``
-- the numpy ``RKMK.add_stage`` (lcons/integrators/rkmk.py) agent by agent, with no
intermediate arrays per operation; group operations branch on ``m`` as in ``closed_loops``. The
stepper in ``lcons.kernels.stepper`` drives them, one step at a time or in the loops of
``lcons.kernels.loops``; on threads, ``stage_range_threads`` and ``combine_threads`` run the same
pieces on blocks of agents in parallel (numba's ``prange``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from . import se3_ops, so3_ops
from .closed_loops import (
    SCRATCH_ROWS,
    body_accelerations,
    gradient_law,
    laplacian_pinv,
    laplacian_rows,
    position_consensus,
    reference_velocities,
    reference_velocity,
    sigma_rhs,
    spatial_targets,
    tracking_solve,
)
from .jit import inline_kernel, kernel, parallel_kernel


@inline_kernel
def _combination(c, count, K, L, a, k):
    """``(sum_j c_j K[j, a, k], sum_j c_j L[j, a, k])`` over ``j < count``, zero ``c_j`` skipped
    (the zero pattern of a tableau is structural)."""
    sk = 0.0
    sl = 0.0
    for j in range(count):
        if c[j] != 0.0:
            sk += c[j] * K[j, a, k]
            sl += c[j] * L[j, a, k]
    return sk, sl


@inline_kernel
def _driven_combination(c, count, KD, r, k):
    """``sum_j c_j KD[j, r, k]`` over ``j < count`` (``r``: which driven element)."""
    s = 0.0
    for j in range(count):
        s += c[j] * KD[j, r, k]
    return s


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster), a block at a time
def stage_states(row, i, h, g0, v0, K, L, u, Yg, Yv, dim, lo, hi):
    """Stage ``i``'s states of agents ``lo .. hi - 1``: ``u = h sum_j a_ij k_j``, ``Yg = g0 exp(u)``,
    ``Yv = v0 + h sum_j a_ij l_j`` (``dim``: the law's dimension marker)."""
    m = dim.ndim
    for a in range(lo, hi):
        for k in range(m):
            su, sv = _combination(row, i, K, L, a, k)
            u[a, k] = h * su
            Yv[a, k] = v0[a, k] + h * sv
        if m == 3:
            so3_ops.exp_compose(g0[a], u[a], Yg[a])
        else:
            se3_ops.exp_compose(g0[a], u[a], Yg[a])


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster), a block at a time
def stage_slopes(u, Yv, acc, Ki, Li, dim, lo, hi):
    """Stage slopes of agents ``lo .. hi - 1``: ``k = dexpinv(u, Yv)``, ``l = acc``."""
    m = dim.ndim
    for a in range(lo, hi):
        if m == 3:
            so3_ops.dexpinv(u[a], Yv[a], Ki[a])
        else:
            se3_ops.dexpinv(u[a], Yv[a], Ki[a])
        for k in range(m):
            Li[a, k] = acc[a, k]


@kernel
def driven_state(row, i, h, gd0, KD, ud, gd, dim):
    """The driven elements (objective III's reference, a union's members' own: ``gd0 (R, d, d)``) at
    stage ``i``."""
    m = dim.ndim
    for r in range(gd0.shape[0]):
        for k in range(m):
            ud[r, k] = h * _driven_combination(row, i, KD, r, k)
        if m == 3:
            so3_ops.exp_compose(gd0[r], ud[r], gd[r])
        else:
            se3_ops.exp_compose(gd0[r], ud[r], gd[r])


@kernel
def driven_slope(ud, ref, t, vr, KDi, dim):
    """Each driven element's slope ``dexpinv(u_r, v_r(t))`` (``ref (R, 4, m)``: its velocity's numbers)."""
    m = dim.ndim
    for r in range(ref.shape[0]):
        reference_velocity(ref[r], t, vr[r])
        if m == 3:
            so3_ops.dexpinv(ud[r], vr[r], KDi[r])
        else:
            se3_ops.dexpinv(ud[r], vr[r], KDi[r])


@inline_kernel  # the body of stage_range (one block) and of stage_range_threads (a block a thread)
def _stages_on_blocks(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v, blocks):
    """Stages ``i0 .. i0 + len(rows) - 1``; stage ``i0 + q`` uses ``rows[q, :i0 + q]`` at ``times[q]``.

    Writes ``K[i]`` (algebra slopes), ``L[i]`` (accelerations), ``KD[i]`` (driven element) and
    the last stage's velocity into ``last_v`` (the field's ``xi`` there, for FSAL). The per-agent
    pieces run on ``blocks`` blocks of agents, one ``prange`` iteration each (numba's threads in
    :func:`stage_range_threads`, one after another elsewhere); objective II's Laplacian solve,
    objective III's solve in generations and the driven elements run once, between them. No number
    crosses agents inside a piece: the numbers do not depend on the blocks.
    """
    n, m = v0.shape[0], law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    dim, loop = law[25], law[0]
    R, D = law[10].shape[0], gd0.shape[0]  # reference nodes, driven elements
    Yg = np.empty_like(g0)
    Yv = np.empty_like(v0)
    # u, the accelerations and objective II's and III's intermediate terms b, x, y in one allocation
    # (none of b, x, y otherwise: 3 n m values a call, measured 20 % of objective I's stage at 10^4 agents)
    rows_bxy = n if loop == 2 or loop == 3 else 0
    work = np.empty((2 * n + 3 * rows_bxy, m))
    u, acc = work[:n], work[n:2 * n]
    b, x, y = work[2 * n:2 * n + rows_bxy], work[2 * n + rows_bxy:2 * n + 2 * rows_bxy], work[2 * n + 2 * rows_bxy:]
    gd = gd0.copy()
    driven_work = np.zeros((2, D, m))
    ud, vr = driven_work[0], driven_work[1]
    # the scratch of the pieces a stage runs, allocated once a call, not once a stage (each ~20 ns;
    # objective I's step 2.56 -> 2.30 us): one block's vectors and relative position, the references'
    # velocities and accelerations, the Laplacian solve's rows
    lap = laplacian_rows(law[12], law[13]) if loop == 2 else 0
    scratch = np.empty((SCRATCH_ROWS + 2 * R + lap, m))
    at = SCRATCH_ROWS
    v_ref, a_ref, lap_work = scratch[at:at + R], scratch[at + R:at + 2 * R], scratch[at + 2 * R:]
    rel_one = np.empty_like(g0[0])
    for q in range(rows.shape[0]):
        i = i0 + q
        t = times[q]
        row, Ki, Li = rows[q], K[i], L[i]
        for p in prange(blocks):
            stage_states(row, i, h, g0, v0, K, L, u, Yg, Yv, dim, p * n // blocks, (p + 1) * n // blocks)
        if driven:
            driven_state(row, i, h, gd0, KD, ud, gd, dim)
        # the law's accelerations: the per-agent part on blocks (objective II: the spatial targets x,
        # III: the b_i), then the sequential part (II's Laplacian solve, III's solve in generations).
        # Dispatched here, not in an inlined function taking the law: numba copies an inlined
        # function's arguments, and each copy of the ~27-array tuple cost an atomic reference count
        # up and down per array (~60 a stage, ~5 ns each), a third of a small problem's stage (measured
        # in the compiled IR and timed: docs/decisions.md)
        if loop == 3:
            reference_velocities(law[10], t, v_ref)
        for p in prange(blocks):
            lo, hi = p * n // blocks, (p + 1) * n // blocks
            if blocks == 1:
                rel, own = rel_one, scratch[:SCRATCH_ROWS]
            else:  # on threads each block allocates its own inside the parallel region (where the loop body
                # is a function of its own): the caller's there ran 10^4 agents on 2 threads at 0.65 s
                # against 0.55-0.58 s, taken as aliasing the arrays (and sharing cache lines)
                rel, own = np.empty_like(g0[0]), np.empty((SCRATCH_ROWS, m))
            if loop == 1:
                position_consensus(Yg, Yv, law, acc, lo, hi, rel, own)
            elif loop == 2:
                sigma_rhs(Yg, Yv, Yg, v_ref, law, b, lo, hi)  # no reference node: never read
                spatial_targets(Yg, b, x, dim, lo, hi)
            elif loop == 3:
                sigma_rhs(Yg, Yv, gd, v_ref, law, b, lo, hi)
            else:
                gradient_law(Yg, Yv, law, acc, lo, hi)
        if loop == 2:
            laplacian_pinv(x, law, y, lap_work)
            for p in prange(blocks):
                body_accelerations(Yg, y, acc, dim, p * n // blocks, (p + 1) * n // blocks)
        elif loop == 3:
            tracking_solve(t, Yg, gd, law, b, acc, a_ref, scratch)
        for p in prange(blocks):
            stage_slopes(u, Yv, acc, Ki, Li, dim, p * n // blocks, (p + 1) * n // blocks)
        if driven:
            driven_slope(ud, law[10], t, vr, KD[i], dim)
    last_v[:] = Yv


@kernel
def stage_range(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v):
    """:func:`_stages_on_blocks` on one thread, all agents one block."""
    _stages_on_blocks(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v, 1)


@parallel_kernel
def stage_range_threads(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v, blocks):
    """:func:`_stages_on_blocks` on numba's threads (``numba.set_num_threads``), ``blocks`` blocks of agents."""
    _stages_on_blocks(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v, blocks)


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster), a block at a time
def combine_block(weights, h, g0, v0, K, L, g_out, v_out, dim, lo, hi):
    """``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` for agents ``lo .. hi - 1``."""
    s = weights.size
    m = dim.ndim
    u = np.empty(m)
    for a in range(lo, hi):
        for k in range(m):
            su, sv = _combination(weights, s, K, L, a, k)
            u[k] = h * su
            v_out[a, k] = v0[a, k] + h * sv
        if m == 3:
            so3_ops.exp_compose(g0[a], u, g_out[a])
        else:
            se3_ops.exp_compose(g0[a], u, g_out[a])


@kernel
def combine_driven(weights, h, gd0, KD, gd_out, dim):
    """The driven element at the step's end: :func:`driven_state` with the step's weights."""
    driven_state(weights, weights.size, h, gd0, KD, np.empty((gd0.shape[0], dim.ndim)), gd_out, dim)


@inline_kernel
def _combine_on_blocks(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim, blocks):
    n = g0.shape[0]
    for p in prange(blocks):
        combine_block(weights, h, g0, v0, K, L, g_out, v_out, dim, p * n // blocks, (p + 1) * n // blocks)
    if driven:
        combine_driven(weights, h, gd0, KD, gd_out, dim)


@kernel
def combine(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim):
    """``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` and the driven element likewise (``dim``: the
    law's dimension marker, ``params[25]``)."""
    _combine_on_blocks(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim, 1)


@parallel_kernel
def combine_threads(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim, blocks):
    """:func:`combine` on numba's threads, ``blocks`` blocks of agents."""
    _combine_on_blocks(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim, blocks)


@kernel
def _scaled_square(e, K, L, KD, driven, v0, v1, rtol, atol, a0, a1, r):
    """``sum (x / scale)^2`` of the combination ``e`` of the slopes (AdaptiveRKMK._scales), over
    agents ``a0 .. a1 - 1`` and the driven element ``r``."""
    s = e.size
    m = v0.shape[1]
    pos = atol + rtol  # coordinate scale of SO(3) and SE(3) is 1
    total = 0.0
    for a in range(a0, a1):
        for k in range(m):
            xk, xl = _combination(e, s, K, L, a, k)
            sc = atol + rtol * max(abs(v0[a, k]), abs(v1[a, k]))
            total += (xk / pos) ** 2 + (xl / sc) ** 2
    if driven:
        for k in range(m):
            total += (_driven_combination(e, s, KD, r, k) / pos) ** 2
    return total


@kernel
def error_norm(E, dop853, h, v0, v1, K, L, KD, driven, rtol, atol, members):
    """The scaled local error norm, as ``AdaptiveRKMK.error_norm`` (rows of ``E``: ``b - b_hat``):
    the largest over ``members`` equal blocks of agents, each with the shared driven element or, when
    there is one per member (``KD (s, members, m)``), its own."""
    per, m = v0.shape[0] // members, v0.shape[1]
    size = 2 * m * per + (m if driven else 0)
    own = KD.shape[1] == members and members > 1
    worst = 0.0
    for b in range(members):
        a0, a1 = b * per, (b + 1) * per
        r = b if own else 0
        if not dop853:
            norm = math.sqrt(h * h * _scaled_square(E[0], K, L, KD, driven, v0, v1, rtol, atol, a0, a1, r) / size)
        else:
            e5 = _scaled_square(E[0], K, L, KD, driven, v0, v1, rtol, atol, a0, a1, r)
            e3 = _scaled_square(E[1], K, L, KD, driven, v0, v1, rtol, atol, a0, a1, r)
            norm = 0.0 if e5 == 0.0 and e3 == 0.0 else abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * size)
        if norm != norm:  # NaN: max() would drop it, and a non-finite step must not look exact
            return norm
        worst = max(worst, norm)
    return worst
