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

from . import se3_ops, so3_ops
from .closed_loops import (
    acceleration,
    body_accelerations,
    gradient_law,
    laplacian_pinv,
    position_consensus,
    reference_velocity,
    sigma_rhs,
    spatial_targets,
    tracking_solve,
)
from .jit import inline_kernel, kernel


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


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster); callable alone on threads
def stage_states(row, i, h, g0, v0, K, L, u, Yg, Yv, dim, lo, hi):
    """Stage ``i``'s states of agents ``lo .. hi - 1``: ``u = h sum_j a_ij k_j``, ``Yg = g0 exp(u)``,
    ``Yv = v0 + h sum_j a_ij l_j`` (``dim``: the law's dimension marker)."""
    m = len(dim)
    for a in range(lo, hi):
        for k in range(m):
            su, sv = _combination(row, i, K, L, a, k)
            u[a, k] = h * su
            Yv[a, k] = v0[a, k] + h * sv
        if m == 3:
            so3_ops.exp_compose(g0[a], u[a], Yg[a])
        else:
            se3_ops.exp_compose(g0[a], u[a], Yg[a])


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster); callable alone on threads
def stage_slopes(u, Yv, acc, Ki, Li, dim, lo, hi):
    """Stage slopes of agents ``lo .. hi - 1``: ``k = dexpinv(u, Yv)``, ``l = acc``."""
    m = len(dim)
    for a in range(lo, hi):
        if m == 3:
            so3_ops.dexpinv(u[a], Yv[a], Ki[a])
        else:
            se3_ops.dexpinv(u[a], Yv[a], Ki[a])
        for k in range(m):
            Li[a, k] = acc[a, k]


@kernel
def driven_state(row, i, h, gd0, KD, ud, gd, dim):
    """The driven element (objective III's reference) at stage ``i``."""
    m = len(dim)
    for k in range(m):
        ud[k] = h * _driven_combination(row, i, KD, k)
    if m == 3:
        so3_ops.exp_compose(gd0, ud, gd)
    else:
        se3_ops.exp_compose(gd0, ud, gd)


@kernel
def driven_slope(ud, ref, t, vr, KDi, dim):
    m = len(dim)
    reference_velocity(ref, t, vr)
    if m == 3:
        so3_ops.dexpinv(ud, vr, KDi)
    else:
        se3_ops.dexpinv(ud, vr, KDi)


@kernel
def stage_accelerations(t, Yg, Yv, gd, law, acc, b, x, y, lo, hi):
    """The per-agent part of the law's accelerations, agents ``lo .. hi - 1`` (all of them on objective
    I and the baselines; objective II: the spatial targets ``x``; objective III: the ``b_i``)."""
    loop = law[0]
    if loop == 1:
        position_consensus(Yg, Yv, law, acc, lo, hi)
    elif loop == 2:
        spatial_targets(t, Yg, Yv, law, b, x, lo, hi)
    elif loop == 3:
        sigma_rhs(t, Yg, Yv, gd, law, b, lo, hi)
    else:
        gradient_law(Yg, Yv, law, acc, lo, hi)


@kernel
def solve_accelerations(t, Yg, gd, law, acc, b, x, y):
    """The sequential part of the law's accelerations: objective II's Laplacian solve (then
    :func:`body_accelerations` per agent), objective III's solve in generations; nothing otherwise."""
    loop = law[0]
    if loop == 2:
        laplacian_pinv(x, law, y)
    elif loop == 3:
        tracking_solve(t, Yg, gd, law, b, acc)


