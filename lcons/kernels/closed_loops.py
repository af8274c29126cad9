"""The closed loops on SO(3) and SE(3), compiled: body accelerations of every agent from one state.

Each loop is the numpy law of ``lcons.objectives`` (position.py, velocity.py, tracking.py, and the
edge-potential baselines of gradient.py)
written agent by agent over the receiver-sorted edge list, so one pass over an agent's edges
builds every per-edge sum the law needs. ``m`` is the algebra's dimension, 3 (SO(3)) or 6 (SE(3)),
read from the length of the law's dimension marker, so numba compiles each group's loops with
``m`` a constant; each group operation is called as ``so3_ops.f`` or ``se3_ops.f`` under a branch
on ``m`` at the call site, which the compiler removes (through a dispatching wrapper function,
inlined, the loops ran 2-3x slower: measured). The parameters arrive as one tuple built by
``lcons.kernels.law.CompiledLaw`` (its docstring lists the fields).
"""

from __future__ import annotations

import math

import numpy as np

from . import se3_ops, so3_ops
from .jit import inline_kernel, kernel

#: scratch vectors (rows of ``m``) an inlined agent-level loop takes from its caller: allocated once a
#: call of the stages, not once a block and stage (~20 ns each). sigma_rhs and gradient_law keep their
#: own: the compiler then knows it aliases no argument (given the caller's, objective II's step was
#: 10 % slower and the chordal baseline's 16 %, measured)
SCRATCH_ROWS = 3


@inline_kernel
def reference_velocity(ref, t, out):
    """``v_r(t) = c + A sin(omega t + phase)`` per component (a constant has ``A = 0``)."""
    for k in range(ref.shape[1]):
        out[k] = ref[0, k] + ref[1, k] * math.sin(ref[2, k] * t + ref[3, k])


@inline_kernel
def reference_velocities(ref, t, out):
    """Every reference node's velocity at ``t`` (``ref``: the law's ``law[10]``), ``out (R, m)``: what
    :func:`sigma_rhs` reads. It takes the array, not the law's tuple: an inlined function's copy of the
    tuple takes a reference on each of its arrays (docs/decisions.md)."""
    for r in range(ref.shape[0]):
        reference_velocity(ref[r], t, out[r])


@inline_kernel
def laplacian_rows(inv_size, keep):
    """The scratch rows :func:`laplacian_pinv` takes (``law[12]``, ``law[13]``): a sum per component
    and the grounded solve's."""
    return inv_size.size + keep.size


@inline_kernel
def reference_acceleration(ref, t, out):
    """``v_r'(t) = A omega cos(omega t + phase)``."""
    for k in range(ref.shape[1]):
        out[k] = ref[1, k] * ref[2, k] * math.cos(ref[2, k] * t + ref[3, k])


@inline_kernel
def _apply(m, M, x, out):
    """``out = M x`` for an ``m x m`` matrix (inertia, dissipation)."""
    for r in range(m):
        s = 0.0
        for c in range(m):
            s += M[r, c] * x[c]
        out[r] = s


@inline_kernel  # into the stage loop: 2.8-3.1 -> 2.45 us a step of obj1 (RK4), compile time the same
def position_consensus(g, v, law, acc, lo, hi, rel, work):
    """Objective I: ``v_i' = -(1/alpha_i) I^{-1} (Kp sum_j a_ij grad_ij + R_diss v_i)``, agents ``lo .. hi - 1``
    (``rel (d, d)``, ``work (SCRATCH_ROWS, m)``: the caller's scratch)."""
    _, Kp, P, R_diss, Iinv, alpha, _, offsets, sender = law[:9]
    k_pos = law[24]
    m = law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    grad, force, damp = work[0], work[1], work[2]
    for i in range(lo, hi):
        grad[:] = 0.0
        for e in range(offsets[i], offsets[i + 1]):
            if m == 3:  # g_ij = g_j^{-1} g_i and its gradient
                so3_ops.transpose_times(g[sender[e]], g[i], rel)
                so3_ops.trace_grad_add(P[e], rel, grad)
            else:
                se3_ops.between(g[sender[e]], g[i], rel)
                se3_ops.pose_grad_add(P[e], k_pos[e], rel, grad)
        _apply(m, R_diss[i], v[i], damp)
        for k in range(m):
            force[k] = Kp[i] * grad[k] + damp[k]
        _apply(m, Iinv[i], force, damp)
        for k in range(m):
            acc[i, k] = -damp[k] / alpha[i]


