"""The trajectory environment protocol of DESIGN.md as a Gymnasium base class.

Every registered ``gps/*`` env derives from :class:`TrajectoryEnv` and so offers, on ``env.unwrapped``:

* **Conditions.** ``num_conditions`` training and ``num_test_conditions`` test conditions.
  ``reset(options={"condition": i})`` starts training condition ``i``; ``{"condition": "test:j"}`` starts
  test condition ``j``. ``info["condition"]`` says which (``i`` or ``"test:j"``). The choice is *sticky*:
  later resets without options (a VecEnv's auto-reset) restart the same condition. Until one is chosen,
  or after ``{"condition": None}``, each reset draws a training condition from the env's seeded RNG, so
  ordinary RL algorithms train on all of them. ``{"state": x}`` starts an ad-hoc state instead.
* **Fixed horizon.** ``horizon`` steps of ``dt`` seconds; the env never terminates early and reports
  ``truncated=True`` on step ``horizon`` (the registered ``TimeLimit`` agrees).
* **State and observation.** ``info["state"]`` is the Markov state x (after the step). The observation
  equals the state unless the env offers another one (for example a "blind" one).
* **Cost.** ``cost(X, U)`` takes ``(N, T, dX)`` states x_0..x_{T-1} and ``(N, T, dU)`` actions and returns
  :class:`CostTerms` ``(l, lx, lu, lxx, luu, lux)``; terminal weights sit on t = T-1 and the step reward
  is exactly ``-l_t(x_t, u_t)`` for the (clipped) action that was applied.
* **Success.** ``info["is_success"]`` on the last step, judged on x_{T-1}: the last state of the
  trajectory, the one the terminal cost weighs.
* **Instability.** ``info["unstable"]`` is true when a step produced a non-finite state or the simulator
  flagged it (MuJoCo resets a diverging simulation and warns); agents drop such samples.
* **Known model (optional).** Analytic envs implement :class:`AnalyticModelMixin`.

Subclasses implement ``_set_condition``, ``_next_state``, ``_cost_terms``, ``_success`` and
``_render_frame`` (and ``_observation`` if the observation is not the state).
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

Condition = int | str

try:  # the clip ufunc itself: np.clip adds ~1.5 µs of Python dispatch per call (same ufunc, same results)
    from numpy._core.umath import clip as _clip
except ImportError:  # numpy < 2
    from numpy.core.umath import clip as _clip


class CostTerms(NamedTuple):
    """Per-step cost and its derivatives; every field has leading shape ``(N, T)``."""

    l: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray


def parse_condition(condition: Condition, num_conditions: int, num_test_conditions: int) -> tuple[str, int]:
    """Turn ``3`` into ``("train", 3)`` and ``"test:3"`` into ``("test", 3)``, checking the range.

    :param condition: a training index or ``"test:<index>"``.
    :param num_conditions: how many training conditions the env has.
    :param num_test_conditions: how many test conditions the env has.
    :return: ``(kind, index)`` with kind ``"train"`` or ``"test"``.
    """
    if isinstance(condition, (int, np.integer)) and not isinstance(condition, bool):
        kind, index, count = "train", int(condition), num_conditions
    elif isinstance(condition, str) and condition.startswith("test:") and condition[5:].isdigit():
        kind, index, count = "test", int(condition[5:]), num_test_conditions
    elif isinstance(condition, str) and condition.isdigit():
        kind, index, count = "train", int(condition), num_conditions
    else:
        raise ValueError(
            f"Unknown condition {condition!r}: use a training index 0..{num_conditions - 1} "
            f"or 'test:<j>' with j in 0..{num_test_conditions - 1}."
        )
    if not 0 <= index < count:
        raise ValueError(f"Condition {condition!r} is out of range: this env has {count} {kind} conditions.")
    return kind, index


def condition_label(kind: str, index: int) -> Condition:
    """The inverse of :func:`parse_condition`: ``("train", 2) -> 2``, ``("test", 2) -> "test:2"``."""
    return index if kind == "train" else f"test:{index}"


class TrajectoryEnv(gym.Env):
    """Base class of the fixed-horizon, condition-aware envs (see the module docstring).

    :param horizon: steps per episode, T.
    :param dt: seconds per step.
    :param num_conditions: number of training conditions.
    :param num_test_conditions: number of test conditions.
    :param state_dim: dimension of the Markov state x.
    :param action_low: lower action bounds (the action space is a float32 Box).
    :param action_high: upper action bounds.
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param observation_dim: dimension of the observation; defaults to the state dimension.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        horizon: int,
        dt: float,
        num_conditions: int,
        num_test_conditions: int,
        state_dim: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        render_mode: str | None = None,
        observation_dim: int | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            raise ValueError(f"render_mode={render_mode!r} is not supported; use one of {modes}.")
        if horizon < 2:
            raise ValueError(f"horizon must be at least 2 steps, got {horizon}.")
        self.horizon = int(horizon)
        self.dt = float(dt)
        self.num_conditions = int(num_conditions)
        self.num_test_conditions = int(num_test_conditions)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / self.dt))}
        low = np.asarray(action_low, dtype=np.float32)
        high = np.asarray(action_high, dtype=np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float64)
        obs_dim = state_dim if observation_dim is None else observation_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self._sticky: tuple[str, int] | None = None
        self._current: tuple[str, int] = ("train", 0)
        self._state = np.zeros(state_dim)
        self._t = 0
        self._time_index = np.arange(self.horizon)  # step t's cost uses the slice [t:t+1] (no allocation)
        self._bounds_of: spaces.Box | None = None
        self._bounds: tuple[np.ndarray, np.ndarray] = (low, high)

    # ----------------------------------------------------------------- subclass API
    def _set_condition(self, kind: str, index: int) -> np.ndarray:
        """Configure the condition (target, layout) and return its initial state x_0."""
        raise NotImplementedError

    def _next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Advance the simulation one control step from state x with the (clipped) action u."""
        raise NotImplementedError

    def _cost_terms(self, X: np.ndarray, U: np.ndarray, t: np.ndarray, derivatives: bool) -> CostTerms | np.ndarray:
        """Cost of ``(N, K, dX)`` states and ``(N, K, dU)`` actions at time indices ``t`` (shape ``(K,)``).

        Returns :class:`CostTerms` when ``derivatives`` is true, else only ``l`` of shape ``(N, K)``.
        """
        raise NotImplementedError

    def _success(self, x_final: np.ndarray) -> bool:
        """The task's success rule, judged on the final state x_{T-1}."""
        raise NotImplementedError

    def _render_frame(self) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 picture of the current state."""
        raise NotImplementedError

    def _observation(self, x: np.ndarray) -> np.ndarray:
        """What a global policy sees; by default the state itself."""
        return x.copy()

    def _step_was_unstable(self) -> bool:
        """Whether the simulator flagged the last step (e.g. MuJoCo's bad-acceleration warning)."""
        return False

    # ----------------------------------------------------------------- protocol
    @property
    def condition(self) -> Condition:
        """The condition of the current episode (``i`` or ``"test:j"``)."""
        return condition_label(*self._current)

    @property
    def state(self) -> np.ndarray:
        """A copy of the current Markov state x."""
        return self._state.copy()

    def cost(self, X: np.ndarray, U: np.ndarray) -> CostTerms:
        """Cost terms of whole trajectories under the current condition.

        :param X: states ``(N, T, dX)`` (or ``(T, dX)``), x_0..x_{T-1}. Shorter trajectories (T < horizon)
            are costed as the first T steps of an episode: their last step is not terminal.
        :param U: actions ``(N, T, dU)`` (or ``(T, dU)``).
        :return: :class:`CostTerms` with leading shape ``(N, T)`` (``(T,)`` for unbatched input).
        """
        X, U, squeeze = self._check_trajectories(X, U)
        terms = self._cost_terms(X, U, np.arange(X.shape[1]), derivatives=True)
        return CostTerms(*(a[0] for a in terms)) if squeeze else terms

    def cost_value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Only the per-step cost ``l`` of :meth:`cost` (no derivatives), shape ``(N, T)``."""
        X, U, squeeze = self._check_trajectories(X, U)
        l = self._cost_terms(X, U, np.arange(X.shape[1]), derivatives=False)
        return l[0] if squeeze else l

    def initial_state(self, condition: Condition) -> np.ndarray:
        """The initial state of a condition. Switches the env to that condition (its cost, target and
        layout), as :meth:`reset` would, without starting an episode; planners call it on their own copy."""
        kind, index = parse_condition(condition, self.num_conditions, self.num_test_conditions)
        self._current = (kind, index)
        return np.array(self._set_condition(kind, index), dtype=np.float64)

    def _check_trajectories(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        X = np.asarray(X, dtype=np.float64)
        U = np.asarray(U, dtype=np.float64)
        squeeze = X.ndim == 2
        if squeeze:
            X, U = X[None], U[None]
        dX, dU = self.state_space.shape[0], self.action_space.shape[0]
        if X.ndim != 3 or U.ndim != 3 or X.shape[:2] != U.shape[:2] or X.shape[2] != dX or U.shape[2] != dU:
            raise ValueError(
                f"cost expects X of shape (N, T, {dX}) and U of shape (N, T, {dU}); got {X.shape} and {U.shape}."
            )
        if X.shape[1] > self.horizon:
            raise ValueError(f"Trajectories have {X.shape[1]} steps but the horizon is {self.horizon}.")
        return X, U, squeeze

    # ----------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "condition" in options:
            c = options["condition"]
            self._sticky = None if c is None else parse_condition(c, self.num_conditions, self.num_test_conditions)
        if self._sticky is not None:
            self._current = self._sticky
        else:
            self._current = ("train", int(self.np_random.integers(self.num_conditions)))
        x0 = self._set_condition(*self._current)
        if "state" in options:
            x0 = np.asarray(options["state"], dtype=np.float64)
            if x0.shape != self.state_space.shape:
                raise ValueError(f"options['state'] must have shape {self.state_space.shape}, got {x0.shape}.")
        self._state = np.array(x0, dtype=np.float64)
        self._t = 0
        return self._observation(self._state), {"condition": self.condition, "state": self._state.copy(), "t": 0}

    def _action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The action bounds as float64 arrays, cached per action-space object (a subclass may replace it)."""
        space = self.action_space
        if self._bounds_of is not space:
            self._bounds = (space.low.astype(np.float64), space.high.astype(np.float64))
            self._bounds_of = space
        return self._bounds

    def step(self, action):
        # Lean on purpose (scripts/bench_envs.py measures the overhead beyond the simulation): the clip ufunc
        # without np.clip's Python wrapper, cached float64 bounds, one index array per step; same results.
        if self._t >= self.horizon:
            raise RuntimeError(f"The episode is over after {self.horizon} steps; call reset() first.")
        low, high = self._action_bounds()
        u = _clip(np.asarray(action, dtype=np.float64).reshape(low.shape), low, high)
        x, t = self._state, self._t
        tt = self._time_index[t:t + 1] if t < self._time_index.size else np.array([t])  # horizon changed later
        l = float(self._cost_terms(x[None, None], u[None, None], tt, derivatives=False)[0, 0])
        info: dict[str, Any] = {"condition": condition_label(*self._current), "cost": l}
        last = t == self.horizon - 1
        if last:
            info["is_success"] = bool(self._success(x))
        state = np.asarray(self._next_state(x, u), dtype=np.float64)
        self._state = state
        self._t = t + 1
        info["unstable"] = not np.isfinite(state).all() or self._step_was_unstable()
        info["state"] = state.copy()
        info["t"] = self._t
        return self._observation(state), -l, False, last, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._render_frame()
        return None


class AnalyticModelMixin:
    """Known-model protocol of analytic envs, used by ``ILQG``.

    ``dynamics(x, u)`` and ``dynamics_derivatives(x, u)`` are vectorised over any leading shape.
    ``dynamics_hessians`` (second-order terms, for DDP) is optional: envs without it return ``None``.
    ``jit_step`` is optional too: a numba ``@njit`` function ``(x, u, params, out) -> None`` for one
    state with parameters ``self.jit_params`` (a float64 array), which planners use to roll out many
    candidates in compiled code, and ``env.step`` uses it too. It must compute exactly what ``dynamics``
    computes, bit for bit. Assign it as
    ``jit_step = staticmethod(my_step)``: a bare numba function on a class binds like a method.
    """

    jit_step = None
    _step_with_jit = False  # set per subclass below

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)

        def owner(name: str) -> type:
            return next(k for k in cls.__mro__ if name in k.__dict__)

        # env.step runs the compiled kernel (~1 µs instead of ~10-50 µs of vectorised numpy on one state; the
        # two agree bit for bit, tests/test_bench_envs.py), but only where jit_step was defined with or after
        # the dynamics it mirrors: a subclass that overrides dynamics alone keeps stepping with its dynamics.
        jit_owner = owner("jit_step")
        cls._step_with_jit = jit_owner is not AnalyticModelMixin and issubclass(jit_owner, owner("dynamics"))

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state, shape ``(..., dX)``, for states ``(..., dX)`` and actions ``(..., dU)``."""
        raise NotImplementedError

    def dynamics_derivatives(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians ``(fx (..., dX, dX), fu (..., dX, dU))`` of :meth:`dynamics`."""
        raise NotImplementedError

    def dynamics_hessians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Second derivatives ``(fxx (..., dX, dX, dX), fux (..., dX, dU, dX), fuu (..., dX, dU, dU))``.

        Index order is ``[output, input, input]``. ``None`` when the env does not provide them.
        """
        return None

    def _next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        step = self.jit_step
        if step is None or not self._step_with_jit:
            return self.dynamics(x, u)
        out = np.empty(x.shape[-1])
        step(x, u, self.jit_params, out)
        return out
