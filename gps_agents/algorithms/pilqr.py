"""``PILQR``: LQR-FLM's model-based step folded into PI2's model-free one (Chebotar et al. 2017; the original's
``AlgorithmTrajOptPILQR`` with ``TrajOptPILQR``, reference/gps_codebase.md §2.9).

One iteration, per condition:

1. run N episodes with the TVLG controller, recording the standard-normal exploration noise;
2. expand the cost to a quadratic around the samples and fit TVLG dynamics with the GMM prior (as LQRFLM);
3. replay every sample through the noise-free fitted dynamics with its recorded noise and take the residual
   cost c − ĉ, the part the linear-quadratic model does not explain (:mod:`gps_agents.local.residual`);
4. from the second iteration on, the ``res_percent`` step rule: where the residual's share r_t of the
   cost-to-go exceeds ``res_ratio_dec`` halve step_mult_t, where it is below ``res_ratio_inc`` double it;
5. the LQR step with one KL bound ε_t = kl_step_t · step_mult_t per time step
   (:mod:`gps_agents.local.per_step_kl`);
6. PI2 on the residual: the temperatures η_t from the *full* cost-to-go (so the step is as bold as PI2's
   would be; raised where needed so that the residual weights, too, stay within ``kl_threshold`` of uniform),
   the weights from the residual cost-to-go, and the LQR controller's feedforward and covariance
   re-weighted over the recorded noise, its gains kept (:func:`gps_agents.local.pi2.noise_weighted_controller`).

A zero residual (a linear system with a quadratic cost) gives uniform weights, and then the new controller is
exactly the LQR step's. The schedules ``kl_step``, ``min_step_mult`` and ``max_step_mult`` are a scalar, a
``(start, end)`` pair interpolated linearly over the horizon, or one value per step: defined for any T (the
original's arrays were hard-wired to T = 100).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.base import whole_number
from gps_agents.algorithms.local_base import LocalControllerAlgorithm
from gps_agents.algorithms.lqr_flm import LQRFLM, cost_hyperparameters, dynamics_hyperparameters
from gps_agents.local.kl_step import warn_if_kept
from gps_agents.local.pilqr import lqr_step, model_residual, res_percent_step_mult, residual_pi2
from gps_agents.sampling import TrajectorySamples

STEP_RULES = ("res_percent", "const")


def horizon_schedule(value: float | list[float] | tuple[float, ...], horizon: int, name: str) -> np.ndarray:
    """A per-step schedule from a scalar, a ``(start, end)`` pair (linear in t) or ``horizon`` values."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        out = np.full(horizon, float(arr))
    elif arr.shape == (2,) and horizon != 2:
        out = np.linspace(arr[0], arr[1], horizon)
    elif arr.shape == (horizon,):
        out = arr.copy()
    else:
        raise ValueError(f"{name} must be a number, a (start, end) pair or {horizon} values (one per step), "
                         f"got shape {arr.shape}.")
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}.")
    return out


def schedule_value(value: float | list[float] | tuple[float, ...]) -> float | list[float]:
    """A schedule argument as JSON likes it (saved with the agent): a float or a list of floats."""
    return float(value) if np.ndim(value) == 0 else [float(x) for x in value]


