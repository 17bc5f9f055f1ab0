"""Evaluation over conditions: one sub-env pinned to each condition, SB3's ``evaluate_policy`` on top.

Works for any agent with SB3's ``predict`` (ours and the SB3 baselines) on ``gps/*`` envs, whose sticky
conditions keep each sub-env on its condition across resets, and on foreign envs, whose conditions are reset seeds
(:class:`SeededResets` keeps a sub-env on its seed). The cost of an episode is −return.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv


def has_conditions(env: gym.Env) -> bool:
    """Whether ``env`` has conditions of its own (a ``gps/*`` env); a foreign env's conditions are reset seeds."""
    return hasattr(env.unwrapped, "num_conditions")


class SeededResets(gym.Wrapper):
    """Every reset starts from ``reset(seed=k)``, k drawn from ``seeds`` (always the one, if one is given): the
    conditions of a foreign env (one without the trajectory protocol's), as the trajectory agents sample them.

    :param env: the env.
    :param seeds: the reset seeds, i.e. the condition labels.
    :param rng_seed: seed of the draw among several.
    """

    def __init__(self, env: gym.Env, seeds: Sequence[int], rng_seed: int | None = None) -> None:
        super().__init__(env)
        if not seeds:
            raise ValueError("SeededResets needs at least one seed.")
        self.seeds = [int(k) for k in seeds]
        self._rng = np.random.default_rng(rng_seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        chosen = self.seeds[0] if len(self.seeds) == 1 else int(self._rng.choice(self.seeds))
        return self.env.reset(seed=chosen, options=options)


def pinned_env(make_env: Callable[[], gym.Env], condition: Any) -> gym.Env:
    """A Monitor-wrapped env whose resets all start ``condition``: the protocol's sticky condition on a ``gps/*``
    env, the start of ``reset(seed=condition)`` on a foreign one."""
    env = make_env()
    if has_conditions(env):
        env = Monitor(env)
        env.reset(options={"condition": condition})
        return env
    env = Monitor(SeededResets(env, [int(condition)]))
    env.reset()
    return env


def condition_vec_env(make_env: Callable[[], gym.Env], conditions: Sequence[Any]) -> DummyVecEnv:
    """A DummyVecEnv with sub-env i pinned to ``conditions[i]``.

    :param make_env: builds one env, e.g. ``lambda: gym.make("gps/Pendulum-v0")``.
    :param conditions: condition labels (``0``, ``"test:3"``, …).
    """
    return DummyVecEnv([lambda c=c: pinned_env(make_env, c) for c in conditions])


def evaluate_conditions(model, make_env: Callable[[], gym.Env], conditions: Sequence[Any],
                        episodes_per_condition: int = 1, deterministic: bool = True) -> dict[str, Any]:
    """Mean ± std of cost, return and success over episodes and conditions.

    All conditions run side by side, one sub-env pinned to each (:func:`condition_vec_env`), so ``predict``
    sees one batch per step: an evaluation over the 300 test targets of a reacher costs 50 calls, not 15 000.

    :param model: anything with SB3's ``predict``.
    :param make_env: builds one env.
    :param conditions: condition labels to evaluate on.
    :param episodes_per_condition: episodes from each condition.
    :param deterministic: deterministic actions.
    :return: dict with ``cost_mean``, ``cost_std``, ``return_mean``, ``return_std``, ``success_rate``
        (NaN if the env does not report success) and per-condition lists.
    """
    conditions = list(conditions)
    returns: list[list[float]] = [[] for _ in conditions]
    successes: list[list[float]] = [[] for _ in conditions]

    def record(local_vars: dict[str, Any], _globals: dict[str, Any]) -> None:
        i, info = local_vars["i"], local_vars["info"]
        if not local_vars["done"] or len(returns[i]) >= episodes_per_condition or "episode" not in info:
            return
        returns[i].append(float(info["episode"]["r"]))
        successes[i].append(float(info["is_success"]) if "is_success" in info else np.nan)

    venv = condition_vec_env(make_env, conditions)
    try:
        evaluate_policy(model, venv, n_eval_episodes=episodes_per_condition * len(conditions),
                        deterministic=deterministic, callback=record)
    finally:
        venv.close()
    per_return = [np.asarray(r, dtype=np.float64) for r in returns]
    per_success = [np.asarray(s, dtype=np.float64) for s in successes]
    all_returns = np.concatenate(per_return)
    all_success = np.concatenate(per_success)
    return {
        "conditions": conditions,
        "episodes": int(all_returns.size),
        "return_mean": float(all_returns.mean()),
        "return_std": float(all_returns.std()),
        "cost_mean": float(-all_returns.mean()),
        "cost_std": float(all_returns.std()),
        "success_rate": float(np.nanmean(all_success)) if np.isfinite(all_success).any() else float("nan"),
        "per_condition_return": [float(r.mean()) for r in per_return],
        "per_condition_success": [float(np.nanmean(s)) if np.isfinite(s).any() else float("nan") for s in per_success],
    }
