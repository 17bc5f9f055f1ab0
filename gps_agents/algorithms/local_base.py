"""``LocalControllerAlgorithm``: what the local-controller agents (LQR-FLM, PI2, PILQR) share.

One TVLG controller per condition, initialised by an LQR that holds x_0, a PD law or open-loop noise
(:mod:`gps_agents.local.init`), explored with (optionally time-smoothed) Gaussian noise whose standard-normal
draws are recorded (:mod:`gps_agents.noise`), and saved bit-exactly with the agent. Subclasses implement
``_setup_local`` (their own state) and ``_update``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.base import TrajectoryAlgorithm
from gps_agents.linear_gaussian import LinearGaussianController, controller_arrays, controller_from_arrays
from gps_agents.local.init import init_lqr, init_pd
from gps_agents.noise import exploration_noise
from gps_agents.sampling import ControllerFn, linear_gaussian_actions

INITS = ("lqr", "pd", "zero")


class LocalControllerAlgorithm(TrajectoryAlgorithm):
    """Base class of the agents whose policy is a TVLG controller per condition (not used directly).

    :param policy: ``"TVLGPolicy"``.
    :param env: the env.
    :param num_samples: episodes per condition per iteration (N).
    :param init: initial controller: ``"lqr"`` (hold x_0), ``"pd"`` or ``"zero"`` (open-loop noise).
    :param init_var: initial action variance.
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"`` (u acts as g·u); default ones.
    :param smooth_noise: Gaussian-smooth the exploration noise in time.
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param conditions: condition labels to train on.
    :param horizon: episode length (foreign envs only).
    :param seed: seed of the agent's random numbers.
    :param verbose: 0 silent, 1 training info.
    :param tensorboard_log: TensorBoard log directory.
    :param policy_kwargs: extra policy arguments.
    :param device: torch device.
    :param _init_setup_model: build the agent now.
    :param hyper: the subclass's own hyperparameters (JSON-serialisable), saved with the agent.
    """

    def __init__(
        self,
        policy: str | type = "TVLGPolicy",
        env: gym.Env | VecEnv | str | None = None,
        num_samples: int = 5,
        init: str = "lqr",
        init_var: float = 1.0,
        init_stiffness: float = 1.0,
        init_stiffness_vel: float = 0.5,
        init_final_weight: float = 1.0,
        init_gains: list[float] | None = None,
        smooth_noise: bool = True,
        smooth_noise_var: float = 2.0,
        conditions: list[Any] | None = None,
        horizon: int | None = None,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
        hyper: dict[str, Any] | None = None,
    ) -> None:
        if init not in INITS:
            raise ValueError(f"Unknown init {init!r}; choose one of {INITS}.")
        if init_var <= 0:
            raise ValueError(f"init_var must be positive, got {init_var}.")
        self.hyper = {
            "init": init, "init_var": float(init_var), "init_stiffness": float(init_stiffness),
            "init_stiffness_vel": float(init_stiffness_vel), "init_final_weight": float(init_final_weight),
            "init_gains": None if init_gains is None else list(init_gains), "smooth_noise": bool(smooth_noise),
            "smooth_noise_var": float(smooth_noise_var), **(hyper or {}),
        }
        super().__init__(policy, env, num_samples, conditions, horizon, seed, verbose, tensorboard_log, policy_kwargs,
                         device, _init_setup_model)

    def _init_kwargs(self) -> dict[str, Any]:
        return {**super()._init_kwargs(), **self.hyper}

    # ------------------------------------------------------------------ setup
    def _setup_agent(self) -> None:
        self._set_controllers(self._initial_controllers())
        self._setup_local()

    def _setup_local(self) -> None:
        """The subclass's own state (dual variables, priors, …)."""

    def _initial_controllers(self) -> LinearGaussianController:
        h, task = self.hyper, self.task
        M, T, dU = task.num_conditions, task.horizon, task.action_dim
        if h["init"] == "lqr":
            dt = float(self.env.get_attr("dt", [0])[0]) if self.env is not None and self.env.has_attr("dt") else 0.05
            return init_lqr(task.x0, T, dU, dt, h["init_var"], h["init_stiffness"], h["init_stiffness_vel"],
                            h["init_final_weight"], h["init_gains"])
        if h["init"] == "pd":
            return init_pd(task.x0, T, dU, h["init_var"], h["init_stiffness"], h["init_stiffness_vel"])
        return LinearGaussianController.constant(T, task.state_dim, dU, 0.0, h["init_var"], (M,))

    def _set_controllers(self, controllers: LinearGaussianController) -> None:
        """Install new local controllers (and hand them to the TVLG policy that acts with them)."""
        self.controllers = controllers
        self.policy.set_controllers(controllers, self.task.x0)

    # ------------------------------------------------------------------ sampling
    def _exploration(self) -> tuple[ControllerFn, np.ndarray]:
        h, task = self.hyper, self.task
        noise = exploration_noise(self.rng, (task.num_conditions, self.num_samples, task.horizon, task.action_dim),
                                  h["smooth_noise"], h["smooth_noise_var"])
        return linear_gaussian_actions(self.controllers), noise

    def _redraw_noise(self, m: int) -> np.ndarray:
        h, task = self.hyper, self.task
        return exploration_noise(self.rng, (task.horizon, task.action_dim), h["smooth_noise"], h["smooth_noise_var"])

    # ------------------------------------------------------------------ persistence
    def _state_arrays(self) -> dict[str, np.ndarray]:
        return controller_arrays(self.controllers, "ctrl/")

    def _load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self._set_controllers(controller_from_arrays(arrays, "ctrl/"))
