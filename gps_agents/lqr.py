"""The linear-Gaussian core: LQR backward pass, forward pass, expected cost and trajectory KL.

Everything works on a quadratic surrogate of the cost in y = [x; u] (n = dX + dU),

    l_t(y) ≈ ½ yᵀ C_t y + c_tᵀ y + cc_t,

and on linear-Gaussian dynamics x_{t+1} ~ N(F_t y_t + f_t, D_t), with T states x_0..x_{T-1} and T
actions (the GPS convention: the cost of x_{T-1} is the terminal cost and V_T = 0). Arrays may carry
leading batch axes (one per condition); a batch is solved by one call.

* :func:`backward_pass` — Riccati recursion (compiled, see :mod:`gps_agents.riccati`) with optional
  Levenberg-Marquardt regularisation of Q_uu, box limits on u (a box QP per step, Tassa et al. 2014) and
  second-order dynamics terms (DDP).
* :func:`anchor_surrogate` — the KL-regularised surrogate (c − η log p̄(u|x)) / (η + ν) of LQR-FLM,
  MDGPS and PILQR (reference/gps_codebase.md §2.6); its LQR solution is the max-entropy controller
  N(K x + k, Q̃_uu⁻¹) given by :func:`controller_from_backward`. :func:`policy_weighted_surrogate` adds a
  per-step weighted KL to a second reference (GPS, BADMM).
* :func:`state_marginals`, :func:`forward_pass` — state (state-action) marginals under a TVLG controller
  and linear-Gaussian dynamics.
* :func:`expected_cost` — the Laplace estimate E[l_t] under those marginals.
* :func:`trajectory_kl` — KL(p_new(τ) ‖ p_old(τ)) for two controllers sharing dynamics and x_0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController, symmetrize
from gps_agents.riccati import backward_batch, backward_batch_parallel

#: batches at least this large run on numba's threads (LQR-FLM's 4 conditions at dX=26: 7.9 -> 4.4 ms; a single
#: problem stays serial, where a pool wake-up costs more than it saves)
PARALLEL_MIN_BATCH = 4


class BackwardResult(NamedTuple):
    """Output of :func:`backward_pass` (leading batch axes as in the input)."""

    K: np.ndarray  #: gains ``(..., T, dU, dX)``
    k: np.ndarray  #: feedforward ``(..., T, dU)``
    Quu: np.ndarray  #: regularised Q_uu ``(..., T, dU, dU)``, the controller's precision
    Vxx: np.ndarray  #: value Hessians ``(..., T, dX, dX)``
    Vx: np.ndarray  #: value gradients ``(..., T, dX)``
    expected_reduction: np.ndarray  #: ``(..., 2)``: Σ kᵀQ_u and ½ Σ kᵀQ_uu k
    failed_step: np.ndarray  #: ``(...)`` int: -1, or the step whose Q_uu was not positive definite

    @property
    def ok(self) -> bool:
        return bool(np.all(self.failed_step < 0))


class StateActionMarginals(NamedTuple):
    """Gaussian marginals of y_t = [x_t; u_t]."""

    mean: np.ndarray  #: ``(..., T, n)``
    cov: np.ndarray  #: ``(..., T, n, n)``


def backward_pass(
    F: np.ndarray,
    f: np.ndarray,
    C: np.ndarray,
    c: np.ndarray,
    reg: float | np.ndarray = 0.0,
    u_lower: np.ndarray | None = None,
    u_upper: np.ndarray | None = None,
    k_init: np.ndarray | None = None,
    dynamics_hessians: np.ndarray | None = None,
    control_noise: np.ndarray | None = None,
    u_nominal: np.ndarray | None = None,
) -> BackwardResult:
    """Solve the LQR problem backwards in time.

    :param F: dynamics matrices ``(..., T, dX, n)``; F at t = T-1 is unused (V_T = 0).
    :param f: dynamics offsets ``(..., T, dX)``.
    :param C: cost Hessians ``(..., T, n, n)``.
    :param c: cost gradients ``(..., T, n)``.
    :param reg: μ added to the diagonal of Q_uu before the gains are computed (scalar or per batch).
    :param u_lower: lower bounds on u (in the coordinates of the problem) ``(..., T, dU)``; enables
        the box QP together with ``u_upper``.
    :param u_upper: upper bounds on u ``(..., T, dU)``.
    :param k_init: warm start of the box QP ``(..., T, dU)`` (default zeros).
    :param dynamics_hessians: second derivatives of the dynamics ``(..., T, dX, n, n)`` (DDP).
    :param control_noise: variances ``(dU,)`` of multiplicative control noise x' += F_u diag(u) ε (iLQG,
        Todorov & Li 2005); needs ``u_nominal``, the absolute actions around which δu is taken.
    :param u_nominal: ``(..., T, dU)`` nominal actions (only used with ``control_noise``).
    :return: :class:`BackwardResult`; check ``failed_step`` (a non-PD Q_uu stops the pass).
    """
    F = np.ascontiguousarray(F, dtype=np.float64)
    batch = F.shape[:-3]
    T, dX, n = F.shape[-3:]
    dU = n - dX
    B = int(np.prod(batch))

    def flat(a, shape):
        full = (*batch, *shape)
        # conversions cost microseconds each, as much as a small pass: only when needed
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == full and a.flags.c_contiguous):
            a = np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), full))
        return a.reshape(B, *shape)

    Fb, fb, Cb, cb = flat(F, (T, dX, n)), flat(f, (T, dX)), flat(C, (T, n, n)), flat(c, (T, n))
    use_box = u_lower is not None or u_upper is not None
    lower = flat(-np.inf if u_lower is None else u_lower, (T, dU))
    upper = flat(np.inf if u_upper is None else u_upper, (T, dU))
    use_hessian = dynamics_hessians is not None
    H = flat(dynamics_hessians, (T, dX, n, n)) if use_hessian else np.zeros((B, T, 0, 0, 0))
    regb = flat(reg, ())
    noise_u = np.zeros(dU) if control_noise is None else np.ascontiguousarray(control_noise, dtype=np.float64)
    u_nom = flat(0.0 if u_nominal is None else u_nominal, (T, dU))
    K = np.zeros((B, T, dU, dX))
    k = flat(0.0 if k_init is None else k_init, (T, dU)).copy()
    Quu = np.zeros((B, T, dU, dU))
    Vxx = np.zeros((B, T, dX, dX))
    Vx = np.zeros((B, T, dX))
    dV = np.zeros((B, 2))
    status = np.empty(B, dtype=np.int64)
    solve = backward_batch_parallel if B >= PARALLEL_MIN_BATCH else backward_batch
    solve(Fb, fb, Cb, cb, regb, H, use_hessian, noise_u, u_nom, lower, upper, use_box, K, k, Quu, Vxx, Vx, dV, status)
    return BackwardResult(
        K.reshape(*batch, T, dU, dX), k.reshape(*batch, T, dU), Quu.reshape(*batch, T, dU, dU),
        Vxx.reshape(*batch, T, dX, dX), Vx.reshape(*batch, T, dX), dV.reshape(*batch, 2), status.reshape(batch),
    )


def controller_from_backward(result: BackwardResult) -> LinearGaussianController:
    """The max-entropy controller N(K x + k, Q_uu⁻¹) of a successful backward pass."""
    return LinearGaussianController.from_precision(result.K, result.k, result.Quu)


def policy_log_quadratic(anchor: LinearGaussianController) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """−log p̄(u|x) as a quadratic in y = [x; u]: ½ yᵀ M y + vᵀ y + const.

    :return: ``(M (..., T, n, n), v (..., T, n), c (..., T))`` with M = [[K̄ᵀP̄K̄, −K̄ᵀP̄], [−P̄K̄, P̄]],
        v = [K̄ᵀP̄k̄; −P̄k̄] and c = ½ k̄ᵀP̄k̄ + ½ log|2πΣ̄| (the constant matters for the KL).
    """
    K, k, P = anchor.K, anchor.k, anchor.precision
    PK = P @ K
    M = np.concatenate(
        [np.concatenate([np.swapaxes(K, -1, -2) @ PK, -np.swapaxes(PK, -1, -2)], axis=-1),
         np.concatenate([-PK, P], axis=-1)],
        axis=-2,
    )
    Pk = np.einsum("...ij,...j->...i", P, k)
    v = np.concatenate([np.einsum("...ji,...j->...i", K, Pk), -Pk], axis=-1)
    logdet = 2.0 * np.log(np.diagonal(anchor.chol, axis1=-2, axis2=-1)).sum(-1)
    const = 0.5 * np.einsum("...i,...i->...", k, Pk) + 0.5 * (logdet + anchor.dU * np.log(2.0 * np.pi))
    return symmetrize(M), v, const


def anchor_surrogate(
    C: np.ndarray, c: np.ndarray, anchor: LinearGaussianController, eta: float | np.ndarray, nu: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The KL-regularised surrogate cost (l(y) − η log p̄(u|x)) / (η + ν) as ``(C̃, c̃)``.

    :param C: cost Hessians ``(..., T, n, n)``.
    :param c: cost gradients ``(..., T, n)``.
    :param anchor: the controller p̄ the step stays close to (previous controller or policy linearisation).
    :param eta: dual variable η of the KL constraint; scalar or one per batch element.
    :param nu: max-entropy weight ν (0 for plain LQR-FLM).
    """
    M, v, _ = policy_log_quadratic(anchor)
    return surrogate_from_quadratic(C, c, M, v, eta, nu)


