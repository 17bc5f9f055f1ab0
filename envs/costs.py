"""Closed-form cost building blocks shared by the envs (values and derivatives, vectorised)."""

from __future__ import annotations

import math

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
    if not derivatives and X.shape[0] == 1 and X.shape[1] == 1:  # env.step's case: two dot products
        d = X[0, 0] - (x_target if np.ndim(x_target) == 1 else x_target[0])
        u = U[0, 0]
        return np.array([[0.5 * (float(np.dot(state_weights[0] * d, d)) + float(np.dot(action_weights[0] * u, u)))]])
    d = X - x_target
    lx = state_weights * d
    lu = action_weights * U
    l = 0.5 * (np.sum(lx * d, axis=-1) + np.sum(lu * U, axis=-1))
    if not derivatives:
        return l
    N, K, dX = X.shape
    dU = U.shape[2]
    lxx = np.zeros((N, K, dX, dX))
    np.einsum("...ii->...i", lxx)[...] = state_weights  # write through the diagonal view
    luu = np.zeros((N, K, dU, dU))
    np.einsum("...ii->...i", luu)[...] = action_weights
    lux = np.zeros((N, K, dU, dX))
    return CostTerms(l, lx, lu, lxx, luu, lux)


def schedule_weights(t: np.ndarray, horizon: int, running: np.ndarray, final: np.ndarray) -> np.ndarray:
    """Per-step diagonal weights: ``running`` for t < T-1 and ``final`` at the terminal step T-1.

    :return: ``(len(t), dim)`` weights.
    """
    running = np.asarray(running, dtype=np.float64)
    final = np.asarray(final, dtype=np.float64)
    return np.where((np.asarray(t) == horizon - 1)[:, None], final, running)


