"""Compiled (numba) kernels of the Riccati backward pass: one Riccati step, a box-constrained QP,
and the loop over time, for one problem or a batch of them.

Python call overhead, not flops, dominates these small dense problems (DESIGN.md "Speed"), so the
sequential loop over time runs in compiled code with explicit loops and preallocated work arrays (no
allocation inside the loop). The public, documented entry point is
:func:`gps_agents.lqr.backward_pass`; the kernels here take plain contiguous float64 arrays.

Notation: y = [x; u] (n = dX + dU), dynamics x' = F y + f, cost ½ yᵀ C y + cᵀ y, value
V(x) = ½ xᵀ Vxx x + Vxᵀ x. Status codes: -1 success, t >= 0 the step whose Q_uu was not positive
definite (or not finite).
"""

from __future__ import annotations

import numba as nb
import numpy as np

_BOX_MAX_ITER = 100
_BOX_MIN_GRAD = 1e-8
_BOX_MIN_REL_IMPROVE = 1e-8
_BOX_STEP_DECREASE = 0.6
_BOX_MIN_STEP = 1e-22
_BOX_ARMIJO = 0.1
_BLAS_MIN_DIM = 12


# ----------------------------------------------------------------------------- small dense helpers
@nb.njit(cache=True)
def cholesky_lower(A, L, n):
    """L Lᵀ = A[:n, :n] for symmetric A; False if A is not positive definite (or not finite)."""
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            if i == j:
                if not s > 0.0:  # also catches NaN
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@nb.njit(cache=True)
def cholesky_solve(L, B, n, m):
    """Overwrite B[:n, :m] with A⁻¹ B given the lower Cholesky factor L of A (n × n)."""
    for col in range(m):
        for i in range(n):
            s = B[i, col]
            for p in range(i):
                s -= L[i, p] * B[p, col]
            B[i, col] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = B[i, col]
            for p in range(i + 1, n):
                s -= L[p, i] * B[p, col]
            B[i, col] = s / L[i, i]


@nb.njit(cache=True)
def _quadratic(H, g, x):
    n = g.shape[0]
    v = 0.0
    for i in range(n):
        s = 0.5 * H[i, i] * x[i]
        for j in range(i):
            s += H[i, j] * x[j]
        v += x[i] * (s + g[i])
    return v


# ----------------------------------------------------------------------------- box QP
@nb.njit(cache=True)
def box_qp(H, g, lower, upper, x, free, work):
    """Projected-Newton solve of min ½ xᵀHx + gᵀx s.t. lower <= x <= upper (Tassa et al. 2014, boxQP).

    ``x`` holds the warm start on entry and the minimiser on exit; ``free`` receives the unclamped set.
    ``work`` is an ``(n, 3n + 4)`` scratch array.
    :return: False if the free block of H was not positive definite.
    """
    n = g.shape[0]
    Hf = work[:, :n]
    Lf = work[:, n:2 * n]
    rhs = work[:, 2 * n:2 * n + 1]
    grad = work[:, 2 * n + 1]
    search = work[:, 2 * n + 2]
    cand = work[:, 2 * n + 3]
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        x[i] = min(max(x[i], lower[i]), upper[i])
    value = _quadratic(H, g, x)
    for _ in range(_BOX_MAX_ITER):
        for i in range(n):
            s = g[i]
            for j in range(n):
                s += H[i, j] * x[j]
            grad[i] = s
        nf = 0
        for i in range(n):
            clamped = (x[i] <= lower[i] and grad[i] > 0.0) or (x[i] >= upper[i] and grad[i] < 0.0)
            free[i] = not clamped
            if free[i]:
                idx[nf] = i
                nf += 1
        if nf == 0:
            return True
        gnorm = 0.0
        for a in range(nf):
            gnorm += grad[idx[a]] ** 2
        for a in range(nf):
            for b in range(nf):
                Hf[a, b] = H[idx[a], idx[b]]
        if not cholesky_lower(Hf, Lf, nf):
            return False
        if np.sqrt(gnorm) < _BOX_MIN_GRAD:
            return True
        # Newton step on the free set, holding the clamped coordinates where they are.
        for a in range(nf):
            s = g[idx[a]]
            for j in range(n):
                if not free[j]:
                    s += H[idx[a], j] * x[j]
            rhs[a, 0] = s
        cholesky_solve(Lf, rhs, nf, 1)
        for i in range(n):
            search[i] = 0.0
        for a in range(nf):
            search[idx[a]] = -rhs[a, 0] - x[idx[a]]
        slope = 0.0
        for i in range(n):
            slope += search[i] * grad[i]
        if slope >= 0.0:
            return True
        step = 1.0
        while True:  # projected Armijo line search
            for i in range(n):
                cand[i] = min(max(x[i] + step * search[i], lower[i]), upper[i])
            new_value = _quadratic(H, g, cand)
            if (new_value - value) / (step * slope) >= _BOX_ARMIJO:
                break
            step *= _BOX_STEP_DECREASE
            if step < _BOX_MIN_STEP:
                return True
        converged = abs(value - new_value) <= _BOX_MIN_REL_IMPROVE * abs(value)
        for i in range(n):
            x[i] = cand[i]
        value = new_value
        if converged:
            return True
    return True


