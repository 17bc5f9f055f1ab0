"""``LQRFLM``: LQR with fitted linear models (Levine & Abbeel 2014), the original's ``AlgorithmTrajOpt``.

One iteration, per condition (reference/gps_codebase.md §2.1–2.7):

1. run N episodes with the TVLG controller and (smoothed) exploration noise;
2. expand the env's cost to a quadratic around the samples (:mod:`gps_agents.cost`), or, on an env without cost
   derivatives, fit one to the samples' rewards (:mod:`gps_agents.learned_cost`);
3. refit the condition's GMM prior on its sliding window and fit TVLG dynamics with the NIW MAP
   (:mod:`gps_agents.dynamics`);
4. adapt the step size from the predicted and the actual improvement of the last step (Laplace
   estimates under the old and the new dynamics);
5. take the KL-constrained LQR step with ε = kl_step · step_mult · T (:mod:`gps_agents.local.kl_step`),
   warm-starting η from the last iteration.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv
from threadpoolctl import threadpool_limits

from gps_agents.algorithms.local_base import LocalControllerAlgorithm
from gps_agents.cost import QuadraticCost, quadratic_expansion
from gps_agents.dynamics import GMMPrior, LinearGaussianDynamics, fit_dynamics, mixture_fitting
from gps_agents.learned_cost import COST_MODES, LearnedQuadraticCost
from gps_agents.linear_gaussian import LinearGaussianController, controller_arrays, controller_from_arrays
from gps_agents.local.kl_step import kl_constrained_step, warn_if_kept
from gps_agents.lqr import expected_cost, forward_pass
from gps_agents.parallel import condition_map
from gps_agents.sampling import TrajectorySamples
from gps_agents.task import private_env_copy


def laplace_cost(controller: LinearGaussianController, dynamics: LinearGaussianDynamics, cost: QuadraticCost) -> float:
    """Expected total cost of a controller under linear-Gaussian dynamics and a quadratic cost model."""
    marginals = forward_pass(controller, dynamics.F, dynamics.f, dynamics.D, dynamics.x0_mean, dynamics.x0_cov)
    return float(expected_cost(marginals, cost.Cm, cost.cv, cost.cc).sum())


def new_step_multiplier(predicted: float, actual: float, step_mult: float, min_mult: float, max_mult: float,
                        min_step_mult: float, max_step_mult: float) -> float:
    """The original's step rule: fit I(KL) = (pred/KL)·KL + ((act − pred)/KL²)·KL² and move to its optimum.

    new_mult = pred / (2 max(1e-4, pred − act)), clipped to [min_mult, max_mult] (the original hard-coded
    [0.1, 5] and ignored its own settings), then step_mult ← clip(new_mult · step_mult, min/max_step_mult).
    A predicted improvement of exactly 0 (the step was not taken: a condition kept where no η gave a PD step
    leaves its controller as it was) or a non-finite one says nothing about the step size: step_mult stays.
    """
    if predicted == 0.0 or not np.isfinite(predicted):
        return float(step_mult)
    new_mult = predicted / (2.0 * max(1e-4, predicted - actual))
    new_mult = min(max(new_mult, min_mult), max_mult)
    return float(min(max(new_mult * step_mult, min_step_mult), max_step_mult))


def dynamics_hyperparameters(dynamics_prior, prior_max_clusters, prior_min_samples_per_cluster, prior_max_samples,
                             prior_strength, prior_em_iterations, prior_max_points, dynamics_regularization,
                             initial_eta) -> dict[str, Any]:
    """The dynamics-fit and dual hyperparameters every fitted-model agent (LQR-FLM, PILQR) saves, checked
    and as JSON types; the arguments are LQRFLM's of the same names."""
    if dynamics_prior not in ("gmm", None):
        raise ValueError(f"dynamics_prior must be 'gmm' or None, got {dynamics_prior!r}.")
    return {
        "dynamics_prior": dynamics_prior, "prior_max_clusters": int(prior_max_clusters),
        "prior_min_samples_per_cluster": int(prior_min_samples_per_cluster),
        "prior_max_samples": int(prior_max_samples), "prior_strength": float(prior_strength),
        "prior_em_iterations": int(prior_em_iterations), "prior_max_points": prior_max_points,
        "dynamics_regularization": float(dynamics_regularization), "initial_eta": float(initial_eta),
    }


