"""What a trajectory agent needs to know about its env: horizon, conditions, state, initial states.

``gps/*`` envs (the trajectory protocol of DESIGN.md) provide all of it. A foreign Gymnasium env with a
Box action space works with less: the state is the observation, the horizon is the registered
``max_episode_steps`` (or the agent's ``horizon`` argument), and the conditions are fixed reset seeds.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv


@dataclass
class TaskInfo:
    """The fixed-horizon, multi-condition task an agent trains on.

    :param horizon: T, steps per episode.
    :param state_dim: dX.
    :param action_dim: dU.
    :param conditions: condition labels: env conditions (``0``, ``"test:2"``) or reset seeds.
    :param protocol: whether the env speaks the trajectory protocol (conditions, ``info["state"]``, cost).
    :param x0: initial state of each condition ``(M, dX)``.
    """

    horizon: int
    state_dim: int
    action_dim: int
    conditions: list[Any]
    protocol: bool
    x0: np.ndarray

    @property
    def num_conditions(self) -> int:
        return len(self.conditions)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_vec_env(cls, venv: VecEnv, conditions: list[Any] | None = None, horizon: int | None = None) -> TaskInfo:
        """Inspect ``venv`` (as set up by SB3's BaseAlgorithm)."""
        protocol = all(venv.has_attr(a) for a in ("num_conditions", "state_space", "cost", "horizon"))
        dU = venv.action_space.shape[0]
        if protocol:
            T = int(venv.get_attr("horizon", [0])[0]) if horizon is None else int(horizon)
            dX = int(venv.get_attr("state_space", [0])[0].shape[0])
            labels = list(range(int(venv.get_attr("num_conditions", [0])[0]))) if conditions is None else list(conditions)
        else:
            spec = venv.get_attr("spec", [0])[0]
            T = horizon if horizon is not None else getattr(spec, "max_episode_steps", None)
            if T is None:
                raise ValueError(
                    "This env has no fixed horizon: it is not a gps/* env and its spec has no max_episode_steps. "
                    "Pass horizon=<steps per episode> to the agent."
                )
            if len(venv.observation_space.shape) != 1:
                raise TypeError(f"Trajectory agents need a flat Box observation on foreign envs, got "
                                f"{venv.observation_space}.")
            dX = venv.observation_space.shape[0]
            labels = [0] if conditions is None else [int(c) for c in conditions]
            if venv.num_envs != 1:
                raise ValueError("On foreign envs (conditions are reset seeds) trajectory agents need a single env.")
        if not labels:
            raise ValueError("An agent needs at least one condition.")
        task = cls(int(T), dX, dU, labels, protocol, np.zeros((len(labels), dX)))
        task.x0 = np.stack([task.reset(venv, np.array([m] * venv.num_envs))[1][0] for m in range(len(labels))])
        return task

    # ------------------------------------------------------------------ use
    def reset(self, venv: VecEnv, cond: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start condition ``conditions[cond[i]]`` in sub-env i; return observations and states."""
        if self.protocol:
            venv.set_options([{"condition": self.conditions[m]} for m in cond])
            obs = venv.reset()
            states = np.stack([np.asarray(info["state"], dtype=np.float64) for info in venv.reset_infos])
        else:
            venv.seed(int(self.conditions[cond[0]]))
            obs = venv.reset()
            states = np.asarray(obs, dtype=np.float64).reshape(len(cond), -1)
        return obs, states

    def states_after_step(self, obs: np.ndarray, infos: list[dict], dones: np.ndarray) -> np.ndarray:
        """The Markov states after a VecEnv step (before any auto-reset)."""
        if self.protocol:
            return np.stack([np.asarray(info["state"], dtype=np.float64) for info in infos])
        return np.stack([np.asarray(info["terminal_observation"] if done else o, dtype=np.float64)
                         for o, info, done in zip(obs, infos, dones, strict=True)])

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "state_dim": self.state_dim, "action_dim": self.action_dim,
                "conditions": self.conditions, "protocol": self.protocol, "x0": self.x0.tolist()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TaskInfo:
        return cls(int(d["horizon"]), int(d["state_dim"]), int(d["action_dim"]), list(d["conditions"]),
                   bool(d["protocol"]), np.asarray(d["x0"], dtype=np.float64))


def private_env_copy(venv: VecEnv) -> Any:
    """A fresh, unwrapped copy of the VecEnv's first env, owned by the agent (a planner's model, or where
    it evaluates cost derivatives), so it never disturbs the episodes the agent runs."""
    spec = venv.get_attr("spec", [0])[0]
    if spec is not None and spec.id in gym.registry:
        kwargs = {k: v for k, v in spec.kwargs.items() if k != "render_mode"}
        return gym.make(spec.id, **kwargs).unwrapped
    if isinstance(venv, DummyVecEnv):
        return copy.deepcopy(venv.envs[0].unwrapped)
    raise ValueError("The agent needs its own copy of the env (a model, or for cost derivatives): register the env "
                     "(gym.make) or use a DummyVecEnv.")