def point_penalty(
    P: np.ndarray,
    targets: np.ndarray,
    l1: float,
    l2: float,
    alpha: float,
    point_weights: np.ndarray | None = None,
    penalty: str = "log",
    derivatives: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | np.ndarray:
    """The GPS end-effector penalty, summed over k points, with its exact gradient and Hessian.

    With d_k = p_k − p*_k and s_k = Σ_i w_ki d_ki² (w = ``point_weights``, default 1):

    * ``penalty="log"`` (GPS ``evallogl2term``, per point): φ_k = ½ l2 s_k + ½ l1 log(α + s_k);
      ∂φ/∂d = w⊙d (l2 + l1/ψ) with ψ = α + s_k, and the exact Hessian
      diag(w)(l2 + l1/ψ) − 2 l1 (w⊙d)(w⊙d)ᵀ/ψ² (the original code used −1× there; this is the true one,
      which is indefinite for s_k > α).
    * ``penalty="sqrt"`` (GPS ``evall1l2term``-like, per point): φ_k = ½ l2 s_k + l1 √(α + s_k), a convex cost
      whose exact Hessian diag(w)(l2 + l1/√ψ) − l1 (w⊙d)(w⊙d)ᵀ/ψ^{3/2} is positive semi-definite.

    :param P: points ``(..., k, 3)``.
    :param targets: target points, broadcastable to ``P``.
    :param l1: weight of the log (or square-root) term.
    :param l2: weight of the quadratic term.
    :param alpha: α > 0, the offset inside the log or square root.
    :param point_weights: per-coordinate weights w, broadcastable to ``(k, 3)``; default all ones.
    :param penalty: ``"log"`` or ``"sqrt"``.
    :param derivatives: also return the gradient and Hessian with respect to the points.
    :return: ``l (...)``, or ``(l, g (..., k, 3), H (..., k, 3, 3))`` (the Hessian is block-diagonal over points).
    """
    if penalty not in ("log", "sqrt"):
        raise ValueError(f"Unknown penalty {penalty!r}; use 'log' or 'sqrt'.")
    d = np.asarray(P, dtype=np.float64) - targets
    w = np.ones(d.shape[-2:]) if point_weights is None else np.broadcast_to(np.asarray(point_weights, float),
                                                                           d.shape[-2:])
    wd = w * d
    s = np.einsum("...ki,...ki->...k", wd, d)
    psi = alpha + s
    if penalty == "log":
        l = (0.5 * l2 * s + 0.5 * l1 * np.log(psi)).sum(-1)
    else:
        l = (0.5 * l2 * s + l1 * np.sqrt(psi)).sum(-1)
    if not derivatives:
        return l
    if penalty == "log":
        scale, outer = l2 + l1 / psi, 2.0 * l1 / psi ** 2
    else:
        root = np.sqrt(psi)
        scale, outer = l2 + l1 / root, l1 / (psi * root)
    g = wd * scale[..., None]
    H = (w[..., :, None] * np.eye(3)) * scale[..., None, None] - outer[..., None, None] * wd[..., :, None] * wd[..., None, :]
    return l, g, H


def ee_point_cost(
    X: np.ndarray,
    U: np.ndarray,
    point_index: int,
    targets: np.ndarray,
    time_weights: np.ndarray,
    action_weights: np.ndarray,
    l1: float,
    l2: float,
    alpha: float,
    point_weights: np.ndarray | None = None,
    penalty: str = "log",
    derivatives: bool = True,
) -> CostTerms | np.ndarray:
    """l_t = w_t Σ_k φ(p_k − p*_k) + ½ Σ_j wu_j u_j² on the k end-effector points stored in the state.

    φ is :func:`point_penalty`; the points are ``X[..., point_index:point_index + 3k]`` (the GPS state
    keeps them after qpos and qvel), so the cost and its exact derivatives live on those state entries.

    :param X: states ``(N, K, dX)``.
    :param U: actions ``(N, K, dU)``.
    :param point_index: index of the first point coordinate in the state.
    :param targets: target points ``(k, 3)``, or ``(K, k, 3)``: one set per step (a moving target).
    :param time_weights: the multiplier w_t of each step, ``(K,)`` (e.g. 1, and 10 at t = T−1).
    :param action_weights: ``wu`` ``(dU,)``.
    :param l1: weight of the log (or square-root) term.
    :param l2: weight of the quadratic term.
    :param alpha: α of the log (or square-root) term.
    :param point_weights: per-coordinate weights, broadcastable to ``(k, 3)``.
    :param penalty: ``"log"`` or ``"sqrt"`` (see :func:`point_penalty`).
    :param derivatives: return :class:`CostTerms` if true, else only ``l`` ``(N, K)``.
    """
    targets = np.asarray(targets, dtype=np.float64)
    N, K, dX = X.shape
    if targets.ndim not in (2, 3) or targets.shape[-1] != 3 or (targets.ndim == 3 and targets.shape[0] not in (1, K)):
        raise ValueError(f"targets must have shape (k, 3) or ({K}, k, 3) (one set per step of X), got {targets.shape}.")
    k = targets.shape[-2]
    if not derivatives and N == 1 and K == 1:  # env.step's case: plain floats, a third of the numpy path's time
        return np.array([[_one_step_ee_cost(X[0, 0], U[0, 0], point_index, targets, float(np.asarray(time_weights)[0]),
                                            action_weights, l1, l2, alpha, point_weights, penalty)]])
    dU = U.shape[2]
    sl = slice(point_index, point_index + 3 * k)
    P = X[..., sl].reshape(N, K, k, 3)
    wt = np.asarray(time_weights, dtype=np.float64)
    wu = np.asarray(action_weights, dtype=np.float64)
    out = point_penalty(P, targets, l1, l2, alpha, point_weights, penalty, derivatives)
    lp = out[0] if derivatives else out
    l = wt * lp + 0.5 * np.einsum("nkj,j,nkj->nk", U, wu, U)
    if not derivatives:
        return l
    _, g, H = out
    lx = np.zeros((N, K, dX))
    lx[..., sl] = wt[:, None] * g.reshape(N, K, 3 * k)
    lxx = np.zeros((N, K, dX, dX))
    for j in range(k):
        b = point_index + 3 * j
        lxx[..., b:b + 3, b:b + 3] = wt[:, None, None] * H[..., j, :, :]
    luu = np.zeros((N, K, dU, dU))
    luu[..., np.arange(dU), np.arange(dU)] = wu
    return CostTerms(l, lx, wu * U, lxx, luu, np.zeros((N, K, dU, dX)))


def _one_step_ee_cost(x, u, point_index, targets, time_weight, action_weights, l1, l2, alpha, point_weights, penalty):
    """:func:`ee_point_cost`'s l for one state and action, in Python floats (the same sums, same order of terms);
    ``targets`` ``(k, 3)`` or ``(1, k, 3)``."""
    n = targets.size
    d = (x[point_index:point_index + n] - targets.ravel()).tolist()
    if point_weights is None:
        sq = [v * v for v in d]
    else:
        pw = np.asarray(point_weights, dtype=np.float64)
        w = pw.ravel() if pw.size == n else np.broadcast_to(pw, targets.shape).ravel()  # (k, 3) needs no broadcast
        sq = [wi * v * v for wi, v in zip(w.tolist(), d, strict=True)]
    total = 0.0
    for j in range(0, n, 3):
        s = sq[j] + sq[j + 1] + sq[j + 2]
        total += 0.5 * l2 * s + (0.5 * l1 * math.log(alpha + s) if penalty == "log" else l1 * math.sqrt(alpha + s))
    return time_weight * total + 0.5 * float(np.dot(u * u, action_weights))