@kernel
def stage_range(rows, times, i0, h, g0, v0, gd0, driven, K, L, KD, law, last_v):
    """Stages ``i0 .. i0 + len(rows) - 1``; stage ``i0 + q`` uses ``rows[q, :i0 + q]`` at ``times[q]``.

    Writes ``K[i]`` (algebra slopes), ``L[i]`` (accelerations), ``KD[i]`` (driven element) and
    the last stage's velocity into ``last_v`` (the field's ``xi`` there, for FSAL). The pieces are
    the block kernels above, for all agents at once; ``FusedRKMK`` on threads calls the same pieces
    on blocks of agents (each agent's arithmetic is the same: the numbers do not depend on threads).
    """
    n, m = v0.shape[0], len(law[25])  # m: a compile-time constant (see law.CompiledLaw)
    dim = law[25]
    Yg = np.empty_like(g0)
    Yv = np.empty_like(v0)
    u = np.empty((n, m))
    acc = np.empty((n, m))
    # objective II's and III's intermediate terms (none otherwise: 3 n m values a call, measured 20 %
    # of objective I's stage at 10^4 agents)
    rows_bxy = n if law[0] == 2 or law[0] == 3 else 0
    b, x, y = np.empty((rows_bxy, m)), np.empty((rows_bxy, m)), np.empty((rows_bxy, m))
    gd = gd0.copy()
    ud = np.zeros(m)
    vr = np.empty(m)
    for q in range(rows.shape[0]):
        i = i0 + q
        t = times[q]
        stage_states(rows[q], i, h, g0, v0, K, L, u, Yg, Yv, dim, 0, n)
        if driven:
            driven_state(rows[q], i, h, gd0, KD, ud, gd, dim)
        stage_accelerations(t, Yg, Yv, gd, law, acc, b, x, y, 0, n)
        solve_accelerations(t, Yg, gd, law, acc, b, x, y)
        if law[0] == 2:
            body_accelerations(Yg, y, acc, 0, n)
        stage_slopes(u, Yv, acc, K[i], L[i], dim, 0, n)
        if driven:
            driven_slope(ud, law[10], t, vr, KD[i], dim)
    last_v[:] = Yv


@inline_kernel  # into stage_range and combine (as one loop it was 5-8 % faster); callable alone on threads
def combine_block(weights, h, g0, v0, K, L, g_out, v_out, dim, lo, hi):
    """``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` for agents ``lo .. hi - 1``."""
    s = weights.size
    m = len(dim)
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
    driven_state(weights, weights.size, h, gd0, KD, np.empty(len(dim)), gd_out, dim)


@kernel
def combine(weights, h, g0, v0, gd0, driven, K, L, KD, g_out, v_out, gd_out, dim):
    """``(g exp(h sum w_i k_i), v + h sum w_i l_i)`` and the driven element likewise (``dim``: the
    law's dimension marker, ``params[25]``)."""
    combine_block(weights, h, g0, v0, K, L, g_out, v_out, dim, 0, g0.shape[0])
    if driven:
        combine_driven(weights, h, gd0, KD, gd_out, dim)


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
        stage_range(A, stage_times, 0, h, g, v, gd, driven, K, L, KD, law, last_v)
        combine(b, h, g, v, gd, driven, K, L, KD, g1, v1, gd1, law[25])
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


@inline_kernel
def dense_weights(polynomial, rows, s, w):
    """``ButcherTableau.dense_weights``, operation for operation (``rows``: its ``dense_factors``)."""
    count, width = rows.shape
    if polynomial:
        for i in range(width):
            acc = rows[count - 1, i]
            for j in range(count - 2, -1, -1):
                acc = acc * s + rows[j, i]
            w[i] = acc * s
        return
    w[:] = 0.0
    for r in range(count):
        factor = s if r % 2 == 0 else 1.0 - s
        for i in range(width):
            w[i] = (w[i] + rows[count - 1 - r, i]) * factor


@inline_kernel
def _field(t, g, v, gd, law, xi, acc):
    """The field ``(xi, v')`` at ``(t, state)``, as ``CompiledLaw.rhs`` gives it."""
    xi[:] = v
    acceleration(t, g, v, gd, law, acc)


#: what ``adaptive_run`` returns: the stop reached, the step budget spent, a full record buffer,
#: a non-finite error estimate, a step below round-off
REACHED, BUDGET, FULL, NON_FINITE, TOO_SMALL = 0, 1, 2, 3, 4


