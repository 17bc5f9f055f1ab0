"""Planar point mass that must pass a wall through its gap (``gps/PointMassWall-v0``): a task on which the
quadratic cost model is wrong by design.

In the spirit of the original's ``mjc_disc_cost_pilqr_example`` (a point mass whose cost has a binary
region with zero derivatives): the cost has a part that no local quadratic model sees, so LQR-based updates
(LQR-FLM, ILQG) ignore it, while PI2 and PILQR, which also use the sampled cost itself, can learn it.

**Model**: the double integrator of :mod:`envs.classic.double_integrator` (x = [p_x, p_y, v_x, v_y],
u = acceleration, exact zero-order-hold discretisation), T = 100, dt = 0.05 s; |u_i| ≤ 10 m/s², loose
enough that exploration noise of a few m/s² is rarely clipped (clipping would be a second model error).

**Wall**: the band ``wall_x[0] ≤ p_x ≤ wall_x[1]`` = [−0.6, −0.4] m, of any height, except for a gap
``gap_y[0] < p_y < gap_y[1]`` = (0.15, 0.45) m. Each step whose position lies in the wall costs
``wall_cost`` = 10: a step function of the position, whose derivatives are zero where they exist. The
straight path from the starts to the goal crosses the wall at |p_y| < 0.1 m, where it pays that cost for
every step it spends in the 0.2 m band; the detour through the gap costs only a few units of the quadratic
cost more. The gap is near enough to the straight path for exploration noise of a few m/s² to find it.

**Cost**: l_t = ½ (x − x*)ᵀ Q_t (x − x*) + ½ r uᵀu + wall_cost · 1[p_t in the wall], with the double
integrator's weights (running (0.1, 0.1, 0.01, 0.01), final (100, 100, 10, 10), r = 0.01) and the goal
x* = 0, at rest at the origin. The derivatives are those of the quadratic part (the indicator's are zero).

**Conditions**: the 4 training conditions start at rest at p = (−1, y₀), y₀ ∈ {−0.15, −0.05, 0.05, 0.15};
the test conditions are drawn once from ``test_seed``: at rest, p_x uniform in [−1.2, −0.8], p_y in
[−0.3, 0.3].

**Success** (on x_{T−1}): ‖p‖ < 0.05 m, ‖v‖ < 0.1 m/s, and no step x_0..x_{T−1} inside the wall.
"""

from __future__ import annotations

import numpy as np

from envs.classic.double_integrator import SUCCESS_DISTANCE, SUCCESS_SPEED, DoubleIntegratorEnv
from envs.rendering import Canvas

TRAIN_Y0 = (-0.15, -0.05, 0.05, 0.15)


class PointMassWallEnv(DoubleIntegratorEnv):
    """2-D point mass to the origin through the gap of a wall whose cost no quadratic model sees.

    :param horizon: steps per episode.
    :param dt: seconds per step.
    :param max_accel: bound on each action component [m/s²].
    :param wall_x: (left, right) x extent of the wall band [m].
    :param gap_y: (bottom, top) y extent of the gap [m].
    :param wall_cost: cost of each step inside the wall.
    :param num_test_conditions: how many test starts to draw.
    :param test_seed: seed of the test starts.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 0.05,
        max_accel: float = 10.0,
        wall_x: tuple[float, float] = (-0.6, -0.4),
        gap_y: tuple[float, float] = (0.15, 0.45),
        wall_cost: float = 10.0,
        num_test_conditions: int = 8,
        test_seed: int = 12345,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(horizon=horizon, dt=dt, max_accel=max_accel, num_test_conditions=num_test_conditions,
                         test_seed=test_seed, render_mode=render_mode)
        self.wall_x = (float(wall_x[0]), float(wall_x[1]))
        self.gap_y = (float(gap_y[0]), float(gap_y[1]))
        if not (self.wall_x[0] < self.wall_x[1] and self.gap_y[0] < self.gap_y[1]):
            raise ValueError(f"wall_x and gap_y must be (low, high) pairs, got {wall_x} and {gap_y}.")
        self.wall_cost = float(wall_cost)
        self.train_starts = np.array([[-1.0, y0, 0.0, 0.0] for y0 in TRAIN_Y0])
        rng = np.random.default_rng(test_seed)
        self.test_starts = np.column_stack([rng.uniform(-1.2, -0.8, num_test_conditions),
                                            rng.uniform(-0.3, 0.3, num_test_conditions),
                                            np.zeros((num_test_conditions, 2))])
        self._extent = 1.4
        self._wall_steps = 0

    def in_wall(self, p: np.ndarray) -> np.ndarray:
        """Whether positions ``(..., 2)`` (or states) lie inside the wall."""
        px, py = p[..., 0], p[..., 1]
        in_band = (px >= self.wall_x[0]) & (px <= self.wall_x[1])
        in_gap = (py > self.gap_y[0]) & (py < self.gap_y[1])
        return in_band & ~in_gap

    # ----------------------------------------------------------------- protocol hooks
    def reset(self, *, seed=None, options=None):
        self._wall_steps = 0
        return super().reset(seed=seed, options=options)

    def _next_state(self, x, u):
        self._wall_steps += self._in_wall_one(float(x[0]), float(x[1]))
        return super()._next_state(x, u)

    def _in_wall_one(self, px: float, py: float) -> bool:
        return self.wall_x[0] <= px <= self.wall_x[1] and not self.gap_y[0] < py < self.gap_y[1]

    def _cost_terms(self, X, U, t, derivatives):
        terms = super()._cost_terms(X, U, t, derivatives)
        if not derivatives and X.shape[0] == 1 and X.shape[1] == 1:  # env.step's case, in floats
            return terms + self.wall_cost * self._in_wall_one(float(X[0, 0, 0]), float(X[0, 0, 1]))
        penalty = self.wall_cost * self.in_wall(X)
        if not derivatives:
            return terms + penalty
        return terms._replace(l=terms.l + penalty)

    def _success(self, x_final):
        # x_{T-1} is judged before the env records it (its step has not advanced yet)
        return (self._wall_steps == 0 and not self.in_wall(x_final) and np.linalg.norm(x_final[:2]) < SUCCESS_DISTANCE
                and np.linalg.norm(x_final[2:]) < SUCCESS_SPEED)

    def _render_frame(self):
        canvas = Canvas(extent=self._extent, center=(-0.5, 0.1))
        top, bottom = 0.1 + self._extent, 0.1 - self._extent
        canvas.rectangle((self.wall_x[0], bottom), (self.wall_x[1], self.gap_y[0]), color=(120, 120, 130))
        canvas.rectangle((self.wall_x[0], self.gap_y[1]), (self.wall_x[1], top), color=(120, 120, 130))
        canvas.cross((0.0, 0.0), 0.08, color=(40, 160, 60))
        p, v = self._state[:2], self._state[2:]
        canvas.line(tuple(p), tuple(p + 0.5 * v), color=(90, 90, 90), width=0.015)
        canvas.circle(tuple(p), 0.05)
        return canvas.to_array()
