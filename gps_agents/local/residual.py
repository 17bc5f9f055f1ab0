"""PILQR's residual cost: what the linear-quadratic model does not explain (Chebotar et al. 2017, eq. 6–8;
reference/gps_codebase.md §2.9).

Each sample is replayed through the *noise-free* fitted linear dynamics from the fitted initial mean, with
the controller that drew it and the standard-normal noise it recorded, and the quadratic cost model is
evaluated along the replay. On linear dynamics with a quadratic cost the replay is the sample itself and
the residual is zero; discontinuities, contacts and model error are what remains.
"""

from __future__ import annotations

import numpy as np

from gps_agents.cost import QuadraticCost
from gps_agents.linear_gaussian import LinearGaussianController


def replay_model_cost(controller: LinearGaussianController, F: np.ndarray, f: np.ndarray, x0_mean: np.ndarray,
                      cost: QuadraticCost, noise: np.ndarray) -> np.ndarray:
    """The quadratic model's cost along each sample's replay.

    :param controller: the controllers that drew the samples ``(M, T, ...)``.
    :param F: fitted dynamics ``(M, T, dX, n)``.
    :param f: offsets ``(M, T, dX)``.
    :param x0_mean: fitted initial-state means ``(M, dX)``.
    :param cost: the quadratic model (``cc (M, T)``, ``cv (M, T, n)``, ``Cm (M, T, n, n)``).
    :param noise: the recorded standard-normal noise ``(M, N, T, dU)``.
    :returns: ĉ ``(M, N, T)``.
    """
    M, N, T, _ = noise.shape
    x = np.broadcast_to(x0_mean[:, None, :], (M, N, x0_mean.shape[-1]))
    out = np.empty((M, N, T))
    for t in range(T):
        u = (np.einsum("mij,mnj->mni", controller.K[:, t], x) + controller.k[:, t, None]
             + np.einsum("mij,mnj->mni", controller.chol[:, t], noise[:, :, t]))
        y = np.concatenate([x, u], axis=-1)
        Cy = np.einsum("mij,mnj->mni", cost.Cm[:, t], y)
        out[:, :, t] = cost.cc[:, t, None] + np.einsum("mni,mi->mn", y, cost.cv[:, t]) + 0.5 * np.einsum("mni,mni->mn", y, Cy)
        x = np.einsum("mij,mnj->mni", F[:, t], y) + f[:, t, None]
    return out


def residual_ratio(residual: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """r_t = mean_i Σ_{τ≥t} |res_{i,τ}| / mean_i Σ_{τ≥t} |c_{i,τ}|, the residual's share of the cost-to-go.

    :param residual: ``(..., N, T)``.
    :param cost: ``(..., N, T)``.
    :returns: ``(..., T)``.
    """
    def to_go(a):
        return np.cumsum(np.abs(a)[..., ::-1], axis=-1)[..., ::-1].mean(axis=-2)

    return to_go(residual) / np.maximum(to_go(cost), 1e-300)
