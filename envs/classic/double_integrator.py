"""Planar point mass (double integrator) relocation, optionally through via points (``gps/DoubleIntegrator-v0``).

State x = [p_x, p_y, v_x, v_y], action u = [a_x, a_y] (an acceleration, |a_i| ≤ ``max_accel`` = 2 m/s²).
The continuous system p̈ = u is discretised exactly under a zero-order hold:

    p' = p + dt v + ½ dt² u,      v' = v + dt u,

with T = 100 and dt = 0.05 (5 s). The model is linear, so its Hessians are zero.

Cost (per step, GPS convention): l_t = ½ (x − x*_t)ᵀ Q_t (x − x*_t) + ½ r uᵀu, with Q_t = diag(state_weights)
for t < T−1 and diag(final_weights) at t = T−1, and the target x* = 0 (at rest at the origin).

Via points (the seed lecture's task): ``via_points`` is a sequence of ``(time_step, (x, y))`` pairs,
0 ≤ time_step ≤ T−1. At each via time k the position weights become ``via_weight`` (1e4 by default) and the
position target becomes the via point; the velocity weights and targets of that step stay as they were.
The lecture's example (via points (2, 0) at t₁ = 50 and (−4, 0) at t₂ = 100 of a 1-based horizon of 100,
weights 1e4 on position and 1e-6 elsewhere) is ``via_points=[(49, (2, 0)), (99, (-4, 0))]`` with
``state_weights=final_weights=(1e-6,) * 4`` (and a larger ``max_accel``: with 2 m/s², 6 m in 2.5 s is out of
reach). ``gym.make("gps/DoubleIntegrator-v0", via_points=...)`` passes it through.

Conditions: the 4 training conditions start at rest at distance 1 from the target, at angles 0°, 90°,
180° and 270° (x_0 = [cos α, sin α, 0, 0]). The test conditions are drawn once from ``test_seed``: at rest,
angle uniform in [0, 2π), distance uniform in [0.5, 1.5].

Success: on x_{T−1}, ‖p − p*_{T−1}‖ < 0.05 m and ‖v‖ < 0.1 m/s (p*_{T−1} is the origin, or the via point
if one sits at T−1); with via points, also ‖p_k − via_k‖ < 0.05 m at every via time k (the env records
the state it passes through at those steps).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

from envs.core import AnalyticModelMixin, TrajectoryEnv
from envs.costs import quadratic_cost, schedule_weights
from envs.rendering import Canvas

TRAIN_ANGLES = np.array([0.0, 0.5, 1.0, 1.5]) * np.pi

SUCCESS_DISTANCE = 0.05
SUCCESS_SPEED = 0.1


@nb.njit(cache=True)
def double_integrator_step(x, u, params, out):
    """One control step for a single state; params = [dt]."""
    dt = params[0]
    for i in range(2):
        out[i] = x[i] + dt * x[i + 2] + 0.5 * dt * dt * u[i]
        out[i + 2] = x[i + 2] + dt * u[i]


def _at_rest_on_circle(angles: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """States at rest at the given polar positions around the origin, ``(len(angles), 4)``."""
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles), np.zeros((len(angles), 2))])


class DoubleIntegratorEnv(AnalyticModelMixin, TrajectoryEnv):
    """Planar double integrator relocation, optionally through via points (see the module docstring).

    :param horizon: steps per episode.
    :param dt: seconds per step.
    :param max_accel: bound on each action component [m/s²].
    :param state_weights: running diagonal weights on (p_x, p_y, v_x, v_y).
    :param final_weights: terminal diagonal weights on (p_x, p_y, v_x, v_y) at t = T−1.
    :param action_weight: weight r on uᵀu.
    :param via_points: ``None`` or a sequence of ``(time_step, (x, y))`` pairs with 0 ≤ time_step ≤ T−1.
    :param via_weight: position weight at the via times.
    :param num_test_conditions: how many test starts to draw.
    :param test_seed: seed of the test starts.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    jit_step = staticmethod(double_integrator_step)

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 0.05,
        max_accel: float = 2.0,
        state_weights: tuple[float, float, float, float] = (0.1, 0.1, 0.01, 0.01),
        final_weights: tuple[float, float, float, float] = (100.0, 100.0, 10.0, 10.0),
        action_weight: float = 0.01,
        via_points: Sequence[tuple[int, tuple[float, float]]] | None = None,
        via_weight: float = 1e4,
        num_test_conditions: int = 8,
        test_seed: int = 12345,
        render_mode: str | None = None,
    ) -> None:
        limit = float(max_accel)
        super().__init__(horizon, dt, len(TRAIN_ANGLES), num_test_conditions, 4, [-limit] * 2, [limit] * 2, render_mode)
        self.max_accel = limit
        self.jit_params = np.array([dt], dtype=np.float64)
        self.state_weights = np.asarray(state_weights, dtype=np.float64)
        self.final_weights = np.asarray(final_weights, dtype=np.float64)
        self.action_weight = float(action_weight)
        self.via_weight = float(via_weight)
        self.via_points = self._parse_via_points(via_points)
        # the full-horizon weight and target schedules; _cost_terms indexes them by t
        self._weights = schedule_weights(np.arange(self.horizon), self.horizon, self.state_weights, self.final_weights)
        self._targets = np.zeros((self.horizon, 4))
        for k, point in self.via_points.items():
            self._weights[k, :2] = self.via_weight
            self._targets[k, :2] = point
        rng = np.random.default_rng(test_seed)
        angles = rng.uniform(0.0, 2 * np.pi, num_test_conditions)
        radii = rng.uniform(0.5, 1.5, num_test_conditions)
        self.test_starts = _at_rest_on_circle(angles, radii)
        self.train_starts = _at_rest_on_circle(TRAIN_ANGLES, np.ones(len(TRAIN_ANGLES)))
        self._via_distance: dict[int, float] = {}
        reach = [1.5, *np.abs(self.test_starts[:, :2]).ravel(), *(np.abs(p).max() for p in self.via_points.values())]
        self._extent = 1.2 * max(reach)

    def _parse_via_points(self, via_points) -> dict[int, np.ndarray]:
        if via_points is None:
            return {}
        parsed: dict[int, np.ndarray] = {}
        try:
            items = [(k, np.asarray(p, dtype=np.float64)) for k, p in via_points]
        except (TypeError, ValueError) as error:
            message = f"via_points must be a sequence of (time_step, (x, y)) pairs, got {via_points!r}."
            raise ValueError(message) from error
        for k, point in items:
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.horizon:
                raise ValueError(f"via point time step {k!r} must be an integer in 0..{self.horizon - 1}.")
            if point.shape != (2,):
                raise ValueError(f"via point {point.tolist()!r} at step {k} must be an (x, y) pair.")
            if int(k) in parsed:
                raise ValueError(f"two via points share time step {k}.")
            parsed[int(k)] = point
        return dict(sorted(parsed.items()))

    # ----------------------------------------------------------------- model
    def dynamics(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        dt = self.dt
        v_next = x[..., 2:] + dt * u
        return np.concatenate([x[..., :2] + dt * x[..., 2:] + 0.5 * dt * dt * u, v_next], axis=-1)

    def dynamics_derivatives(self, x, u):
        x = np.asarray(x, dtype=np.float64)
        dt, eye = self.dt, np.eye(2)
        A = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
        B = np.vstack([0.5 * dt * dt * eye, dt * eye])
        shape = x.shape[:-1]
        return np.broadcast_to(A, (*shape, 4, 4)).copy(), np.broadcast_to(B, (*shape, 4, 2)).copy()

    def dynamics_hessians(self, x, u):
        shape = np.shape(x)[:-1]
        return np.zeros((*shape, 4, 4, 4)), np.zeros((*shape, 4, 2, 4)), np.zeros((*shape, 4, 2, 2))

    # ----------------------------------------------------------------- protocol hooks
    def reset(self, *, seed=None, options=None):
        self._via_distance = {}
        return super().reset(seed=seed, options=options)

    def _next_state(self, x, u):
        if self._t in self.via_points:  # record where the trajectory passes at each via time
            self._via_distance[self._t] = float(np.linalg.norm(x[:2] - self.via_points[self._t]))
        return self.dynamics(x, u)

    def _set_condition(self, kind, index):
        starts = self.train_starts if kind == "train" else self.test_starts
        return starts[index].copy()

    def _cost_terms(self, X, U, t, derivatives):
        R = np.full((len(t), 2), self.action_weight)
        return quadratic_cost(X, U, self._targets[t], self._weights[t], R, derivatives)

    def _success(self, x_final):
        last = self.horizon - 1
        if np.linalg.norm(x_final[:2] - self._targets[last, :2]) >= SUCCESS_DISTANCE:
            return False
        if np.linalg.norm(x_final[2:]) >= SUCCESS_SPEED:
            return False
        earlier = [k for k in self.via_points if k < last]
        return all(self._via_distance.get(k, np.inf) < SUCCESS_DISTANCE for k in earlier)

    def _render_frame(self):
        canvas = Canvas(extent=self._extent)
        canvas.cross((0.0, 0.0), 0.08, color=(40, 160, 60))
        for point in self.via_points.values():
            canvas.cross(tuple(point), 0.06, color=(60, 120, 200))
        p, v = self._state[:2], self._state[2:]
        canvas.line(tuple(p), tuple(p + 0.5 * v), color=(90, 90, 90), width=0.015)
        canvas.circle(tuple(p), 0.06)
        return canvas.to_array()
