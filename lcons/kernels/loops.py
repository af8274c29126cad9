"""The fixed-step and adaptive loops over the fused stages, compiled: the steps between two records
(or two breaks) run in one call, without Python per step.

``advance`` takes what ``FusedRKMK.step`` takes, step after step; ``adaptive_run`` repeats
``AdaptiveRKMK.iterate`` (lcons/integrators/adaptive.py) operation for operation -- step-size
control, error norm, FSAL, dense output -- over the one-step kernels of ``lcons.kernels.stages``.
``lcons.kernels.stepper`` drives both (``FusedRKMK.advance``, ``CompiledAdaptiveLoop``).
"""

from __future__ import annotations

import math

import numpy as np

from . import se3_ops, so3_ops
from .closed_loops import acceleration, reference_velocity
from .jit import inline_kernel, kernel
from .stages import combine, error_norm, stage_range


@kernel
def advance(A, c, b, times, marks, g, v, gd, driven, K, L, KD, law, out_g, out_v, out_gd):
    """Fixed steps along ``times`` from ``(g, v, gd)``, in place: each step what ``FusedRKMK.step`` does
    (``stage_range`` at ``t + c h``, then ``combine`` with ``b``), with no Python between the steps;
    the state after step ``marks[j]`` (increasing, 1 .. ``times.size - 1``) is copied to ``out_*[j]``
    (records: a small problem's records then cost no call each). ``K``, ``L``, ``KD`` are the stages'
    buffers (``KD`` zero when nothing is driven)."""
    s = b.size
    g1, v1, gd1 = np.empty_like(g), np.empty_like(v), np.empty_like(gd)
    last_v = np.empty_like(v)
    stage_times = np.empty(s)
    j = 0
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
        if j < marks.size and marks[j] == q + 1:
            out_g[j] = g
            out_v[j] = v
            out_gd[j] = gd
            j += 1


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
def _vector_field(t, g, v, gd, law, xi, acc):
    """The field ``(xi, v')`` at ``(t, state)``, as ``CompiledLaw.rhs`` gives it."""
    xi[:] = v
    acceleration(t, g, v, gd, law, acc)


@inline_kernel
def _exp_compose(g, u, out, m):
    if m == 3:
        so3_ops.exp_compose(g, u, out)
    else:
        se3_ops.exp_compose(g, u, out)


@inline_kernel
def _dexpinv(u, w, out, m):
    if m == 3:
        so3_ops.dexpinv(u, w, out)
    else:
        se3_ops.dexpinv(u, w, out)


@inline_kernel
def _member_rms(x, scale_v, v, driven_x, driven, per, b, pos, rtol, atol, size, ones):
    """``rms`` of ``AdaptiveRKMK.initial_step`` for member ``b`` (agents ``b per .. (b + 1) per - 1``):
    ``x`` (n, m) scaled as positions (``pos``), or, with ``ones``, the positions' own scale (1 each);
    ``v`` (n, m) as velocities (``atol + rtol |v0|``); the driven element's ``driven_x`` (R, m) as
    positions (the shared one, or the member's own when each has one)."""
    m = v.shape[1]
    r = b if driven_x.shape[0] > 1 else 0
    total = 0.0
    for a in range(b * per, (b + 1) * per):
        for k in range(m):
            total += ((1.0 if ones else x[a, k]) / pos) ** 2
    for a in range(b * per, (b + 1) * per):
        for k in range(m):
            total += (v[a, k] / (atol + rtol * abs(scale_v[a, k]))) ** 2
    if driven:
        for k in range(m):
            total += ((1.0 if ones else driven_x[r, k]) / pos) ** 2
    return math.sqrt(total / size)