@kernel
def gradient_law(g, v, law, acc, lo, hi):
    """The edge-potential baselines (lcons.objectives.gradient), applied through the plant:
    ``v_i' = I^{-1} (ad*_v (I v) - Kp sum_j a_ij grad_ij - R_diss d_i)``, ``d_i = v_i`` at rest
    (loop 4) or ``sum_j a_ij w_ij`` (relative damping, loop 5); ``grad`` of the group's own error
    function (chordal, potential 0) or, on SO(3), the geodesic (1, reshaped past ``rho``) or the
    memoryless quaternion potential (2). Agents ``lo .. hi - 1``."""
    loop, Kp, P, R_diss, Iinv, _, _, offsets, sender = law[:9]
    k_pos, inertia, potential, rho, radius = law[24], law[26], law[27], law[28], law[29]
    relative = loop == 5
    m = law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    rel = np.empty_like(g[0])  # its own scratch, as sigma_rhs's
    work = np.empty((7, m))
    grad, d, moved = work[0], work[1], work[2]
    damp, momentum, gyro, force = work[3], work[4], work[5], work[6]
    for i in range(lo, hi):
        grad[:] = 0.0
        if relative:
            d[:] = 0.0
        else:
            d[:] = v[i]
        for e in range(offsets[i], offsets[i + 1]):
            j = sender[e]
            if m == 3:
                so3_ops.transpose_times(g[j], g[i], rel)
                if potential == 1:
                    so3_ops.geodesic_grad_add(rel, rho, radius, grad)
                elif potential == 2:
                    so3_ops.quaternion_grad_add(rel, grad)
                else:
                    so3_ops.trace_grad_add(P[e], rel, grad)
                if relative:
                    so3_ops.act_inverse(rel, v[j], moved)
            else:
                se3_ops.between(g[j], g[i], rel)
                se3_ops.pose_grad_add(P[e], k_pos[e], rel, grad)
                if relative:
                    se3_ops.act_inverse(rel, v[j], moved)
            if relative:
                for k in range(m):
                    d[k] += v[i, k] - moved[k]
        _apply(m, R_diss[i], d, damp)
        _apply(m, inertia[i], v[i], momentum)
        if m == 3:
            so3_ops.coadjoint(v[i], momentum, gyro)
        else:
            se3_ops.coadjoint(v[i], momentum, gyro)
        for k in range(m):
            force[k] = gyro[k] - Kp[i] * grad[k] - damp[k]
        _apply(m, Iinv[i], force, acc[i])


