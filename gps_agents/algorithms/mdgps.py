"""``MDGPS``: mirror-descent guided policy search (Montgomery & Levine 2016): local controllers teach a neural
network. The original's ``AlgorithmMDGPS`` (``local="lqr_flm"``), ``AlgorithmMDGPSPILQR`` (``local="pilqr"``,
Chebotar et al. 2017) and ``AlgorithmPIGPS`` (``local="pi2"``, Chebotar et al. 2016); reference/gps_codebase.md
§2.11, §2.13.

One iteration:

1. N episodes per condition from the local controllers (off-policy, the default) or, from the second iteration
   on (``on_policy_start``: a later one), from the network (``sample_on_policy``; with ``recall_lost``, a condition
   the network has lost from the controllers it was last solved under, :mod:`gps_agents.algorithms.mdgps_recall`);
2. (``lqr_flm``, ``pilqr``) the cost's quadratic expansion and the dynamics fit with the GMM prior, as LQRFLM;
3. the policy linearisation π̄ per condition (:mod:`gps_agents.policy_linearization`). In the first iteration,
   before the network has been taught anything, π̄ is the initial controllers themselves (the original first
   fitted the network to them and so trained it twice in that iteration);
4. the step rule: ``laplace`` or ``mc`` (predicted against actual improvement, one step for all conditions,
   from Laplace estimates under the fitted models or from the sampled costs), PILQR's ``res_percent``, or
   ``const``;
5. C-step: each local controller lowers its cost within ε of π̄ by its own update, with π̄ as the anchor
   (:mod:`gps_agents.algorithms.mdgps_c_steps`: LQR-FLM's KL-constrained step, PILQR's, or PI2 then a KL-bounded
   step towards π̄);
6. S-step: the network is fitted to the new controllers' mean actions at the sampled states, precision-weighted
   (:meth:`GaussianMLPPolicy.fit <gps_agents.policy_net.GaussianMLPPolicy.fit>`).

``predict`` acts with the network, from the observation alone; the local controllers are kept (and saved) for
training only.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.base import whole_number
from gps_agents.algorithms.local_base import LocalControllerAlgorithm
from gps_agents.algorithms.lqr_flm import LQRFLM, cost_hyperparameters, dynamics_hyperparameters
from gps_agents.algorithms.mdgps_c_steps import MDGPSCSteps
from gps_agents.algorithms.mdgps_network import MDGPSNetworkFit, anchor_with_policy_noise
from gps_agents.algorithms.mdgps_recall import MDGPSRecall
from gps_agents.algorithms.mdgps_step_rule import MDGPSStepRule
from gps_agents.algorithms.pilqr import horizon_schedule, schedule_value
from gps_agents.algorithms.s_step_history import StateHistory
from gps_agents.linear_gaussian import (
    LinearGaussianController,
    controller_arrays,
    controller_from_arrays,
    with_variance_floor,
)
from gps_agents.policy_net import GaussianMLPPolicy
from gps_agents.sampling import ControllerFn, TrajectorySamples

#: step rules each local update supports (``laplace`` and ``mc`` need the fitted model's predicted improvement)
STEP_RULES = {"lqr_flm": ("laplace", "mc", "const"), "pilqr": ("res_percent", "const"), "pi2": ("const",)}
#: per-local defaults of the arguments left ``None``: the original's ALG_MDGPS, ALG_MDGPS_PILQR and PIGPS settings
LOCAL_DEFAULTS = {
    "lqr_flm": {"num_samples": 5, "kl_step": 0.2, "min_step_mult": 0.01, "max_step_mult": 10.0,
                "step_rule": "laplace", "smooth_noise": True},
    "pilqr": {"num_samples": 20, "kl_step": [0.4, 0.2], "min_step_mult": [0.01, 0.5], "max_step_mult": [10.0, 5.0],
              "step_rule": "res_percent", "smooth_noise": False},
    "pi2": {"num_samples": 20, "kl_step": 1.0, "min_step_mult": 1.0, "max_step_mult": 1.0, "step_rule": "const",
            "smooth_noise": False},
}


class MDGPS(MDGPSCSteps, MDGPSStepRule, MDGPSNetworkFit, MDGPSRecall, LQRFLM):
    """MDGPS: a Gaussian MLP policy taught by KL-bounded local controller updates.

    :param policy: ``"GaussianMLPPolicy"`` (alias ``"MlpPolicy"``); its settings (``net_arch``, ``iterations``,
        ``batch_size``, ``learning_rate``, ``weight_decay``, ``init_var``, …) go in ``policy_kwargs``.
    :param env: a ``gps/*`` env; its observation (e.g. ``observation="blind"``) is what the network sees. Any env with
        a Box action space and a fixed horizon works with less (``cost``).
    :param local: the C-step: ``"lqr_flm"``, ``"pi2"`` or ``"pilqr"``.
    :param num_samples: episodes per condition per iteration (default 5 for ``lqr_flm``, 20 otherwise). ``pi2`` and
        ``pilqr`` need many: PI2's damped covariance shrinks by sampling noise alone, by about 0.95 per iteration
        with 20 samples but 0.75 with 5, and with 5 one Reacher seed collapsed to eigenvalues of 1e-11 and lost
        positive-definiteness at iteration 31 (results/mdgps.md).
    :param kl_step: KL bound per time step before the multiplier: ε = Σ_t kl_step_t · step_mult (``pilqr``: one
        bound per step); a scalar, a ``(start, end)`` pair or T values. Default 0.2 (``lqr_flm``), (0.4, 0.2)
        (``pilqr``), 1.0 (``pi2``, as its PI2 threshold).
    :param min_step_mult: lower bound of the multiplier (a schedule for ``pilqr``).
    :param max_step_mult: upper bound of the multiplier (a schedule for ``pilqr``).
    :param min_mult: lower bound of one ``laplace``/``mc`` update of the multiplier.
    :param max_mult: upper bound of one such update.
    :param step_rule: ``"laplace"`` (default of ``lqr_flm``), ``"mc"``, ``"res_percent"`` (``pilqr``) or ``"const"``
        (``pi2``, which has no model to predict an improvement with).
    :param sample_on_policy: sample from the network instead of the controllers, from the second iteration on (or
        from ``on_policy_start``).
    :param on_policy_start: with ``sample_on_policy``, the first iteration (counted from 0) that samples from the
        network; the ones before sample from the controllers. Default 1, the earliest: the network must have been
        taught once. A later start lets the controllers explore first (they learn a task sooner than a network that
        samples itself) and then trains the network on the states it visits itself.
    :param min_action_var: a floor on the new controllers' action covariances after every C-step, Σ_t ⪰
        diag(min_action_var), one variance or one per action (:func:`~gps_agents.linear_gaussian.with_variance_floor`),
        or ``None`` (the original: none). The network's variance is fitted from the controllers' precisions, so
        on-policy sampling gets the floor too. Why: on Door (PILQR-MDGPS, seed 4) the controllers' log|Σ_t| fell by
        about 0.12 per iteration, from 12.9 to 0 at 1920 episodes per condition, and the network that had opened all
        9 held-out positions since 560 began to lose them at 1760. Measured with a floor there (13 seeds,
        results/mdgps_Door-v0.md): 10 seeds meet the Door target against 9, but as few late evaluations do (239
        against 250 of 325), so it is not the fix it was aimed at.
    :param recall_lost: with ``sample_on_policy``, draw each condition's first sample without noise, and sample a
        training condition the network has lost (that sample fails) from the last controllers under which the network
        solved it, every other iteration until it is back (:mod:`gps_agents.algorithms.mdgps_recall`); needs an env
        with ``info["is_success"]``. Measured on Door (2 seeds), it lost more training positions than without.
    :param follow_average: with ``policy_kwargs={"average_rate": ...}``, the C-step's anchor (the linearisation π̄)
        and on-policy samples use the running average of the network's weights, the network ``predict`` acts with,
        instead of the last fit; the S-step still fits the last fit, which the average then follows. Measured on Door
        (2 seeds, results/mdgps_Door-v0.md): learning stalls, at most 1 of 4 training positions in 3000 episodes per
        condition against 4 of 4 by 960 without.
    :param s_step_history: how many iterations' sampled states the S-step fits the network at, this one included
        (default 1, the original's). The earlier states are given the new controllers' actions and precisions
        (:mod:`gps_agents.algorithms.s_step_history`), so the fit sees more states and a set that changes less
        between iterations; the Adam steps per fit stay the same. GPS has it too (``dual_gd``).
    :param policy_prior: ``"gmm"`` (the prior of the policy linearisation) or ``None`` (plain regression).
    :param policy_prior_max_samples: trajectories in its window.
    :param policy_prior_strength: its pseudo-observations.
    :param policy_sample_mode: ``"add"`` (sliding window) or ``"replace"`` (current samples only).
    :param linearization_regularization: ridge on the state block of the linearisation's regression, in squared
        state units. The original's 1e-8 let the few samples' near-null directions (end-effector points are
        functions of the joints) carry large spurious gains; under the fitted model they made the local steps
        unstable (PILQR-MDGPS on Reacher: the residual replay diverged, residual share 1e26; with 1e-4 at most 7).
    :param res_ratio_dec: ``res_percent``: halve step_mult_t where the residual's share exceeds this.
    :param res_ratio_inc: ``res_percent``: double it where the share is below this.
    :param cons_per_step: ``pilqr``: one KL bound per time step (the original's choice) instead of one bound
        Σ_t ε_t for the trajectory. Off by default: around the linearised policy the per-step search often did not
        converge and fell back on the anchor's own gains (Insertion2D: cost rose from -5 to +39 within two
        iterations, where the global bound went from -9 to -71 in four).
    :param kl_threshold: PI2's KL(weights ‖ uniform) per step (``pi2``, ``pilqr``).
    :param covariance_damping: PI2's covariance damping d.
    :param min_temperature: lower bound of PI2's temperatures.
    :param init: initial controller: ``"lqr"`` (hold x_0), ``"pd"`` or ``"zero"``.
    :param init_var: initial action variance.
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"``.
    :param smooth_noise: Gaussian-smooth the exploration noise in time (default: on for ``lqr_flm`` only).
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param dynamics_prior: ``"gmm"`` or ``None`` (``lqr_flm`` and ``pilqr``; ``pi2`` fits no dynamics).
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
    :param seed: seed of the agent's random numbers (noise, network initialisation, minibatches).
    :param verbose: 0 silent, 1 training info.
    :param tensorboard_log: TensorBoard log directory.
    :param policy_kwargs: arguments of :class:`~gps_agents.policy_net.GaussianMLPPolicy`.
    :param device: torch device.
    :param _init_setup_model: build the agent now.
    """

    policy_aliases: ClassVar[dict[str, type]] = {"GaussianMLPPolicy": GaussianMLPPolicy, "MlpPolicy": GaussianMLPPolicy}
    policy: GaussianMLPPolicy
    acts_on_state = False

    def __init__(
        self,
        policy: str | type = "GaussianMLPPolicy",
        env: gym.Env | VecEnv | str | None = None,
        local: str = "lqr_flm",
        num_samples: int | None = None,
        kl_step: float | list[float] | None = None,
        min_step_mult: float | list[float] | None = None,
        max_step_mult: float | list[float] | None = None,
        min_mult: float = 0.1,
        max_mult: float = 5.0,
        step_rule: str | None = None,
        sample_on_policy: bool = False,
        on_policy_start: int = 1,
        min_action_var: float | None = None,
        recall_lost: bool = False,
        follow_average: bool = False,
        s_step_history: int = 1,
        policy_prior: str | None = "gmm",
        policy_prior_max_samples: int = 20,
        policy_prior_strength: float = 1.0,
        policy_sample_mode: str = "add",
        linearization_regularization: float = 1e-4,
        res_ratio_dec: float = 0.2,
        res_ratio_inc: float = 0.05,
        cons_per_step: bool = False,
        kl_threshold: float = 1.0,
        covariance_damping: float = 2.0,
        min_temperature: float = 1e-3,
        init: str = "lqr",
        init_var: float = 1.0,
        init_stiffness: float = 1.0,
        init_stiffness_vel: float = 0.5,
        init_final_weight: float = 1.0,
        init_gains: list[float] | None = None,
        smooth_noise: bool | None = None,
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
        if local not in LOCAL_DEFAULTS:
            raise ValueError(f"Unknown local update {local!r}; choose one of {sorted(LOCAL_DEFAULTS)}.")
        given = {"num_samples": num_samples, "kl_step": kl_step, "min_step_mult": min_step_mult,
                 "max_step_mult": max_step_mult, "step_rule": step_rule, "smooth_noise": smooth_noise}
        d = {k: LOCAL_DEFAULTS[local][k] if v is None else v for k, v in given.items()}
        if d["step_rule"] not in STEP_RULES[local]:
            raise ValueError(f"step_rule {d['step_rule']!r} does not go with local={local!r}; choose one of "
                             f"{STEP_RULES[local]}.")
        if local != "pilqr" and (np.ndim(d["min_step_mult"]) or np.ndim(d["max_step_mult"])):
            raise ValueError("min_step_mult and max_step_mult are schedules for local='pilqr' only; give numbers.")
        if local != "lqr_flm" and d["num_samples"] < 2:
            raise ValueError(f"local={local!r} reweights samples: it needs at least 2 per condition.")
        if kl_threshold <= 0:
            raise ValueError(f"kl_threshold must be positive, got {kl_threshold}.")
        whole_number(on_policy_start, "on_policy_start", 1, "an iteration; the network is taught in iteration 0")
        if on_policy_start != 1 and not sample_on_policy:
            raise ValueError("on_policy_start only applies with sample_on_policy=True; set that too, or leave "
                             "on_policy_start at 1.")
        if recall_lost and not sample_on_policy:
            raise ValueError("recall_lost only applies with sample_on_policy=True (off-policy samples come from the "
                             "controllers already); set that too, or leave recall_lost off.")
        if follow_average and not (policy_kwargs or {}).get("average_rate"):
            raise ValueError("follow_average follows the running average of the network's weights; give "
                             "policy_kwargs={'average_rate': ...} too, or leave follow_average off.")
        if min_action_var is not None and not np.all(np.asarray(min_action_var, dtype=np.float64) > 0):
            raise ValueError(f"min_action_var must be positive variances (one, or one per action) or None, got "
                             f"{min_action_var}.")
        if policy_prior not in ("gmm", None):
            raise ValueError(f"policy_prior must be 'gmm' or None, got {policy_prior!r}.")
        hyper = {
            "local": local, "kl_step": schedule_value(d["kl_step"]), "min_step_mult": schedule_value(d["min_step_mult"]),
            "max_step_mult": schedule_value(d["max_step_mult"]), "min_mult": float(min_mult),
            "max_mult": float(max_mult), "step_rule": d["step_rule"], "sample_on_policy": bool(sample_on_policy),
            "on_policy_start": int(on_policy_start),
            "min_action_var": None if min_action_var is None else np.asarray(min_action_var, dtype=np.float64).tolist(),
            "recall_lost": bool(recall_lost), "follow_average": bool(follow_average),
            "s_step_history": StateHistory(s_step_history).iterations,
            "policy_prior": policy_prior, "policy_prior_max_samples": int(policy_prior_max_samples),
            "policy_prior_strength": float(policy_prior_strength), "policy_sample_mode": policy_sample_mode,
            "linearization_regularization": float(linearization_regularization),
            "res_ratio_dec": float(res_ratio_dec), "res_ratio_inc": float(res_ratio_inc),
            "cons_per_step": bool(cons_per_step), "kl_threshold": float(kl_threshold),
            "covariance_damping": float(covariance_damping), "min_temperature": float(min_temperature),
            **dynamics_hyperparameters(dynamics_prior, prior_max_clusters, prior_min_samples_per_cluster,
                                       prior_max_samples, prior_strength, prior_em_iterations, prior_max_points,
                                       dynamics_regularization, initial_eta),
            **cost_hyperparameters(cost, cost_kwargs),
        }
        self._cost_env = None
        # LQRFLM's constructor fixes LQR-FLM's own hyperparameters, so go to the shared base directly (as PILQR)
        LocalControllerAlgorithm.__init__(self, policy, env, int(d["num_samples"]), init, init_var, init_stiffness,
                                          init_stiffness_vel, init_final_weight, init_gains, bool(d["smooth_noise"]),
                                          smooth_noise_var, conditions, horizon, seed, verbose, tensorboard_log,
                                          policy_kwargs, device, _init_setup_model, hyper)

    def _init_kwargs(self) -> dict[str, Any]:
        return {**super()._init_kwargs(), "policy_kwargs": dict(self.policy_kwargs)}

    def _needs_cost_model(self) -> bool:
        return self.hyper["local"] != "pi2"  # PI2's C-step reweights samples: no cost model, no dynamics

    # ------------------------------------------------------------------ setup
    def _setup_local(self) -> None:
        super()._setup_local()  # LQR-FLM's: dual variables, step multipliers, dynamics priors
        h, M, T = self.hyper, self.task.num_conditions, self.task.horizon
        self.kl_schedule = horizon_schedule(h["kl_step"], T, "kl_step")
        if h["local"] == "pi2":
            self.priors = None  # PI2 fits no dynamics
        if h["local"] == "pilqr":
            self.min_mult_schedule = horizon_schedule(h["min_step_mult"], T, "min_step_mult")
            self.max_mult_schedule = horizon_schedule(h["max_step_mult"], T, "max_step_mult")
            self.eta = np.full((M, T) if h["cons_per_step"] else (M,), h["initial_eta"])
            self.step_mult = np.ones((M, T))
        self._setup_network_fit(h["s_step_history"])
        self._setup_recall()
        self.prev_anchor: LinearGaussianController | None = None
        # laplace/mc: the total costs (M, N) of the samples the last step used, and the conditions it kept
        self.prev_mc: np.ndarray | float | None = None
        self.prev_kept = np.zeros(self.task.num_conditions, dtype=bool)

    def _set_controllers(self, controllers: LinearGaussianController) -> None:
        self.controllers = controllers  # the network acts; the controllers only teach it

    @property
    def _on_policy_now(self) -> bool:
        """Whether this iteration samples from the network (never before it has been taught once)."""
        return self.hyper["sample_on_policy"] and self.iteration >= self.hyper["on_policy_start"]

    def _exploration(self) -> tuple[ControllerFn, np.ndarray]:
        act, noise = super()._exploration()
        if not self._on_policy_now:
            return act, noise
        followed, std = self._followed_actions, self.policy.std

        def act_policy(cond: np.ndarray, t: int, x: np.ndarray, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
            return followed(obs) + std * eps

        if self._recall_on:
            return self._recall_actions(act_policy), self._recall_noise(noise)
        return act_policy, noise

    # ------------------------------------------------------------------ update
    def _update_single_threaded(self, samples: TrajectorySamples) -> dict[str, float]:
        h = self.hyper
        started = time.perf_counter()
        model = self._needs_cost_model()
        cost = self._quadratic_cost(samples) if model else None
        dynamics = self._fit_all(samples) if model else None
        fitted = time.perf_counter()
        anchor = self.linearize(samples) if self.iteration > 0 else self.controllers
        sampler = self._recall_sampler(anchor_with_policy_noise(anchor, self.policy.variance.numpy())) \
            if self._on_policy_now else self.controllers
        linearized = time.perf_counter()
        values: dict[str, float] = {}
        if self.prev_anchor is not None and h["step_rule"] in ("laplace", "mc"):
            values.update(self._adjust_step(samples, anchor, dynamics, cost))
        c_step = {"lqr_flm": self._c_step_lqr_flm, "pilqr": self._c_step_pilqr, "pi2": self._c_step_pi2}[h["local"]]
        new, kept, c_values = c_step(samples, sampler, anchor, dynamics, cost)
        if h["min_action_var"] is not None:
            new = with_variance_floor(new, h["min_action_var"])
        c_done = time.perf_counter()
        values.update(c_values)
        values.update(self._s_step(samples, new))
        if self._recall_on and self._on_policy_now:
            values.update(self._recall_after_update(samples, new))
        if h["step_rule"] in ("laplace", "mc"):  # what the next iteration's step rule compares with
            self.prev_anchor, self.prev_controllers, self.prev_fit = anchor, new, (dynamics, cost)
            self.prev_mc, self.prev_kept = samples.total_cost(), kept
        self._set_controllers(new)
        values.update({"train/step_mult": float(np.mean(self.step_mult)), "time/fit_s": fitted - started,
                       "time/linearize_s": linearized - fitted, "time/c_step_s": c_done - linearized,
                       "time/s_step_s": time.perf_counter() - c_done})
        return values

    # ------------------------------------------------------------------ persistence
    def _resume_arrays(self) -> dict[str, np.ndarray]:
        arrays = super()._resume_arrays()
        if self.prev_anchor is not None:
            arrays.update(controller_arrays(self.prev_anchor, "prev_anchor/"))
            arrays["prev_mc"] = np.array(self.prev_mc)
            arrays["prev_kept"] = self.prev_kept.copy()
        arrays.update(self.state_history.arrays())
        if self._recall_on:
            arrays.update(self._recall_arrays())
        for m, prior in enumerate(self.policy_priors or []):
            arrays.update({f"policy_prior{m}/{name}": a for name, a in prior.state_arrays().items()})
        return arrays

    def _load_resume_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._load_resume_arrays(arrays)
        if "prev_anchor/K" in arrays:
            self.prev_anchor = controller_from_arrays(arrays, "prev_anchor/")
            # checkpoints from before the kept mask hold one mean over all samples (kept as it is) and no mask
            self.prev_mc = arrays["prev_mc"] if np.ndim(arrays["prev_mc"]) else float(arrays["prev_mc"])
            self.prev_kept = np.asarray(arrays.get("prev_kept", self.prev_kept), dtype=bool)
        self.state_history.load_arrays(arrays)
        self._load_recall_arrays(arrays)
        for m, prior in enumerate(self.policy_priors or []):
            prefix = f"policy_prior{m}/"
            prior.load_state_arrays({k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)})
