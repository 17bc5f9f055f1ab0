"""PILQR's two halves as functions of the anchor they stay close to (Chebotar et al. 2017; reference/gps_codebase.md
§2.9): the LQR step on the fitted model, then PI2 on the residual cost the model misses, and the ``res_percent``
step rule. :class:`~gps_agents.PILQR` anchors the LQR step at the previous controllers, PILQR-MDGPS
(``MDGPS(local="pilqr")``) at the linearised global policy; everything else is the same.
"""

from __future__ import annotations

import numpy as np

from gps_agents.cost import QuadraticCost
from gps_agents.dynamics import LinearGaussianDynamics
from gps_agents.linear_gaussian import LinearGaussianController, stack_controllers
from gps_agents.local.kl_step import KLStepResult, kl_constrained_step, stack_dynamics
from gps_agents.local.per_step_kl import PerStepKLResult, per_step_kl_step
from gps_agents.local.pi2 import cost_to_go, kl_to_uniform, noise_weighted_controller, pi2_temperature, pi2_weights
from gps_agents.local.residual import replay_model_cost, residual_ratio


def model_residual(sampler: LinearGaussianController, dynamics: list[LinearGaussianDynamics], cost: QuadraticCost,
                   sample_cost: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The residual cost c − ĉ of every sample and its share of the cost-to-go (:mod:`gps_agents.local.residual`).

    :param sampler: the controllers that drew the samples ``(M, T, ...)``.
    :param dynamics: fitted dynamics per condition.
    :param cost: the quadratic cost model ``(M, T, ...)``.
    :param sample_cost: sampled per-step costs ``(M, N, T)``.
    :param noise: the recorded standard-normal noise ``(M, N, T, dU)``.
    :returns: the residual ``(M, N, T)`` and its share r_t ``(M, T)``.
    """
    F, f, _, x0_mean, _ = stack_dynamics(dynamics)
    residual = sample_cost - replay_model_cost(sampler, F, f, x0_mean, cost, noise)
    return residual, residual_ratio(residual, sample_cost)


def lqr_step(anchor: LinearGaussianController, dynamics: list[LinearGaussianDynamics], cost: QuadraticCost,
             epsilon: np.ndarray, eta: np.ndarray, cons_per_step: bool, iteration: int | None = None,
             keep_if_no_pd: bool = False) -> tuple[KLStepResult | PerStepKLResult, np.ndarray]:
    """The LQR half: one KL bound per time step, or one Σ_t ε_t for the trajectory (LQR-FLM's global step).

    :param anchor: p̄, the controllers the step stays close to ``(M, T, ...)``.
    :param dynamics: fitted dynamics per condition.
    :param cost: the quadratic cost model ``(M, T, ...)``.
    :param epsilon: per-step bounds ε_t ``(M, T)``.
    :param eta: warm starts, ``(M, T)`` per step or ``(M,)`` global.
    :param cons_per_step: one bound per step.
    :param iteration: the algorithm's iteration, for error messages.
    :param keep_if_no_pd: a condition with no PD solution for any η keeps its anchor instead of raising.
    :returns: the search's result and each condition's total KL ``(M,)``.
    """
    if cons_per_step:
        step = per_step_kl_step(anchor, dynamics, cost.Cm, cost.cv, epsilon, eta, iteration=iteration,
                                keep_if_no_pd=keep_if_no_pd)
        return step, step.kl.sum(-1)
    step = kl_constrained_step(anchor, dynamics, cost.Cm, cost.cv, epsilon.sum(-1), eta, iteration=iteration,
                               keep_if_no_pd=keep_if_no_pd)
    return step, step.kl


def residual_pi2(lqr: LinearGaussianController, cost: np.ndarray, residual: np.ndarray, noise: np.ndarray,
                 kl_threshold: float, covariance_damping: float, min_temperature: float
                 ) -> tuple[LinearGaussianController, np.ndarray, np.ndarray]:
    """The PI2 half: the LQR controllers' feedforward and covariance re-weighted over the recorded noise by the
    residual cost-to-go, gains kept (:func:`~gps_agents.local.pi2.noise_weighted_controller`).

    The temperatures come from the *full* cost-to-go (so the step is as bold as PI2's would be, as in the
    original), raised where needed so that the residual weights too stay within ``kl_threshold`` of uniform:
    where the model misses a lot (a residual that varies more than the cost, in contact), the full-cost η put all
    weight on one sample and collapsed Σ to ~1e-160 on Insertion2D.

    :param lqr: the LQR step's controllers ``(M, T, ...)``.
    :param cost: sampled per-step costs ``(M, N, T)``.
    :param residual: their residual c − ĉ ``(M, N, T)``.
    :param noise: the recorded standard-normal noise ``(M, N, T, dU)``.
    :param kl_threshold: KL(weights ‖ uniform) per step.
    :param covariance_damping: see :func:`~gps_agents.local.pi2.noise_weighted_controller`.
    :param min_temperature: lower bound of the temperatures.
    :returns: the new controllers and, per condition, the mean temperature and mean weights' KL ``(M,)``.
    """
    new, temperatures, weights_kl = [], [], []
    for m in range(cost.shape[0]):
        S_residual = cost_to_go(residual[m])
        eta = np.maximum(pi2_temperature(cost_to_go(cost[m]), kl_threshold, min_temperature),
                         pi2_temperature(S_residual, kl_threshold, min_temperature))
        weights = pi2_weights(S_residual, eta)
        new.append(noise_weighted_controller(lqr[m], noise[m], weights, covariance_damping))
        temperatures.append(np.mean(eta))
        weights_kl.append(np.mean(kl_to_uniform(weights)))
    return stack_controllers(new), np.array(temperatures), np.array(weights_kl)


def res_percent_step_mult(step_mult: np.ndarray, ratio: np.ndarray, ratio_dec: float, ratio_inc: float,
                          min_step_mult: np.ndarray, max_step_mult: np.ndarray, per_step: bool) -> np.ndarray:
    """``res_percent``: shrink the LQR step where the model misses much of the cost, grow it where it misses little.

    :param step_mult: multipliers ``(M, T)``.
    :param ratio: the residual's share of the cost-to-go ``(M, T)``
        (:func:`~gps_agents.local.residual.residual_ratio`).
    :param ratio_dec: halve where the share is above this.
    :param ratio_inc: double where it is below this.
    :param min_step_mult: lower bounds ``(T,)``.
    :param max_step_mult: upper bounds ``(T,)``.
    :param per_step: one multiplier per step; otherwise every step follows the whole trajectory's share (t = 0).
    :returns: the new multipliers ``(M, T)``.
    """
    if not per_step:
        ratio = np.repeat(ratio[:, :1], ratio.shape[1], axis=1)
    factor = np.where(ratio > ratio_dec, 0.5, np.where(ratio < ratio_inc, 2.0, 1.0))
    return np.clip(step_mult * factor, min_step_mult, max_step_mult)
