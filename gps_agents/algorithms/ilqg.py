"""``ILQG``: iLQR / iLQG / DDP on the env's known model, the best-case reference line.

Each ``learn`` iteration executes the current plans on the real env (``num_samples`` episodes per
condition; optionally replanning every ``mpc_replan_every`` steps from the measured state), then plans
on a private copy of the env's model (:mod:`gps_agents.known_model`) from each condition's initial
state, warm-started from the previous plan. Model queries are logged as ``time/model_steps`` and are
not env steps. ``predict`` returns ū_t + K_t (x − x̄_t) for the condition the episode started in.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.base import TrajectoryAlgorithm
from gps_agents.known_model.ilqr import ILQROptions, ilqr
from gps_agents.known_model.model import AnalyticModel, KnownModel, missing_model_attributes
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.sampling import ControllerFn, TrajectorySamples
from gps_agents.task import private_env_copy


def make_known_model(env: Any) -> KnownModel:
    """The planner's model over an (unwrapped) env: analytic envs directly, MuJoCo envs through MuJoCo."""
    if not missing_model_attributes(env):
        return AnalyticModel(env)
    if hasattr(env, "model") and hasattr(env, "data") and callable(getattr(env, "cost", None)):
        from gps_agents.known_model.mujoco_model import MujocoModel

        return MujocoModel(env)
    return AnalyticModel(env)  # raises a TypeError naming what is missing


