"""KL divergences between linear-Gaussian controllers and the global policy, measured on the samples, and the
KL-bounded step towards a linear-Gaussian reference π̄ that needs no dynamics model.

With states x_{i,t} from samples instead of model marginals, E_x[KL(p(u|x) ‖ q(u|x))] is still exact for two
linear-Gaussian policies, because it is quadratic in x: the sample mean and covariance of x_t go where
:func:`~gps_agents.lqr.trajectory_kl` takes the forward pass's marginals (:func:`sample_kl`).

:func:`kl_bounded_towards` is the model-free counterpart of the KL-constrained LQR step: given an improved
controller p (e.g. PI2's) and the reference π̄, it solves

    min_q Σ_t E_x[KL(q ‖ p)]   s.t.   Σ_t E_x[KL(q ‖ π̄)] ≤ ε,

whose solution is the geometric mixture q_α ∝ p^{1−α} π̄^α, again linear-Gaussian (:func:`geometric_mixture`); the
KL to π̄ falls monotonically from KL(p ‖ π̄) at α = 0 to 0 at α = 1, so α is found by bisection.

:func:`anchored_step` runs a model-based KL step around π̄ and, for a condition where π̄ admits no positive-definite
solution, around a fallback anchor instead.

:func:`policy_controller_kl` is the S-step's objective, Σ_t KL(π_θ(u|o) ‖ p(u|x)) per sample, for the network's
diagonal Gaussian (the KL of the 2014 GPS constraint); :func:`controller_policy_kl` is the other direction, KL(p ‖ π_θ),
that BADMM's dual ν_t follows.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController, spd_inverse, stack_controllers
from gps_agents.local.kl_step import PDSearchError
from gps_agents.lqr import StateActionMarginals, trajectory_kl


class BoundedStep(NamedTuple):
    """Outcome of :func:`kl_bounded_towards`."""

    controller: LinearGaussianController  #: q_α ``(T, ...)``
    alpha: float  #: the mixing weight of the reference (0: p itself)
    kl: float  #: Σ_t E_x[KL(q_α ‖ π̄)] on the samples


def sample_marginals(X: np.ndarray) -> StateActionMarginals:
    """The samples' state mean and (1/N) covariance per step, ``X (..., N, T, dX)``, as marginals of x only."""
    mean = X.mean(axis=-3)
    centred = X - mean[..., None, :, :]
    cov = np.einsum("...nti,...ntj->...tij", centred, centred) / X.shape[-3]
    return StateActionMarginals(mean, cov)


def sample_kl(new: LinearGaussianController, ref: LinearGaussianController, X: np.ndarray) -> np.ndarray:
    """Per-step E_{x ~ samples}[KL(new(u|x) ‖ ref(u|x))], ``(..., T)``.

    :param new: ``(..., T, ...)``.
    :param ref: ``(..., T, ...)``.
    :param X: the states the expectation runs over ``(..., N, T, dX)``.
    """
    return trajectory_kl(new, ref, sample_marginals(X))


def geometric_mixture(p: LinearGaussianController, q: LinearGaussianController, alpha: float) -> LinearGaussianController:
    """p^{1−α} q^α, normalised: precision (1−α)P_p + αP_q, gains and offsets precision-weighted."""
    P = (1.0 - alpha) * p.precision + alpha * q.precision
    Pp, Pq = (1.0 - alpha) * p.precision, alpha * q.precision
    cov = spd_inverse(P)
    K = cov @ (Pp @ p.K + Pq @ q.K)
    k = np.einsum("...ij,...j->...i", cov, np.einsum("...ij,...j->...i", Pp, p.k) + np.einsum("...ij,...j->...i", Pq, q.k))
    return LinearGaussianController.from_precision(K, k, P)


def kl_bounded_towards(p: LinearGaussianController, ref: LinearGaussianController, X: np.ndarray, epsilon: float,
                       iterations: int = 40) -> BoundedStep:
    """The controller closest to ``p`` whose KL to ``ref`` on the samples' states is at most ε (see the module).

    :param p: the improved controller ``(T, ...)``.
    :param ref: the reference π̄ ``(T, ...)``.
    :param X: sampled states ``(N, T, dX)``.
    :param epsilon: the bound on Σ_t E_x[KL(q ‖ π̄)].
    :param iterations: bisection steps on α (40 give α to 1e-12).
    """
    kl = float(sample_kl(p, ref, X).sum())
    if kl <= epsilon:
        return BoundedStep(p, 0.0, kl)
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if sample_kl(geometric_mixture(p, ref, mid), ref, X).sum() > epsilon:
            lo = mid
        else:
            hi = mid
    q = geometric_mixture(p, ref, hi)  # the end that satisfies the bound
    return BoundedStep(q, hi, float(sample_kl(q, ref, X).sum()))