@kernel
def initial_step(t0, g, v, gd, driven, law, xi0, a0, rtol, atol, max_step, order, members):
    """``AdaptiveRKMK.initial_step`` (Hairer's starting step, per member the hardest one's) from the
    field ``(xi0, a0)`` at ``t0``, with one more evaluation of the field: returns ``h``, not positive
    when the field is too large to take any step (the caller says so). Sums run in order, as the
    compiled error norm's do (numpy's are pairwise: the step differs from the numpy one by round-off)."""
    n, m = v.shape
    per = n // members
    pos = atol + rtol  # the coordinate scale of SO(3) and SE(3) is 1
    size = 2 * m * per + (m if driven else 0)
    R = gd.shape[0]
    vd0, vd1, fd = np.zeros((R, m)), np.zeros((R, m)), np.zeros((R, m))
    if driven:
        for r in range(R):
            reference_velocity(law[10][r], t0, vd0[r])
    h0 = math.inf
    for b in range(members):
        d0 = _member_rms(xi0, v, v, vd0, driven, per, b, pos, rtol, atol, size, True)
        d1 = _member_rms(xi0, v, a0, vd0, driven, per, b, pos, rtol, atol, size, False)
        if d0 != d0 or d1 != d1:  # a field not finite: no step can follow it
            return math.nan
        if not (d0 < 1e-5 or d1 < 1e-5):
            h0 = min(h0, 0.01 * d0 / max(d1, 1e-300))
    if not math.isfinite(h0):
        h0 = 1e-6
    h0 = min(h0, max_step)
    if not h0 > 0:
        return h0
    g1, v1, gd1 = np.empty_like(g), np.empty_like(v), np.empty_like(gd)
    u = np.empty(m)
    for a in range(n):
        for k in range(m):
            u[k] = h0 * xi0[a, k]
            v1[a, k] = v[a, k] + h0 * a0[a, k]
        _exp_compose(g[a], u, g1[a], m)
    if driven:
        for r in range(R):
            for k in range(m):
                u[k] = h0 * vd0[r, k]
            _exp_compose(gd[r], u, gd1[r], m)
    xi1, acc1 = np.empty_like(v), np.empty_like(v)
    _vector_field(t0 + h0, g1, v1, gd1, law, xi1, acc1)
    # f1 - f0: dexpinv(h0 xi0, xi1) - xi0 and acc1 - a0 (in place), and the driven element's
    df = np.empty_like(v)
    w = np.empty(m)
    for a in range(n):
        for k in range(m):
            u[k] = h0 * xi0[a, k]
        _dexpinv(u, xi1[a], w, m)
        for k in range(m):
            df[a, k] = w[k] - xi0[a, k]
            acc1[a, k] = acc1[a, k] - a0[a, k]
    if driven:
        for r in range(R):
            reference_velocity(law[10][r], t0 + h0, vd1[r])
            for k in range(m):
                u[k] = h0 * vd0[r, k]
            _dexpinv(u, vd1[r], w, m)
            for k in range(m):
                fd[r, k] = w[k] - vd0[r, k]
    h1 = math.inf
    for b in range(members):
        d1 = _member_rms(xi0, v, a0, vd0, driven, per, b, pos, rtol, atol, size, False)
        d2 = _member_rms(df, v, acc1, fd, driven, per, b, pos, rtol, atol, size, False) / h0
        worst = max(d1, d2)
        if worst > 1e-15:
            h1 = min(h1, (0.01 / max(worst, 1e-300)) ** (1.0 / (order + 1)))
    if not math.isfinite(h1):
        h1 = max(1e-6, h0 * 1e-3)
    return min(100 * h0, h1, max_step)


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
            _vector_field(t, g, v, gd, law, first_xi, first_acc)
            counts[3] += 1
            counts[5] = 1
        K[0] = first_xi
        L[0] = first_acc
        if driven:  # FusedRKMK.stages: the driven velocities at t, afresh
            for rd in range(KD.shape[1]):
                reference_velocity(law[10][rd], t, KD[0, rd])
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
            _vector_field(t, g, v, gd, law, first_xi, first_acc)
            counts[3] += 1
        h *= factor
    clock[0], clock[1] = t, h
    return written, status


#: what ``segments_run`` returns besides ``adaptive_run``'s: a segment whose field allows no starting step
NO_START = 5


@kernel
def segments_run(A, c, b, E, dop853, fsal, polynomial, dense_rows, A_extra, c_extra, control, clock, counts,
                 segment, bounds, slots, first_step, order, g, v, gd, driven, K, L, KD, first_xi, first_acc, laws,
                 outs, every, out_g, out_v, out_gd, out_n, out_t, out_counts):
    """``lcons.switching.switched_adaptive`` over a stretch of a switching graph's segments, compiled:
    segment ``k`` runs from ``bounds[k]`` to ``bounds[k + 1]`` on ``laws[slots[k]]`` (a tuple of law
    parameter tuples), restarting there as ``AdaptiveRKMK.iterate`` does -- the field afresh, a new
    starting step (``first_step`` if positive), no rejected step carried, a step count of its own --
    and each stretch of steps is ``adaptive_run``'s. ``segment = [k, starting]`` is where the stretch
    stands (updated in place); records go to ``out_*`` as ``adaptive_run`` writes them, with
    ``out_counts`` the run's counts at each. Returns ``(records written, status)``: REACHED at the
    stretch's end; FULL, BUDGET (``counts[7]`` attempted steps in all, for the caller's signals) and
    the failures as ``adaptive_run`` gives them, with the caller to call again after FULL or BUDGET;
    NO_START when a segment's field is too large for any step (``clock[0]`` says where)."""
    written = 0
    budget = counts[7]
    left = budget
    while segment[0] < slots.size:
        k = segment[0]
        law = laws[slots[k]]
        start, stop = bounds[k], bounds[k + 1]
        if segment[1] == 1:
            _vector_field(start, g, v, gd, law, first_xi, first_acc)
            counts[3] += 1
            if first_step > 0:
                h = first_step
            else:
                h = initial_step(start, g, v, gd, driven, law, first_xi, first_acc, control[0], control[1], control[5],
                                 order, counts[6])
                counts[3] += 1
            clock[0] = start
            if not h > 0:
                return written, NO_START
            clock[1] = h
            counts[0], counts[4], counts[5] = 0, 0, 1
            segment[1] = 0
        control[7], control[8], control[9] = stop, stop, 0.0  # the segment's end is its run's end, as iterate has it
        attempted = counts[1] + counts[2]
        counts[7] = left
        made, status = adaptive_run(A, c, b, E, dop853, fsal, polynomial, dense_rows, A_extra, c_extra, control, clock,
                                    counts, g, v, gd, driven, K, L, KD, first_xi, first_acc, law, outs, every,
                                    out_g[written:], out_v[written:], out_gd[written:], out_n[written:],
                                    out_t[written:], out_counts[written:])
        counts[7] = budget
        written += made
        left -= counts[1] + counts[2] - attempted
        if status != REACHED:
            return written, status
        segment[0] += 1
        segment[1] = 1
        if left <= 0 and segment[0] < slots.size:
            return written, BUDGET
    return written, REACHED

