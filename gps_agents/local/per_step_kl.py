"""The LQR step with one KL bound per time step (PILQR's ``cons_per_step``; reference/gps_codebase.md §2.6).

    min_p E_p[Σ_t l_t]  s.t.  E_{x_t ~ p}[KL(p(u_t|x_t) ‖ p̄(u_t|x_t))] ≤ ε_t  for every t,

through its dual with a vector η. For given η the Lagrangian Σ_t E[l_t − η_t log p̄(u_t|x_t)] − η_t H(p_t) is
minimised exactly by max-entropy LQR on the surrogate l̃_t = l_t − η_t log p̄ (:func:`backward_pass` on
C_t + η_t·PKLm_t, c_t + η_t·PKLv_t): K_t = −Q̃_uu⁻¹Q̃_ux, k_t = −Q̃_uu⁻¹Q̃_u, Σ_t = η_t Q̃_uu⁻¹. With every η_t
equal this *is* LQR-FLM's global step. (The original instead propagated the true-cost value of the new
controller, Λ_t = Q_uu/η_t + P̄_t; on the GPS costs, whose log term makes the Hessian indefinite near the
target, that value blew up on Insertion2D until no η_t ≤ 10¹⁶ gave a PD Λ_0. The KL terms in the soft value
keep it bounded, and raising η_t fixes a non-PD Q̃_uu as in the global search.)

η is found per step by the same geometric bisection as the global search (at most ×10 per step), all steps
at once; the steps interact (KL_t depends on every η through the state marginals and the value function),
so where bisection has not met every |KL_t − ε_t| < tol·ε_t after ``bisection_rounds``, Adam ascends the dual
(gradient KL_t − ε_t, as the original) — here on log η, so one step size suits every scale of η (the
original's α = 0.005 on η itself barely moves an η of 10³). A Q̃_uu that is not positive definite raises
that step's η_t and those of the steps after it (the original raised only η_t), the increments doubling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps_agents.dynamics import LinearGaussianDynamics
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.local.kl_step import PDSearchError, stack_dynamics
from gps_agents.lqr import backward_pass, policy_log_quadratic, state_marginals, trajectory_kl


@dataclass
class PerStepKLResult:
    """Outcome of :func:`per_step_kl_step`, leading axis the conditions."""

    controller: LinearGaussianController  #: the new controllers ``(M, T, ...)``
    eta: np.ndarray  #: dual variables ``(M, T)``
    kl: np.ndarray  #: per-step KL achieved ``(M, T)``
    passes: np.ndarray  #: backward/forward passes used ``(M,)``
    converged: np.ndarray  #: every step within tolerance (or inactive) ``(M,)``; where not, the result is the
    #: boldest iterate of the search that kept every KL_t ≤ (1 + tol) ε_t (at worst the anchor itself)
    kept: np.ndarray  #: given up on (``keep_if_no_pd``: no η_t gave a PD solution), its controller the anchor ``(M,)``


def per_step_backward(F: np.ndarray, f: np.ndarray, C: np.ndarray, c: np.ndarray, anchor: LinearGaussianController,
                      eta: np.ndarray, log_quadratic: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[LinearGaussianController, np.ndarray]:
    """The backward pass of the per-step Lagrangian at η, batched over a leading axis.

    :param F: dynamics ``(M, T, dX, n)``.
    :param f: offsets ``(M, T, dX)``.
    :param C: cost Hessians ``(M, T, n, n)``, absolute coordinates.
    :param c: cost gradients ``(M, T, n)``.
    :param anchor: p̄ ``(M, T, ...)``.
    :param eta: ``(M, T)``.
    :param log_quadratic: −log p̄ as ``(M, v)`` of :func:`policy_log_quadratic`, when a search has it already.
    :returns: the controllers and each condition's first step (from the end) whose Q̃_uu was not positive
        definite, or -1 (``(M,)``); a failed condition's controller is not valid.
    """
    M_kl, v_kl = policy_log_quadratic(anchor)[:2] if log_quadratic is None else log_quadratic
    C_tilde = C + eta[..., None, None] * M_kl
    c_tilde = c + eta[..., None] * v_kl
    result = backward_pass(F, f, C_tilde, c_tilde)
    precision = result.Quu / eta[..., None, None]
    ok = result.failed_step < 0
    precision[~ok] = anchor.precision[~ok]  # placeholders, so the controller can be built; never used
    return LinearGaussianController.from_precision(result.K, result.k, precision), result.failed_step


def per_step_kl_step(prev: LinearGaussianController, dynamics: list[LinearGaussianDynamics], C: np.ndarray,
                     c: np.ndarray, epsilon: np.ndarray, eta0: np.ndarray, min_eta: float = 1e-8, max_eta: float = 1e16,
                     bisection_rounds: int = 20, adam_steps: int = 200, adam_lr: float = 0.1, del0: float = 1e-4,
                     tol: float = 0.1, iteration: int | None = None, keep_if_no_pd: bool = False) -> PerStepKLResult:
    """One per-step-KL LQR update of M controllers.

    :param prev: anchors p̄ ``(M, T, ...)``.
    :param dynamics: fitted dynamics per condition.
    :param C: cost Hessians ``(M, T, n, n)``.
    :param c: cost gradients ``(M, T, n)``.
    :param epsilon: KL bounds ε_t ``(M, T)``.
    :param eta0: warm starts ``(M, T)``.
    :param min_eta: lower end of the η bracket.
    :param max_eta: upper end of the η bracket.
    :param bisection_rounds: rounds of per-step geometric bisection (the original's 20).
    :param adam_steps: Adam steps on log η afterwards where bisection did not converge (the original's 200).
    :param adam_lr: Adam's step size on log η.
    :param del0: first increment of η_t when Λ_t is not positive definite.
    :param tol: relative tolerance on every KL_t.
    :param iteration: the algorithm's iteration, for error messages.
    :param keep_if_no_pd: where no η_t ≤ ``max_eta`` gives a PD solution, return that condition's anchor unchanged
        (the step's limit as every η_t → ∞; KL 0, not converged) instead of raising, as
        :func:`~gps_agents.local.kl_step.kl_constrained_step` does; the other conditions are searched as usual.
        Its η comes back as the warm start it came in with, not ``max_eta``: the PD fix's first increment is
        0.1 η, so a warm start at ``max_eta`` would give up again after a few failures.
    :raises PDSearchError: naming the condition and step if no η_t ≤ ``max_eta`` gives a PD solution (unless
        ``keep_if_no_pd``).
    """
    F, f, D, x0_mean, x0_cov = stack_dynamics(dynamics)
    M, T = epsilon.shape
    log_quadratic = policy_log_quadratic(prev)[:2]  # the same for every η
    epsilon = np.asarray(epsilon, dtype=np.float64)
    eta = np.clip(np.asarray(eta0, dtype=np.float64).copy(), min_eta, max_eta)
    lo, hi = np.full((M, T), min_eta), np.full((M, T), max_eta)
    passes = np.zeros(M, dtype=np.int64)
    delta = np.maximum(del0, 0.1 * eta)
    kept = np.zeros(M, dtype=bool)  #: conditions given up on (keep_if_no_pd): they return their anchor

    def evaluate(eta):
        """Backward (with the PD fix) and forward pass at η; returns the controller, η used and KL_t."""
        while True:
            new, failed_step = per_step_backward(F, f, C, c, prev, eta, log_quadratic)
            passes[:] += 1
            bad = np.flatnonzero((failed_step >= 0) & ~kept)
            if bad.size == 0:
                break
            eta = eta.copy()
            t_bad = failed_step[bad]
            lo[bad, t_bad] = np.maximum(lo[bad, t_bad], eta[bad, t_bad])  # never try a failing η_t again
            # raise η_t and every later η_s: Q̃_uu,t is the sum of step t's cost, η_t P̄_t and the value of the
            # steps after it, which an indefinite cost (the GPS log term) can make arbitrarily negative through
            # small later η (Insertion2D: no η_t ≤ 1e16 alone sufficed); the KL terms η_s K̄ᵀP̄K̄ bound it
            for m, t in zip(bad, t_bad, strict=True):
                eta[m, t:] = np.minimum(eta[m, t:] + delta[m, t:], max_eta)
                delta[m, t:] = np.minimum(2.0 * delta[m, t:], max_eta)
            over = eta[bad, t_bad] >= max_eta
            if over.any() and keep_if_no_pd:
                kept[bad[over]] = True
            elif over.any():
                m, t = int(bad[over][0]), int(t_bad[over][0])
                where = f" at iteration {iteration}" if iteration is not None else ""
                raise PDSearchError(f"Condition {m}{where}: no positive-definite per-step LQR solution at step {t} "
                                    f"even for η = {max_eta:g}; check the cost and the fitted dynamics for NaN/Inf.")
        new[kept] = prev[kept]  # a kept condition is its anchor
        marginals = state_marginals(new, F, f, D, x0_mean, x0_cov)
        kl = trajectory_kl(new, prev, marginals)
        # remember each condition's boldest iterate that keeps every step within its bound
        feasible = np.all(kl <= (1 + tol) * epsilon, axis=1) & (kl.sum(1) > safe_kl) & ~kept
        safe[feasible] = new[feasible]
        safe_kl[feasible], safe_eta[feasible] = kl[feasible].sum(1), eta[feasible]
        return new, eta, kl

    def status(eta, kl):
        con = kl - epsilon
        ok = np.abs(con) < tol * epsilon
        inactive = (con < 0) & (eta <= min_eta * (1 + 1e-12))
        return con, ok | inactive | kept[:, None]  # nothing left to search where a condition is kept

    safe, safe_kl, safe_eta = prev.copy(), np.zeros(M), eta.copy()  # the anchor itself is always feasible
    new, eta, kl = evaluate(eta)
    con, ok = status(eta, kl)
    for _ in range(bisection_rounds):
        if ok.all():
            break
        down = (con < 0) & ~ok  # η_t too large: that step is too timid
        hi[down] = eta[down]
        eta[down] = np.maximum(np.sqrt(lo[down] * hi[down]), 0.1 * hi[down])
        up = (con > 0) & ~ok
        lo[up] = eta[up]
        eta[up] = np.minimum(np.sqrt(lo[up] * hi[up]), 10.0 * lo[up])
        new, eta, kl = evaluate(eta)
        con, ok = status(eta, kl)
    if not ok.all():
        new, eta, kl, con, ok = _adam_refine(evaluate, status, new, eta, kl, con, ok, epsilon, min_eta, max_eta,
                                             adam_steps, adam_lr)
    converged = ok.all(axis=1) & ~kept
    eta[kept], kl[kept] = np.clip(np.asarray(eta0, dtype=np.float64), min_eta, max_eta)[kept], 0.0
    if not (converged | kept).all():
        # an unconverged search can end far outside the bounds (on a fitted model whose closed loop is unstable,
        # the state marginals and with them KL_t explode: 1.7e8 nats on Insertion2D): take the boldest
        # feasible iterate seen instead, or the anchor, and let the next iteration try again
        bad = ~converged & ~kept
        new[bad] = safe[bad]
        eta[bad] = safe_eta[bad]
        kl[bad] = trajectory_kl(new[bad], prev[bad], state_marginals(new[bad], F[bad], f[bad], D[bad], x0_mean[bad],
                                                                    x0_cov[bad]))
    return PerStepKLResult(new, eta, kl, passes, converged, kept)


def _adam_refine(evaluate, status, new, eta, kl, con, ok, epsilon, min_eta, max_eta, steps, lr):
    """Adam ascent of the dual on log η (gradient (KL_t − ε_t)/ε_t), for the conditions not yet converged."""
    active = ~ok.all(axis=1)
    log_eta = np.log(eta)
    m1 = np.zeros_like(log_eta)
    m2 = np.zeros_like(log_eta)
    beta1, beta2, eps = 0.9, 0.999, 1e-8
    for i in range(1, steps + 1):
        g = np.where(active[:, None], con / epsilon, 0.0)
        m1 = beta1 * m1 + (1 - beta1) * g
        m2 = beta2 * m2 + (1 - beta2) * g * g
        step = lr * (m1 / (1 - beta1 ** i)) / (np.sqrt(m2 / (1 - beta2 ** i)) + eps)
        log_eta = np.clip(log_eta + step, np.log(min_eta), np.log(max_eta))
        trial, eta_used, kl_trial = evaluate(np.exp(log_eta))
        log_eta = np.log(eta_used)
        con_trial, ok_trial = status(eta_used, kl_trial)
        # keep each condition's controller from this step (conditions are independent)
        new[active] = trial[active]
        eta[active], kl[active], con[active], ok[active] = eta_used[active], kl_trial[active], con_trial[active], \
            ok_trial[active]
        active = active & ~ok.all(axis=1)
        if not active.any():
            break
    return new, eta, kl, con, ok