class PILQR(LQRFLM):
    """PILQR: per-step KL-constrained LQR on fitted dynamics, then PI2 on the residual cost.

    :param policy: ``"TVLGPolicy"``.
    :param env: a ``gps/*`` env (its ``cost(X, U)`` gives the cost derivatives), or any env with a Box action space
        and a fixed horizon, whose rewards the agent then fits a quadratic cost to (``cost``).
    :param num_samples: episodes per condition per iteration (the original's PILQR configs used 20; with few, PI2's
        damped covariance shrinks fast by sampling noise alone, see :class:`~gps_agents.MDGPS`).
    :param kl_step: the per-step KL bound before the multiplier: scalar, ``(start, end)`` or T values (the
        original's linspace(0.4, 0.2, 100) is the default pair).
    :param min_step_mult: lower bound of step_mult_t (schedule as ``kl_step``).
    :param max_step_mult: upper bound of step_mult_t (schedule as ``kl_step``).
    :param step_rule: ``"res_percent"`` (residual-share rule) or ``"const"``.
    :param converge_after: from this iteration on (counted from 0), cap step_mult_t at ``converge_max_step_mult``
        (default ``None``: never). A convergence phase, which the original does not have: wherever the quadratic
        model explains most of the cost, ``res_percent`` keeps the multiplier near its cap, so the controllers go on
        moving by over 100 nats per iteration and never settle, and their noisy rollouts keep failing now and then
        (Plug: results/pilqr.md).
    :param converge_max_step_mult: the multiplier's cap from ``converge_after`` on (1: the ``kl_step`` schedule itself).
    :param res_ratio_dec: halve step_mult_t where the residual's share of the cost-to-go is above this.
    :param res_ratio_inc: double step_mult_t where it is below this.
    :param cons_per_step: one KL bound per time step (PILQR); ``False`` uses one bound Σ_t ε_t for the whole
        trajectory, LQR-FLM's global constraint.
    :param kl_threshold: PI2's KL(weights ‖ uniform) per step, in nats.
    :param covariance_damping: d of Σ ← m^{1/d} Σ_LQR; ≤ 0 takes the weighted covariance.
    :param min_temperature: lower bound of PI2's temperatures.
    :param init: initial controller: ``"lqr"`` (hold x_0), ``"pd"`` or ``"zero"``.
    :param init_var: initial action variance (the original's PILQR configs used 10 with unit gains).
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"``.
    :param smooth_noise: Gaussian-smooth the exploration noise in time (the PILQR configs turn it off: the
        LQR and KL math assume white noise).
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param dynamics_prior: ``"gmm"`` or ``None``.
    :param prior_max_clusters: GMM components at most.
    :param prior_min_samples_per_cluster: tuples per component.
    :param prior_max_samples: trajectories in the prior's window.
    :param prior_strength: pseudo-observations of the prior.
    :param prior_em_iterations: EM iterations per update of the warm-started mixture.
    :param prior_max_points: fit the mixture on at most this many tuples.
    :param dynamics_regularization: diagonal added before conditioning the joint Gaussian.
    :param initial_eta: starting η of the dual search (every step).
    :param cost: where the quadratic cost model comes from: ``"env"``, the env's ``cost(X, U)`` derivatives;
        ``"learned"``, a quadratic fitted to the samples' rewards (:mod:`gps_agents.learned_cost`, for envs
        without derivatives); ``"auto"`` (default), the env's where it has one, else the learned one.
    :param cost_kwargs: arguments of :class:`~gps_agents.learned_cost.LearnedQuadraticCost` (``iterations``,
        ``condition_strength``, ``ridge``, ``convex``) when the cost is learned.
    :param conditions: condition labels to train on.
    :param horizon: episode length on foreign envs (default: their ``max_episode_steps``).
    :param seed: seed of the agent's random numbers.
    :param verbose: 0 silent, 1 training info.
    :param tensorboard_log: TensorBoard log directory.
    :param policy_kwargs: extra policy arguments.
    :param device: torch device.
    :param _init_setup_model: build the agent now.
    """

    def __init__(
        self,
        policy: str | type = "TVLGPolicy",
        env: gym.Env | VecEnv | str | None = None,
        num_samples: int = 20,
        kl_step: float | list[float] = (0.4, 0.2),
        min_step_mult: float | list[float] = (0.01, 0.5),
        max_step_mult: float | list[float] = (10.0, 5.0),
        step_rule: str = "res_percent",
        converge_after: int | None = None,
        converge_max_step_mult: float = 1.0,
        res_ratio_dec: float = 0.2,
        res_ratio_inc: float = 0.05,
        cons_per_step: bool = True,
        kl_threshold: float = 1.0,
        covariance_damping: float = 2.0,
        min_temperature: float = 1e-3,
        init: str = "lqr",
        init_var: float = 1.0,
        init_stiffness: float = 1.0,
        init_stiffness_vel: float = 0.5,
        init_final_weight: float = 1.0,
        init_gains: list[float] | None = None,
        smooth_noise: bool = False,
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
        if step_rule not in STEP_RULES:
            raise ValueError(f"Unknown step_rule {step_rule!r}; choose one of {STEP_RULES}.")
        if not 0 < res_ratio_inc <= res_ratio_dec:
            raise ValueError(f"Need 0 < res_ratio_inc <= res_ratio_dec, got {res_ratio_inc} and {res_ratio_dec}.")
        if kl_threshold <= 0:
            raise ValueError(f"kl_threshold must be positive, got {kl_threshold}.")
        if num_samples < 2:
            raise ValueError(f"PILQR reweights samples: it needs at least 2 per condition, got {num_samples}.")
        if converge_after is not None:
            converge_after = whole_number(converge_after, "converge_after", 0, "an iteration, counted from 0; None: never")
        if not converge_max_step_mult > 0:
            raise ValueError(f"converge_max_step_mult must be positive, got {converge_max_step_mult}.")

        hyper = {
            "kl_step": schedule_value(kl_step), "min_step_mult": schedule_value(min_step_mult),
            "max_step_mult": schedule_value(max_step_mult), "step_rule": step_rule,
            "converge_after": converge_after,
            "converge_max_step_mult": float(converge_max_step_mult),
            "res_ratio_dec": float(res_ratio_dec), "res_ratio_inc": float(res_ratio_inc),
            "cons_per_step": bool(cons_per_step), "kl_threshold": float(kl_threshold),
            "covariance_damping": float(covariance_damping), "min_temperature": float(min_temperature),
            **dynamics_hyperparameters(dynamics_prior, prior_max_clusters, prior_min_samples_per_cluster,
                                       prior_max_samples, prior_strength, prior_em_iterations, prior_max_points,
                                       dynamics_regularization, initial_eta),
            **cost_hyperparameters(cost, cost_kwargs),
        }
        self._cost_env = None
        # LQRFLM's constructor fixes LQR-FLM's own hyperparameters, so go to the shared base directly
        LocalControllerAlgorithm.__init__(self, policy, env, num_samples, init, init_var, init_stiffness,
                                          init_stiffness_vel, init_final_weight, init_gains, smooth_noise,
                                          smooth_noise_var, conditions, horizon, seed, verbose, tensorboard_log,
                                          policy_kwargs, device, _init_setup_model, hyper)

    # ------------------------------------------------------------------ setup
    def _setup_local(self) -> None:
        super()._setup_local()
        h, M, T = self.hyper, self.task.num_conditions, self.task.horizon
        self.kl_schedule = horizon_schedule(h["kl_step"], T, "kl_step")
        self.min_mult_schedule = horizon_schedule(h["min_step_mult"], T, "min_step_mult")
        self.max_mult_schedule = horizon_schedule(h["max_step_mult"], T, "max_step_mult")
        if np.any(self.min_mult_schedule > self.max_mult_schedule):
            raise ValueError("min_step_mult must not exceed max_step_mult at any step.")
        shape = (M, T) if h["cons_per_step"] else (M,)
        self.eta = np.full(shape, h["initial_eta"])
        self.step_mult = np.ones((M, T))

    # ------------------------------------------------------------------ update
    def _update_single_threaded(self, samples: TrajectorySamples) -> dict[str, float]:
        h = self.hyper
        started = time.perf_counter()
        cost = self._quadratic_cost(samples)
        expanded = time.perf_counter()
        dynamics = self._fit_all(samples)
        fitted = time.perf_counter()
        residual, ratio = model_residual(self.controllers, dynamics, cost, samples.cost, samples.noise)
        if self._converging:  # the phase starts at its cap or below
            self.step_mult = np.minimum(self.step_mult, self._step_mult_bounds()[1])
        if self.iteration > 0 and h["step_rule"] == "res_percent":
            self._adjust_step_by_residual(ratio)
        epsilon = self.kl_schedule * self.step_mult
        # as in LQRFLM: a condition with no PD step for any η keeps its LQR half this iteration
        step, kl_total = lqr_step(self.controllers, dynamics, cost, epsilon, self.eta, h["cons_per_step"],
                                  self.iteration, keep_if_no_pd=True)
        warn_if_kept(step.kept, self.iteration)
        lqr_done = time.perf_counter()
        new, temperatures, weights_kl = residual_pi2(step.controller, samples.cost, residual, samples.noise,
                                                     h["kl_threshold"], h["covariance_damping"], h["min_temperature"])
        self.eta = step.eta
        self._set_controllers(new)
        done = time.perf_counter()
        return {
            "train/residual_ratio": float(np.mean(ratio[:, 0])), "train/kl": float(np.mean(kl_total)),
            "train/kl_target": float(np.mean(epsilon.sum(-1))), "train/eta": float(10 ** np.mean(np.log10(step.eta))),
            "train/step_mult": float(np.mean(self.step_mult)), "train/eta_passes": float(np.mean(step.passes)),
            "train/eta_converged": float(np.mean(step.converged)),
            "train/controllers_kept": float(step.kept.sum()), "train/temperature": float(np.mean(temperatures)),
            "train/weights_kl": float(np.mean(weights_kl)), "time/cost_s": expanded - started,
            "time/fit_s": fitted - expanded, "time/dual_s": lqr_done - fitted, "time/pi2_s": done - lqr_done,
        }

    @property
    def _converging(self) -> bool:
        """Whether this iteration is in the convergence phase (``converge_after``)."""
        start = self.hyper["converge_after"]
        return start is not None and self.iteration >= start

    def _step_mult_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """This iteration's bounds of step_mult_t: the schedules, capped in the convergence phase."""
        if not self._converging:
            return self.min_mult_schedule, self.max_mult_schedule
        cap = self.hyper["converge_max_step_mult"]
        return np.minimum(self.min_mult_schedule, cap), np.minimum(self.max_mult_schedule, cap)

    def _adjust_step_by_residual(self, ratio: np.ndarray) -> None:
        """``res_percent`` (:func:`~gps_agents.local.pilqr.res_percent_step_mult`) on this agent's multipliers."""
        h = self.hyper
        low, high = self._step_mult_bounds()
        self.step_mult = res_percent_step_mult(self.step_mult, ratio, h["res_ratio_dec"], h["res_ratio_inc"], low, high,
                                               h["cons_per_step"])
