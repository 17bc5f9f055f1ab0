"""Compiled (numba) kernels of the Riccati backward pass: the Q-function, one Riccati step and the loop over
time, for one problem or a batch of them (the gains and the box-constrained QP are in :mod:`gps_agents.box_qp`).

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

from gps_agents.box_qp import box_gains

_BLAS_MIN_DIM = 12


@nb.njit(cache=True, nogil=True)
def make_workspace(dX, dU):
    """Scratch arrays for :func:`riccati_step` (allocated once per problem)."""
    n = dX + dU
    return (np.empty((dX, n)), np.empty((n, n)), np.empty(n), np.empty(dX), np.empty((dU, dU)),
            np.empty((dU, dX + 1)), np.empty((dU, dX)), np.empty(dU), np.empty((dU, 3 * dU + 4)),
            np.empty(dU, dtype=np.bool_))


@nb.njit(cache=True, nogil=True)
def q_quadratic(Vxx, F, C, VF, Qyy):
    """Q_yy = C + Fᵀ Vxx F, keeping VF = Vxx F (the control-noise terms need it).

    BLAS once the matrices amortise its call; below that scalar accumulators (accumulating into the arrays
    makes every add wait for the previous store), with the sums over p in the same order either way.
    """
    dX = Vxx.shape[0]
    n = C.shape[0]
    if n >= _BLAS_MIN_DIM:
        np.dot(Vxx, F, VF)
        np.dot(F.T, VF, Qyy)
        for i in range(n):
            for j in range(n):
                Qyy[i, j] += C[i, j]
        return
    for i in range(dX):
        for j in range(n):
            s = 0.0
            for p in range(dX):
                s += Vxx[i, p] * F[p, j]
            VF[i, j] = s
    for i in range(n):
        for j in range(n):
            s = C[i, j]
            for p in range(dX):
                s += F[p, i] * VF[p, j]
            Qyy[i, j] = s


@nb.njit(cache=True, nogil=True)
def add_control_noise(Qyy, Qy, F, VF, noise_u, u_nom, dX):
    """iLQG's multiplicative control noise (Todorov & Li 2005): x' += F_u diag(u) ε, ε_j ~ N(0, noise_u_j),
    adds ½ Σ_j noise_u_j G_jj u_j² to Q (G = F_uᵀ Vxx' F_u, u = u_nom + δu)."""
    for j in range(noise_u.shape[0]):
        if noise_u[j] > 0.0:
            g = 0.0
            for p in range(dX):
                g += F[p, dX + j] * VF[p, dX + j]
            g *= noise_u[j]
            Qyy[dX + j, dX + j] += g
            Qy[dX + j] += g * u_nom[j]


@nb.njit(cache=True, nogil=True)
def symmetrize_in_place(A):
    n = A.shape[0]
    for i in range(n):
        for j in range(i):
            s = 0.5 * (A[i, j] + A[j, i])
            A[i, j] = s
            A[j, i] = s


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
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
    # Q function.
    q_quadratic(Vxx, F, C, VF, Qyy)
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
    add_control_noise(Qyy, Qy, F, VF, noise_u, u_nom, dX)
    symmetrize_in_place(Qyy)
    # gains from the regularised Q_uu (box-constrained when use_box: Tassa et al. 2014)
    if not box_gains(Qyy, Qy, dX, reg, lower, upper, use_box, K, k, Quu_out, L, rhs, m, box_work, free, False):
        return False, 0.0, 0.0
    # the value update in the form that holds for any (K, k), e.g. clamped or regularised gains
    d1, d2 = value_update(Qyy, Qy, K, k, Vxx, Vx, m, M)
    return True, d1, d2


# ----------------------------------------------------------------------------- loops over time
@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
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
