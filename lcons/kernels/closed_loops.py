"""The three closed loops on SO(3), compiled: body accelerations of every agent from one state.

Each loop is the numpy law of ``lcons.objectives`` (position.py, velocity.py, tracking.py)
written agent by agent over the receiver-sorted edge list, so one pass over an agent's edges
builds every per-edge sum the law needs. The parameters arrive as one tuple built by
``lcons.kernels.law.CompiledLaw`` (its docstring lists the fields).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import inline_kernel, kernel
from .so3_ops import act, act_inverse, trace_grad_add, trace_hessvec_add, transpose_times


@inline_kernel
def reference_velocity(ref, t, out):
    """``v_r(t) = c + A sin(omega t + phase)`` per component (a constant has ``A = 0``)."""
    for k in range(3):
        out[k] = ref[0, k] + ref[1, k] * math.sin(ref[2, k] * t + ref[3, k])


@inline_kernel
def reference_acceleration(ref, t, out):
    """``v_r'(t) = A omega cos(omega t + phase)``."""
    for k in range(3):
        out[k] = ref[1, k] * ref[2, k] * math.cos(ref[2, k] * t + ref[3, k])


@inline_kernel
def _apply3(M, x, out):
    for r in range(3):
        out[r] = M[r, 0] * x[0] + M[r, 1] * x[1] + M[r, 2] * x[2]


@kernel
def position_consensus(g, v, law, acc):
    """Objective I: ``v_i' = -(1/alpha_i) I^{-1} (Kp sum_j a_ij grad_ij + R_diss v_i)``."""
    _, Kp, P, R_diss, Iinv, alpha, _, offsets, sender = law[:9]
    n = g.shape[0]
    rel = np.empty((3, 3))
    grad = np.empty(3)
    force = np.empty(3)
    damp = np.empty(3)
    for i in range(n):
        grad[:] = 0.0
        for e in range(offsets[i], offsets[i + 1]):
            transpose_times(g[sender[e]], g[i], rel)  # g_ij = g_j^{-1} g_i
            trace_grad_add(P, rel, grad)
        _apply3(R_diss, v[i], damp)
        for k in range(3):
            force[k] = Kp * grad[k] + damp[k]
        _apply3(Iinv[i], force, damp)
        for k in range(3):
            acc[i, k] = -damp[k] / alpha[i]


@kernel
def sigma_rhs(t, g, v, gd, law, b):
    """``b_i`` of the sigma-based loops (II, III), SPEC section 2; node ``n`` is the reference."""
    _, Kp, P, R_diss, Iinv, alpha, _, offsets, sender, _, ref = law[:11]
    n = g.shape[0]
    v_ref = np.empty(3)
    reference_velocity(ref, t, v_ref)
    rel = np.empty((3, 3))
    grad, wsum, moved_sum, hess = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    moved, w, tmp, sigma, tmp2 = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(n):
        grad[:] = 0.0
        wsum[:] = 0.0
        moved_sum[:] = 0.0
        hess[:] = 0.0
        for e in range(offsets[i], offsets[i + 1]):
            j = sender[e]
            gj = gd if j == n else g[j]
            vj = v_ref if j == n else v[j]
            transpose_times(gj, g[i], rel)  # g_ij = g_j^{-1} g_i
            trace_grad_add(P, rel, grad)
            act_inverse(rel, vj, moved)  # Ad(g_i^{-1} g_j) v_j = g_ij^T v_j
            for k in range(3):
                w[k] = v[i, k] - moved[k]
                wsum[k] += w[k]
                moved_sum[k] += moved[k]
            trace_hessvec_add(P, rel, w, hess)
        # sigma_i = sum w_ij + Kp I^{-1} sum grad_ij
        _apply3(Iinv[i], grad, tmp)
        for k in range(3):
            sigma[k] = wsum[k] + Kp * tmp[k]
        # target_i = -(1/alpha_i) I^{-1} (Kp sum grad_ij + R_diss sigma_i)
        _apply3(R_diss, sigma, tmp)
        for k in range(3):
            tmp[k] = Kp * grad[k] + tmp[k]
        _apply3(Iinv[i], tmp, tmp2)
        _apply3(Iinv[i], hess, tmp)
        vi = v[i]
        # b_i = target_i - v_i x sum Ad(.) v_j - Kp I^{-1} sum hessvec(g_ij, w_ij)
        b[i, 0] = -tmp2[0] / alpha[i] - (vi[1] * moved_sum[2] - vi[2] * moved_sum[1]) - Kp * tmp[0]
        b[i, 1] = -tmp2[1] / alpha[i] - (vi[2] * moved_sum[0] - vi[0] * moved_sum[2]) - Kp * tmp[1]
        b[i, 2] = -tmp2[2] / alpha[i] - (vi[0] * moved_sum[1] - vi[1] * moved_sum[0]) - Kp * tmp[2]


