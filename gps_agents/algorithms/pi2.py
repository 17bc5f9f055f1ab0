"""``PI2``: the model-free path-integral update of TVLG controllers (the original's ``AlgorithmTrajOptPI2``).

Each iteration runs N episodes per condition with the current controller and its exploration noise, then,
per condition and time step, reweights the sampled feedforward actions u_{i,t} − K_t x_{i,t} by
softmax(−S_{i,t}/η_t) of their cost-to-go, with η_t chosen so the weights stay ``kl_threshold`` nats from
uniform (:mod:`gps_agents.local.pi2`). No dynamics model and no cost derivatives are used: the cost is the
env's reward, so PI2 also runs on foreign Gymnasium envs (conditions are then reset seeds).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from gps_agents.algorithms.local_base import LocalControllerAlgorithm
from gps_agents.linear_gaussian import stack_controllers
from gps_agents.local.pi2 import pi2_update
from gps_agents.sampling import TrajectorySamples


class PI2(LocalControllerAlgorithm):
    """PI2 on TVLG controllers.

    :param policy: ``"TVLGPolicy"``.
    :param env: any env with a Box action space (a ``gps/*`` env, or a foreign one with ``horizon``).
    :param num_samples: episodes per condition per iteration (the original used 20–30).
    :param kl_threshold: KL(weights ‖ uniform) per time step, in nats.
    :param covariance_damping: d of Σ ← (tr(Σ⁻¹Σ̂)/dU)^{1/d} Σ; ≤ 0 takes the weighted covariance itself.
    :param min_temperature: lower bound of η_t.
    :param init: initial controller: ``"lqr"``, ``"pd"`` or ``"zero"``.
    :param init_var: initial action variance.
    :param init_stiffness: position stiffness of ``"lqr"`` (the PD gain of ``"pd"``).
    :param init_stiffness_vel: velocity stiffness relative to the position stiffness.
    :param init_final_weight: terminal multiplier of ``"lqr"``'s holding cost.
    :param init_gains: per-joint actuator gains of ``"lqr"``.
    :param smooth_noise: Gaussian-smooth the exploration noise in time (the PILQR configs turn it off).
    :param smooth_noise_var: width of the smoothing filter (steps).
    :param conditions: condition labels (on foreign envs: reset seeds).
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
        conditions: list[Any] | None = None,
        horizon: int | None = None,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        if kl_threshold <= 0:
            raise ValueError(f"kl_threshold must be positive, got {kl_threshold}.")
        if num_samples < 2:
            raise ValueError(f"PI2 reweights samples: it needs at least 2 per condition, got {num_samples}.")
        hyper = {"kl_threshold": float(kl_threshold), "covariance_damping": float(covariance_damping),
                 "min_temperature": float(min_temperature)}
        super().__init__(policy, env, num_samples, init, init_var, init_stiffness, init_stiffness_vel, init_final_weight,
                         init_gains, smooth_noise, smooth_noise_var, conditions, horizon, seed, verbose,
                         tensorboard_log, policy_kwargs, device, _init_setup_model, hyper)

    def _update(self, samples: TrajectorySamples) -> dict[str, float]:
        h = self.hyper
        new, temperatures, kls = [], [], []
        for m in range(self.task.num_conditions):
            controller, eta, kl = pi2_update(self.controllers[m], samples.X[m], samples.U[m], samples.cost[m],
                                             h["kl_threshold"], h["covariance_damping"], h["min_temperature"])
            new.append(controller)
            temperatures.append(np.mean(eta))
            kls.append(np.mean(kl))
        self._set_controllers(stack_controllers(new))
        return {"train/temperature": float(np.mean(temperatures)), "train/weights_kl": float(np.mean(kls))}
