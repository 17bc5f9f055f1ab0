"""The KL-constrained LQR step of LQR-FLM (Levine & Abbeel 2014; reference/gps_codebase.md §2.6).

    min_p E_p[Σ_t l_t]  s.t.  KL(p(τ) ‖ p̄(τ)) ≤ ε,

solved through its dual: for a given η the LQR solution of the surrogate (l − η log p̄)/η is the
max-entropy controller N(K x + k, Q̃_uu⁻¹) (:func:`gps_agents.lqr.anchor_surrogate`); η is found by
geometric bisection (warm-started, at most ×10 per step) until |KL − ε| < 0.1 ε. A Q̃_uu that is not
positive definite is fixed by raising η (which pulls Q̃_uu towards the anchor's precision), with the
increment doubling each time, as in the original. All conditions are solved together: one batched
backward pass and one batched forward pass per bisection step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gps_agents.dynamics import LinearGaussianDynamics
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.lqr import (
    backward_pass,
    forward_pass,
    policy_log_quadratic,
    surrogate_from_quadratic,
    trajectory_kl,
)


class PDSearchError(RuntimeError):
    """No positive-definite solution was found even for a very large η."""


@dataclass
class KLStepResult:
    """Outcome of :func:`kl_constrained_step`, one entry per condition."""

    controller: LinearGaussianController  #: the new controllers ``(M, T, ...)``
    eta: np.ndarray  #: the dual variables found ``(M,)``
    kl: np.ndarray  #: KL(p_new ‖ p_prev) achieved ``(M,)``
    passes: np.ndarray  #: backward/forward passes used ``(M,)``
    converged: np.ndarray  #: whether |KL − ε| < tol·ε (or the constraint was inactive) ``(M,)``


def stack_dynamics(dynamics: list[LinearGaussianDynamics]) -> tuple[np.ndarray, ...]:
    """F, f, D, x0_mean, x0_cov of several conditions stacked on a leading axis."""
    return tuple(np.stack([getattr(d, name) for d in dynamics]) for name in ("F", "f", "D", "x0_mean", "x0_cov"))


def kl_constrained_step(prev: LinearGaussianController, dynamics: list[LinearGaussianDynamics], C: np.ndarray,
                        c: np.ndarray, epsilon: np.ndarray, eta0: np.ndarray, min_eta: float = 1e-8,
                        max_eta: float = 1e16, max_iter: int = 50, del0: float = 1e-4, tol: float = 0.1,
                        iteration: int | None = None) -> KLStepResult:
    """One LQR-FLM update of M controllers.

    :param prev: anchors p̄ (the previous controllers) ``(M, T, ...)``.
    :param dynamics: fitted dynamics per condition.
    :param C: cost Hessians ``(M, T, n, n)`` (absolute coordinates).
    :param c: cost gradients ``(M, T, n)``.
    :param epsilon: KL bounds ``(M,)``.
    :param eta0: warm starts of η ``(M,)``.
    :param min_eta: lower end of the η bracket.
    :param max_eta: upper end of the η bracket.
    :param max_iter: bisection steps.
    :param del0: first increment of η when Q̃_uu is not positive definite.
    :param tol: relative KL tolerance.
    :param iteration: the algorithm's iteration, for error messages.
    :raises PDSearchError: naming the condition (and iteration) if no PD solution exists for any η.
    """
    F, f, D, x0_mean, x0_cov = stack_dynamics(dynamics)
    M = len(eta0)
    eta = np.clip(np.asarray(eta0, dtype=np.float64).copy(), min_eta, max_eta)
    lo, hi = np.full(M, min_eta), np.full(M, max_eta)
    epsilon = np.asarray(epsilon, dtype=np.float64)
    done = np.zeros(M, dtype=bool)
    passes = np.zeros(M, dtype=np.int64)
    kl = np.full(M, np.inf)
    best = prev.copy()
    log_quadratic = policy_log_quadratic(prev)[:2]  # −log p̄ as (M, v), the same for every η
    for _ in range(max_iter):
        active = np.flatnonzero(~done)
        if active.size == 0:
            break
        new, eta_used, extra, last_failed = _pd_backward([q[active] for q in log_quadratic], F[active], f[active],
                                                         C[active], c[active], eta[active], max_eta, del0, active,
                                                         iteration)
        # η at or below a value that failed the PD test is never tried again
        lo[active] = np.where(np.isfinite(last_failed), np.maximum(lo[active], last_failed), lo[active])
        eta[active] = eta_used
        passes[active] += 1 + extra
        marginals = forward_pass(new, F[active], f[active], D[active], x0_mean[active], x0_cov[active])
        kl_a = trajectory_kl(new, prev[active], marginals).sum(-1)
        for name in ("K", "k", "cov", "chol", "precision"):
            getattr(best, name)[active] = getattr(new, name)
        kl[active] = kl_a
        con = kl_a - epsilon[active]
        ok = np.abs(con) < tol * epsilon[active]
        inactive = (con < 0) & (eta[active] <= min_eta * (1 + 1e-12))  # the unconstrained optimum fits in ε
        done[active[ok | inactive]] = True
        step_down = active[(con < 0) & ~ok & ~inactive]  # η too large: the step is too timid
        hi[step_down] = eta[step_down]
        eta[step_down] = np.maximum(np.sqrt(lo[step_down] * hi[step_down]), 0.1 * hi[step_down])
        step_up = active[(con > 0) & ~ok]  # η too small: the step is too far
        lo[step_up] = eta[step_up]
        eta[step_up] = np.minimum(np.sqrt(lo[step_up] * hi[step_up]), 10.0 * lo[step_up])
    return KLStepResult(best, eta, kl, passes, done)


def _pd_backward(log_quadratic, F, f, C, c, eta, max_eta, del0, conditions, iteration):
    """Backward pass at η, raising η where Q̃_uu is not PD (only those conditions are solved again).

    The increment starts at max(del0, η/10) and doubles (the original's started at del0 = 1e-4 whatever
    η was, so a fix at η ≈ 1 took a dozen passes). Returns the controllers, the η used, the extra passes
    and the last η that failed (or NaN).
    """
    eta = eta.copy()
    extra = np.zeros(len(eta), dtype=np.int64)
    last_failed = np.full(len(eta), np.nan)
    result = backward_pass(F, f, *surrogate_from_quadratic(C, c, *log_quadratic, eta))
    K, k, Quu, status = result.K, result.k, result.Quu, result.failed_step.copy()
    delta = np.maximum(del0, 0.1 * eta)
    while np.any(status >= 0):
        failed = np.flatnonzero(status >= 0)
        last_failed[failed] = eta[failed]
        eta[failed] += delta[failed]
        delta[failed] *= 2.0
        extra[failed] += 1
        too_large = failed[eta[failed] >= max_eta]
        if too_large.size:
            m = int(conditions[too_large[0]])
            where = f" at iteration {iteration}" if iteration is not None else ""
            raise PDSearchError(
                f"Condition {m}{where}: no positive-definite LQR solution even for η = {max_eta:g} (failing step "
                f"{int(status[too_large[0]])}). The cost or the fitted dynamics are not usable there: check for "
                "NaN/Inf in the samples or a non-convex cost term."
            )
        quad = [q[failed] for q in log_quadratic]
        retry = backward_pass(F[failed], f[failed], *surrogate_from_quadratic(C[failed], c[failed], *quad, eta[failed]))
        K[failed], k[failed], Quu[failed], status[failed] = retry.K, retry.k, retry.Quu, retry.failed_step
    return LinearGaussianController.from_precision(K, k, Quu), eta, extra, last_failed