# ----------------------------------------------------------------------------- one Riccati step
@nb.njit(cache=True)
def make_workspace(dX, dU):
    """Scratch arrays for :func:`riccati_step` (allocated once per problem)."""
    n = dX + dU
    return (np.empty((dX, n)), np.empty((n, n)), np.empty(n), np.empty(dX), np.empty((dU, dU)),
            np.empty((dU, dX + 1)), np.empty((dU, dX)), np.empty(dU), np.empty((dU, 3 * dU + 4)),
            np.empty(dU, dtype=np.bool_))


@nb.njit(cache=True)
def value_update(Qyy, Qy, K, k, Vxx, Vx, m, M):
    """V at t for any (K, k), with the unregularised Q (both backward passes use it):
    Vxx = Qxx + Kᵀ(Quu K + Qux) + Quxᵀ K,
    Vx = Qx + Kᵀ(Quu k + Qu) + Quxᵀ k. :return: (kᵀQ_u, ½ kᵀQ_uu k)."""
    dX = Vxx.shape[0]
    dU = k.shape[0]
    d1 = 0.0
    d2 = 0.0
    for i in range(dU):
        s = Qy[dX + i]
        for p in range(dU):
            s += Qyy[dX + i, dX + p] * k[p]
        m[i] = s
        d1 += k[i] * Qy[dX + i]
        d2 += 0.5 * k[i] * (s - Qy[dX + i])
        for j in range(dX):
            s = Qyy[dX + i, j]
            for p in range(dU):
                s += Qyy[dX + i, dX + p] * K[p, j]
            M[i, j] = s
    for i in range(dX):
        for j in range(i, dX):
            s = Qyy[i, j]
            for p in range(dU):
                s += K[p, i] * M[p, j] + Qyy[dX + p, i] * K[p, j]
            Vxx[i, j] = s
        s = Qy[i]
        for p in range(dU):
            s += K[p, i] * m[p] + Qyy[dX + p, i] * k[p]
        Vx[i] = s
    for i in range(dX):
        for j in range(i):
            Vxx[i, j] = Vxx[j, i]
    return d1, d2


@nb.njit(cache=True)
def riccati_step(Vxx, Vx, F, f, C, c, reg, H, use_hessian, noise_u, u_nom, lower, upper, use_box, K, k, Quu_out,
                 ws):
    """One step of the backward pass at time t.

    Q_yy = C + Fᵀ Vxx' F (+ Σ_i Vx'_i H_i for DDP), Q_y = c + Fᵀ (Vx' + Vxx' f). Multiplicative
    control noise (iLQG, Todorov & Li 2005) x' += F_u diag(u) ε with ε_j ~ N(0, noise_u_j) adds
    E[½ δx'ᵀ Vxx' δx'] = ½ Σ_j noise_u_j G_jj u_j² (G = F_uᵀ Vxx' F_u) with u = u_nom + δu.
    The gains minimise Q over u with Q_uu + reg·I (box-constrained when ``use_box``; ``k`` holds the
    warm start on entry). Overwrites Vxx, Vx with the value at t and writes K, k and Quu_out (the
    regularised Q_uu: the controller's precision).

    :return: (ok, kᵀQ_u, ½ kᵀQ_uu k).
    """
    VF, Qyy, Qy, tmp, L, rhs, M, m, box_work, free = ws
    dX = Vxx.shape[0]
    n = C.shape[0]
    dU = n - dX
    # Q function.
    if n >= _BLAS_MIN_DIM:  # BLAS wins once the matrices are big enough to amortise its call
        np.dot(Vxx, F, VF)
        np.dot(F.T, VF, Qyy)
        for i in range(n):
            for j in range(n):
                Qyy[i, j] += C[i, j]
    else:
        for i in range(dX):
            for j in range(n):
                VF[i, j] = 0.0
            for p in range(dX):
                a = Vxx[i, p]
                for j in range(n):
                    VF[i, j] += a * F[p, j]
        for i in range(n):
            for j in range(n):
                Qyy[i, j] = C[i, j]
        for p in range(dX):
            for i in range(n):
                a = F[p, i]
                for j in range(n):
                    Qyy[i, j] += a * VF[p, j]
    if use_hessian:
        for p in range(dX):
            for i in range(n):
                for j in range(n):
                    Qyy[i, j] += Vx[p] * H[p, i, j]
    for i in range(dX):
        s = Vx[i]
        for p in range(dX):
            s += Vxx[i, p] * f[p]
        tmp[i] = s
    for i in range(n):
        s = c[i]
        for p in range(dX):
            s += F[p, i] * tmp[p]
        Qy[i] = s
    for j in range(noise_u.shape[0]):
        if noise_u[j] > 0.0:
            g = 0.0
            for p in range(dX):
                g += F[p, dX + j] * VF[p, dX + j]
            g *= noise_u[j]
            Qyy[dX + j, dX + j] += g
            Qy[dX + j] += g * u_nom[j]
    for i in range(n):
        for j in range(i):
            s = 0.5 * (Qyy[i, j] + Qyy[j, i])
            Qyy[i, j] = s
            Qyy[j, i] = s
    # Gains from the regularised Q_uu.
    for i in range(dU):
        for j in range(dU):
            Quu_out[i, j] = Qyy[dX + i, dX + j]
        Quu_out[i, i] += reg
        m[i] = k[i]  # box-QP warm start
    if not cholesky_lower(Quu_out, L, dU):
        return False, 0.0, 0.0
    for i in range(dU):
        for j in range(dX):
            rhs[i, j] = Qyy[dX + i, j]
        rhs[i, dX] = Qy[dX + i]
    for i in range(dU):
        for j in range(dX + 1):
            if not np.isfinite(rhs[i, j]):
                return False, 0.0, 0.0
    cholesky_solve(L, rhs, dU, dX + 1)
    inside = True
    for i in range(dU):
        k[i] = -rhs[i, dX]
        for j in range(dX):
            K[i, j] = -rhs[i, j]
        inside = inside and lower[i] <= k[i] <= upper[i]
    if use_box and not inside:
        for i in range(dU):
            k[i] = m[i]
        if not box_qp(Quu_out, Qy[dX:], lower, upper, k, free, box_work):
            return False, 0.0, 0.0
        nf = 0
        for i in range(dU):
            if free[i]:
                for j in range(dX):
                    rhs[nf, j] = Qyy[dX + i, j]
                nf += 1
        Hf = box_work[:, :dU]
        a = 0
        for i in range(dU):  # the free block of Q_uu
            if free[i]:
                b = 0
                for j in range(dU):
                    if free[j]:
                        Hf[a, b] = Quu_out[i, j]
                        b += 1
                a += 1
        cholesky_lower(Hf, L, nf)  # a principal block of a PD matrix is PD
        cholesky_solve(L, rhs, nf, dX)
        a = 0
        for i in range(dU):
            for j in range(dX):
                K[i, j] = -rhs[a, j] if free[i] else 0.0
            if free[i]:
                a += 1
    # the value update in the form that holds for any (K, k), e.g. clamped or regularised gains
    d1, d2 = value_update(Qyy, Qy, K, k, Vxx, Vx, m, M)
    return True, d1, d2


