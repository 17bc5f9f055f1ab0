"""The planner's backward pass (iLQR / iLQG / DDP with action limits), compiled, on the model's own blocks.

:func:`gps_agents.lqr.backward_pass` takes the dynamics and cost as stacked y = [x; u] blocks
``F (T, dX, n)``, ``C (T, n, n)`` and ``H (T, dX, n, n)``. Assembling those from the model's fx, fu,
lxx, luu, lux, fxx, fux, fuu in numpy, and the wrapper's argument conversions, cost more than the pass
itself on the small analytic problems (DESIGN.md "Speed"), so :func:`plan_backward` takes the blocks as the
model returns them and contracts the DDP terms Σ_p V'x_p f_p,yy straight into Q_yy at each step. Its
arithmetic is the same, operation for operation, as :func:`gps_agents.riccati.riccati_step` with f = 0
(the planner works in deviation coordinates), so iLQR's iterates are unchanged.

One difference, for the action limits (Tassa et al. 2014, "Control-limited differential dynamic
programming"): with limits, the gains come from the box QP alone, which needs only the *free* block of
Q_uu + μI to be positive definite. ``riccati_step`` first asks the whole Q_uu + μI to be positive
definite. The Gauss-Newton Q_uu of iLQR is (l_uu > 0, V'xx positive semi-definite), so iLQR's results
do not change, but DDP's second-order terms V'x·f_yy make V'xx, and through F_uᵀ V'xx F_u also Q_uu,
indefinite at some steps whose action is held at its limit. That check then forced μ up for the whole
trajectory, and DDP crawled: on the torque-limited pendulum it stopped 0.45 % above the optimum after
959 iterations instead of converging in 55 (results/solvers.md).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from gps_agents.box_qp import box_gains
from gps_agents.riccati import add_control_noise, q_quadratic, symmetrize_in_place, value_update


@nb.njit(cache=True)
def first_nonfinite(a):
    """Index along the first axis of the first non-finite entry of ``a`` (C-contiguous, any shape), or -1."""
    flat = a.ravel()
    per_row = flat.shape[0] // max(a.shape[0], 1)
    for i in range(flat.shape[0]):
        if not np.isfinite(flat[i]):
            return i // per_row
    return -1


@nb.njit(cache=True)
def expansion_nonfinite(fx, fu, lx, lu, lxx, luu, lux, fxx, fux, fuu, use_hessian):
    """The first non-finite block of a trajectory expansion (one call instead of one per array).

    :return: ``(which, t)``: which = 0 dynamics Jacobians, 1 cost Hessians, 2 cost gradients, 3 dynamics
        Hessians, and t the step; ``(-1, -1)`` if all are finite.
    """
    for which, t in ((0, first_nonfinite(fx)), (0, first_nonfinite(fu)), (1, first_nonfinite(lxx)),
                     (1, first_nonfinite(luu)), (1, first_nonfinite(lux)), (2, first_nonfinite(lx)),
                     (2, first_nonfinite(lu))):
        if t >= 0:
            return which, t
    if use_hessian:
        for t in (first_nonfinite(fxx), first_nonfinite(fux), first_nonfinite(fuu)):
            if t >= 0:
                return 3, t
    return -1, -1


@nb.njit(cache=True)
def _q_function(Vxx, Vx, F, C, c, use_hessian, fxx, fux, fuu, t, noise_u, u_nom, VF, Qyy, Qy):
    """Q_yy = C + Fᵀ V'xx F (+ Σ_p V'x_p f_p,yy), Q_y = c + Fᵀ V'x, plus the multiplicative-noise terms.

    Same operations in the same order as ``riccati_step`` (f = 0); the DDP terms are read from the
    model's blocks fxx ``(dX, dX, dX)``, fux ``(dX, dU, dX)``, fuu ``(dX, dU, dU)`` instead of a
    stacked ``(dX, n, n)`` array, which gives every entry the same sum (they are indexed at step ``t``
    only when ``use_hessian``, so they may be empty otherwise).
    """
    dX = Vxx.shape[0]
    n = C.shape[0]
    dU = n - dX
    q_quadratic(Vxx, F, C, VF, Qyy)
    if use_hessian:
        for i in range(dX):
            for j in range(dX):
                s = Qyy[i, j]
                for p in range(dX):
                    s += Vx[p] * fxx[t, p, i, j]
                Qyy[i, j] = s
        for a in range(dU):
            for j in range(dX):
                s = Qyy[dX + a, j]
                r = Qyy[j, dX + a]
                for p in range(dX):
                    s += Vx[p] * fux[t, p, a, j]
                    r += Vx[p] * fux[t, p, a, j]
                Qyy[dX + a, j] = s
                Qyy[j, dX + a] = r
            for b in range(dU):
                s = Qyy[dX + a, dX + b]
                for p in range(dX):
                    s += Vx[p] * fuu[t, p, a, b]
                Qyy[dX + a, dX + b] = s
    for i in range(n):
        s = c[i]
        for p in range(dX):
            s += F[p, i] * Vx[p]
        Qy[i] = s
    add_control_noise(Qyy, Qy, F, VF, noise_u, u_nom, dX)
    symmetrize_in_place(Qyy)


@nb.njit(cache=True)
def plan_backward(fx, fu, lx, lu, lxx, luu, lux, fxx, fux, fuu, use_hessian, noise_u, u_nom, lower, upper, use_box,
                  reg, K, k, Quu, dV):
    """Backward pass t = T-1 … 0 (V_T = 0) in deviation coordinates around the nominal trajectory.

    :param fx: ``(T-1, dX, dX)`` and ``fu`` ``(T-1, dX, dU)``: dynamics Jacobians of steps 0 … T-2.
    :param lx: ``(T, dX)``, ``lu`` ``(T, dU)``, ``lxx`` ``(T, dX, dX)``, ``luu`` ``(T, dU, dU)``,
        ``lux`` ``(T, dU, dX)``: cost derivatives.
    :param fxx: ``(T-1, dX, dX, dX)``, ``fux`` ``(T-1, dX, dU, dX)``, ``fuu`` ``(T-1, dX, dU, dU)``: the
        dynamics' second derivatives ``[output, input, input]`` (read only when ``use_hessian``).
    :param noise_u: ``(dU,)`` variances of multiplicative control noise (iLQG; zeros for none) around
        the nominal actions ``u_nom`` ``(T, dU)``.
    :param lower: ``(T, dU)`` and ``upper``: limits on δu (used when ``use_box``).
    :param reg: μ added to Q_uu's diagonal.
    :param K: out ``(T, dU, dX)``; ``k`` ``(T, dU)``: in, the box QP's warm start; out, the steps;
        ``Quu`` out ``(T, dU, dU)``: Q_uu + μI; ``dV`` out ``(2,)``: Σ kᵀQ_u and ½ Σ kᵀQ_uu k.
    :return: -1, or the step at which no gains could be found (μ too small).
    """
    T, dX = lx.shape
    dU = lu.shape[1]
    n = dX + dU
    Vxx = np.zeros((dX, dX))
    Vx = np.zeros(dX)
    F = np.zeros((dX, n))
    C = np.empty((n, n))
    c = np.empty(n)
    VF, Qyy, Qy = np.empty((dX, n)), np.empty((n, n)), np.empty(n)
    L, rhs, M, m = np.empty((dU, dU)), np.empty((dU, dX + 1)), np.empty((dU, dX)), np.empty(dU)
    box_work, free = np.empty((dU, 3 * dU + 4)), np.empty(dU, dtype=np.bool_)
    # Per-step inputs and outputs go through these buffers: slicing K[t], k[t], … instead creates an array
    # view (with reference counting) per argument and step, which costs more than the arithmetic here.
    Kt, kt, Qt = np.empty((dU, dX)), np.empty(dU), np.empty((dU, dU))
    lo, hi, un = np.empty(dU), np.empty(dU), np.empty(dU)
    dV[0] = 0.0
    dV[1] = 0.0
    for t in range(T - 1, -1, -1):
        last = t == T - 1  # V_T = 0: no dynamics terms (F stays zero)
        if not last:
            for p in range(dX):
                for j in range(dX):
                    F[p, j] = fx[t, p, j]
                for j in range(dU):
                    F[p, dX + j] = fu[t, p, j]
        for i in range(dX):
            c[i] = lx[t, i]
            for j in range(dX):
                C[i, j] = lxx[t, i, j]
        for a in range(dU):
            c[dX + a] = lu[t, a]
            for j in range(dX):
                C[dX + a, j] = lux[t, a, j]
                C[j, dX + a] = lux[t, a, j]
            for b in range(dU):
                C[dX + a, dX + b] = luu[t, a, b]
            lo[a], hi[a], un[a], kt[a] = lower[t, a], upper[t, a], u_nom[t, a], k[t, a]
        _q_function(Vxx, Vx, F, C, c, use_hessian and not last, fxx, fux, fuu, t, noise_u, un, VF, Qyy, Qy)
        if not box_gains(Qyy, Qy, dX, reg, lo, hi, use_box, Kt, kt, Qt, L, rhs, m, box_work, free, True):
            return t
        d1, d2 = value_update(Qyy, Qy, Kt, kt, Vxx, Vx, m, M)
        dV[0] += d1
        dV[1] += d2
        for a in range(dU):
            k[t, a] = kt[a]
            for j in range(dX):
                K[t, a, j] = Kt[a, j]
            for b in range(dU):
                Quu[t, a, b] = Qt[a, b]
    return -1
