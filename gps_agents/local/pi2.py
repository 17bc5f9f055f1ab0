"""PI2: the model-free path-integral update of TVLG controllers (Theodorou et al. 2010;
reference/gps_codebase.md §2.8, as PILQR uses it, Chebotar et al. 2017).

Per time step t, with S_{i,t} = Σ_{τ≥t} c_{i,τ} the cost-to-go of sample i:

* the temperature η_t solves the REPS-style dual min_η η ε + η log (1/N) Σ_i exp(−S̃_{i,t}/η), whose
  stationarity condition is KL(p_t ‖ uniform) = ε for the weights below; it is found by bisection on
  log η (the KL falls monotonically in η), all steps at once (the original called scipy's L-BFGS-B per step);
* the weights are p_{i,t} = softmax_i(−S_{i,t}/η_t);
* the new feedforward k_t and covariance Σ_t are weighted moments of the sampled feedforward actions, the
  gains K_t are kept; covariance damping keeps Σ's shape and moves only its scale slowly.
"""

from __future__ import annotations

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController


def cost_to_go(cost: np.ndarray) -> np.ndarray:
    """S_t = Σ_{τ≥t} c_τ along the last axis."""
    return np.cumsum(cost[..., ::-1], axis=-1)[..., ::-1]


def pi2_weights(S: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Softmax weights over samples: ``S (N, T)``, ``eta (T,)`` → ``(N, T)`` summing to 1 over N."""
    z = -(S - S.min(axis=0)) / eta
    w = np.exp(z - z.max(axis=0))
    return w / w.sum(axis=0)


def kl_to_uniform(p: np.ndarray) -> np.ndarray:
    """KL(p ‖ uniform) over the first axis."""
    N = p.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * np.log(N * p), 0.0)
    return terms.sum(axis=0)


def pi2_temperature(S: np.ndarray, kl_threshold: float, min_temperature: float = 1e-3, max_temperature: float = 1e12,
                    iterations: int = 100) -> np.ndarray:
    """The temperatures η_t whose weights have KL(p_t ‖ uniform) = ``kl_threshold`` (clipped to the bounds).

    :param S: cost-to-go ``(N, T)``.
    :param kl_threshold: ε; at least log N makes any η admissible, so ``min_temperature`` is returned.
    :param min_temperature: lower bound (the original's ``min_temperature``).
    :param max_temperature: upper bound, raised where needed to 1000 × the step's spread of S, at which the weights
        are uniform to within 0.1 %: a fixed bound let a cost-to-go spread far beyond it (a residual replay that
        diverged through the fitted model on Reacher PILQR-MDGPS; weights peaked to 1e-110 imply spreads of 1e14
        and more) put all weight on one sample, which zeroed the covariance (eigenvalues 1e-60) and left no
        positive-definite LQR step an iteration later.
    :param iterations: bisection steps on log η (100 halve the bracket to far below float precision).
    """
    spread = S.max(axis=0) - S.min(axis=0)
    lo = np.full(S.shape[1], np.log(min_temperature))
    hi = np.log(np.maximum(max_temperature, np.where(np.isfinite(spread), 1e3 * spread, 0.0)))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        too_peaked = kl_to_uniform(pi2_weights(S, np.exp(mid))) > kl_threshold
        lo = np.where(too_peaked, mid, lo)
        hi = np.where(too_peaked, hi, mid)
    return np.exp(hi)  # the end whose KL is at most the threshold


def spread_is_measured(weights: np.ndarray) -> np.ndarray:
    """``(T,)``: where the weights ``(N, T)`` rest on more than one sample, so that their weighted spread measures
    something. On one sample (1 − Σ_i p_i² below 1e-9) the spread is zero by construction, not by evidence; the
    damped covariance then keeps its scale (m = 1) instead of being multiplied by ~1e-150 (PILQR-MDGPS on Reacher,
    5 samples: eigenvalues of 1e-60 and, an iteration later, no positive-definite LQR step)."""
    return 1.0 - np.einsum("nt,nt->t", weights, weights) > 1e-9


def weighted_controller(prev: LinearGaussianController, actions: np.ndarray, weights: np.ndarray,
                        covariance_damping: float, reference_cov: np.ndarray | None = None) -> LinearGaussianController:
    """K kept from ``prev``; k_t and Σ_t from the weighted moments of ``actions`` (the feedforward parts).

    :param prev: the controller whose gains (and covariance shape, when damped) are kept, ``(T, ...)``.
    :param actions: feedforward samples ũ_{i,t} ``(N, T, dU)``.
    :param weights: ``(N, T)``.
    :param covariance_damping: d > 0: Σ_t = m^{1/d} Σ_ref with m = tr(Σ_ref⁻¹ Σ̂_t)/dU (1 where
        :func:`spread_is_measured` is false); d ≤ 0: Σ_t = Σ̂_t.
    :param reference_cov: Σ_ref (default ``prev.cov``).
    """
    k = np.einsum("nt,nti->ti", weights, actions)
    centred = actions - k
    cov_hat = np.einsum("nt,nti,ntj->tij", weights, centred, centred)
    ref = prev.cov if reference_cov is None else reference_cov
    if covariance_damping > 0:
        m = np.einsum("tij,tji->t", np.linalg.inv(ref), cov_hat) / prev.dU
        m = np.where(spread_is_measured(weights), np.maximum(m, 1e-12), 1.0)
        cov = m[:, None, None] ** (1.0 / covariance_damping) * ref
    else:
        cov = cov_hat + 1e-8 * np.eye(prev.dU)
    return LinearGaussianController.from_covariance(prev.K.copy(), k, cov)


def noise_weighted_controller(lqr: LinearGaussianController, noise: np.ndarray, weights: np.ndarray,
                              covariance_damping: float) -> LinearGaussianController:
    """PILQR's PI2 step on the LQR controller's exploration ũ_{i,t} = k_t + L_t ε_{i,t} (K and the shape of Σ kept).

    The original takes the weighted moments of ũ itself; here the sample mean ε̄_t of the noise is subtracted
    first and the weighted spread of ε is measured against its uniform-weight spread (a control variate). Both
    remove only sampling noise (E ε̄ = 0, E tr Ĉ = dU), and they make uniform weights, i.e. a zero residual,
    return the LQR controller exactly, so PILQR then *is* the LQR step:

        k_t = k_LQR,t + L_t Σ_i p_{i,t} (ε_{i,t} − ε̄_t),     Σ_t = m_t^{1/d} Σ_LQR,t,
        m_t = Σ_i p_{i,t} ‖ε_{i,t} − ε̄_t − δ_t‖² / ((1/N) Σ_i ‖ε_{i,t} − ε̄_t‖²),  δ_t = Σ_i p_{i,t} (ε_{i,t} − ε̄_t).

    :param lqr: the controller of the LQR step ``(T, ...)``.
    :param noise: the recorded standard-normal noise ``(N, T, dU)``.
    :param weights: PI2 weights ``(N, T)``.
    :param covariance_damping: d > 0 as above (m_t = 1 where :func:`spread_is_measured` is false); d ≤ 0 takes
        Σ_t = L_t Ĉ_t L_tᵀ with Ĉ_t the weighted covariance of ε.
    """
    centred = noise - noise.mean(axis=0)
    shift = np.einsum("nt,nti->ti", weights, centred)
    k = lqr.k + np.einsum("tij,tj->ti", lqr.chol, shift)
    spread = centred - shift
    if covariance_damping > 0:
        weighted = np.einsum("nt,nti,nti->t", weights, spread, spread)
        uniform = np.einsum("nti,nti->t", centred, centred) / noise.shape[0]
        m = np.where(spread_is_measured(weights), np.maximum(weighted, 1e-300) / np.maximum(uniform, 1e-300), 1.0)
        cov = m[:, None, None] ** (1.0 / covariance_damping) * lqr.cov
    else:
        c_hat = np.einsum("nt,nti,ntj->tij", weights, spread, spread)
        cov = lqr.chol @ c_hat @ np.swapaxes(lqr.chol, -1, -2) + 1e-8 * np.eye(lqr.dU)
    return LinearGaussianController.from_covariance(lqr.K.copy(), k, cov)


def pi2_update(prev: LinearGaussianController, X: np.ndarray, U: np.ndarray, cost: np.ndarray, kl_threshold: float,
               covariance_damping: float, min_temperature: float = 1e-3
               ) -> tuple[LinearGaussianController, np.ndarray, np.ndarray]:
    """One PI2 update of one condition's controller from its samples (the steps of the module docstring).

    :param prev: the controller whose gains are kept and whose feedforward the samples explored, ``(T, ...)``.
    :param X: sampled states ``(N, T, dX)``.
    :param U: sampled actions ``(N, T, dU)``.
    :param cost: per-step costs ``(N, T)``.
    :param kl_threshold: KL(weights ‖ uniform) per step, in nats.
    :param covariance_damping: see :func:`weighted_controller`.
    :param min_temperature: lower bound of η_t.
    :returns: the new controller, the temperatures η_t ``(T,)`` and the weights' KL to uniform ``(T,)``.
    """
    S = cost_to_go(cost)
    eta = pi2_temperature(S, kl_threshold, min_temperature)
    weights = pi2_weights(S, eta)
    actions = U - np.einsum("tij,ntj->nti", prev.K, X)  # the feedforward parts u − K x
    return weighted_controller(prev, actions, weights, covariance_damping), eta, kl_to_uniform(weights)

