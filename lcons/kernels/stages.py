"""RKMK stages, combinations and error norms on SO(3) and SE(3), compiled and fused with the closed loop.

One call evaluates a run of stages: for stage ``i``, ``u = h sum_j a_ij k_j``, the stage state
``(g exp(u), v + h sum_j a_ij l_j)``, the law's accelerations there, and ``k_i = dexpinv(u, v)``
-- the numpy ``RKMK.add_stage`` (lcons/integrators/rkmk.py) agent by agent, with no
intermediate arrays per operation; group operations branch on ``m`` as in ``closed_loops``. The
stepper in ``lcons.kernels.stepper`` drives them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from . import se3_ops, so3_ops
from .closed_loops import (
    body_accelerations,
    gradient_law,
    laplacian_pinv,
    position_consensus,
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
def _driven_combination(c, count, KD, k):
    """``sum_j c_j KD[j, k]`` over ``j < count``."""
    s = 0.0
    for j in range(count):
        s += c[j] * KD[j, k]
    return s


@inline_kernel
def _chunk(n, chunks, c):
    """Agents ``lo .. hi - 1`` of chunk ``c`` of ``chunks``."""
    return (c * n) // chunks, ((c + 1) * n) // chunks


def _stage_range(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v, chunks):
    """Stages ``i0 .. i0 + len(rows) - 1``; stage ``i0 + q`` uses ``rows[q, :i0 + q]`` at ``times[q]``.

    Writes ``K[i]`` (algebra slopes), ``L[i]`` (accelerations), ``KD[i]`` (driven element) and
    the last stage's velocity into ``last_v`` (the field's ``xi`` there, for FSAL). Agents go in
    ``chunks`` blocks, in parallel in :data:`stage_range_threads` (each agent's arithmetic is the
    same whatever the blocks: no sum crosses agents, so the numbers do not depend on the threads);
    objective II's Laplacian solve and objective III's solve in generations stay sequential.
    """
    n, m = v0.shape[0], len(law[25])  # m: a compile-time constant (see law.CompiledLaw)
    loop = law[0]
    Yg = np.empty_like(g0)
    Yv = np.empty_like(v0)
    u = np.empty((n, m))
    acc = np.empty((n, m))
    b, x, y = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    gd = gd0.copy()
    ud = np.zeros(m)
    vr = np.empty(m)
    for q in range(rows.shape[0]):
        i = i0 + q
        row = rows[q]
        t = times[q]
        for c in prange(chunks):
            lo, hi = _chunk(n, chunks, c)
            for a in range(lo, hi):
                for k in range(m):
                    su, sv = _combination(row, i, K, L, a, k)
                    u[a, k] = h * su
                    Yv[a, k] = v0[a, k] + h * sv
                if m == 3:
                    so3_ops.exp_compose(g0[a], u[a], Yg[a])
                else:
                    se3_ops.exp_compose(g0[a], u[a], Yg[a])
        if driven:
            for k in range(m):
                ud[k] = h * _driven_combination(row, i, KD, k)
            if m == 3:
                so3_ops.exp_compose(gd0, ud, gd)
            else:
                se3_ops.exp_compose(gd0, ud, gd)
        # the law's accelerations at the stage (closed_loops.acceleration, its per-agent parts in blocks)
        if loop == 2:
            for c in prange(chunks):
                lo, hi = _chunk(n, chunks, c)
                spatial_targets(t, Yg, Yv, law, b, x, lo, hi)
            laplacian_pinv(x, law, y)
            for c in prange(chunks):
                lo, hi = _chunk(n, chunks, c)
                body_accelerations(Yg, y, acc, lo, hi)
        elif loop == 3:
            for c in prange(chunks):
                lo, hi = _chunk(n, chunks, c)
                sigma_rhs(t, Yg, Yv, gd, law, b, lo, hi)
            tracking_solve(t, Yg, gd, law, b, acc)
        else:
            for c in prange(chunks):
                lo, hi = _chunk(n, chunks, c)
                if loop == 1:
                    position_consensus(Yg, Yv, law, acc, lo, hi)
                else:
                    gradient_law(Yg, Yv, law, acc, lo, hi)
        for c in prange(chunks):
            lo, hi = _chunk(n, chunks, c)
            for a in range(lo, hi):
                if m == 3:
                    so3_ops.dexpinv(u[a], Yv[a], K[i, a])
                else:
                    se3_ops.dexpinv(u[a], Yv[a], K[i, a])
                for k in range(m):
                    L[i, a, k] = acc[a, k]
        if driven:
            reference_velocity(law[10], t, vr)
            if m == 3:
                so3_ops.dexpinv(ud, vr, KD[i])
            else:
                se3_ops.dexpinv(ud, vr, KD[i])
    last_v[:] = Yv


def _combine(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim, chunks):
    """``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` and the driven element likewise (``dim``: the
    law's dimension marker, ``params[25]``); agents in ``chunks`` blocks, as :func:`_stage_range`."""
    s = weights.size
    m = len(dim)
    n = g0.shape[0]
    for c in prange(chunks):
        lo, hi = _chunk(n, chunks, c)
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
    if driven:
        ud = np.empty(m)
        for k in range(m):
            ud[k] = h * _driven_combination(weights, s, KD, k)
        if m == 3:
            so3_ops.exp_compose(gd0, ud, gd_out)
        else:
            se3_ops.exp_compose(gd0, ud, gd_out)


#: one source, two compilations: on one thread (``chunks`` 1, the loops plain ranges), and on
#: numba's threads (``integrator.threads``; the blocks in parallel)
stage_range, stage_range_threads = kernel(_stage_range), parallel_kernel(_stage_range)
combine, combine_threads = kernel(_combine), parallel_kernel(_combine)


@kernel
def advance(A, c, b, times, g, v, gd, driven, K, L, KD, law):
    """Fixed steps along ``times`` from ``(g, v, gd)``, in place: each step what ``FusedRKMK.step`` does
    (``stage_range`` at ``t + c h``, then ``combine`` with ``b``), with no Python between the steps.
    ``K``, ``L``, ``KD`` are the stages' buffers (``KD`` zero when nothing is driven)."""
    s = b.size
    g1, v1, gd1 = np.empty_like(g), np.empty_like(v), np.empty_like(gd)
    last_v = np.empty_like(v)
    stage_times = np.empty(s)
    for q in range(times.size - 1):
        t = times[q]
        h = times[q + 1] - times[q]
        for i in range(s):
            stage_times[i] = t + c[i] * h
        stage_range(A, stage_times, 0, h, g, v, gd, driven, K, L, KD, law, last_v, 1)
        combine(b, h, g, v, gd, driven, K, L, KD, g1, v1, gd1, law[25], 1)
        g[:] = g1
        v[:] = v1
        if driven:
            gd[:] = gd1


@kernel
def _scaled_square(e, K, L, KD, driven, v0, v1, rtol, atol, a0, a1):
    """``sum (x / scale)^2`` of the combination ``e`` of the slopes (AdaptiveRKMK._scales), over
    agents ``a0 .. a1 - 1`` and the driven element."""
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
            total += (_driven_combination(e, s, KD, k) / pos) ** 2
    return total


@kernel
def error_norm(E, dop853, h, v0, v1, K, L, KD, driven, rtol, atol, members):
    """The scaled local error norm, as ``AdaptiveRKMK.error_norm`` (rows of ``E``: ``b - b_hat``):
    the largest over ``members`` equal blocks of agents, each with the shared driven element."""
    per, m = v0.shape[0] // members, v0.shape[1]
    size = 2 * m * per + (m if driven else 0)
    worst = 0.0
    for b in range(members):
        a0, a1 = b * per, (b + 1) * per
        if not dop853:
            norm = math.sqrt(h * h * _scaled_square(E[0], K, L, KD, driven, v0, v1, rtol, atol, a0, a1) / size)
        else:
            e5 = _scaled_square(E[0], K, L, KD, driven, v0, v1, rtol, atol, a0, a1)
            e3 = _scaled_square(E[1], K, L, KD, driven, v0, v1, rtol, atol, a0, a1)
            norm = 0.0 if e5 == 0.0 and e3 == 0.0 else abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * size)
        if norm != norm:  # NaN: max() would drop it, and a non-finite step must not look exact
            return norm
        worst = max(worst, norm)
    return worst
