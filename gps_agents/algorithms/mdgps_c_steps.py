"""MDGPS's C-steps: each local update lowers its condition's cost within ε of the policy linearisation π̄
(reference/gps_codebase.md §2.11, §2.9, PIGPS §2.10).

* ``lqr_flm``: the KL-constrained LQR step with π̄ as anchor (:func:`~gps_agents.local.kl_step.kl_constrained_step`);
* ``pilqr``: PILQR's LQR step anchored at π̄ with per-step bounds, then PI2 on the residual cost
  (:mod:`gps_agents.local.pilqr`);
* ``pi2``: PI2 on the samples, then the KL-bounded step towards π̄
  (:func:`~gps_agents.local.policy_kl.kl_bounded_towards`), since PI2 has no model to put the anchor in.

Where no η gives a positive-definite step around π̄, a condition falls back to the sampling controllers as anchor;
where none does around either, it keeps them for the iteration (a ``RuntimeWarning``, ``train/controllers_kept``).
Each C-step returns the new controllers ``(M, T, ...)``, the kept mask ``(M,)`` and its log values.
"""

from __future__ import annotations

import numpy as np

from gps_agents.cost import QuadraticCost
from gps_agents.linear_gaussian import LinearGaussianController, stack_controllers
from gps_agents.local.kl_step import kl_constrained_step, warn_if_kept
from gps_agents.local.pi2 import pi2_update
from gps_agents.local.pilqr import lqr_step, model_residual, res_percent_step_mult, residual_pi2
from gps_agents.local.policy_kl import anchored_step, kl_bounded_towards

CStepResult = tuple[LinearGaussianController, np.ndarray, dict[str, float]]


class MDGPSCSteps:
    """The three C-steps of :class:`~gps_agents.algorithms.mdgps.MDGPS`, which supplies ``hyper``, ``eta``,
    ``step_mult``, ``kl_schedule``, the step-multiplier schedules and ``iteration``."""

    def _step_around(self, step_fn, anchor, sampler):
        """``step_fn(anchor, conditions, keep_if_no_pd=False)`` around π̄, a condition with no PD step there around
        its sampling controllers, one with none around either kept (with a warning) → (step, fell_back, kept)."""
        step, fell_back, kept = anchored_step(step_fn, anchor, sampler,
                                              keep_step=lambda a, idx: step_fn(a, idx, keep_if_no_pd=True))
        warn_if_kept(kept, self.iteration)
        return step, fell_back, kept

    def _c_step_lqr_flm(self, samples, sampler, anchor, dynamics, cost) -> CStepResult:
        epsilon = self.kl_schedule.sum() * self.step_mult

        def step_fn(a, idx, keep_if_no_pd=False):
            return kl_constrained_step(a, [dynamics[i] for i in idx], cost.Cm[idx], cost.cv[idx], epsilon[idx],
                                       self.eta[idx], iteration=self.iteration, keep_if_no_pd=keep_if_no_pd)

        step, fell_back, kept = self._step_around(step_fn, anchor, sampler)
        self.eta = step.eta
        return step.controller, kept, {
            "train/kl": float(np.mean(step.kl)), "train/kl_target": float(np.mean(epsilon)),
            "train/eta": float(np.mean(step.eta)), "train/eta_passes": float(np.mean(step.passes)),
            "train/eta_converged": float(np.mean(step.converged)), "train/anchor_fallbacks": float(fell_back.sum()),
            "train/controllers_kept": float(kept.sum())}

    def _c_step_pilqr(self, samples, sampler, anchor, dynamics, cost) -> CStepResult:
        h = self.hyper
        residual, ratio = model_residual(sampler, dynamics, cost, samples.cost, samples.noise)
        if self.iteration > 0 and h["step_rule"] == "res_percent":
            self.step_mult = res_percent_step_mult(self.step_mult, ratio, h["res_ratio_dec"], h["res_ratio_inc"],
                                                   self.min_mult_schedule, self.max_mult_schedule, h["cons_per_step"])
        epsilon = self.kl_schedule * self.step_mult

        def step_fn(a, idx, keep_if_no_pd=False):
            return lqr_step(a, [dynamics[i] for i in idx], QuadraticCost(*(part[idx] for part in cost)), epsilon[idx],
                            self.eta[idx], h["cons_per_step"], self.iteration, keep_if_no_pd)[0]

        step, fell_back, kept = self._step_around(step_fn, anchor, sampler)  # a kept condition: the sampler's LQR half
        kl_total = step.kl.sum(-1) if h["cons_per_step"] else step.kl
        self.eta = step.eta
        new, temperatures, weights_kl = residual_pi2(step.controller, samples.cost, residual, samples.noise,
                                                     h["kl_threshold"], h["covariance_damping"], h["min_temperature"])
        return new, kept, {
            "train/kl": float(np.mean(kl_total)), "train/kl_target": float(np.mean(epsilon.sum(-1))),
            "train/residual_ratio": float(np.mean(ratio[:, 0])), "train/eta": float(10 ** np.mean(np.log10(step.eta))),
            "train/eta_converged": float(np.mean(step.converged)), "train/anchor_fallbacks": float(fell_back.sum()),
            "train/controllers_kept": float(kept.sum()), "train/temperature": float(np.mean(temperatures)),
            "train/weights_kl": float(np.mean(weights_kl))}

    def _c_step_pi2(self, samples, sampler, anchor, dynamics, cost) -> CStepResult:
        h = self.hyper
        epsilon = self.kl_schedule.sum() * self.step_mult
        new, kls, alphas, temperatures = [], [], [], []
        for m in range(self.task.num_conditions):
            improved, eta, _ = pi2_update(sampler[m], samples.X[m], samples.U[m], samples.cost[m], h["kl_threshold"],
                                          h["covariance_damping"], h["min_temperature"])
            bounded = kl_bounded_towards(improved, anchor[m], samples.X[m], float(epsilon[m]))
            new.append(bounded.controller)
            kls.append(bounded.kl)
            alphas.append(bounded.alpha)
            temperatures.append(np.mean(eta))
        return stack_controllers(new), np.zeros(len(new), dtype=bool), {
            "train/kl": float(np.mean(kls)), "train/kl_target": float(np.mean(epsilon)),
            "train/policy_pull": float(np.mean(alphas)), "train/temperature": float(np.mean(temperatures))}