class ILQG(TrajectoryAlgorithm):
    """Known-model trajectory optimisation as an SB3-style agent.

    :param policy: ``"TVLGPolicy"``.
    :param env: a ``gps/*`` env with a known model (analytic or MuJoCo).
    :param method: ``"ilqr"``, ``"ilqg"`` (multiplicative control noise in the backward pass) or ``"ddp"``.
    :param num_samples: episodes per condition per iteration on the real env.
    :param solver_iterations: solver iterations per ``learn`` iteration (default: until convergence, at
        most ``max_iter``).
    :param max_iter: solver iteration limit per planning call.
    :param tol_rel_cost: relative cost change at which the solver stops.
    :param tol_grad: gradient norm at which the solver stops.
    :param control_noise: variance of the multiplicative control noise of ``"ilqg"``.
    :param mpc_replan_every: replan from the measured state every this many steps while executing (MPC);
        ``None`` executes the TVLG plan as it is.
    :param mpc_iterations: solver iterations per MPC replan.
    :param execution_noise: scale of the controller's Gaussian noise Q_uu⁻¹ while executing (0: deterministic).
    :param model_env: the env instance to plan on (default: a fresh copy of ``env``); pass a different one to
        plan on an approximate model. Not saved with the agent.
    :param conditions: condition labels to train on (default: all training conditions).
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
        method: str = "ilqr",
        num_samples: int = 1,
        solver_iterations: int | None = None,
        max_iter: int = 200,
        tol_rel_cost: float = 1e-7,
        tol_grad: float = 1e-4,
        control_noise: float = 0.01,
        mpc_replan_every: int | None = None,
        mpc_iterations: int = 5,
        execution_noise: float = 0.0,
        model_env: gym.Env | None = None,
        conditions: list[Any] | None = None,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        self.options = ILQROptions(method=method, max_iter=max_iter, tol_rel_cost=tol_rel_cost, tol_grad=tol_grad,
                                   control_noise=control_noise)
        if mpc_replan_every is not None and mpc_replan_every < 1:
            raise ValueError(f"mpc_replan_every must be a positive number of steps or None, got {mpc_replan_every}.")
        if solver_iterations is not None and solver_iterations < 1:
            raise ValueError(f"solver_iterations must be positive or None, got {solver_iterations}.")
        self.solver_iterations = solver_iterations
        self.mpc_replan_every = mpc_replan_every
        self.mpc_iterations = int(mpc_iterations)
        self.execution_noise = float(execution_noise)
        self._model: KnownModel | None = None
        self._model_env = None if model_env is None else model_env.unwrapped
        super().__init__(policy, env, num_samples, conditions, None, seed, verbose, tensorboard_log, policy_kwargs,
                         device, _init_setup_model)

    def _init_kwargs(self) -> dict[str, Any]:
        o = self.options
        base = {k: v for k, v in super()._init_kwargs().items() if k != "horizon"}
        return {**base, "method": o.method, "solver_iterations": self.solver_iterations,
                "max_iter": o.max_iter, "tol_rel_cost": o.tol_rel_cost, "tol_grad": o.tol_grad,
                "control_noise": o.control_noise, "mpc_replan_every": self.mpc_replan_every,
                "mpc_iterations": self.mpc_iterations, "execution_noise": self.execution_noise}

    # ------------------------------------------------------------------ setup
    def _setup_agent(self) -> None:
        M, T, dX, dU = self.task.num_conditions, self.task.horizon, self.task.state_dim, self.task.action_dim
        if self.env is not None:
            self.model  # noqa: B018  (fail now, with a clear message, if the env has no known model)
        low, high = self.action_space.low.astype(np.float64), self.action_space.high.astype(np.float64)
        u_start = np.clip(np.zeros(dU), low, high)
        self.X_nominal = np.repeat(self.task.x0[:, None, :], T, axis=1)
        self.U_nominal = np.tile(u_start, (M, T, 1))
        self.gains = np.zeros((M, T, dU, dX))
        self.precision = np.tile(np.eye(dU), (M, T, 1, 1))
        self.plan_cost = np.full(M, np.nan)
        self._sync_policy()

    @property
    def model(self) -> KnownModel:
        """The planner's private model (built from the env on first use)."""
        if self._model is None:
            if self.env is None:
                raise ValueError("ILQG needs an env to plan on; pass env= to load() or call set_env().")
            env = self._model_env if self._model_env is not None else private_env_copy(self.env)
            self._model = make_known_model(env)
        return self._model

    def controllers(self) -> LinearGaussianController:
        """The plans as TVLG controllers u ~ N(ū + K (x − x̄), Q_uu⁻¹), one per condition."""
        k = self.U_nominal - np.einsum("mtij,mtj->mti", self.gains, self.X_nominal)
        return LinearGaussianController.from_precision(self.gains, k, self.precision)

    def _sync_policy(self) -> None:
        """The policy acts as ILQG executes: predict(deterministic=False) draws execution_noise · L_t ε."""
        controllers = self.controllers()
        controllers.chol = self.execution_noise * controllers.chol
        self.policy.set_controllers(controllers, self.task.x0)

    # ------------------------------------------------------------------ sampling
    def _exploration(self) -> tuple[ControllerFn, np.ndarray]:
        M, N, T, dU = self.task.num_conditions, self.num_samples, self.task.horizon, self.task.action_dim
        noise = self.rng.standard_normal((M, N, T, dU))
        chol = self.execution_noise * self.controllers().chol
        plans: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

        def act(cond: np.ndarray, t: int, x: np.ndarray, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
            u = np.empty((len(cond), dU))
            for j, m in enumerate(cond):
                if t == 0:
                    plans[j] = (self.X_nominal[m].copy(), self.U_nominal[m].copy(), self.gains[m].copy())
                elif self.mpc_replan_every and t % self.mpc_replan_every == 0:
                    plans[j] = self._replan(m, t, x[j], plans[j])
                Xb, Ub, Kb = plans[j]
                u[j] = Ub[t] + Kb[t] @ (x[j] - Xb[t]) + chol[m, t] @ eps[j]
            return u

        return act, noise

    def _replan(self, m: int, t: int, x: np.ndarray, plan):
        """MPC: re-optimise steps t..T-1 from the measured state, warm-started from the current plan."""
        Xb, Ub, Kb = plan
        self.model.set_condition(self.task.conditions[m])
        opts = dataclasses.replace(self.options, max_iter=self.mpc_iterations)
        res = self._counted(lambda: ilqr(self.model, x, Ub[t:], opts, t0=t))
        Xb, Ub, Kb = Xb.copy(), Ub.copy(), Kb.copy()
        Xb[t:], Ub[t:], Kb[t:] = res.X, res.U, res.K
        return Xb, Ub, Kb

    def _counted(self, fn):
        before = self.model.model_steps
        result = fn()
        self.model_steps += self.model.model_steps - before
        return result

    # ------------------------------------------------------------------ update
    def _update(self, samples: TrajectorySamples) -> dict[str, float]:
        iters, costs, converged = [], [], []
        opts = self.options if self.solver_iterations is None else \
            dataclasses.replace(self.options, max_iter=self.solver_iterations)
        for m, condition in enumerate(self.task.conditions):
            x0 = self.model.set_condition(condition)
            self.task.x0[m] = x0
            res = self._counted(lambda x0=x0, m=m: ilqr(self.model, x0, self.U_nominal[m], opts))
            self.X_nominal[m], self.U_nominal[m], self.gains[m], self.precision[m] = res.X, res.U, res.K, res.Quu
            self.plan_cost[m] = res.cost
            iters.append(res.iterations)
            costs.append(res.cost)
            converged.append(res.converged)
        self._sync_policy()
        return {"train/plan_cost": float(np.mean(costs)), "train/solver_iterations": float(np.mean(iters)),
                "train/converged": float(np.mean(converged))}

    # ------------------------------------------------------------------ persistence
    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {"X_nominal": self.X_nominal, "U_nominal": self.U_nominal, "gains": self.gains,
                "precision": self.precision, "plan_cost": self.plan_cost}

    def _load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        for name in ("X_nominal", "U_nominal", "gains", "precision", "plan_cost"):
            setattr(self, name, np.array(arrays[name]))
        self._sync_policy()
