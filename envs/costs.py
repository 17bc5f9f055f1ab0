"""Closed-form cost building blocks shared by the envs (values and derivatives, vectorised)."""

from __future__ import annotations

import numpy as np

from envs.core import CostTerms


def quadratic_cost(
    X: np.ndarray,
    U: np.ndarray,
    x_target: np.ndarray,
    state_weights: np.ndarray,
    action_weights: np.ndarray,
    derivatives: bool,
) -> CostTerms | np.ndarray:
    """l = ½ Σ_i w_i (x_i − x*_i)² + ½ Σ_j r_j u_j² with diagonal, possibly time-varying weights.

    :param X: states ``(N, K, dX)``.
    :param U: actions ``(N, K, dU)``.
    :param x_target: target state, ``(dX,)`` or per step ``(K, dX)``.
    :param state_weights: diagonal state weights per step, ``(K, dX)``.
    :param action_weights: diagonal action weights per step, ``(K, dU)``.
    :param derivatives: return :class:`CostTerms` if true, else only ``l`` ``(N, K)``.
    """
    d = X - x_target
    l = 0.5 * np.einsum("nki,ki,nki->nk", d, state_weights, d) + 0.5 * np.einsum("nkj,kj,nkj->nk", U, action_weights, U)
    if not derivatives:
        return l
    N, K, dX = X.shape
    dU = U.shape[2]
    lx = state_weights * d
    lu = action_weights * U
    lxx = np.zeros((N, K, dX, dX))
    lxx[..., np.arange(dX), np.arange(dX)] = state_weights
    luu = np.zeros((N, K, dU, dU))
    luu[..., np.arange(dU), np.arange(dU)] = action_weights
    lux = np.zeros((N, K, dU, dX))
    return CostTerms(l, lx, lu, lxx, luu, lux)


def schedule_weights(t: np.ndarray, horizon: int, running: np.ndarray, final: np.ndarray) -> np.ndarray:
    """Per-step diagonal weights: ``running`` for t < T-1 and ``final`` at the terminal step T-1.

    :return: ``(len(t), dim)`` weights.
    """
    running = np.asarray(running, dtype=np.float64)
    final = np.asarray(final, dtype=np.float64)
    return np.where((np.asarray(t) == horizon - 1)[:, None], final, running)