@kernel
def _center(x, labels, inv_size, sums):
    """``x`` minus its mean over each connected component (in place)."""
    sums[:] = 0.0
    for a in range(x.shape[0]):
        for k in range(3):
            sums[labels[a], k] += x[a, k]
    for a in range(x.shape[0]):
        for k in range(3):
            x[a, k] -= sums[labels[a], k] * inv_size[labels[a]]


@kernel
def laplacian_pinv(x, law, y):
    """``y = L^+ x`` from the grounded Laplacian's sparse LU (``lcons.objectives.laplacian``).

    ``Pr A Pc = L U`` with unit-diagonal ``L``; diagonals are held apart from the CSC arrays.
    """
    labels, inv_size, keep, Lp, Li, Lx, Ld, Up, Ui, Ux, Ud, perm_r, perm_c = law[11:24]
    sums = np.empty((inv_size.size, 3))
    _center(x, labels, inv_size, sums)
    nk = keep.size
    z = np.empty((nk, 3))
    for p in range(nk):
        for k in range(3):
            z[perm_r[p], k] = x[keep[p], k]
    for j in range(nk):  # forward: L z = Pr x
        for k in range(3):
            z[j, k] /= Ld[j]
        for q in range(Lp[j], Lp[j + 1]):
            for k in range(3):
                z[Li[q], k] -= Lx[q] * z[j, k]
    for j in range(nk - 1, -1, -1):  # backward: U z = .
        for k in range(3):
            z[j, k] /= Ud[j]
        for q in range(Up[j], Up[j + 1]):
            for k in range(3):
                z[Ui[q], k] -= Ux[q] * z[j, k]
    y[:] = 0.0
    for p in range(nk):
        for k in range(3):
            y[keep[p], k] = z[perm_c[p], k]
    _center(y, labels, inv_size, sums)


@kernel
def velocity_consensus(t, g, v, law, acc):
    """Objective II: spatial accelerations ``y = L^+ D b``, ``v_i' = g_i^{-1} y_i`` (errata 3)."""
    n = g.shape[0]
    b = np.empty((n, 3))
    sigma_rhs(t, g, v, g[0], law, b)  # no reference node: g[0] is never read
    x = np.empty((n, 3))
    for i in range(n):
        act(g[i], b[i], x[i])
    y = np.empty((n, 3))
    laplacian_pinv(x, law, y)
    for i in range(n):
        act_inverse(g[i], y[i], acc[i])


@kernel
def reference_tracking(t, g, v, gd, law, acc):
    """Objective III: ``v_i' = (b_i + sum_j a_ij Ad(g_i^{-1} g_j) v_j') / delta_i`` in solve order."""
    degree, offsets, sender, order, ref = law[6], law[7], law[8], law[9], law[10]
    n = g.shape[0]
    b = np.empty((n, 3))
    sigma_rhs(t, g, v, gd, law, b)
    a_ref = np.empty(3)
    reference_acceleration(ref, t, a_ref)
    tmp, moved = np.empty(3), np.empty(3)
    for q in range(n):
        i = order[q]  # every sender of i is solved before i (generations from the reference)
        for k in range(3):
            acc[i, k] = b[i, k]
        for e in range(offsets[i], offsets[i + 1]):
            j = sender[e]
            gj = gd if j == n else g[j]
            act(gj, a_ref if j == n else acc[j], tmp)
            act_inverse(g[i], tmp, moved)
            for k in range(3):
                acc[i, k] += moved[k]
        for k in range(3):
            acc[i, k] /= degree[i]


@kernel
def acceleration(t, g, v, gd, law, acc):
    """Body accelerations ``acc (n, 3)`` of the law's objective (``law[0]``)."""
    objective = law[0]
    if objective == 1:
        position_consensus(g, v, law, acc)
    elif objective == 2:
        velocity_consensus(t, g, v, law, acc)
    else:
        reference_tracking(t, g, v, gd, law, acc)