def cost_hyperparameters(cost: str, cost_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """The cost-model hyperparameters of every LQR-based agent, checked; the arguments are LQRFLM's."""
    if cost not in COST_MODES:
        raise ValueError(f"cost must be one of {COST_MODES}, got {cost!r}.")
    if cost_kwargs and cost == "env":
        raise ValueError("cost_kwargs configure the learned cost; with cost='env' there is none. Drop them, or use "
                         "cost='learned' or 'auto'.")
    return {"cost": cost, "cost_kwargs": LearnedQuadraticCost.check_kwargs(cost_kwargs)}


class LQRFLM(LocalControllerAlgorithm):
    """LQR-FLM: local TVLG controllers improved through dynamics fitted from samples.

    :param policy: ``"TVLGPolicy"``.
    :param env: a ``gps/*`` env (its ``cost(X, U)`` gives the cost derivatives), or any env with a Box action space
        and a fixed horizon, whose rewards the agent then fits a quadratic cost to (``cost``).
    :param num_samples: episodes per condition per iteration (N).
    :param kl_step: base KL step per time step; ε = kl_step · step_mult · T.
    :param min_step_mult: lower bound of the step multiplier.
    :param max_step_mult: upper bound of the step multiplier.
    :param min_mult: lower bound of one step-rule update of the multiplier.
    :param max_mult: upper bound of one step-rule update.
    :param init: initial controller: ``"lqr"`` (hold x_0), ``"pd"`` or ``"zero"`` (open-loop noise).
    :param init_var: initial action variance.
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"`` (u acts as g·u); default ones.
    :param smooth_noise: Gaussian-smooth the exploration noise in time.
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param dynamics_prior: ``"gmm"`` or ``None`` (plain regression; needs N > dX + dU to be well posed).
    :param prior_max_clusters: GMM components at most.
    :param prior_min_samples_per_cluster: tuples per component.
    :param prior_max_samples: trajectories in the prior's window.
    :param prior_strength: pseudo-observations of the prior.
    :param prior_em_iterations: EM iterations per update of the warm-started mixture (see
        :class:`~gps_agents.dynamics.GMMPrior`). The default (1, incremental EM) keeps an update cheaper than
        the sampling it follows and was as sample-efficient as 2 on Insertion2D/3D (results/insertion.md);
        100 with ``prior_max_points=None`` runs EM to convergence on every tuple, as the original did.
    :param prior_max_points: fit the mixture on at most this many of the window's tuples (every k-th; they are
        strongly correlated in time); ``None`` uses all of them, as the original did.
    :param dynamics_regularization: diagonal added before conditioning the joint Gaussian.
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
    :param policy_kwargs: extra policy arguments.
    :param device: torch device.
    :param _init_setup_model: build the agent now.
    """

    def __init__(
        self,
        policy: str | type = "TVLGPolicy",
        env: gym.Env | VecEnv | str | None = None,
        num_samples: int = 5,
        kl_step: float = 0.2,
        min_step_mult: float = 0.01,
        max_step_mult: float = 10.0,
        min_mult: float = 0.1,
        max_mult: float = 5.0,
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
        if kl_step <= 0:
            raise ValueError(f"kl_step must be positive, got {kl_step}.")
        hyper = {
            "kl_step": float(kl_step), "min_step_mult": float(min_step_mult), "max_step_mult": float(max_step_mult),
            "min_mult": float(min_mult), "max_mult": float(max_mult),
            **dynamics_hyperparameters(dynamics_prior, prior_max_clusters, prior_min_samples_per_cluster,
                                       prior_max_samples, prior_strength, prior_em_iterations, prior_max_points,
                                       dynamics_regularization, initial_eta),
            **cost_hyperparameters(cost, cost_kwargs),
        }
        self._cost_env = None
        super().__init__(policy, env, num_samples, init, init_var, init_stiffness, init_stiffness_vel, init_final_weight,
                         init_gains, smooth_noise, smooth_noise_var, conditions, horizon, seed, verbose, tensorboard_log,
                         policy_kwargs, device, _init_setup_model, hyper)

    # ------------------------------------------------------------------ setup
    def _setup_local(self) -> None:
        h, M = self.hyper, self.task.num_conditions
        self.prev_controllers: LinearGaussianController | None = None
        self.prev_fit: tuple[list[LinearGaussianDynamics], QuadraticCost] | None = None
        self._laplace_cache: tuple | None = None  # (controllers, dynamics, their Laplace costs) of the last step rule
        self.eta = np.full(M, h["initial_eta"])
        self.step_mult = np.ones(M)
        self.priors = [self._new_prior(m) for m in range(M)] if h["dynamics_prior"] == "gmm" else None
        self.learned_cost: LearnedQuadraticCost | None = None  # made on first use where the cost is learned
        if self.hyper["cost"] == "env" and self.env is not None and self._needs_cost_model():
            _ = self.cost_env  # an env without a cost is refused now, not after the first samples
        if self.priors is not None:
            import sklearn.mixture  # noqa: F401  (import once here, not inside the first update's timing)

    def _new_prior(self, m: int) -> GMMPrior:
        h = self.hyper
        seed = None if self.seed is None else (self.seed * 1000 + m) % 2**32  # sklearn takes 32-bit seeds
        return GMMPrior(h["prior_max_clusters"], h["prior_min_samples_per_cluster"], h["prior_max_samples"],
                        h["prior_strength"], seed, h["prior_em_iterations"], h["prior_max_points"])

    @property
    def cost_env(self):
        """The agent's private env copy that evaluates cost derivatives under each condition."""
        if not self._env_has_cost():
            raise TypeError(f"{type(self).__name__}(cost='env') needs the env's cost(X, U) with derivatives; "
                            f"{type(self._cost_env).__name__} has none. Use cost='learned' (a quadratic fitted to the "
                            "rewards), give the env a cost, or use a model-free agent.")
        return self._cost_env

    def _env_has_cost(self) -> bool:
        if self._cost_env is None:
            if self.env is None:
                raise ValueError(f"{type(self).__name__} needs an env to learn; pass env= to load() or call set_env().")
            self._cost_env = private_env_copy(self.env)
        return callable(getattr(self._cost_env, "cost", None))

    def _needs_cost_model(self) -> bool:
        """Whether the updates use a quadratic cost model and fitted dynamics (every LQR update does)."""
        return True

    def _new_learned_cost(self) -> LearnedQuadraticCost:
        return LearnedQuadraticCost(self.task.num_conditions, **self.hyper["cost_kwargs"])

    def _uses_learned_cost(self) -> bool:
        """Whether the cost model is fitted to rewards (``cost="learned"``, or ``"auto"`` on an env without a cost)."""
        mode = self.hyper["cost"]
        if self.learned_cost is None and (mode == "learned" or (mode == "auto" and not self._env_has_cost())):
            self.learned_cost = self._new_learned_cost()
        return self.learned_cost is not None

    # ------------------------------------------------------------------ update
    def _update(self, samples: TrajectorySamples) -> dict[str, float]:
        # Every array here is small: one BLAS/OpenMP thread is faster, and far faster on a busy machine.
        with threadpool_limits(limits=1):
            return self._update_single_threaded(samples)

    def _update_single_threaded(self, samples: TrajectorySamples) -> dict[str, float]:
        h, task = self.hyper, self.task
        started = time.perf_counter()
        cost = self._quadratic_cost(samples)
        expanded = time.perf_counter()
        dynamics = self._fit_all(samples)
        fitted = time.perf_counter()
        values: dict[str, float] = {}
        if self.prev_fit is not None:
            values.update(self._adjust_step(dynamics, cost))
        epsilon = h["kl_step"] * self.step_mult * task.horizon
        # a condition with no PD step for any η keeps its controllers this iteration instead of ending training
        step = kl_constrained_step(self.controllers, dynamics, cost.Cm, cost.cv, epsilon, self.eta,
                                   iteration=self.iteration, keep_if_no_pd=True)
        warn_if_kept(step.kept, self.iteration)
        dual = time.perf_counter()
        self.prev_controllers, self.prev_fit = self.controllers, (dynamics, cost)
        self.eta = step.eta
        self._set_controllers(step.controller)
        values.update({
            "train/kl": float(np.mean(step.kl)), "train/kl_target": float(np.mean(epsilon)),
            "train/eta": float(np.mean(step.eta)), "train/step_mult": float(np.mean(self.step_mult)),
            "train/eta_passes": float(np.mean(step.passes)), "train/eta_converged": float(np.mean(step.converged)),
            "train/controllers_kept": float(step.kept.sum()),
            "time/cost_s": expanded - started, "time/fit_s": fitted - expanded, "time/dual_s": dual - fitted,
        })
        return values

    # ------------------------------------------------------------------ persistence
    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {**super()._state_arrays(), "eta": self.eta, "step_mult": self.step_mult}

    def _load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._load_state_arrays(arrays)
        self.eta, self.step_mult = np.array(arrays["eta"]), np.array(arrays["step_mult"])

    def _resume_arrays(self) -> dict[str, np.ndarray]:
        arrays: dict[str, np.ndarray] = {}
        if self.prev_controllers is not None:
            arrays.update(controller_arrays(self.prev_controllers, "prev/"))
            dynamics, cost = self.prev_fit
            for name in ("F", "f", "D", "x0_mean", "x0_cov"):
                arrays[f"prev/dyn_{name}"] = np.stack([getattr(d, name) for d in dynamics])
            arrays.update({"prev/cc": cost.cc, "prev/cv": cost.cv, "prev/Cm": cost.Cm})
        for m, prior in enumerate(self.priors or []):
            arrays.update({f"prior{m}/{name}": a for name, a in prior.state_arrays().items()})
        if self.learned_cost is not None:
            arrays.update({f"cost/{name}": a for name, a in self.learned_cost.state_arrays().items()})
        return arrays

    def _load_resume_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if "prev/K" in arrays:
            self.prev_controllers = controller_from_arrays(arrays, "prev/")
            dyn = [LinearGaussianDynamics(*(arrays[f"prev/dyn_{name}"][m] for name in ("F", "f", "D", "x0_mean", "x0_cov")))
                   for m in range(self.task.num_conditions)]
            self.prev_fit = (dyn, QuadraticCost(arrays["prev/cc"], arrays["prev/cv"], arrays["prev/Cm"]))
        for m, prior in enumerate(self.priors or []):
            prefix = f"prior{m}/"
            prior.load_state_arrays({k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)})
        if any(name.startswith("cost/") for name in arrays):
            self.learned_cost = self._new_learned_cost()
            self.learned_cost.load_state_arrays({k[5:]: v for k, v in arrays.items() if k.startswith("cost/")})

    # ------------------------------------------------------------------ fits
    def _quadratic_cost(self, samples: TrajectorySamples) -> QuadraticCost:
        """The env's cost expanded to a quadratic around each condition's samples, stacked ``(M, T, ...)``; or,
        where the cost is learned, the quadratic fitted to these samples' rewards and the last iterations'."""
        if self._uses_learned_cost():
            self.learned_cost.add(samples.X, samples.U, samples.cost)
            return self.learned_cost.fit()
        costs = []
        for m, condition in enumerate(self.task.conditions):
            self.cost_env.initial_state(condition)
            costs.append(quadratic_expansion(self.cost_env.cost(samples.X[m], samples.U[m]), samples.X[m],
                                             samples.U[m]))
        return QuadraticCost(*(np.stack(parts) for parts in zip(*costs, strict=True)))

    def _fit_all(self, samples: TrajectorySamples) -> list[LinearGaussianDynamics]:
        """Every condition's dynamics, fitted in threads (:func:`gps_agents.parallel.condition_map`)."""
        M = self.task.num_conditions
        if self.priors is None:
            return [self._fit(m, samples) for m in range(M)]
        with mixture_fitting(limit_threads=False):  # once here (not thread-safe); _update already limits threads
            return condition_map(lambda m: self._fit(m, samples, in_context=True), M)

    def _fit(self, m: int, samples: TrajectorySamples, in_context: bool = False) -> LinearGaussianDynamics:
        X, U = samples.X[m], samples.U[m]
        reg = self.hyper["dynamics_regularization"]
        if self.priors is None:
            return fit_dynamics(X, U, None, reg)
        prior = self.priors[m]
        prior.update(X, U, in_context=in_context)
        return fit_dynamics(X, U, prior.eval(X, U), reg, x0_prior=prior.initial_state())

    def _adjust_step(self, dynamics: list[LinearGaussianDynamics], cost: QuadraticCost) -> dict[str, float]:
        """Model-based step rule (reference §2.7) from Laplace estimates of the last step."""
        h = self.hyper
        prev_dynamics, prev_cost = self.prev_fit
        # The last update's j_act is this one's j_prev (same controller, dynamics and cost): reuse it when the
        # cache is of exactly those objects (not after a resume, nor if a subclass replaced the controllers).
        cached = self._laplace_cache
        reuse = cached is not None and cached[0] is self.prev_controllers and cached[1] is prev_dynamics

        def estimates(m: int) -> tuple[float, float, float]:
            prev_c = QuadraticCost(prev_cost.cc[m], prev_cost.cv[m], prev_cost.Cm[m])
            cur_c = QuadraticCost(cost.cc[m], cost.cv[m], cost.Cm[m])
            j_prev = cached[2][m] if reuse else laplace_cost(self.prev_controllers[m], prev_dynamics[m], prev_c)
            return (j_prev, laplace_cost(self.controllers[m], prev_dynamics[m], prev_c),
                    laplace_cost(self.controllers[m], dynamics[m], cur_c))

        j_prev, j_pred, j_act = (np.array(j) for j in zip(*condition_map(estimates, self.task.num_conditions),
                                                            strict=True))
        predicted, actual = j_prev - j_pred, j_prev - j_act
        for m in range(self.task.num_conditions):
            self.step_mult[m] = new_step_multiplier(predicted[m], actual[m], self.step_mult[m], h["min_mult"],
                                                    h["max_mult"], h["min_step_mult"], h["max_step_mult"])
        self._laplace_cache = (self.controllers, dynamics, j_act)
        return {"train/predicted_improvement": float(np.mean(predicted)),
                "train/actual_improvement": float(np.mean(actual))}
