"""Compiled (numba) dense kernels of the control step: Cholesky factor and solve, the box-constrained QP
of Tassa et al. 2014 ("Control-limited differential dynamic programming", projected Newton), and the gains
of a Riccati step computed with them (:func:`box_gains`), shared by :mod:`gps_agents.riccati` and the
planner's :mod:`gps_agents.known_model.backward`. They take plain contiguous float64 arrays and allocate
nothing.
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


# ----------------------------------------------------------------------------- small dense helpers
@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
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
@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
def box_gains(Qyy, Qy, dX, reg, lower, upper, use_box, K, k, Quu_out, L, rhs, m, box_work, free, free_block_only):
    """K, k minimising Q over δu with Q_uu + μI (``k`` holds the box QP's warm start on entry).

    Without limits Q_uu + μI must be positive definite. With limits the unconstrained Newton step is kept
    when Q_uu + μI is positive definite and the step lies inside the box; otherwise the box QP runs, and
    clamped actions get no feedback. ``free_block_only``: with limits, accept an indefinite Q_uu + μI when
    the box QP's free block is positive definite (Tassa et al. 2014; the planner, whose DDP terms make Q_uu
    indefinite at clamped steps); otherwise the whole Q_uu + μI must be (``riccati_step``, the LQR step).
    """
    dU = Qy.shape[0] - dX
    for i in range(dU):
        for j in range(dU):
            Quu_out[i, j] = Qyy[dX + i, dX + j]
        Quu_out[i, i] += reg
        m[i] = k[i]
    pd = cholesky_lower(Quu_out, L, dU)
    if not pd and not (use_box and free_block_only):
        return False
    for i in range(dU):
        for j in range(dX):
            rhs[i, j] = Qyy[dX + i, j]
        rhs[i, dX] = Qy[dX + i]
    for i in range(dU):
        for j in range(dX + 1):
            if not np.isfinite(rhs[i, j]):
                return False
    inside = False
    if pd:
        cholesky_solve(L, rhs, dU, dX + 1)
        inside = True
        for i in range(dU):
            k[i] = -rhs[i, dX]
            for j in range(dX):
                K[i, j] = -rhs[i, j]
            inside = inside and lower[i] <= k[i] <= upper[i]
    if not use_box or inside:
        return True
    for i in range(dU):
        k[i] = m[i]
    if not box_qp(Quu_out, Qy[dX:], lower, upper, k, free, box_work):
        return False
    nf = 0
    for i in range(dU):
        if free[i]:
            for j in range(dX):
                rhs[nf, j] = Qyy[dX + i, j]
            nf += 1
    Hf = box_work[:, :dU]
    a = 0
    for i in range(dU):  # the free block of Q_uu + μI
        if free[i]:
            b = 0
            for j in range(dU):
                if free[j]:
                    Hf[a, b] = Quu_out[i, j]
                    b += 1
            a += 1
    if not cholesky_lower(Hf, L, nf):  # box_qp checked it; kept for safety against its early exits
        return False
    cholesky_solve(L, rhs, nf, dX)
    a = 0
    for i in range(dU):
        for j in range(dX):
            K[i, j] = -rhs[a, j] if free[i] else 0.0
        if free[i]:
            a += 1
    return True