# ----------------------------------------------------------------------------- loops over time
@nb.njit(cache=True)
def backward_loop(F, f, C, c, reg, H, use_hessian, noise_u, u_nom, lower, upper, use_box, K, k, Quu, Vxx, Vx, dV):
    """The backward pass of one problem, t = T-1 … 0, with V_T = 0 (terminal cost sits on t = T-1).

    ``k`` on entry is the warm start of the box QP. :return: -1, or the failing step.
    """
    T, dX, n = F.shape
    ws = make_workspace(dX, n - dX)
    Vxx_t = np.zeros((dX, dX))
    Vx_t = np.zeros(dX)
    dV[0] = 0.0
    dV[1] = 0.0
    for t in range(T - 1, -1, -1):
        ok, d1, d2 = riccati_step(
            Vxx_t, Vx_t, F[t], f[t], C[t], c[t], reg, H[t], use_hessian, noise_u, u_nom[t], lower[t], upper[t],
            use_box, K[t], k[t], Quu[t], ws,
        )
        if not ok:
            return t
        dV[0] += d1
        dV[1] += d2
        Vxx[t] = Vxx_t
        Vx[t] = Vx_t
    return -1


@nb.njit(cache=True)
def backward_batch(F, f, C, c, reg, H, use_hessian, noise_u, u_nom, lower, upper, use_box, K, k, Quu, Vxx, Vx, dV,
                   status):
    """:func:`backward_loop` over a leading batch axis (conditions), in one call.

    Serial: a numba thread pool (prange) costs milliseconds per call to wake on a busy 2-core machine, more
    than a few passes at these sizes, and contends with BLAS threads; :func:`backward_batch_parallel` is the
    choice for batches of several problems.
    """
    for b in range(F.shape[0]):
        status[b] = backward_loop(
            F[b], f[b], C[b], c[b], reg[b], H[b], use_hessian, noise_u, u_nom[b], lower[b], upper[b], use_box,
            K[b], k[b], Quu[b], Vxx[b], Vx[b], dV[b],
        )


@nb.njit(cache=True, parallel=True)
def backward_batch_parallel(F, f, C, c, reg, H, use_hessian, noise_u, u_nom, lower, upper, use_box, K, k, Quu, Vxx, Vx,
                            dV, status):
    """:func:`backward_batch` with the problems spread over numba's threads (each has its own workspace), for
    batches large enough that the pool's wake-up is small beside the work."""
    for b in nb.prange(F.shape[0]):
        status[b] = backward_loop(
            F[b], f[b], C[b], c[b], reg[b], H[b], use_hessian, noise_u, u_nom[b], lower[b], upper[b], use_box,
            K[b], k[b], Quu[b], Vxx[b], Vx[b], dV[b],
        )
