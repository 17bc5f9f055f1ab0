"""Pendulum swing-up with the seed lecture's dynamics (``gps/Pendulum-v0``).

φ̈ = (−μ φ̇ + m g l sin φ + u) / (m l²), with φ = 0 **upright** (so sin φ pushes it away from upright)
and φ = π hanging. The angle is not wrapped: the state is x = [φ, φ̇] on the real line, and the cost pulls
φ to 0. The lecture's second-order discretisation is used:

    φ' = φ + dt φ̇ + ½ dt² φ̈,      φ̇' = φ̇ + dt φ̈.

The default torque limit (5 N·m) is below m·g·l = 9.81 N·m, so the pendulum cannot be lifted directly and
must pump. ``max_torque=None`` removes the limit (the solver benchmark uses it).

Cost (per step, GPS convention): l_t = ½ (x − x*)ᵀ Q_t (x − x*) + ½ r u², with Q_t = diag(state_weights)
for t < T−1 and diag(final_weights) at t = T−1, x* = [0, 0].

Conditions: training condition 0 hangs at rest (φ = π, φ̇ = 0); the others start near hanging with small
offsets. Test conditions are drawn once from ``test_seed`` around hanging.

Success: on x_{T−1}, |wrap(φ)| < 0.05 rad and |φ̇| < 0.1 rad/s.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from envs.core import AnalyticModelMixin, TrajectoryEnv
from envs.costs import quadratic_cost, schedule_weights
from envs.rendering import Canvas

UNLIMITED_TORQUE = 1e4

TRAIN_STARTS = np.array([[np.pi, 0.0], [np.pi - 0.3, 0.0], [np.pi + 0.3, 0.0], [np.pi, 1.0]])


@nb.njit(cache=True)
def pendulum_step(x, u, params, out):
    """One control step for a single state; params = [m, l, g, mu, dt]."""
    m, l, g, mu, dt = params[0], params[1], params[2], params[3], params[4]
    acc = (-mu * x[1] + m * g * l * np.sin(x[0]) + u[0]) / (m * l * l)
    out[0] = x[0] + dt * x[1] + 0.5 * dt * dt * acc
    out[1] = x[1] + dt * acc


class PendulumEnv(AnalyticModelMixin, TrajectoryEnv):
    """Pendulum swing-up (see the module docstring).

    :param horizon: steps per episode.
    :param dt: seconds per step.
    :param mass: bob mass m [kg].
    :param length: rod length l [m].
    :param gravity: g [m/s²].
    :param damping: viscous friction μ [N·m·s].
    :param max_torque: torque limit [N·m]; ``None`` for an (effectively) unlimited torque.
    :param state_weights: running diagonal weights on (φ, φ̇).
    :param final_weights: terminal diagonal weights on (φ, φ̇) at t = T−1.
    :param action_weight: weight r on u².
    :param num_test_conditions: how many test starts to draw.
    :param test_seed: seed of the test starts.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    jit_step = staticmethod(pendulum_step)

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 0.05,
        mass: float = 1.0,
        length: float = 1.0,
        gravity: float = 9.81,
        damping: float = 0.05,
        max_torque: float | None = 5.0,
        state_weights: tuple[float, float] = (1.0, 0.1),
        final_weights: tuple[float, float] = (1000.0, 100.0),
        action_weight: float = 0.01,
        num_test_conditions: int = 8,
        test_seed: int = 12345,
        render_mode: str | None = None,
    ) -> None:
        limit = UNLIMITED_TORQUE if max_torque is None else float(max_torque)
        super().__init__(horizon, dt, len(TRAIN_STARTS), num_test_conditions, 2, [-limit], [limit], render_mode)
        self.mass, self.length, self.gravity, self.damping = mass, length, gravity, damping
        self.max_torque = max_torque
        self.jit_params = np.array([mass, length, gravity, damping, dt], dtype=np.float64)
        self.state_weights = np.asarray(state_weights, dtype=np.float64)
        self.final_weights = np.asarray(final_weights, dtype=np.float64)
        self.action_weight = float(action_weight)
        rng = np.random.default_rng(test_seed)
        self.test_starts = np.column_stack(
            [np.pi + rng.uniform(-0.5, 0.5, num_test_conditions), rng.uniform(-1.0, 1.0, num_test_conditions)]
        )

    # ----------------------------------------------------------------- model
    def _acceleration(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        m, l = self.mass, self.length
        return (-self.damping * x[..., 1] + m * self.gravity * l * np.sin(x[..., 0]) + u[..., 0]) / (m * l * l)

    def dynamics(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        acc = self._acceleration(x, u)
        dt = self.dt
        return np.stack([x[..., 0] + dt * x[..., 1] + 0.5 * dt * dt * acc, x[..., 1] + dt * acc], axis=-1)

    def dynamics_derivatives(self, x, u):
        x = np.asarray(x, dtype=np.float64)
        m, l, dt = self.mass, self.length, self.dt
        inertia = m * l * l
        da_dphi = m * self.gravity * l * np.cos(x[..., 0]) / inertia
        da_dvel = -self.damping / inertia
        shape = x.shape[:-1]
        fx = np.empty((*shape, 2, 2))
        fx[..., 0, 0] = 1.0 + 0.5 * dt * dt * da_dphi
        fx[..., 0, 1] = dt + 0.5 * dt * dt * da_dvel
        fx[..., 1, 0] = dt * da_dphi
        fx[..., 1, 1] = 1.0 + dt * da_dvel
        fu = np.empty((*shape, 2, 1))
        fu[..., 0, 0] = 0.5 * dt * dt / inertia
        fu[..., 1, 0] = dt / inertia
        return fx, fu

    def dynamics_hessians(self, x, u):
        x = np.asarray(x, dtype=np.float64)
        m, l, dt = self.mass, self.length, self.dt
        d2a = -m * self.gravity * l * np.sin(x[..., 0]) / (m * l * l)
        shape = x.shape[:-1]
        fxx = np.zeros((*shape, 2, 2, 2))
        fxx[..., 0, 0, 0] = 0.5 * dt * dt * d2a
        fxx[..., 1, 0, 0] = dt * d2a
        return fxx, np.zeros((*shape, 2, 1, 2)), np.zeros((*shape, 2, 1, 1))

    # ----------------------------------------------------------------- protocol hooks
    def _set_condition(self, kind, index):
        starts = TRAIN_STARTS if kind == "train" else self.test_starts
        return starts[index].copy()

    def _cost_terms(self, X, U, t, derivatives):
        W = schedule_weights(t, self.horizon, self.state_weights, self.final_weights)
        R = np.full((len(t), 1), self.action_weight)
        return quadratic_cost(X, U, np.zeros(2), W, R, derivatives)

    def _success(self, x_final):
        phi = (x_final[0] + np.pi) % (2 * np.pi) - np.pi
        return abs(phi) < 0.05 and abs(x_final[1]) < 0.1

    def _render_frame(self):
        canvas = Canvas(extent=1.4 * self.length)
        phi = self._state[0]
        tip = (self.length * np.sin(phi), self.length * np.cos(phi))
        canvas.circle((0.0, self.length), 0.04 * self.length, color=(40, 160, 60))
        canvas.line((0.0, 0.0), tip, width=0.04 * self.length)
        canvas.circle(tip, 0.08 * self.length)
        canvas.circle((0.0, 0.0), 0.03 * self.length, color=(40, 40, 40))
        return canvas.to_array()
