"""Known models that planners (``ILQG``) query: the protocol and the adapter for analytic envs.

A model is a private copy of the env, so planning never disturbs the episode the agent is running
("plans on the model, executes on the real env"). It knows the condition it plans for (the cost and,
for some tasks, the dynamics depend on it) and counts its queries, which the agents log as
``time/model_steps`` instead of counting them as env steps.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


class ModelError(RuntimeError):
    """A model returned something a planner cannot use (NaN/Inf derivatives, wrong shapes)."""


@runtime_checkable
class KnownModel(Protocol):
    """What a planner needs from a model (shapes: ``X (..., dX)``, ``U (..., dU)``)."""

    state_dim: int
    action_dim: int
    horizon: int
    action_low: np.ndarray
    action_high: np.ndarray
    model_steps: int

    def set_condition(self, condition: Any) -> np.ndarray:
        """Plan for this condition from now on; return its initial state."""

    def step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Next states for a batch of states and actions."""

    def derivatives(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians ``fx (..., dX, dX)`` and ``fu (..., dX, dU)`` of :meth:`step`."""

    def hessians(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Second derivatives of :meth:`step` ``(fxx (..., dX, dX, dX), fux (..., dX, dU, dX),
        fuu (..., dX, dU, dU))``, index order ``[output, input, input]``, or ``None``."""

    def cost(self, X: np.ndarray, U: np.ndarray):
        """``CostTerms`` of trajectories ``(N, T, ·)`` under the current condition."""

    def cost_value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step cost ``(N, T)`` only."""


REQUIRED_ANALYTIC = ("dynamics", "dynamics_derivatives", "cost", "initial_state")


def missing_model_attributes(env: Any) -> list[str]:
    """Names of the analytic known-model protocol members that ``env`` lacks."""
    return [name for name in REQUIRED_ANALYTIC if not callable(getattr(env, name, None))]


class EnvCost:
    """The model's cost is its env's (under the condition the model was set to)."""

    env: Any

    def cost(self, X: np.ndarray, U: np.ndarray):
        return self.env.cost(X, U)

    def cost_value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        if hasattr(self.env, "cost_value"):
            return self.env.cost_value(X, U)
        return self.env.cost(X, U)[0]


class AnalyticModel(EnvCost):
    """Adapter over an env that implements ``envs.core.AnalyticModelMixin`` (duck-typed).

    :param env: an *unwrapped* env instance owned by the model (not the one the agent steps).
    """

    def __init__(self, env: Any) -> None:
        missing = missing_model_attributes(env)
        if missing:
            raise TypeError(
                f"{type(env).__name__} has no known model for planning: it lacks {', '.join(missing)}. "
                "ILQG needs an analytic model (dynamics, dynamics_derivatives, cost, initial_state) or a "
                "MuJoCo env with the trajectory protocol; use a model-free agent on other envs."
            )
        self.env = env
        self.state_dim = env.state_space.shape[0]
        self.action_dim = env.action_space.shape[0]
        self.horizon = env.horizon
        self.action_low = np.asarray(env.action_space.low, dtype=np.float64)
        self.action_high = np.asarray(env.action_space.high, dtype=np.float64)
        self.jit_step = getattr(env, "jit_step", None)
        self.jit_params = getattr(env, "jit_params", None)
        self.model_steps = 0

    def set_condition(self, condition: Any) -> np.ndarray:
        return self.env.initial_state(condition)

    def step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        self.model_steps += int(np.prod(np.shape(X)[:-1]))
        return self.env.dynamics(X, U)

    def derivatives(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.model_steps += int(np.prod(np.shape(X)[:-1]))
        return self.env.dynamics_derivatives(X, U)

    def hessians(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        # passed on as the env returns them: the planner's backward pass reads the three blocks directly
        return self.env.dynamics_hessians(X, U) if hasattr(self.env, "dynamics_hessians") else None