def surrogate_from_quadratic(C: np.ndarray, c: np.ndarray, M: np.ndarray, v: np.ndarray, eta: float | np.ndarray,
                             nu: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`anchor_surrogate` from −log p̄ already written as ``(M, v)`` (:func:`policy_log_quadratic`),
    for dual searches that try many η with one anchor."""
    eta = np.asarray(eta, dtype=np.float64)
    scale = 1.0 / (eta + nu)
    w = eta * scale
    return (C * scale[..., None, None, None] + M * w[..., None, None, None],
            c * scale[..., None, None] + v * w[..., None, None])


def policy_weighted_surrogate(C: np.ndarray, c: np.ndarray, M: np.ndarray, v: np.ndarray, eta: float,
                              M_policy: np.ndarray, v_policy: np.ndarray,
                              weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The surrogate (l − η log p̄ − ν_t log π̄) / (η + ν_t) of GPS and BADMM (reference/gps_codebase.md §2.12),
    with a per-step weight ν_t on the KL to a second reference π̄ (the policy's linearisation).

    Its LQR solution is p(u|x) ∝ exp(−Q_t / (η + ν_t)): the entropy term of step t carries η + ν_t, so each
    step has its own temperature. Dividing step t by its own η + ν_t would put the factor (η + ν_{t+1})/(η + ν_t)
    on the value of the next step (the original multiplied it in inside its backward pass). We divide every
    step by one common η + mean_t ν_t instead, which leaves the backward pass as it is (gains and values are
    those of the unnormalised problem, scaled), and return the per-step factor that turns its Q̃_uu into the
    controller's precision Q_uu / (η + ν_t). With ν = 0 the surrogate and the factor (exactly 1) are those of
    :func:`surrogate_from_quadratic`, to the bit.

    :param C: cost Hessians ``(T, n, n)`` (Lagrange terms already folded in, if any).
    :param c: cost gradients ``(T, n)``.
    :param M: −log p̄ as a quadratic (:func:`policy_log_quadratic`) ``(T, n, n)``.
    :param v: its linear term ``(T, n)``.
    :param eta: η of the KL bound to p̄.
    :param M_policy: −log π̄ as a quadratic ``(T, n, n)``.
    :param v_policy: its linear term ``(T, n)``.
    :param weight: ν_t ≥ 0 ``(T,)``.
    :returns: ``(C̃, c̃, factor)``; the controller's precision at step t is factor_t · Q̃_uu,t.
    """
    weight = np.asarray(weight, dtype=np.float64)
    common = eta + weight.mean()
    scale = 1.0 / common
    w_eta, w_policy = eta * scale, weight * scale
    C_tilde = C * scale + M * w_eta + M_policy * w_policy[:, None, None]
    c_tilde = c * scale + v * w_eta + v_policy * w_policy[:, None]
    return C_tilde, c_tilde, common / (eta + weight)


class StateMarginals(NamedTuple):
    """Gaussian marginals of the states x_t alone."""

    mean: np.ndarray  #: ``(..., T, dX)``
    cov: np.ndarray  #: ``(..., T, dX, dX)``


def state_marginals(
    controller: LinearGaussianController,
    F: np.ndarray,
    f: np.ndarray,
    D: np.ndarray | None,
    x0_mean: np.ndarray,
    x0_cov: np.ndarray,
) -> StateMarginals:
    """Propagate the Gaussian state marginals through time (what :func:`trajectory_kl` needs; the η searches
    call this, not :func:`forward_pass`, and skip assembling the joint with the actions).

    :param controller: TVLG controller ``(..., T, dU, dX)``.
    :param F: dynamics ``(..., T, dX, n)``.
    :param f: offsets ``(..., T, dX)``.
    :param D: process-noise covariances ``(..., T, dX, dX)`` or ``None`` for none.
    :param x0_mean: initial-state means ``(..., dX)``.
    :param x0_cov: initial-state covariances ``(..., dX, dX)``.
    """
    K, k, S = controller.K, controller.k, controller.cov
    T, dX = K.shape[-3], K.shape[-1]
    batch = np.broadcast_shapes(K.shape[:-3], F.shape[:-3], np.shape(x0_mean)[:-1])
    # The closed loop is x' = M_t x + b_t + noise with M_t = F_x + F_u K_t, b_t = F_u k_t + f_t and noise
    # covariance Q_t = F_u S_t F_uᵀ + D_t (all t at once). F_u is copied to contiguous memory: numpy's matmul
    # takes a slow non-BLAS loop on strided operands.
    Fu = np.ascontiguousarray(F[..., dX:])
    M = F[..., :dX] + Fu @ K
    b = (Fu @ k[..., None])[..., 0] + f
    Q = Fu @ S @ np.swapaxes(Fu, -1, -2)
    if D is not None:
        Q += D
    mu_x = np.empty((*batch, T, dX))
    sig_x = np.empty((*batch, T, dX, dX))
    mu_x[..., 0, :] = x0_mean
    sig_x[..., 0, :, :] = x0_cov
    for t in range(T - 1):
        Mt = M[..., t, :, :]
        mu_x[..., t + 1, :] = (Mt @ mu_x[..., t, :, None])[..., 0] + b[..., t, :]
        sig_x[..., t + 1, :, :] = Mt @ sig_x[..., t, :, :] @ np.swapaxes(Mt, -1, -2) + Q[..., t, :, :]
    return StateMarginals(mu_x, symmetrize(sig_x))


def forward_pass(controller: LinearGaussianController, F: np.ndarray, f: np.ndarray, D: np.ndarray | None,
                 x0_mean: np.ndarray, x0_cov: np.ndarray) -> StateActionMarginals:
    """Propagate the Gaussian state-action marginals through time (arguments as :func:`state_marginals`)."""
    K, k, S = controller.K, controller.k, controller.cov
    mu_x, sig_x = state_marginals(controller, F, f, D, x0_mean, x0_cov)
    dX, dU = K.shape[-1], K.shape[-2]
    # the joint of y = [x; u] by blocks: Σ_ux = K Σ_x, Σ_uu = K Σ_x Kᵀ + S (cheaper than [I; K] Σ_x [I; K]ᵀ)
    KS = K @ sig_x
    mean = np.empty((*mu_x.shape[:-1], dX + dU))
    mean[..., :dX] = mu_x
    mean[..., dX:] = (K @ mu_x[..., None])[..., 0] + k
    cov = np.empty((*sig_x.shape[:-2], dX + dU, dX + dU))
    cov[..., :dX, :dX] = sig_x
    cov[..., dX:, :dX] = KS
    cov[..., :dX, dX:] = np.swapaxes(KS, -1, -2)
    cov[..., dX:, dX:] = KS @ np.swapaxes(K, -1, -2) + S
    return StateActionMarginals(mean, cov)


def expected_cost(marginals: StateActionMarginals, C: np.ndarray, c: np.ndarray,
                  cc: np.ndarray | float = 0.0) -> np.ndarray:
    """E[½ yᵀCy + cᵀy + cc] per step under Gaussian marginals: cc + ½ tr(ΣC) + ½ μᵀCμ + μᵀc → ``(..., T)``."""
    mu, sig = marginals
    quad = (mu[..., None, :] @ C @ mu[..., :, None])[..., 0, 0]
    return cc + 0.5 * np.sum(sig * np.swapaxes(C, -1, -2), axis=(-2, -1)) + 0.5 * quad + np.sum(mu * c, axis=-1)


def trajectory_kl(new: LinearGaussianController, old: LinearGaussianController,
                  marginals: StateActionMarginals | StateMarginals) -> np.ndarray:
    """Per-step E_{x_t ~ p_new}[KL(p_new(u_t|x_t) ‖ p_old(u_t|x_t))] → ``(..., T)``.

    With shared dynamics and initial state, the sum over t is KL(p_new(τ) ‖ p_old(τ)).

    :param new: the controller whose state marginals are given.
    :param old: the reference controller.
    :param marginals: :func:`state_marginals` (or :func:`forward_pass`, whose state part is used) of ``new``.
    """
    dX = new.dX
    mu_x = marginals.mean[..., :dX]
    sig_x = marginals.cov[..., :dX, :dX]
    dK = new.K - old.K
    dm = (dK @ mu_x[..., None])[..., 0] + new.k - old.k
    P = old.precision
    logdet_new = 2.0 * np.log(np.diagonal(new.chol, axis1=-2, axis2=-1)).sum(-1)
    logdet_old = 2.0 * np.log(np.diagonal(old.chol, axis1=-2, axis2=-1)).sum(-1)
    trace_cov = np.sum(P * new.cov, axis=(-2, -1))  # tr(P Σ_new), both symmetric
    mahalanobis = (dm[..., None, :] @ P @ dm[..., :, None])[..., 0, 0]
    trace_gain = np.sum((P @ dK @ sig_x) * dK, axis=(-2, -1))  # tr(ΔKᵀ P ΔK Σ_x)
    kl = 0.5 * (trace_cov - new.dU + logdet_old - logdet_new + mahalanobis + trace_gain)
    return np.maximum(kl, 0.0)