def policy_controller_kl(policy_mean: np.ndarray, policy_var: np.ndarray, controller: LinearGaussianController,
                         X: np.ndarray) -> np.ndarray:
    """KL(N(μ_θ(o), diag σ²) ‖ N(K x + k, Σ)) at every sample and step, ``(N, T)``.

    :param policy_mean: the network's means ``(N, T, dU)``.
    :param policy_var: its variance σ² ``(dU,)``.
    :param controller: the local controller ``(T, ...)``.
    :param X: the states ``(N, T, dX)``.
    """
    diff = np.einsum("tij,ntj->nti", controller.K, X) + controller.k - policy_mean
    P = controller.precision
    maha = np.einsum("nti,tij,ntj->nt", diff, P, diff)
    trace = np.einsum("tjj,j->t", P, policy_var)
    return 0.5 * (maha + trace - controller.dU + _logdet(controller) - np.log(policy_var).sum())


def controller_policy_kl(policy_mean: np.ndarray, policy_var: np.ndarray, controller: LinearGaussianController,
                         X: np.ndarray) -> np.ndarray:
    """KL(N(K x + k, Σ) ‖ N(μ_θ(o), diag σ²)) at every sample and step, ``(N, T)``: the other direction of
    :func:`policy_controller_kl`, the one BADMM's policy dual ν_t follows (reference §2.12).

    :param policy_mean: the network's means ``(N, T, dU)``.
    :param policy_var: its variance σ² ``(dU,)``.
    :param controller: the local controller ``(T, ...)``.
    :param X: the states ``(N, T, dX)``.
    """
    diff = np.einsum("tij,ntj->nti", controller.K, X) + controller.k - policy_mean
    maha = np.einsum("nti,i->nt", diff * diff, 1.0 / policy_var)
    trace = np.einsum("tjj,j->t", controller.cov, 1.0 / policy_var)
    return 0.5 * (maha + trace - controller.dU + np.log(policy_var).sum() - _logdet(controller))


def _logdet(controller: LinearGaussianController) -> np.ndarray:
    """log |Σ_t| from the Cholesky factors ``(..., T)``."""
    return 2.0 * np.log(np.diagonal(controller.chol, axis1=-2, axis2=-1)).sum(-1)


def anchored_step(step: Callable[[LinearGaussianController, np.ndarray], Any], anchor: LinearGaussianController,
                  fallback: LinearGaussianController,
                  keep_step: Callable[[LinearGaussianController, np.ndarray], Any] | None = None,
                  ) -> tuple[Any, np.ndarray, np.ndarray]:
    """A KL-constrained step of M conditions around ``anchor``, falling back to ``fallback`` per condition.

    The linearised policy can be a poor anchor under a fitted model: its gains come from a regression on a few
    samples and it was never optimised for that model, so where the cost is indefinite (the GPS log terms) its
    closed loop can make every η fail the positive-definiteness test (the original's "Failed to find PD solution
    even for very large eta", cbfinn/gps #2, #51). Such a condition takes its step around ``fallback`` (the
    controllers that drew the samples, the anchor of LQR-FLM and PILQR) instead, so training goes on; the
    S-step still pulls the next local step back to the policy.

    :param step: ``step(anchor_subset, conditions) -> result`` for the given condition indices; its result is a
        dataclass (:class:`~gps_agents.local.kl_step.KLStepResult` or
        :class:`~gps_agents.local.per_step_kl.PerStepKLResult`) with leading axis the conditions.
    :param anchor: π̄ ``(M, T, ...)``.
    :param fallback: the other anchor ``(M, T, ...)``.
    :param keep_step: like ``step``, the step around ``fallback`` of a condition that fell back: the same search
        that keeps the condition where no η is PD and says so in its result's ``kept`` (e.g.
        ``kl_constrained_step(..., keep_if_no_pd=True)``); ``None``: such a condition raises.
    :returns: the result for all M conditions, which of them fell back ``(M,)``, and which of those were kept
        because no η was PD around the fallback either ``(M,)``.
    :raises PDSearchError: if a condition has no PD solution around either anchor and there is no ``keep_step``.
    """
    M = anchor.K.shape[0]
    try:
        result = step(anchor, np.arange(M))
        return result, np.zeros(M, dtype=bool), result.kept
    except PDSearchError:
        pass
    parts, fell_back = [], np.zeros(M, dtype=bool)
    for m in range(M):
        idx = np.array([m])
        try:
            parts.append(step(anchor[idx], idx))
            continue
        except PDSearchError:
            fell_back[m] = True
        # around the fallback: the keeping search where there is one (it marks the condition kept instead of
        # raising, so no failing search runs twice), else the plain one, which raises where no η is PD
        parts.append((step if keep_step is None else keep_step)(fallback[idx], idx))
    merged = {f.name: (stack_controllers([p.controller[0] for p in parts]) if f.name == "controller"
                       else np.concatenate([getattr(p, f.name) for p in parts]))
              for f in dataclasses.fields(parts[0])}
    result = type(parts[0])(**merged)
    return result, fell_back, result.kept
