"""Closed-loop rollouts of many line-search candidates on a known model, as one batch.

Candidate a follows u_t = clip(ū_t + α_a k_t + K_t (x_t − x̄_t), u_min, u_max): the clipped action is
the one recorded, so the plan that is costed is the plan that runs. With a compiled model step
(``jit_step``) the whole batch runs in numba; otherwise the loop over time calls the vectorised model.
"""

from __future__ import annotations

import numba as nb
import numpy as np


def _make_rollout(step):
    """The batched rollout compiled for one model step function.

    The step is a compile-time constant of the closure rather than an argument: numba types a function
    argument on every call (several microseconds, as much as a short rollout), and a constant lets it call
    the step directly.
    """

    @nb.njit(cache=False)
    def rollout(params, x0, Xbar, Ubar, K, k, alphas, lo, hi, X, U):
        _rollout_loop(step, params, x0, Xbar, Ubar, K, k, alphas, lo, hi, X, U)

    return rollout


_ROLLOUTS: dict = {}


def _compiled_rollout(step):
    if step not in _ROLLOUTS:
        _ROLLOUTS[step] = _make_rollout(step)
    return _ROLLOUTS[step]


@nb.njit(cache=False)
def _rollout_loop(step, params, x0, Xbar, Ubar, K, k, alphas, lo, hi, X, U):
    n_cand, T, dX = X.shape
    dU = U.shape[2]
    dx = np.empty(dX)
    # The model step reads and writes these buffers: passing it views X[a, t], U[a, t], X[a, t + 1] instead
    # creates (and reference-counts) three arrays per step, which took twice as long as the step itself.
    x, u, x_next = np.empty(dX), np.empty(dU), np.empty(dX)
    for a in range(n_cand):
        for i in range(dX):
            x[i] = x0[i]
        for t in range(T):
            for i in range(dX):
                X[a, t, i] = x[i]
                dx[i] = x[i] - Xbar[t, i]
            for j in range(dU):
                s = Ubar[t, j] + alphas[a] * k[t, j]
                for i in range(dX):
                    s += K[t, j, i] * dx[i]
                u[j] = min(max(s, lo[j]), hi[j])
                U[a, t, j] = u[j]
            if t < T - 1:
                step(x, u, params, x_next)
                for i in range(dX):
                    x[i] = x_next[i]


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
        # numba code ignores numpy's error state, so no np.errstate here (entering one costs microseconds)
        _compiled_rollout(model.jit_step)(model.jit_params, np.ascontiguousarray(x0, dtype=np.float64),
                                          np.ascontiguousarray(Xbar), np.ascontiguousarray(Ubar),
                                          np.ascontiguousarray(K), np.ascontiguousarray(k), alphas, model.action_low,
                                          model.action_high, X, U)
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
