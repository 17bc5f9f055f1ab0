"""``GPS``: guided policy search under unknown dynamics with dual variables on the policy/controller agreement.

``method="dual_gd"`` is the constrained formulation of Levine & Abbeel 2014 (Algorithm 1; no public code has it):

    min_{θ, p} E_p[ℓ(τ)]   s.t.   KL(p_i(x_t) π_θ(u_t|x_t) ‖ p_i(x_t, u_t)) = 0   for every condition i and step t,

with Lagrange multipliers λ_{i,t} raised by α·KL_{i,t} after each round (a penalty method rather than dual gradient
descent to convergence). ``method="badmm"`` is the BADMM-GPS of Levine et al. 2016 (the original's
``AlgorithmBADMM``, reference/gps_codebase.md §2.12): multipliers on the mean actions as well, ν_t-weighted
policy KL, several inner rounds per iteration. The pieces are in :mod:`gps_agents.local.policy_dual`.

One iteration:

1. N episodes per condition from the local controllers p_i (never from the network: the original's point that only
   the stabilising controllers touch the system);
2. the cost's quadratic expansion and the dynamics fit with the GMM prior, as LQRFLM;
3. the step rule (``laplace``): predicted against actual improvement of the last controller update's whole
   objective, cost + Σ_t λ_t KL(p ‖ π̄), per condition, as LQR-FLM's rule;
4. ``inner_iterations`` rounds (1 for ``dual_gd``, 4 for ``badmm``) of

   a. S-step: the network is fitted to the controllers (the samplers in the first round, the newest ones after),
      each sample weighted by λ_{i,t} (ν_t), precision-weighted, at this iteration's states (``s_step_history``:
      the last k iterations'); BADMM shifts the targets by its multipliers.
      BADMM skips this in the very first round, where the network has seen nothing (as the original);
   b. the policy's linearisation π̄ around the samples (:meth:`MDGPS.linearize <gps_agents.MDGPS.linearize>`);
   c. dual step: ``dual_gd``, in the last round, λ_t ← λ_t + α·KL_t with KL_t the Monte-Carlo estimate of
      KL(p_i(x_t)π_θ ‖ p_i(x_t, u_t)) on the samples, which were drawn from p_i(x_t); ``badmm``: λ_k (λ_K) in
      every round, ν_t by its rule in the last;
   d. C-step: LQR-FLM's KL-bounded step from the samplers, KL(p ‖ p_prev) ≤ kl_step·T·step_mult, on the surrogate
      (ℓ − η log p_prev − λ_t log π̄)/(η + λ_t) (:func:`~gps_agents.lqr.policy_weighted_surrogate`), BADMM's
      Lagrange terms folded into ℓ.

``predict`` acts with the network, from the observation alone.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.local_base import LocalControllerAlgorithm
from gps_agents.algorithms.lqr_flm import LQRFLM, cost_hyperparameters, dynamics_hyperparameters, new_step_multiplier
from gps_agents.algorithms.mdgps import MDGPS
from gps_agents.algorithms.s_step_history import StateHistory
from gps_agents.cost import QuadraticCost
from gps_agents.dynamics import LinearGaussianDynamics
from gps_agents.linear_gaussian import LinearGaussianController, controller_arrays, controller_from_arrays
from gps_agents.local.kl_step import kl_constrained_step, warn_if_kept
from gps_agents.local.policy_dual import (
    WEIGHT_RULES,
    badmm_target_offset,
    fold_mean_duals,
    increment_duals,
    laplace_objective,
    mean_dual_step,
    update_policy_weight,
)
from gps_agents.sampling import TrajectorySamples

METHODS = ("dual_gd", "badmm")
#: per-method defaults of the arguments left ``None``: α of the 2014 increment (see ``dual_rate``); the original's
#: ALG_BADMM (``lg_step_schedule`` 10, ``inner_iterations`` 4) and the ν rule of all its shipped experiments
METHOD_DEFAULTS = {"dual_gd": {"dual_rate": 0.1, "inner_iterations": 1, "weight_rule": "kl"},
                   "badmm": {"dual_rate": 10.0, "inner_iterations": 4, "weight_rule": "spread"}}


class GPS(MDGPS):
    """GPS: a Gaussian MLP policy and local controllers made to agree through dual variables.

    :param policy: ``"GaussianMLPPolicy"`` (alias ``"MlpPolicy"``); its settings go in ``policy_kwargs``.
    :param env: a ``gps/*`` env; its observation (e.g. ``observation="blind"``) is what the network sees. Any env with
        a Box action space and a fixed horizon works with less (``cost``).
    :param method: ``"dual_gd"`` (Levine & Abbeel 2014) or ``"badmm"`` (Levine et al. 2016).
    :param num_samples: episodes per condition per iteration.
    :param kl_step: KL bound per time step of the controller update before the multiplier: ε = kl_step·T·step_mult.
    :param min_step_mult: lower bound of the multiplier.
    :param max_step_mult: upper bound of the multiplier.
    :param min_mult: lower bound of one ``laplace`` update of the multiplier.
    :param max_mult: upper bound of one such update.
    :param step_rule: ``"laplace"`` (LQR-FLM's, on the cost plus the weighted policy KL) or ``"const"``.
    :param init_dual: the starting λ_t (ν_t) of every condition and step (the original's ``init_pol_wt``, 0.01).
    :param dual_rate: ``dual_gd``: α of λ_t ← λ_t + α·KL_t (default 0.1: λ is in cost units per nat, so α depends on
        the task's cost scale; on four Reacher targets, 10 iterations, the network's cost was -12.9, -10.2, -6.9 and
        +1.8 with α = 0.03, 0.1, 0.3 and 1, and its KL to the controllers 12, 2.2, 1.8 and 0.6 nats; on blind
        Insertion2D α = 0.3 with ``weight_decay=0.05`` held the network's held-out success where 0.1 let it dip,
        results/mdgps_Insertion2D-v0.md); ``badmm``:
        the step of the ``kl`` and ``fixed`` rules of ν (the original's ``lg_step``, default 10; its schedule over
        iterations is not offered).
    :param inner_iterations: rounds of S-step, dual step and C-step per iteration (default 1 for ``dual_gd``, 4 for
        ``badmm``).
    :param s_step_history: ``dual_gd`` with one round only: how many iterations' sampled states the S-step fits the
        network at, this one included (default 1, the 2014 method's). The earlier states get the samplers' actions
        and precisions and the current λ_{i,t} of their condition and step, as MDGPS's option
        (:mod:`gps_agents.algorithms.s_step_history`): the network is fitted to a wider state set that changes less
        between iterations, for the same Adam steps.
    :param weight_rule: ``badmm``: how ν_t moves, ``"kl"`` (ν_t + dual_rate·KL(p ‖ π_θ)_t), ``"fixed"``, ``"ratio"``
        or ``"spread"`` (the original's ``fixed_lg_step`` 0, 1, 2, 3). Default ``"spread"``, the rule of every
        experiment the original shipped, not its ALG_BADMM default ``"kl"``: with ``"kl"`` and lg_step 10, ν rose to
        ~40 in one iteration on DoubleIntegrator (~9 on Reacher), the controllers could no longer move away from the
        network, and the cost stalled (four Reacher targets, 10 iterations: the network's cost +3.6 against -7.6
        with ``"spread"``).
        ``dual_gd`` takes only ``"kl"`` (its λ rule).
    :param mean_dual_rate: ``badmm``: step of the mean-action multipliers λ_k (``policy_dual_rate``).
    :param mean_dual_rate_covar: ``badmm``: step of the gain multipliers λ_K (``policy_dual_rate_covar``).
    :param policy_prior: ``"gmm"`` (the prior of the policy linearisation) or ``None``.
    :param policy_prior_max_samples: trajectories in its window.
    :param policy_prior_strength: its pseudo-observations.
    :param policy_sample_mode: ``"add"`` (sliding window) or ``"replace"``.
    :param linearization_regularization: ridge on the state block of the linearisation (see :class:`MDGPS`).
    :param init: initial controller: ``"lqr"`` (hold x_0), ``"pd"`` or ``"zero"``.
    :param init_var: initial action variance.
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"``.
    :param smooth_noise: Gaussian-smooth the exploration noise in time.
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param dynamics_prior: ``"gmm"`` or ``None``.
    :param prior_max_clusters: GMM components at most (dynamics and policy priors).
    :param prior_min_samples_per_cluster: tuples per component (both priors).
    :param prior_max_samples: trajectories in the dynamics prior's window.
    :param prior_strength: pseudo-observations of the dynamics prior.
    :param prior_em_iterations: EM iterations per update of either mixture.
    :param prior_max_points: fit either mixture on at most this many tuples.
    :param dynamics_regularization: diagonal added before conditioning the dynamics' joint Gaussian.
    :param initial_eta: starting η of the dual search.
    :param cost: where the quadratic cost model comes from: ``"env"``, the env's ``cost(X, U)`` derivatives;
        ``"learned"``, a quadratic fitted to the samples' rewards (:mod:`gps_agents.learned_cost`, for envs
        without derivatives); ``"auto"`` (default), the env's where it has one, else the learned one.
    :param cost_kwargs: arguments of :class:`~gps_agents.learned_cost.LearnedQuadraticCost` (``iterations``,
        ``condition_strength``, ``ridge``, ``convex``) when the cost is learned.
    :param conditions: condition labels to train on (default: all training conditions).
    :param horizon: episode length on foreign envs (default: their ``max_episode_steps``).
    :param seed: seed of the agent's random numbers.
    :param verbose: 0 silent, 1 training info.
    :param tensorboard_log: TensorBoard log directory.
    :param policy_kwargs: arguments of :class:`~gps_agents.policy_net.GaussianMLPPolicy`.
    :param device: torch device.
    :param _init_setup_model: build the agent now.
    """

    def __init__(
        self,
        policy: str | type = "GaussianMLPPolicy",
        env: gym.Env | VecEnv | str | None = None,
        method: str = "dual_gd",
        num_samples: int = 5,
        kl_step: float = 0.2,
        min_step_mult: float = 0.01,
        max_step_mult: float = 10.0,
        min_mult: float = 0.1,
        max_mult: float = 5.0,
        step_rule: str = "laplace",
        init_dual: float = 0.01,
        dual_rate: float | None = None,
        inner_iterations: int | None = None,
        s_step_history: int = 1,
        weight_rule: str | None = None,
        mean_dual_rate: float = 0.1,
        mean_dual_rate_covar: float = 0.0,
        policy_prior: str | None = "gmm",
        policy_prior_max_samples: int = 20,
        policy_prior_strength: float = 1.0,
        policy_sample_mode: str = "add",
        linearization_regularization: float = 1e-4,
        init: str = "lqr",
        init_var: float = 1.0,
        init_stiffness: float = 1.0,
        init_stiffness_vel: float = 0.5,
        init_final_weight: float = 1.0,
        init_gains: list[float] | None = None,
        smooth_noise: bool = True,
        smooth_noise_var: float = 2.0,
        dynamics_prior: str | None = "gmm",
        prior_max_clusters: int = 20,
        prior_min_samples_per_cluster: int = 40,
        prior_max_samples: int = 20,
        prior_strength: float = 1.0,
        prior_em_iterations: int = 1,
        prior_max_points: int | None = 1000,
        dynamics_regularization: float = 1e-6,
        initial_eta: float = 1.0,
        cost: str = "auto",
        cost_kwargs: dict[str, Any] | None = None,
        conditions: list[Any] | None = None,
        horizon: int | None = None,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"Unknown method {method!r}; choose one of {METHODS}.")
        if step_rule not in ("laplace", "const"):
            raise ValueError(f"step_rule must be 'laplace' or 'const', got {step_rule!r}.")
        weight_rule = METHOD_DEFAULTS[method]["weight_rule"] if weight_rule is None else weight_rule
        if weight_rule not in WEIGHT_RULES or (method == "dual_gd" and weight_rule != "kl"):
            raise ValueError(f"weight_rule {weight_rule!r} does not go with method={method!r}; dual_gd takes 'kl', "
                             f"badmm one of {WEIGHT_RULES}.")
        dual_rate = METHOD_DEFAULTS[method]["dual_rate"] if dual_rate is None else dual_rate
        inner = METHOD_DEFAULTS[method]["inner_iterations"] if inner_iterations is None else inner_iterations
        if kl_step <= 0 or init_dual < 0 or dual_rate < 0 or inner < 1:
            raise ValueError("kl_step must be positive, init_dual and dual_rate non-negative, inner_iterations ≥ 1.")
        history = StateHistory(s_step_history).iterations
        if history > 1 and (method != "dual_gd" or inner != 1):
            raise ValueError(f"s_step_history={history} needs method='dual_gd' with inner_iterations=1: BADMM's "
                             "Lagrange terms and the rounds after the first belong to this iteration's samples alone.")
        if method == "badmm" and init_dual <= 0:
            raise ValueError("badmm divides its Lagrange terms by ν: init_dual must be positive.")
        if policy_prior not in ("gmm", None):
            raise ValueError(f"policy_prior must be 'gmm' or None, got {policy_prior!r}.")
        hyper = {
            "method": method, "kl_step": float(kl_step), "min_step_mult": float(min_step_mult),
            "max_step_mult": float(max_step_mult), "min_mult": float(min_mult), "max_mult": float(max_mult),
            "step_rule": step_rule, "init_dual": float(init_dual), "dual_rate": float(dual_rate),
            "inner_iterations": int(inner), "s_step_history": history, "weight_rule": weight_rule,
            "mean_dual_rate": float(mean_dual_rate), "mean_dual_rate_covar": float(mean_dual_rate_covar),
            "policy_prior": policy_prior, "policy_prior_max_samples": int(policy_prior_max_samples),
            "policy_prior_strength": float(policy_prior_strength), "policy_sample_mode": policy_sample_mode,
            "linearization_regularization": float(linearization_regularization),
            **dynamics_hyperparameters(dynamics_prior, prior_max_clusters, prior_min_samples_per_cluster,
                                       prior_max_samples, prior_strength, prior_em_iterations, prior_max_points,
                                       dynamics_regularization, initial_eta),
            **cost_hyperparameters(cost, cost_kwargs),
        }
        self._cost_env = None
        LocalControllerAlgorithm.__init__(self, policy, env, num_samples, init, init_var, init_stiffness,
                                          init_stiffness_vel, init_final_weight, init_gains, smooth_noise,
                                          smooth_noise_var, conditions, horizon, seed, verbose, tensorboard_log,
                                          policy_kwargs, device, _init_setup_model, hyper)

    # ------------------------------------------------------------------ setup
    def _setup_local(self) -> None:
        LQRFLM._setup_local(self)  # η, step multipliers, dynamics priors, the previous fit
        self._setup_network_fit(self.hyper["s_step_history"])
        M, T, dX, dU = self.task.num_conditions, self.task.horizon, self.task.state_dim, self.task.action_dim
        self.prev_anchor = None  # MDGPS's step-rule state; GPS keeps its own (below)
        #: λ_{i,t} of the 2014 method, ν_t of BADMM: the weight of the policy KL per condition and step
        self.policy_dual = np.full((M, T), self.hyper["init_dual"])
        #: BADMM's multipliers on the mean actions and on the gains (zero, and unused, for dual_gd)
        self.lambda_k = np.zeros((M, T, dU))
        self.lambda_K = np.zeros((M, T, dU, dX))
        #: the KL that the last dual step used ``(M, T)``: KL(π_θ ‖ p) for dual_gd, KL(p ‖ π_θ) for BADMM
        self.dual_kl: np.ndarray | None = None
        #: π̄ and the weights of the last controller update: the objective that the step rule checks
        self.prev_policy: tuple[LinearGaussianController, np.ndarray] | None = None

    @property
    def _on_policy_now(self) -> bool:
        return False  # the local controllers draw every sample

    # ------------------------------------------------------------------ update
    def _update_single_threaded(self, samples: TrajectorySamples) -> dict[str, float]:
        h, T = self.hyper, self.task.horizon
        badmm = h["method"] == "badmm"
        started = time.perf_counter()
        cost = self._quadratic_cost(samples)
        dynamics = self._fit_all(samples)
        fitted = time.perf_counter()
        values: dict[str, float] = {}
        if self.prev_policy is not None and h["step_rule"] == "laplace":
            values.update(self._adjust_step(dynamics, cost))
        epsilon = h["kl_step"] * T * self.step_mult
        sampler = new = self.controllers
        s_time = 0.0
        for inner in range(h["inner_iterations"]):
            last = inner == h["inner_iterations"] - 1
            teach = not (badmm and self.iteration == 0 and inner == 0)  # nothing to teach from yet
            if teach:
                s_started = time.perf_counter()
                offset = (badmm_target_offset(new, samples.X, self.policy_dual, self.lambda_k, self.lambda_K)
                          if badmm else None)
                values.update(self._s_step(samples, new, self._sample_weights(), offset))
                s_time += time.perf_counter() - s_started
            anchor = self.linearize(samples, add_samples=inner == 0)
            if teach:
                self._dual_step(samples, sampler, new, anchor, last)
            new, c_values = self._c_step(sampler, anchor, dynamics, cost, epsilon)
        values.update(c_values)
        self.prev_controllers, self.prev_fit = sampler, (dynamics, cost)
        self.prev_policy = (anchor, self.policy_dual.copy())
        self._set_controllers(new)
        values.update({"train/step_mult": float(np.mean(self.step_mult)),
                       "train/policy_dual": float(np.mean(self.policy_dual)),
                       "train/policy_dual_max": float(np.max(self.policy_dual)),
                       "time/fit_s": fitted - started, "time/s_step_s": s_time,
                       "time/c_step_s": time.perf_counter() - fitted - s_time})
        if self.dual_kl is not None:
            values["train/dual_kl"] = float(self.dual_kl.sum(-1).mean())
        if badmm:
            values["train/lambda_k_norm"] = float(np.linalg.norm(self.lambda_k, axis=-1).mean())
        return values

    def _sample_weights(self) -> np.ndarray | None:
        """λ_{i,t} (ν_t) of every sample's condition and step ``(M, 1, T)``, for all the states the S-step fits at;
        uniform while all are zero (then any fit minimises the weighted KL, and the plain one is the sensible
        choice)."""
        if not np.any(self.policy_dual > 0):
            return None
        return self.policy_dual[:, None]

    def _dual_step(self, samples: TrajectorySamples, sampler: LinearGaussianController, new: LinearGaussianController,
                   anchor: LinearGaussianController, last: bool) -> None:
        """Update the duals after an S-step: the 2014 increment, or BADMM's multipliers and ν."""
        h = self.hyper
        if h["method"] == "dual_gd":
            if last:  # KL(p_i(x_t) π_θ ‖ p_i(x_t, u_t)), Monte Carlo on the states p_i drew
                self.dual_kl = self.policy_kl(samples, sampler)
                self.policy_dual = increment_duals(self.policy_dual, self.dual_kl, h["dual_rate"])
            return
        mean = self.policy.mean_actions(samples.obs)
        self.lambda_k, self.lambda_K = mean_dual_step(self.lambda_k, self.lambda_K, new, mean, anchor.K, samples.X,
                                                      self.policy_dual, h["mean_dual_rate"], h["mean_dual_rate_covar"])
        if last:  # the original's MC KL(p ‖ π_θ) between the samplers and the network, on their samples
            kl = self.policy_kl(samples, sampler, reverse=True)
            self.policy_dual = update_policy_weight(self.policy_dual, kl, self.dual_kl, h["weight_rule"],
                                                    h["dual_rate"])
            self.dual_kl = kl

    def _c_step(self, sampler: LinearGaussianController, anchor: LinearGaussianController,
                dynamics: list[LinearGaussianDynamics], cost: QuadraticCost,
                epsilon: np.ndarray) -> tuple[LinearGaussianController, dict[str, float]]:
        """LQR-FLM's KL-bounded step from the samplers, paying λ_t (ν_t) for the KL to π̄."""
        C, c = cost.Cm, cost.cv
        if self.hyper["method"] == "badmm":
            C, c = fold_mean_duals(C, c, self.lambda_k, self.lambda_K)
        # as in LQRFLM: a condition with no PD step for any η keeps its sampler this round instead of ending training
        step = kl_constrained_step(sampler, dynamics, C, c, epsilon, self.eta, iteration=self.iteration,
                                   policy=anchor, policy_weight=self.policy_dual, keep_if_no_pd=True)
        warn_if_kept(step.kept, self.iteration)
        self.eta = step.eta
        return step.controller, {"train/kl": float(np.mean(step.kl)), "train/kl_target": float(np.mean(epsilon)),
                                 "train/eta": float(np.mean(step.eta)), "train/eta_passes": float(np.mean(step.passes)),
                                 "train/eta_converged": float(np.mean(step.converged)),
                                 "train/controllers_kept": float(step.kept.sum())}

    def _adjust_step(self, dynamics: list[LinearGaussianDynamics], cost: QuadraticCost) -> dict[str, float]:
        """LQR-FLM's rule per condition on the objective the last controller update minimised, cost + Σ_t λ_t KL(p ‖
        π̄) with that update's π̄ and λ: predicted under the old fit, actual under the new one."""
        h = self.hyper
        prev_dynamics, prev_cost = self.prev_fit
        anchor, weight = self.prev_policy
        j_prev = laplace_objective(self.prev_controllers, prev_dynamics, prev_cost, anchor, weight)
        predicted = j_prev - laplace_objective(self.controllers, prev_dynamics, prev_cost, anchor, weight)
        actual = j_prev - laplace_objective(self.controllers, dynamics, cost, anchor, weight)
        self.step_mult = np.array([new_step_multiplier(p, a, s, h["min_mult"], h["max_mult"], h["min_step_mult"],
                                                       h["max_step_mult"])
                                   for p, a, s in zip(predicted, actual, self.step_mult, strict=True)])
        return {"train/predicted_improvement": float(np.mean(predicted)),
                "train/actual_improvement": float(np.mean(actual))}

    # ------------------------------------------------------------------ persistence
    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {**super()._state_arrays(), "policy_dual": self.policy_dual, "lambda_k": self.lambda_k,
                "lambda_K": self.lambda_K}

    def _load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._load_state_arrays(arrays)
        self.policy_dual = np.array(arrays["policy_dual"])
        self.lambda_k, self.lambda_K = np.array(arrays["lambda_k"]), np.array(arrays["lambda_K"])

    def _resume_arrays(self) -> dict[str, np.ndarray]:
        arrays = super()._resume_arrays()
        if self.prev_policy is not None:
            arrays.update(controller_arrays(self.prev_policy[0], "prev_policy/"))
            arrays["prev_policy_dual"] = self.prev_policy[1]
        if self.dual_kl is not None:
            arrays["dual_kl"] = self.dual_kl
        return arrays

    def _load_resume_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._load_resume_arrays(arrays)
        if "prev_policy/K" in arrays:
            self.prev_policy = (controller_from_arrays(arrays, "prev_policy/"), np.array(arrays["prev_policy_dual"]))
        if "dual_kl" in arrays:
            self.dual_kl = np.array(arrays["dual_kl"])
