"""Compiled (numba) kernels of the per-condition dynamics fit: the per-step NIW MAP regression and the
collapse of the GMM prior, over all time steps in one call.

Python overhead and memory passes over ``(T, D, D)`` stacks, not flops, dominated the NumPy version at these
sizes (D = 2dX + dU ≈ 60, T ≈ 100): here each step's D × D matrix is built, factored and conditioned while it
sits in cache. Inner loops run over contiguous rows without reductions, so LLVM vectorises them without
``fastmath`` (which would reorder sums and make results depend on the build); the kernels are serial and
deterministic, and release the GIL, so LQRFLM fits its conditions in threads. Loop indices are unsigned (``_u``): numba wraps
negative signed indices around, and that per-access check kept LLVM from vectorising the triangular loops
(the row-oriented Cholesky step ran 2.7x slower with signed indices).
"""

from __future__ import annotations

import numba as nb
import numpy as np

_u = nb.uint64
_ZERO, _ONE, _TWO, _THREE, _FOUR, _FIVE = _u(0), _u(1), _u(2), _u(3), _u(4), _u(5)


@nb.njit(cache=True, nogil=True)
def cluster_weights(log_joint, w):
    """w[r] ∝ Σ_i exp(log_joint[i, r]) over the P points of each row, normalised over the K components.

    :param log_joint: ``(P, R, K)``: log π_k N(y_i | μ_k, Σ_k) of point i of row r.
    :param w: ``(R, K)`` output.
    """
    P, R, K = _u(log_joint.shape[0]), _u(log_joint.shape[1]), _u(log_joint.shape[2])
    for r in range(R):
        best = -np.inf
        for k in range(K):
            top = -np.inf
            for i in range(P):
                top = max(top, log_joint[i, r, k])
            if top == -np.inf:  # no point reaches this component: weight 0 rather than NaN
                w[r, k] = -np.inf
                continue
            s = 0.0
            for i in range(P):
                s += np.exp(log_joint[i, r, k] - top)
            w[r, k] = top + np.log(s)  # log Σ_i exp(·)
            best = max(best, w[r, k])
        total = 0.0
        for k in range(K):
            w[r, k] = np.exp(w[r, k] - best)
            total += w[r, k]
        for k in range(K):
            w[r, k] /= total


@nb.njit(cache=True, nogil=True)
def collapse_scatter(second, mu0, scale, out):
    """out[r] = scale · (second[r] − mu0[r] mu0[r]ᵀ), the mixture covariance of each row's cluster weights times
    the prior strength, written in full (both triangles).

    :param second: ``(R, D (D + 1) / 2)``: Σ_k w_rk (Σ_k + μ_k μ_kᵀ), upper triangles packed row by row.
    :param mu0: ``(R, D)``: Σ_k w_rk μ_k.
    """
    R, D = _u(mu0.shape[0]), _u(mu0.shape[1])
    for r in range(R):
        p = _ZERO
        for i in range(D):
            mi = mu0[r, i]
            for j in range(i, D):
                out[r, i, j] = (second[r, p + j - i] - mi * mu0[r, j]) * scale
            p += D - i
        for i in range(D):  # mirror: the products mi·mj are exactly symmetric, so this equals computing them
            for j in range(i + _ONE, D):
                out[r, j, i] = out[r, i, j]