@kernel
def sigma_rhs(g, v, gd, v_ref, law, b, lo, hi):
    """``b_i`` of the sigma-based loops (II, III), docs/design.md#sigma-loops, for agents ``lo .. hi - 1``;
    nodes ``n ..`` are the references (``gd (R, d, d)``: one, or a union's members' own; ``v_ref (R, m)``
    their velocities now, :func:`reference_velocities`)."""
    _, Kp, P, R_diss, Iinv, alpha, _, offsets, sender = law[:9]
    k_pos = law[24]
    n, m = v.shape[0], law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    # its own scratch, not the caller's: the compiler then knows it aliases no argument (passed in, the
    # scratch made objective II's step 10 % slower, measured)
    rel = np.empty_like(g[0])
    work = np.empty((10, m))
    grad, wsum, moved_sum, hess = work[0], work[1], work[2], work[3]
    moved, w, tmp, sigma, tmp2, gyro = work[4], work[5], work[6], work[7], work[8], work[9]
    for i in range(lo, hi):
        grad[:] = 0.0
        wsum[:] = 0.0
        moved_sum[:] = 0.0
        hess[:] = 0.0
        for e in range(offsets[i], offsets[i + 1]):
            j = sender[e]
            gj = gd[j - n] if j >= n else g[j]
            vj = v_ref[j - n] if j >= n else v[j]
            if m == 3:  # g_ij = g_j^{-1} g_i, its gradient, Ad(g_i^{-1} g_j) v_j = Ad(g_ij^{-1}) v_j
                so3_ops.transpose_times(gj, g[i], rel)
                so3_ops.trace_grad_add(P[e], rel, grad)
                so3_ops.act_inverse(rel, vj, moved)
            else:
                se3_ops.between(gj, g[i], rel)
                se3_ops.pose_grad_add(P[e], k_pos[e], rel, grad)
                se3_ops.act_inverse(rel, vj, moved)
            for k in range(m):
                w[k] = v[i, k] - moved[k]
                wsum[k] += w[k]
                moved_sum[k] += moved[k]
            if m == 3:
                so3_ops.trace_hessvec_add(P[e], rel, w, hess)
            else:
                se3_ops.pose_hessvec_add(P[e], k_pos[e], rel, w, hess)
        # sigma_i = sum w_ij + Kp I^{-1} sum grad_ij
        _apply(m, Iinv[i], grad, tmp)
        for k in range(m):
            sigma[k] = wsum[k] + Kp[i] * tmp[k]
        # target_i = -(1/alpha_i) I^{-1} (Kp sum grad_ij + R_diss sigma_i)
        _apply(m, R_diss[i], sigma, tmp)
        for k in range(m):
            tmp[k] = Kp[i] * grad[k] + tmp[k]
        _apply(m, Iinv[i], tmp, tmp2)
        _apply(m, Iinv[i], hess, tmp)
        # b_i = target_i - ad(v_i) sum Ad(.) v_j - Kp I^{-1} sum hessvec(g_ij, w_ij)
        if m == 3:
            so3_ops.bracket(v[i], moved_sum, gyro)
        else:
            se3_ops.bracket(v[i], moved_sum, gyro)
        for k in range(m):
            b[i, k] = -tmp2[k] / alpha[i] - gyro[k] - Kp[i] * tmp[k]


@inline_kernel
def _center(m, x, labels, inv_size, sums):
    """``x`` minus its mean over each connected component (in place)."""
    sums[:] = 0.0
    for a in range(x.shape[0]):
        for k in range(m):
            sums[labels[a], k] += x[a, k]
    for a in range(x.shape[0]):
        for k in range(m):
            x[a, k] -= sums[labels[a], k] * inv_size[labels[a]]


@inline_kernel  # a call copied the law's arrays' reference counts: ~8 % of a V.1 step
def laplacian_pinv(x, law, y, work):
    """``y = L^+ x`` from the grounded Laplacian's sparse LU (``lcons.objectives.laplacian``).

    ``Pr A Pc = L U`` with unit-diagonal ``L``; diagonals are held apart from the CSC arrays.
    ``work``: the caller's scratch, :func:`laplacian_rows` rows.
    """
    labels, inv_size, keep, Lp, Li, Lx, Ld, Up, Ui, Ux, Ud, perm_r, perm_c = law[11:24]
    m = law[25].ndim
    nk = keep.size
    sums, z = work[:inv_size.size], work[inv_size.size:inv_size.size + nk]
    _center(m, x, labels, inv_size, sums)
    for p in range(nk):
        for k in range(m):
            z[perm_r[p], k] = x[keep[p], k]
    for j in range(nk):  # forward: L z = Pr x
        for k in range(m):
            z[j, k] /= Ld[j]
        for q in range(Lp[j], Lp[j + 1]):
            for k in range(m):
                z[Li[q], k] -= Lx[q] * z[j, k]
    for j in range(nk - 1, -1, -1):  # backward: U z = .
        for k in range(m):
            z[j, k] /= Ud[j]
        for q in range(Up[j], Up[j + 1]):
            for k in range(m):
                z[Ui[q], k] -= Ux[q] * z[j, k]
    y[:] = 0.0
    for p in range(nk):
        for k in range(m):
            y[keep[p], k] = z[perm_c[p], k]
    _center(m, y, labels, inv_size, sums)


@inline_kernel
def spatial_targets(g, b, x, dim, lo, hi):
    """Objective II, agents ``lo .. hi - 1``: the spatial ``x_i = Ad(g_i) b_i`` of ``sigma_rhs``'s ``b_i``."""
    m = dim.ndim  # m: a compile-time constant (the law's dimension marker, see law.CompiledLaw)
    for i in range(lo, hi):
        if m == 3:
            so3_ops.act(g[i], b[i], x[i])
        else:
            se3_ops.act(g[i], b[i], x[i])


