"""Initial TVLG controllers (reference/gps_codebase.md §2.3): an LQR that holds x_0, or PD.

Both assume a fully actuated arm whose state starts with dU joint positions and dU joint velocities
(the GPS state layout [qpos, qvel, ...]); they fail with a clear error otherwise.
"""

from __future__ import annotations

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.lqr import backward_pass, controller_from_backward


def _check_layout(dX: int, dU: int) -> None:
    if 2 * dU > dX:
        raise ValueError(f"The initial controllers assume the state starts with {dU} positions and {dU} velocities, "
                         f"but the state has only {dX} entries; use init='zero'.")


def init_lqr(x0: np.ndarray, T: int, dU: int, dt: float, init_var: float = 1.0, stiffness: float = 1.0,
             stiffness_vel: float = 0.5, final_weight: float = 1.0, init_gains: np.ndarray | None = None
             ) -> LinearGaussianController:
    """LQR on guessed double-integrator dynamics for a cost that holds x_0; Σ_t ≤ init_var·I.

    :param x0: initial states ``(M, dX)``.
    :param T: horizon.
    :param dU: action dimension.
    :param dt: control period.
    :param init_var: action variance scale.
    :param stiffness: position weight.
    :param stiffness_vel: velocity weight relative to ``stiffness``.
    :param final_weight: multiplier of the last step's cost.
    :param init_gains: per-joint actuator gains g (u acts as an acceleration g·u); default ones.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    M, dX = x0.shape
    _check_layout(dX, dU)
    g = np.ones(dU) if init_gains is None else np.asarray(init_gains, dtype=np.float64)
    n = dX + dU
    F = np.zeros((T, dX, n))
    idx = np.arange(dU)
    F[:, idx, idx] = 1.0
    F[:, idx, dU + idx] = dt
    F[:, idx, dX + idx] = dt * dt * g
    F[:, dU + idx, dU + idx] = 1.0
    F[:, dU + idx, dX + idx] = dt * g
    weights = np.zeros(n)
    weights[:dU] = stiffness
    weights[dU:2 * dU] = stiffness * stiffness_vel
    weights[dX:] = 1.0
    C = np.tile(np.diag(weights / init_var), (T, 1, 1))
    C[-1] *= final_weight
    y0 = np.concatenate([x0, np.zeros((M, dU))], axis=1)
    c = -np.einsum("tij,mj->mti", C, y0)
    result = backward_pass(np.broadcast_to(F, (M, T, dX, n)), np.zeros((M, T, dX)),
                           np.broadcast_to(C, (M, T, n, n)), c)
    return controller_from_backward(result)


def init_pd(x0: np.ndarray, T: int, dU: int, init_var: float = 1.0, pos_gains: float = 1.0,
            vel_gains_mult: float = 0.01) -> LinearGaussianController:
    """u = −K_p (q − q_0) − K_d q̇ + N(0, init_var·I).

    :param x0: initial states ``(M, dX)``.
    :param T: horizon.
    :param dU: action dimension.
    :param init_var: action variance.
    :param pos_gains: position gain K_p (scalar).
    :param vel_gains_mult: K_d = vel_gains_mult · K_p.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    M, dX = x0.shape
    _check_layout(dX, dU)
    K = np.zeros((M, T, dU, dX))
    idx = np.arange(dU)
    K[:, :, idx, idx] = -pos_gains
    K[:, :, idx, dU + idx] = -pos_gains * vel_gains_mult
    k = -np.einsum("mtij,mj->mti", K, x0)
    return LinearGaussianController.from_covariance(K, k, np.broadcast_to(init_var * np.eye(dU), (M, T, dU, dU)))