@nb.njit(cache=True, nogil=True)
def fit_steps(X, U, has_prior, mu0, Phi, second, scale, m, n0, reg, F, f, Dyn, failed):
    """Per-step NIW MAP joint Gaussian of [x_t; u_t; x_{t+1}] over the samples, conditioned on [x_t; u_t].

    Writes ``F[t] (dX, dX + dU)``, ``f[t]``, ``Dyn[t]`` for t = 0..T-2 and sets ``failed[t]`` where the
    regularised xu-xu block was not positive definite (those steps are left for the caller's LU fallback).
    Σ = [N Σ̂ + Φ + N m/(N+m)(μ̂ − μ0)(μ̂ − μ0)ᵀ]/(N + n0) with a prior, Σ̂ without; Φ is ``Phi (T-1, D, D)``
    or, if that is empty, scale · (E[y yᵀ] − μ0 μ0ᵀ) from the packed ``second`` (see :func:`collapse_scatter`,
    whose values the same expression gives here). The first n = dX + dU steps
    of an (upper, row-oriented) Cholesky factorisation of Σ + reg·I_xu give R_11 (R_11ᵀR_11 = the regularised
    xu-xu block), Z = R_11⁻ᵀ Σ_xu,x' in the rows above the x'-x' block and, in that block, the Schur
    complement Σ_x'x' − ZᵀZ = Σ_x'x' − F Σ_xu,xu Fᵀ = D; then Fᵀ = R_11⁻¹ Z and f = μ̂_x' − F μ̂_xu.
    """
    N, T, dX, dU = _u(X.shape[0]), _u(X.shape[1]), _u(X.shape[2]), _u(U.shape[2])
    n = dX + dU
    D = n + dX
    Y = np.empty((N, D))
    mean = np.empty(D)
    diff = np.empty(D)
    S = np.empty((D, D))
    G = np.empty((n, dX))
    shrink = N * m / (N + m)
    for t in range(T - _ONE):
        for i in range(N):
            for j in range(dX):
                Y[i, j] = X[i, t, j]
                Y[i, n + j] = X[i, t + _ONE, j]
            for j in range(dU):
                Y[i, dX + j] = U[i, t, j]
        for j in range(D):
            mean[j] = 0.0
        for i in range(N):
            for j in range(D):
                mean[j] += Y[i, j]
        for j in range(D):
            mean[j] /= N
        for i in range(N):
            for j in range(D):
                Y[i, j] -= mean[j]
        # scatter Σ_i c_i c_iᵀ, upper triangle (the factorisation reads no other), four samples per pass
        for a in range(D):
            for b in range(a, D):
                S[a, b] = 0.0
        i = _ZERO
        while i + _FOUR <= N:
            for a in range(D):
                y0, y1, y2, y3 = Y[i, a], Y[i + _ONE, a], Y[i + _TWO, a], Y[i + _THREE, a]
                for b in range(a, D):
                    S[a, b] = (((S[a, b] + y0 * Y[i, b]) + y1 * Y[i + _ONE, b]) + y2 * Y[i + _TWO, b]) \
                        + y3 * Y[i + _THREE, b]
            i += _FOUR
        while i < N:
            for a in range(D):
                ya = Y[i, a]
                for b in range(a, D):
                    S[a, b] += ya * Y[i, b]
            i += _ONE
        if has_prior:
            for j in range(D):
                diff[j] = mean[j] - mu0[t, j]
            if Phi.shape[0] == 0:  # packed mixture moments
                p = _ZERO
                for a in range(D):
                    da, ma = diff[a], mu0[t, a]
                    for b in range(a, D):
                        phi = (second[t, p + b - a] - ma * mu0[t, b]) * scale
                        S[a, b] = ((S[a, b] + phi) + shrink * (da * diff[b])) / (N + n0)
                    p += D - a
            else:
                for a in range(D):
                    da = diff[a]
                    for b in range(a, D):
                        # Φ symmetrised (exactly a no-op for a symmetric Φ); the scatter and the outer product are
                        # exactly symmetric already
                        phi = 0.5 * (Phi[t, a, b] + Phi[t, b, a])
                        S[a, b] = ((S[a, b] + phi) + shrink * (da * diff[b])) / (N + n0)
        else:
            for a in range(D):
                for b in range(a, D):
                    S[a, b] /= N
        for r in range(n):
            S[r, r] += reg
        # up-looking: row i takes the updates of all earlier pivot rows at once, four per pass over the row
        # (the same subtractions in the same order as the textbook right-looking loop, with a quarter of the
        # loop overhead that dominates at these sizes)
        ok = True
        for i in range(D):
            kmax = min(i, n)
            k = _ZERO
            while k + _FOUR <= kmax:
                a0, a1, a2, a3 = S[k, i], S[k + _ONE, i], S[k + _TWO, i], S[k + _THREE, i]
                for j in range(i, D):
                    S[i, j] = (((S[i, j] - a0 * S[k, j]) - a1 * S[k + _ONE, j]) - a2 * S[k + _TWO, j]) \
                        - a3 * S[k + _THREE, j]
                k += _FOUR
            while k < kmax:
                a0 = S[k, i]
                for j in range(i, D):
                    S[i, j] -= a0 * S[k, j]
                k += _ONE
            if i < n:
                d = S[i, i]
                if not d > 0.0:  # also catches NaN
                    ok = False
                    break
                rii = np.sqrt(d)
                S[i, i] = rii
                for j in range(i + _ONE, D):
                    S[i, j] /= rii
        if not ok:
            failed[t] = True
            continue
        for a in range(dX):
            for b in range(a, dX):
                v = S[n + a, n + b]
                Dyn[t, a, b] = v
                Dyn[t, b, a] = v
        # back substitution R_11 G = Z (G = Fᵀ), row by row from the last, four finished rows per pass
        for rr in range(n):
            r = n - _ONE - rr
            for j in range(dX):
                G[r, j] = S[r, n + j]
            k = n
            while k >= r + _FIVE:  # rows k-1 .. k-4 (all > r)
                a0, a1, a2, a3 = S[r, k - _ONE], S[r, k - _TWO], S[r, k - _THREE], S[r, k - _FOUR]
                for j in range(dX):
                    G[r, j] = (((G[r, j] - a0 * G[k - _ONE, j]) - a1 * G[k - _TWO, j]) - a2 * G[k - _THREE, j]) \
                        - a3 * G[k - _FOUR, j]
                k -= _FOUR
            while k > r + _ONE:
                a0 = S[r, k - _ONE]
                for j in range(dX):
                    G[r, j] -= a0 * G[k - _ONE, j]
                k -= _ONE
            rrr = S[r, r]
            for j in range(dX):
                G[r, j] /= rrr
        for j in range(dX):
            f[t, j] = mean[n + j]
        for r in range(n):
            mr = mean[r]
            for j in range(dX):
                g = G[r, j]
                F[t, j, r] = g
                f[t, j] -= g * mr
