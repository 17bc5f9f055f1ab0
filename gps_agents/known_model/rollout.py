"""Closed-loop rollouts of many line-search candidates on a known model, as one batch.

Candidate a follows u_t = clip(ū_t + α_a k_t + K_t (x_t − x̄_t), u_min, u_max): the clipped action is
the one recorded, so the plan that is costed is the plan that runs. With a compiled model step
(``jit_step``) the whole batch runs in numba; otherwise the loop over time calls the vectorised model.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=False)
def _rollout_compiled(step, params, x0, Xbar, Ubar, K, k, alphas, lo, hi, X, U):
    n_cand, T, dX = X.shape
    dU = U.shape[2]
    dx = np.empty(dX)
    for a in range(n_cand):
        X[a, 0] = x0
        for t in range(T):
            for i in range(dX):
                dx[i] = X[a, t, i] - Xbar[t, i]
            for j in range(dU):
                s = Ubar[t, j] + alphas[a] * k[t, j]
                for i in range(dX):
                    s += K[t, j, i] * dx[i]
                U[a, t, j] = min(max(s, lo[j]), hi[j])
            if t < T - 1:
                step(X[a, t], U[a, t], params, X[a, t + 1])


def closed_loop_rollout(model, x0: np.ndarray, Xbar: np.ndarray, Ubar: np.ndarray, K: np.ndarray, k: np.ndarray,
                        alphas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll out every step size in ``alphas`` from ``x0``.

    :param model: a :class:`~gps_agents.known_model.model.KnownModel`.
    :param x0: initial state ``(dX,)``.
    :param Xbar: nominal states ``(T, dX)``.
    :param Ubar: nominal actions ``(T, dU)``.
    :param K: feedback gains ``(T, dU, dX)``.
    :param k: feedforward steps ``(T, dU)``.
    :param alphas: step sizes ``(A,)``.
    :return: states ``(A, T, dX)`` and actions ``(A, T, dU)``.
    """
    alphas = np.asarray(alphas, dtype=np.float64)
    T, dX = Xbar.shape
    dU = Ubar.shape[1]
    X = np.empty((len(alphas), T, dX))
    U = np.empty((len(alphas), T, dU))
    if getattr(model, "jit_step", None) is not None:
        with np.errstate(all="ignore"):
            _rollout_compiled(model.jit_step, model.jit_params, np.ascontiguousarray(x0, dtype=np.float64),
                              np.ascontiguousarray(Xbar), np.ascontiguousarray(Ubar), np.ascontiguousarray(K),
                              np.ascontiguousarray(k), alphas, model.action_low, model.action_high, X, U)
        model.model_steps += len(alphas) * (T - 1)
        return X, U
    x = np.broadcast_to(x0, (len(alphas), dX)).astype(np.float64)
    with np.errstate(all="ignore"):
        for t in range(T):
            X[:, t] = x
            u = Ubar[t] + alphas[:, None] * k[t] + (x - Xbar[t]) @ K[t].T
            U[:, t] = np.clip(u, model.action_low, model.action_high)
            if t < T - 1:
                x = model.step(x, U[:, t])
    return X, U
