"""Condition-aware rollouts of whole fixed-horizon episodes through an SB3 VecEnv.

Each iteration runs ``num_samples`` episodes from every condition. Episodes are spread over the
VecEnv's sub-envs in lock-step rounds; a round starts by choosing each sub-env's condition
(``reset(options={"condition": c})`` on ``gps/*`` envs, a fixed reset seed on foreign envs) and runs
exactly T steps. The recorded states are the env's Markov states ``info["state"]`` (the observations on
a foreign env), the actions are the clipped actions actually applied, the cost is −reward, and the
standard-normal noise behind each action is kept so updates can replay it (PI2, PILQR).
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

#: ``(conditions (n,), t, states (n, dX), observations (n, dO), noise (n, dU)) -> actions (n, dU)``
ControllerFn = Callable[[np.ndarray, int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def linear_gaussian_actions(controllers) -> ControllerFn:
    """The :data:`ControllerFn` of per-condition linear-Gaussian controllers ``(M, T, ...)``: each sub-env's
    u = K_t x + k_t + L_t ε with its condition's arrays (indexed per step, no copy of the controllers)."""
    K, k, chol = controllers.K, controllers.k, controllers.chol

    def act(cond: np.ndarray, t: int, x: np.ndarray, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", K[cond, t], x) + k[cond, t] + np.einsum("nij,nj->ni", chol[cond, t], eps)

    return act


class SampleWarning(UserWarning):
    """A sample was dropped and drawn again."""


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


def collect_samples(algo, controller: ControllerFn, noise: np.ndarray, callback,
                    redraw: Callable[[int], np.ndarray] | None = None, max_attempts: int = 5) -> TrajectorySamples | None:
    """Run ``noise.shape[1]`` episodes from each of the agent's conditions.

    An episode whose simulation went unstable (a non-finite state, action or cost, or ``info["unstable"]``
    from the env, e.g. MuJoCo warnings) is dropped, logged (``rollout/dropped_samples``) and re-drawn with
    fresh noise from ``redraw``, up to ``max_attempts`` times per sample.

    :param algo: the :class:`~gps_agents.algorithms.base.TrajectoryAlgorithm` (its env, task, counters).
    :param controller: the action function (see :data:`ControllerFn`).
    :param noise: standard-normal noise ``(M, N, T, dU)``, one sequence per episode (re-drawn ones replaced).
    :param callback: the SB3 callback; ``on_step()`` runs once per env step and may stop training.
    :param redraw: fresh noise ``(T, dU)`` for condition m; default standard normal from the agent's RNG.
    :param max_attempts: how often one sample may be drawn before sampling gives up.
    :return: the samples, or ``None`` if the callback asked to stop.
    :raises EpisodeError: when an env ends an episode early or a sample stays unstable.
    """
    venv, task = algo.env, algo.task
    M, N, T, dU = noise.shape
    n_envs = venv.num_envs
    jobs = deque((m, i) for m in range(M) for i in range(N))
    if len(jobs) % n_envs:
        raise ValueError(
            f"{M} conditions × {N} samples = {len(jobs)} episodes cannot be split evenly over {n_envs} envs; "
            "choose num_samples (or the number of envs) so that n_envs divides their product."
        )
    if redraw is None:
        def redraw(_m: int) -> np.ndarray:
            return algo.rng.standard_normal((T, dU))
    dX, dO = task.state_dim, venv.observation_space.shape[0]
    X, U = np.zeros((M, N, T, dX)), np.zeros((M, N, T, dU))
    obs_all, cost = np.zeros((M, N, T, dO)), np.zeros((M, N, T))
    final_state, success = np.zeros((M, N, dX)), np.full((M, N), np.nan)
    attempts = np.ones((M, N), dtype=np.int64)
    while jobs:
        batch = [jobs.popleft() for _ in range(min(n_envs, len(jobs)))]
        keep = len(batch)
        batch += [batch[j % keep] for j in range(n_envs - keep)]  # spare sub-envs repeat a job; the copy is dropped
        episode = _run_episodes(algo, controller, noise, np.array(batch), callback)
        if episode is None:
            return None
        ep_X, ep_U, ep_obs, ep_cost, ep_final, ep_success, unstable = episode
        for j, (m, i) in enumerate(batch[:keep]):
            valid = not unstable[j] and all(np.all(np.isfinite(a[j])) for a in (ep_X, ep_U, ep_cost, ep_final))
            if valid:
                X[m, i], U[m, i], obs_all[m, i], cost[m, i] = ep_X[j], ep_U[j], ep_obs[j], ep_cost[j]
                final_state[m, i], success[m, i] = ep_final[j], ep_success[j]
                continue
            algo.dropped_samples += 1
            if attempts[m, i] >= max_attempts:
                raise EpisodeError(f"Condition {task.conditions[m]}: a sample went unstable {max_attempts} times in a "
                                   "row (non-finite state or cost, or a simulator warning); lower the exploration noise "
                                   "or check the env.")
            warnings.warn(f"Dropped an unstable sample of condition {task.conditions[m]}; drawing it again.",
                          SampleWarning, stacklevel=2)
            attempts[m, i] += 1
            noise[m, i] = redraw(m)
            jobs.append((m, i))
    return TrajectorySamples(X, U, obs_all, cost, noise, final_state, success)


def vec_step(venv, actions: np.ndarray):
    """``venv.step(actions)``; on a plain DummyVecEnv the very same steps without its per-step deep copy of
    the observations and infos (a quarter of the sampling time on the analytic envs). Nothing here keeps an
    info past the step, and the envs return fresh info dicts, so the copies protect nothing."""
    if type(venv) is not DummyVecEnv or venv.keys != [None]:
        return venv.step(actions)
    n = venv.num_envs
    obs_out = np.empty_like(venv.buf_obs[None])
    rewards, dones = np.empty(n, dtype=venv.buf_rews.dtype), np.empty(n, dtype=bool)
    infos = []
    for j, env in enumerate(venv.envs):
        obs, rewards[j], terminated, truncated, info = env.step(actions[j])
        dones[j] = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if dones[j]:  # as DummyVecEnv: keep the last observation, then reset
            info["terminal_observation"] = obs
            obs, venv.reset_infos[j] = env.reset()
        obs_out[j] = obs
        infos.append(info)
    return obs_out, rewards, dones, infos


def _run_episodes(algo, controller: ControllerFn, noise: np.ndarray, batch: np.ndarray, callback):
    """One lock-step round of whole episodes, sub-env j running job ``batch[j] = (m, i)``."""
    venv, task = algo.env, algo.task
    T, dU = noise.shape[2:]
    cond, sample = batch[:, 0], batch[:, 1]
    n = len(batch)
    X, U = np.zeros((n, T, task.state_dim)), np.zeros((n, T, dU))
    obs_all, cost = np.zeros((n, T, venv.observation_space.shape[0])), np.zeros((n, T))
    success, unstable = np.full(n, np.nan), np.zeros(n, dtype=bool)
    low, high = venv.action_space.low.astype(np.float64), venv.action_space.high.astype(np.float64)
    obs, x = task.reset(venv, cond)
    with np.errstate(invalid="ignore", over="ignore"):
        for t in range(T):
            u = np.clip(controller(cond, t, x, obs, noise[cond, sample, t]), low, high)
            X[:, t], U[:, t], obs_all[:, t] = x, u, obs
            obs, rewards, dones, infos = vec_step(venv, u.astype(venv.action_space.dtype))
            algo.num_timesteps += n
            if algo.ep_info_buffer is not None:  # None outside learn(), e.g. rolling out a loaded agent
                algo._update_info_buffer(infos, dones)
            cost[:, t] = -rewards
            unstable |= np.array([bool(info.get("unstable", False)) for info in infos])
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
    for j, info in enumerate(infos):
        if "is_success" in info:
            success[j] = float(info["is_success"])
    return X, U, obs_all, cost, x, success, unstable
