"""Condition-aware rollouts of whole fixed-horizon episodes through an SB3 VecEnv.

Each iteration runs ``num_samples`` episodes from every condition. Episodes are spread over the
VecEnv's sub-envs in lock-step rounds; a round starts by choosing each sub-env's condition
(``reset(options={"condition": c})`` on ``gps/*`` envs, a fixed reset seed on foreign envs) and runs
exactly T steps. The recorded states are the env's Markov states ``info["state"]`` (the observations on
a foreign env), the actions are the clipped actions actually applied, the cost is −reward, and the
standard-normal noise behind each action is kept so updates can replay it (PI2, PILQR).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: ``(conditions (n,), t, states (n, dX), observations (n, dO), noise (n, dU)) -> actions (n, dU)``
ControllerFn = Callable[[np.ndarray, int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class EpisodeError(RuntimeError):
    """An env did not produce the whole fixed-horizon episode a trajectory agent needs."""


@dataclass
class TrajectorySamples:
    """N samples from each of M conditions (axes ``(M, N, T, ·)``)."""

    X: np.ndarray  #: states x_0..x_{T-1} ``(M, N, T, dX)``
    U: np.ndarray  #: applied actions ``(M, N, T, dU)``
    obs: np.ndarray  #: observations ``(M, N, T, dO)``
    cost: np.ndarray  #: per-step cost −r_t ``(M, N, T)``
    noise: np.ndarray  #: standard-normal noise used ``(M, N, T, dU)``
    final_state: np.ndarray  #: x_T ``(M, N, dX)``
    success: np.ndarray  #: ``(M, N)`` 1.0 / 0.0, NaN where the env does not report it

    @property
    def num_conditions(self) -> int:
        return self.X.shape[0]

    @property
    def num_samples(self) -> int:
        return self.X.shape[1]

    def total_cost(self) -> np.ndarray:
        """Σ_t cost per sample ``(M, N)``."""
        return self.cost.sum(-1)


def collect_samples(algo, controller: ControllerFn, noise: np.ndarray, callback) -> TrajectorySamples | None:
    """Run ``noise.shape[1]`` episodes from each of the agent's conditions.

    :param algo: the :class:`~gps_agents.algorithms.base.TrajectoryAlgorithm` (its env, task, counters).
    :param controller: the action function (see :data:`ControllerFn`).
    :param noise: standard-normal noise ``(M, N, T, dU)``, one sequence per episode.
    :param callback: the SB3 callback; ``on_step()`` runs once per env step and may stop training.
    :return: the samples, or ``None`` if the callback asked to stop.
    """
    venv, task = algo.env, algo.task
    M, N, T, dU = noise.shape
    n_envs = venv.num_envs
    jobs = [(m, i) for m in range(M) for i in range(N)]
    if len(jobs) % n_envs:
        raise ValueError(
            f"{M} conditions × {N} samples = {len(jobs)} episodes cannot be split evenly over {n_envs} envs; "
            "choose num_samples (or the number of envs) so that n_envs divides their product."
        )
    dX, dO = task.state_dim, venv.observation_space.shape[0]
    X, U = np.zeros((M, N, T, dX)), np.zeros((M, N, T, dU))
    obs_all, cost = np.zeros((M, N, T, dO)), np.zeros((M, N, T))
    final_state, success = np.zeros((M, N, dX)), np.full((M, N), np.nan)
    low, high = venv.action_space.low.astype(np.float64), venv.action_space.high.astype(np.float64)
    for start in range(0, len(jobs), n_envs):
        batch = jobs[start:start + n_envs]
        cond = np.array([m for m, _ in batch])
        sample = np.array([i for _, i in batch])
        obs, x = task.reset(venv, cond)
        for t in range(T):
            u = np.clip(controller(cond, t, x, obs, noise[cond, sample, t]), low, high)
            X[cond, sample, t], U[cond, sample, t], obs_all[cond, sample, t] = x, u, obs
            obs, rewards, dones, infos = venv.step(u.astype(venv.action_space.dtype))
            algo.num_timesteps += n_envs
            algo._update_info_buffer(infos, dones)
            cost[cond, sample, t] = -rewards
            if dones.any() and t < T - 1:
                raise EpisodeError(
                    f"An episode ended after {t + 1} steps, but trajectory agents need whole episodes of "
                    f"T = {T} steps. Use an env that does not terminate early (the gps/* envs never do), or "
                    "set the agent's horizon to the env's episode length."
                )
            x = task.states_after_step(obs, infos, dones)
            callback.update_locals(locals())
            if not callback.on_step():
                return None
        final_state[cond, sample] = x
        for j, info in enumerate(infos):
            if "is_success" in info:
                success[cond[j], sample[j]] = float(info["is_success"])
    return TrajectorySamples(X, U, obs_all, cost, noise, final_state, success)
