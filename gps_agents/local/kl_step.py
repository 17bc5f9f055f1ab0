"""The KL-constrained LQR step of LQR-FLM (Levine & Abbeel 2014; reference/gps_codebase.md §2.6).

    min_p E_p[Σ_t l_t]  s.t.  KL(p(τ) ‖ p̄(τ)) ≤ ε,

solved through its dual: for a given η the LQR solution of the surrogate (l − η log p̄)/η is the
max-entropy controller N(K x + k, Q̃_uu⁻¹) (:func:`gps_agents.lqr.anchor_surrogate`); η is found by
geometric bisection (warm-started, at most ×10 per step) until |KL − ε| < 0.1 ε. A Q̃_uu that is not
positive definite is fixed by raising η (which pulls Q̃_uu towards the anchor's precision), with the
increment doubling each time, as in the original. Each condition has its own search (one backward and one
forward pass per bisection step).

GPS and BADMM add a second, per-step weighted KL term to the policy's linearisation π̄ (``policy``,
``policy_weight``): the surrogate becomes (l − η log p̄ − ν_t log π̄) / (η + ν_t)
(:func:`~gps_agents.lqr.policy_weighted_surrogate`), while the bound ε stays on the KL to p̄.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from gps_agents.dynamics import LinearGaussianDynamics
from gps_agents.linear_gaussian import LinearGaussianController, stack_controllers
from gps_agents.lqr import (
    backward_pass,
    policy_log_quadratic,
    policy_weighted_surrogate,
    state_marginals,
    surrogate_from_quadratic,
    trajectory_kl,
)
from gps_agents.parallel import condition_map


class PDSearchError(RuntimeError):
    """No positive-definite solution was found even for a very large η.

    :param passes: backward passes spent on the search before giving up (reported for a kept condition).
    """

    def __init__(self, message: str, passes: int = 0) -> None:
        super().__init__(message)
        self.passes = int(passes)


def warn_if_kept(kept: np.ndarray, iteration: int | None) -> None:
    """Warn that the conditions in ``kept`` (a step's ``kept``) found no PD solution, so their LQR step is the
    anchor (PILQR's PI2 half still re-weights it)."""
    if np.any(kept):
        warnings.warn(f"Iteration {iteration}: no positive-definite LQR step for any η in condition(s) "
                      f"{np.flatnonzero(kept).tolist()}; their LQR step keeps the controllers that sampled (η → ∞) "
                      "this iteration. If this repeats, check the cost and the fitted dynamics for NaN/Inf or lower "
                      "kl_step.", RuntimeWarning, stacklevel=2)


@dataclass
class KLStepResult:
    """Outcome of :func:`kl_constrained_step`, one entry per condition."""

    controller: LinearGaussianController  #: the new controllers ``(M, T, ...)``
    eta: np.ndarray  #: the dual variables found ``(M,)``
    kl: np.ndarray  #: KL(p_new ‖ p_prev) achieved ``(M,)``
    passes: np.ndarray  #: backward/forward passes used ``(M,)``
    converged: np.ndarray  #: whether |KL − ε| < tol·ε (or the constraint was inactive) ``(M,)``
    kept: np.ndarray  #: given up on (``keep_if_no_pd``: no η gave a PD solution), its controller the anchor ``(M,)``


def stack_dynamics(dynamics: list[LinearGaussianDynamics]) -> tuple[np.ndarray, ...]:
    """F, f, D, x0_mean, x0_cov of several conditions stacked on a leading axis."""
    return tuple(np.stack([getattr(d, name) for d in dynamics]) for name in ("F", "f", "D", "x0_mean", "x0_cov"))


def kl_constrained_step(prev: LinearGaussianController, dynamics: list[LinearGaussianDynamics], C: np.ndarray,
                        c: np.ndarray, epsilon: np.ndarray, eta0: np.ndarray, min_eta: float = 1e-8,
                        max_eta: float = 1e16, max_iter: int = 50, del0: float = 1e-4, tol: float = 0.1,
                        iteration: int | None = None, policy: LinearGaussianController | None = None,
                        policy_weight: np.ndarray | None = None, keep_if_no_pd: bool = False) -> KLStepResult:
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
    :param policy: a second reference π̄ ``(M, T, ...)`` whose KL the step pays for at ν_t per step (GPS, BADMM);
        ``None`` for plain LQR-FLM.
    :param policy_weight: ν_t ≥ 0 ``(M, T)`` (with ``policy``).
    :param keep_if_no_pd: where no η ≤ ``max_eta`` gives a PD solution, return that condition's anchor unchanged
        (the step's limit as η → ∞; KL 0, not converged, η its warm start ``eta0``, ``kept``) instead of raising.
        Measured case (MDGPS on Pusher, seed 2, iteration 3): the anchor's closed loop on the fitted dynamics
        grows 1.1–5× per step, so the O(1/η) cost part of V_xx, roundoff at η = 1e16, is amplified to O(1e5) and
        indefinite within 25 steps.
    :raises PDSearchError: naming the condition (and iteration) if no PD solution exists for any η (unless
        ``keep_if_no_pd``).
    """
    epsilon = np.broadcast_to(np.asarray(epsilon, dtype=np.float64), (len(dynamics),))
    eta0 = np.asarray(eta0, dtype=np.float64)
    # Each condition on its own (in threads): its arrays stay in cache and are views, not the copies that
    # selecting the still-active conditions of a batch made at every bisection step (1.7x faster at dX=26).
    if (policy is None) != (policy_weight is None):
        raise ValueError("policy and policy_weight go together.")

    def surrogate(m: int):
        log_quadratic = policy_log_quadratic(prev[m])[:2]  # −log p̄ as (M, v), the same for every η
        if policy is None:
            return lambda eta: (*surrogate_from_quadratic(C[m], c[m], *log_quadratic, eta), None)
        policy_quadratic = policy_log_quadratic(policy[m])[:2]
        return lambda eta: policy_weighted_surrogate(C[m], c[m], *log_quadratic, eta, *policy_quadratic,
                                                     policy_weight[m])

    def condition(m: int):
        try:
            return (*_condition_step(prev[m], dynamics[m], surrogate(m), float(epsilon[m]), float(eta0[m]), min_eta,
                                     max_eta, max_iter, del0, tol, m, iteration), False)
        except PDSearchError as err:
            if not keep_if_no_pd:
                raise
            # its warm start, not max_eta: a search that starts at max_eta fails at once (the PD fix's first
            # increment is 0.1 η), so the condition would be kept again in every later iteration
            return prev[m], float(np.clip(eta0[m], min_eta, max_eta)), 0.0, err.passes, False, True

    steps = condition_map(condition, len(dynamics))
    controllers, eta, kl, passes, converged, kept = zip(*steps, strict=True)
    return KLStepResult(stack_controllers(list(controllers)), np.array(eta), np.array(kl), np.array(passes),
                        np.array(converged), np.array(kept))


def _condition_step(prev, dyn, surrogate, epsilon, eta, min_eta, max_eta, max_iter, del0, tol, m, iteration):
    """Geometric bisection on η for one condition → (controller, η, KL, passes, converged); ``surrogate(η)`` gives
    the surrogate cost and the factor of the precision (``None`` for 1)."""
    eta = float(np.clip(eta, min_eta, max_eta))
    lo, hi = min_eta, max_eta
    best, kl, passes, done = prev, np.inf, 0, False
    for _ in range(max_iter):
        try:
            best, eta, extra, last_failed = _pd_backward(surrogate, dyn.F, dyn.f, eta, max_eta, del0, m, iteration)
        except PDSearchError as err:
            err.passes += passes  # the passes of the bisection so far, for the kept condition's log
            raise
        if np.isfinite(last_failed):  # η at or below a value that failed the PD test is never tried again
            lo = max(lo, last_failed)
        passes += 1 + extra
        kl = float(trajectory_kl(best, prev, state_marginals(best, dyn.F, dyn.f, dyn.D, dyn.x0_mean,
                                                              dyn.x0_cov)).sum())
        con = kl - epsilon
        if abs(con) < tol * epsilon or (con < 0 and eta <= min_eta * (1 + 1e-12)):
            done = True  # within tolerance, or the unconstrained optimum fits in ε
            break
        if con < 0:  # η too large: the step is too timid
            hi = eta
            eta = max(np.sqrt(lo * hi), 0.1 * hi)
        else:  # η too small: the step is too far
            lo = eta
            eta = min(np.sqrt(lo * hi), 10.0 * lo)
    return best, eta, kl, passes, done


def _pd_backward(surrogate, F, f, eta, max_eta, del0, condition, iteration):
    """Backward pass at η, raising η while Q̃_uu is not PD.

    The increment starts at max(del0, η/10) and doubles (the original's started at del0 = 1e-4 whatever
    η was, so a fix at η ≈ 1 took a dozen passes). Returns the controller, the η used, the extra passes
    and the last η that failed (or NaN).
    """
    extra, last_failed = 0, np.nan
    delta = max(del0, 0.1 * eta)
    while True:
        C_tilde, c_tilde, factor = surrogate(eta)
        result = backward_pass(F, f, C_tilde, c_tilde)
        if result.failed_step < 0:
            precision = result.Quu if factor is None else result.Quu * factor[:, None, None]
            return LinearGaussianController.from_precision(result.K, result.k, precision), eta, extra, last_failed
        last_failed = eta
        eta += delta
        delta *= 2.0
        extra += 1
        if eta >= max_eta:
            where = f" at iteration {iteration}" if iteration is not None else ""
            raise PDSearchError(
                f"Condition {condition}{where}: no positive-definite LQR solution even for η = {max_eta:g} (failing "
                f"step {int(result.failed_step)}). The cost or the fitted dynamics are not usable there: check for "
                "NaN/Inf in the samples or a non-convex cost term.", passes=extra)
