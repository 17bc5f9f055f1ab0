"""SB3 policies of the trajectory agents.

:class:`TVLGPolicy` holds one time-varying linear-Gaussian controller per condition as torch buffers
(so ``state_dict`` saves them) and acts as u_t = K_t x_t + k_t (+ L_t ε). Its recurrent ``state`` is
``(t, condition)`` per env: ``predict`` advances t and, at an episode start (or with ``state=None``),
picks the condition whose initial state is nearest the observation. The controllers act on the Markov
state, so the observation must be the state (the default of every ``gps/*`` env).
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from gps_agents.linear_gaussian import LinearGaussianController


class TVLGPolicy(BasePolicy):
    """Per-condition TVLG controllers behind SB3's ``predict`` interface.

    :param observation_space: the env's observation space (must equal the state space).
    :param action_space: a Box action space.
    :param lr_schedule: unused (SB3 signature).
    :param num_conditions: how many controllers to hold.
    :param horizon: T.
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, lr_schedule=None,
                 num_conditions: int = 1, horizon: int = 1) -> None:
        super().__init__(observation_space, action_space)
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise TypeError(f"TVLGPolicy needs a flat Box observation (the state); got {observation_space}.")
        dX, dU = observation_space.shape[0], action_space.shape[0]
        M, T = num_conditions, horizon
        self.register_buffer("K", th.zeros(M, T, dU, dX, dtype=th.float64))
        self.register_buffer("k", th.zeros(M, T, dU, dtype=th.float64))
        self.register_buffer("chol", th.eye(dU, dtype=th.float64).repeat(M, T, 1, 1))
        self.register_buffer("x0", th.zeros(M, dX, dtype=th.float64))

    @property
    def num_conditions(self) -> int:
        return self.K.shape[0]

    @property
    def horizon(self) -> int:
        return self.K.shape[1]

    def set_controllers(self, controllers: LinearGaussianController, x0: np.ndarray) -> None:
        """Install controllers ``(M, T, ...)`` and the conditions' initial states ``(M, dX)``."""
        if controllers.K.shape != tuple(self.K.shape):
            raise ValueError(f"Controller gains have shape {controllers.K.shape}, the policy holds {tuple(self.K.shape)}.")
        self.K.copy_(th.as_tensor(controllers.K))
        self.k.copy_(th.as_tensor(controllers.k))
        self.chol.copy_(th.as_tensor(controllers.chol))
        self.x0.copy_(th.as_tensor(np.asarray(x0, dtype=np.float64)))

    def nearest_condition(self, obs: np.ndarray) -> np.ndarray:
        """Index of the condition whose initial state is nearest each observation ``(n, dX)``."""
        d = ((obs[:, None, :] - self.x0.numpy()[None]) ** 2).sum(-1)
        return np.argmin(d, axis=1)

    def _predict(self, observation, deterministic: bool = False):
        raise NotImplementedError("TVLGPolicy acts on (t, condition); call predict(obs, state, episode_start).")

    def forward(self, obs, deterministic: bool = False):
        return self._predict(obs, deterministic)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """u_t = K_t x + k_t (+ L_t ε when not deterministic) for each env.

        :param observation: ``(dX,)`` or ``(n_envs, dX)``.
        :param state: ``None`` or the ``(n_envs, 2)`` int array ``[t, condition]`` returned last time.
        :param episode_start: ``(n_envs,)`` bools; where true, t restarts at 0 and the condition is re-chosen.
        :param deterministic: the mean action if true.
        :return: actions and the next state.
        """
        obs = np.asarray(observation, dtype=np.float64)
        vectorized = obs.ndim == 2
        obs = obs.reshape(-1, self.observation_space.shape[0])
        n = obs.shape[0]
        if state is None:
            state = np.zeros((n, 2), dtype=np.int64)
            state[:, 1] = self.nearest_condition(obs)
        else:
            state = np.array(state, dtype=np.int64).reshape(n, 2)
            if episode_start is not None:
                restart = np.asarray(episode_start, dtype=bool).reshape(n)
                if restart.any():
                    state[restart, 0] = 0
                    state[restart, 1] = self.nearest_condition(obs[restart])
        t = np.minimum(state[:, 0], self.horizon - 1)
        m = state[:, 1]
        K, k = self.K.numpy()[m, t], self.k.numpy()[m, t]
        actions = np.einsum("nij,nj->ni", K, obs) + k
        if not deterministic:
            eps = th.randn(n, actions.shape[1], dtype=th.float64).numpy()
            actions = actions + np.einsum("nij,nj->ni", self.chol.numpy()[m, t], eps)
        actions = np.clip(actions, self.action_space.low, self.action_space.high).astype(self.action_space.dtype)
        new_state = np.stack([state[:, 0] + 1, m], axis=1)
        if not vectorized:
            actions = actions[0]
        return actions, new_state