@inline_kernel
def body_accelerations(g, y, acc, dim, lo, hi):
    """Objective II, agents ``lo .. hi - 1``: ``v_i' = Ad(g_i^{-1}) y_i``."""
    m = dim.ndim  # m: a compile-time constant
    for i in range(lo, hi):
        if m == 3:
            so3_ops.act_inverse(g[i], y[i], acc[i])
        else:
            se3_ops.act_inverse(g[i], y[i], acc[i])


@kernel
def velocity_consensus(t, g, v, law, acc):
    """Objective II: spatial accelerations ``y = L^+ D b``, ``v_i' = Ad(g_i^{-1}) y_i`` (errata 3)."""
    n, m = v.shape[0], law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    work = np.empty((3 * n + laplacian_rows(law[12], law[13]), m))
    b, x, y = work[:n], work[n:2 * n], work[2 * n:3 * n]
    no_ref = work[:0]  # no reference node: the driven elements (here g) are never read
    sigma_rhs(g, v, g, no_ref, law, b, 0, n)
    spatial_targets(g, b, x, law[25], 0, n)
    laplacian_pinv(x, law, y, work[3 * n:])
    body_accelerations(g, y, acc, law[25], 0, n)


@kernel
def tracking_solve(t, g, gd, law, b, acc, a_ref, work):
    """Objective III from the ``b_i``: ``v_i' = (b_i + sum_j a_ij Ad(g_i^{-1} g_j) v_j') / delta_i`` in
    solve order (each agent after its parents: sequential). ``a_ref (R, m)``, ``work``: the caller's scratch."""
    degree, offsets, sender, order, ref = law[6], law[7], law[8], law[9], law[10]
    n, m = b.shape[0], law[25].ndim  # m: a compile-time constant (see law.CompiledLaw)
    for r in range(ref.shape[0]):
        reference_acceleration(ref[r], t, a_ref[r])
    tmp, moved = work[0], work[1]
    for q in range(n):
        i = order[q]  # every sender of i is solved before i (generations from the reference)
        for k in range(m):
            acc[i, k] = b[i, k]
        for e in range(offsets[i], offsets[i + 1]):
            j = sender[e]
            gj = gd[j - n] if j >= n else g[j]
            aj = a_ref[j - n] if j >= n else acc[j]
            if m == 3:
                so3_ops.act(gj, aj, tmp)
                so3_ops.act_inverse(g[i], tmp, moved)
            else:
                se3_ops.act(gj, aj, tmp)
                se3_ops.act_inverse(g[i], tmp, moved)
            for k in range(m):
                acc[i, k] += moved[k]
        for k in range(m):  # no incoming link (a switching graph's segment): b_i = 0, v_i' = 0
            acc[i, k] /= max(degree[i], 1.0)


@kernel
def reference_tracking(t, g, v, gd, law, acc):
    """Objective III: ``b_i`` per agent, then :func:`tracking_solve`."""
    n, m, R = v.shape[0], law[25].ndim, law[10].shape[0]  # m: a compile-time constant (see law.CompiledLaw)
    work = np.empty((n + 2 * R + SCRATCH_ROWS, m))
    b, v_ref, a_ref, scratch = work[:n], work[n:n + R], work[n + R:n + 2 * R], work[n + 2 * R:]
    reference_velocities(law[10], t, v_ref)
    sigma_rhs(g, v, gd, v_ref, law, b, 0, n)
    tracking_solve(t, g, gd, law, b, acc, a_ref, scratch)


@kernel
def acceleration(t, g, v, gd, law, acc):
    """Body accelerations ``acc (n, m)`` of the law's loop (``law[0]``: 1-3 the paper's objectives,
    4-5 the baselines' at rest and relative damping)."""
    loop = law[0]
    n = v.shape[0]
    if loop == 1:
        position_consensus(g, v, law, acc, 0, n, np.empty_like(g[0]), np.empty((SCRATCH_ROWS, law[25].ndim)))
    elif loop == 2:
        velocity_consensus(t, g, v, law, acc)
    elif loop == 3:
        reference_tracking(t, g, v, gd, law, acc)
    else:
        gradient_law(g, v, law, acc, 0, n)
