"""The SB3 / sb3-contrib baselines of the benchmark: registry, hyperparameters and construction.

``BASELINES`` maps a name to ``"module:Class"``; adding one is a line here and a file
``scripts/hyperparams/baselines/<name>.yml`` (RL Zoo style, keyed by env id with a ``default``). Besides
constructor arguments an entry may hold the zoo keys the benchmark consumes itself (:data:`ZOO_KEYS`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from common import HYPERPARAMS_DIR, ScriptError, check_hyperparams, read_hyperparams_file
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

#: baseline name -> "module:Class"
BASELINES = {
    "trpo": "sb3_contrib:TRPO",
    "ddpg": "stable_baselines3:DDPG",
    "td3": "stable_baselines3:TD3",
    "sac": "stable_baselines3:SAC",
    "ppo": "stable_baselines3:PPO",
}
BASELINES_DIR = HYPERPARAMS_DIR / "baselines"
#: keys of a baseline entry that the benchmark consumes instead of passing them to the constructor (the zoo's)
ZOO_KEYS = {
    "n_envs": "number of training envs (DummyVecEnv), each drawing random training conditions",
    "normalize": "VecNormalize: true (observations and rewards) or a mapping of VecNormalize arguments",
    "noise_type": "action noise of DDPG/TD3: 'normal' (NormalActionNoise) or 'ornstein-uhlenbeck'",
    "noise_std": "standard deviation of that noise, in SB3's [-1, 1] action scale",
}


def baseline_class(name: str) -> type:
    """The class of a baseline (imported on first use; sb3-contrib is the ``baselines`` extra)."""
    module_name, _, class_name = BASELINES[name].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ScriptError(f"Baseline {name!r} needs {module_name} (pip install -e '.[baselines]'): {err}") from err
    return getattr(module, class_name)


def load_baseline_hyperparams(name: str, env_id: str, overrides: dict[str, Any] | None = None,
                              ) -> tuple[dict[str, Any], str]:
    """The entry for ``env_id`` of ``scripts/hyperparams/baselines/<name>.yml``, then ``overrides``; checked.

    :param name: a key of :data:`BASELINES`.
    :param env_id: the env id to look up (falls back to ``default``).
    :param overrides: hyperparameters that replace the file's (the grid's ``hyperparams``).
    :return: the merged dict and a description of where it came from.
    """
    hyperparams, source = read_hyperparams_file(BASELINES_DIR / f"{name}.yml", env_id)
    cls = baseline_class(name)
    check_hyperparams(name, hyperparams, source, cls=cls, script_keys=ZOO_KEYS)
    if overrides:
        check_hyperparams(name, overrides, "the grid's hyperparams", cls=cls, script_keys=ZOO_KEYS)
        hyperparams = {**hyperparams, **overrides}
        source += " + the grid's hyperparams"
    return hyperparams, source


def action_noise(noise_type: str | None, noise_std: float | None, n_actions: int):
    """The zoo's ``noise_type``/``noise_std`` as an SB3 action-noise object (``None`` without noise)."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    if noise_type is None:
        return None
    kinds = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
    if noise_type not in kinds:
        raise ScriptError(f"noise_type {noise_type!r} is not one of {', '.join(kinds)}.")
    std = 0.1 if noise_std is None else float(noise_std)
    return kinds[noise_type](mean=np.zeros(n_actions), sigma=std * np.ones(n_actions))


class NormalizedPredictor:
    """``predict`` of a model trained under VecNormalize, normalising observations with frozen statistics.

    :param model: the SB3 model.
    :param vec_normalize: its training VecNormalize; its ``obs_rms`` is read, never updated.
    """

    def __init__(self, model: Any, vec_normalize: VecNormalize) -> None:
        self.model = model
        self.vec_normalize = vec_normalize

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        return self.model.predict(self.vec_normalize.normalize_obs(observation), state=state,
                                  episode_start=episode_start, deterministic=deterministic)


@dataclass
class Baseline:
    """A constructed baseline: the model, what evaluates it, and the settings it was built with."""

    model: Any
    predictor: Any
    hyperparams: dict[str, Any]
    source: str


def build_baseline(name: str, env_id: str, make_env: Callable[[], gym.Env], seed: int,
                   overrides: dict[str, Any] | None = None) -> Baseline:
    """Build a baseline on ``n_envs`` copies of the env (random training conditions), seeded.

    :param name: a key of :data:`BASELINES`.
    :param env_id: the env id (for the hyperparameter lookup).
    :param make_env: builds one env.
    :param seed: seed of the model, its envs (SB3 seeds env i with seed + i) and its action noise.
    :param overrides: hyperparameters that replace the file's.
    """
    hyperparams, source = load_baseline_hyperparams(name, env_id, overrides)
    kwargs = dict(hyperparams)
    n_envs = int(kwargs.pop("n_envs", 1))
    normalize = kwargs.pop("normalize", False)
    noise = (kwargs.pop("noise_type", None), kwargs.pop("noise_std", None))
    venv = DummyVecEnv([lambda: Monitor(make_env()) for _ in range(n_envs)])
    vec_normalize = None
    if normalize:
        norm_kwargs = dict(normalize) if isinstance(normalize, dict) else {}
        if "gamma" in kwargs:  # as the zoo does: the return normaliser discounts like the agent
            norm_kwargs.setdefault("gamma", kwargs["gamma"])
        venv = vec_normalize = VecNormalize(venv, **norm_kwargs)
    if noise[0] is not None:
        kwargs["action_noise"] = action_noise(*noise, n_actions=int(np.prod(venv.action_space.shape)))
    try:
        kwargs.setdefault("device", "cpu")
        model = baseline_class(name)(env=venv, seed=seed, verbose=0, **kwargs)
    except (TypeError, ValueError) as err:
        venv.close()
        raise ScriptError(f"Cannot build {name} on {env_id} with {hyperparams} (from {source}): {err}") from err
    predictor = model if vec_normalize is None else NormalizedPredictor(model, vec_normalize)
    return Baseline(model=model, predictor=predictor, hyperparams=hyperparams, source=source)