@kernel
def adaptive_run(A, c, b, E, dop853, fsal, polynomial, dense_rows, A_extra, c_extra, control, clock, counts,
                 g, v, gd, driven, K, L, KD, first_xi, first_acc, law, outs, every,
                 out_g, out_v, out_gd, out_n, out_t, out_counts):
    """``AdaptiveRKMK.iterate``'s loop from ``clock = [t, h]`` to ``control[7]`` (the next break or
    ``t_final``), compiled: the same steps, error norms, step-size factors and dense output, operation
    for operation (tested bit for bit). The state ``(g, v, gd)``, the clock and the counters
    ``counts = [n, accepted, rejected, evaluations, rejected_last, have_first, members, budget,
    pending, needed]`` are updated in place; ``first_*`` hold the field at the current state when
    ``have_first``. Records go to ``out_*``: at ``outs[pending:]`` (dense output), or with ``every``
    at every ``every``-th accepted step and the end; ``out_counts`` holds the accepted, rejected and
    evaluation counts at each record. Returns ``(records written, status)``; on
    FULL the step that did not fit is not taken (its evaluations uncounted) and ``needed`` says how
    many records it makes, so the caller empties the buffer and calls again, which takes the same step.
    """
    rtol, atol, safety, min_factor, max_factor, max_step, exponent, stop, t_final, at_break = (
        control[0], control[1], control[2], control[3], control[4], control[5], control[6], control[7],
        control[8], control[9] != 0.0)
    t, h = clock[0], clock[1]
    members, budget = counts[6], counts[7]
    s = b.size
    dim = law[25]
    cap = out_v.shape[0]
    g1, v1, gd1 = np.empty_like(g), np.empty_like(v), np.empty_like(gd)
    last_v, extra_v = np.empty_like(v), np.empty_like(v)  # the last stage's xi (FSAL); the extra stages'
    stage_times = np.empty(s)
    w = np.empty(K.shape[0])
    one_time = np.empty(1)
    written, attempts, status = 0, 0, REACHED
    eps = 2.220446049250313e-16
    while t < stop:
        if attempts >= budget:
            status = BUDGET
            break
        h = min(h, max_step, stop - t)
        if t + h >= stop or (stop - (t + h)) < 1e-12 * max(1.0, abs(stop)):
            h = stop - t  # land exactly on t_final or the next break
        if h <= 16 * eps * max(1.0, abs(t)):
            status = TOO_SMALL
            break
        if counts[5] == 0:  # a run's start (the caller's first call)
            _field(t, g, v, gd, law, first_xi, first_acc)
            counts[3] += 1
            counts[5] = 1
        K[0] = first_xi
        L[0] = first_acc
        if driven:  # FusedRKMK.stages: the driven velocity at t, afresh
            reference_velocity(law[10], t, KD[0])
        for i in range(1, s):
            stage_times[i] = t + c[i] * h
        stage_range(A[1:], stage_times[1:], 1, h, g, v, gd, driven, K, L, KD, law, last_v)
        combine(b, h, g, v, gd, driven, K, L, KD, g1, v1, gd1, dim)
        err = error_norm(E, dop853, h, v, v1, K, L, KD, driven, rtol, atol, members)
        attempts += 1
        if not math.isfinite(err):
            counts[3] += s - 1
            status = NON_FINITE
            break
        if err > 1.0:
            counts[3] += s - 1
            counts[2] += 1
            h *= max(min_factor, safety * err ** exponent)
            counts[4] = 1
            continue
        t_new = stop if h == stop - t else t + h
        pending = counts[8]
        if every == 0:
            made = 0
            while pending + made < outs.size and outs[pending + made] <= t_new:
                made += 1
        else:
            made = 1 if (counts[0] + 1) % every == 0 or t_new >= t_final else 0
        if written + made > cap:
            counts[9] = made
            status = FULL
            break
        counts[3] += s - 1
        counts[1] += 1
        counts[0] += 1
        extended = False
        for q in range(made):
            x = t_new if every != 0 else outs[pending + q]
            if x < t_new:  # inside the step: the continuous extension
                if not polynomial and not extended:
                    for r in range(A_extra.shape[0]):
                        one_time[0] = t + c_extra[r] * h
                        stage_range(A_extra[r:r + 1], one_time, s + r, h, g, v, gd, driven, K, L, KD, law, extra_v)
                    counts[3] += A_extra.shape[0]
                    extended = True
                dense_weights(polynomial, dense_rows, (x - t) / h, w)
                combine(w[:dense_rows.shape[1]], h, g, v, gd, driven, K, L, KD, out_g[written], out_v[written],
                        out_gd[written], dim)
            else:
                out_g[written] = g1
                out_v[written] = v1
                out_gd[written] = gd1 if driven else gd
            out_t[written] = x
            out_n[written] = counts[0]
            for k in range(3):  # the counters as the Python loop has them when it yields this record
                out_counts[written, k] = counts[1 + k]
            written += 1
        if every == 0:
            counts[8] = pending + made
        factor = max_factor if err == 0 else min(max_factor, safety * err ** exponent)
        if counts[4] != 0:
            factor = min(1.0, factor)
        counts[4] = 0
        g[:] = g1
        v[:] = v1
        if driven:
            gd[:] = gd1
        t = t_new
        if fsal and not (at_break and t_new == stop):  # the last stage is the next step's first
            first_xi[:] = last_v
            first_acc[:] = L[s - 1]
        else:  # past a break the field is evaluated afresh (and every step without FSAL)
            _field(t, g, v, gd, law, first_xi, first_acc)
            counts[3] += 1
        h *= factor
    clock[0], clock[1] = t, h
    return written, status
