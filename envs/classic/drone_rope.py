"""Three planar "drones" joined by two springs, relocated as a formation (``gps/DroneRope-v0``).

Three point masses (mass m = 1 each) move in a horizontal plane (no gravity). Each is actuated by its own
2-D force, |u_i,k| ≤ ``max_force`` = 5 N per component. Neighbours (drones 0–1 and 1–2) are joined by
springs obeying Hooke's law: with d = p_i − p_j, the force on drone i is

    F(d) = −k (‖d‖ − L0) d / ‖d‖ − b (v_i − v_j),

and drone j gets −F (k = 10 N/m, rest length L0 = 0.5 m, damping b = 0 by default; the damping is
isotropic on the relative velocity, so it is linear). L0 = 0 makes the whole system linear.

State x = [p_0, p_1, p_2, v_0, v_1, v_2] (12-D: the three 2-D positions, then the three 2-D velocities),
action u = [u_0, u_1, u_2] (6-D). Discretisation: semi-implicit (symplectic) Euler with T = 100, dt = 0.05,

    v' = v + dt a(x, u),      p' = p + dt v',      a_i = (u_i + Σ spring forces on i) / m.

Guard at ‖d‖ → 0: the direction d/‖d‖ is undefined at d = 0, so the springs use r = max(‖d‖, ε) with
ε = 1e-6 m: below ε the spring force is the linear −k (1 − L0/ε) d (strongly repulsive when L0 > 0),
continuous with Hooke's law at ‖d‖ = ε. ``dynamics``, its Jacobians and Hessians and ``jit_step`` all
compute this same guarded function exactly (its Hessian is zero inside the ε-ball).

Cost (per step, GPS convention): l_t = ½ (x − x*)ᵀ Q_t (x − x*) + ½ r uᵀu, with Q_t = diag(state_weights) for
t < T−1 and diag(final_weights) at t = T−1 (each given as (position weight, velocity weight) or as 12
values), x* the target formation at rest.

Conditions: the target is the formation in a straight line along x at rest-length spacing, drones at
(−L0, 0), (0, 0), (L0, 0), at rest. Each condition starts the same formation at rest, shifted by an offset
from the target (so the conditions differ in x_0, as in GPS, and a controller can tell them apart):
−(1, 0), −(0, 1), −(−1, 0), −(0, −1) for the 4 training conditions, i.e. the formation travels by (1, 0),
(0, 1), (−1, 0), (0, −1); the test offsets are drawn once from ``test_seed`` (angle uniform in [0, 2π),
length uniform in [0.5, 1.5]).

Success: on x_{T−1}, every drone within 0.05 m of its target and every drone's speed below 0.1 m/s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

from envs.core import AnalyticModelMixin, TrajectoryEnv
from envs.costs import quadratic_cost, schedule_weights
from envs.rendering import Canvas

NUM_DRONES = 3
SPRINGS = ((0, 1), (1, 2))
SPRING_EPS = 1e-6
TRAIN_OFFSETS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])

SUCCESS_DISTANCE = 0.05
SUCCESS_SPEED = 0.1


@nb.njit(cache=True)
def drone_rope_step(x, u, params, out):
    """One control step for a single state; params = [m, k, L0, b, dt, eps]."""
    m, k, rest, b, dt, eps = params[0], params[1], params[2], params[3], params[4], params[5]
    force = np.empty(6)
    for i in range(6):
        force[i] = u[i]
    for s in range(2):  # springs (0, 1) and (1, 2)
        i, j = s, s + 1
        dx = x[2 * i] - x[2 * j]
        dy = x[2 * i + 1] - x[2 * j + 1]
        r = max(np.sqrt(dx * dx + dy * dy), eps)
        gain = -k * (1.0 - rest / r)
        fx = gain * dx - b * (x[6 + 2 * i] - x[6 + 2 * j])
        fy = gain * dy - b * (x[6 + 2 * i + 1] - x[6 + 2 * j + 1])
        force[2 * i] += fx
        force[2 * i + 1] += fy
        force[2 * j] -= fx
        force[2 * j + 1] -= fy
    for i in range(6):
        out[6 + i] = x[6 + i] + dt * force[i] / m
        out[i] = x[i] + dt * out[6 + i]


def _expand_weights(weights, name: str) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64).ravel()
    if w.shape == (2,):
        return np.repeat(w, 2 * NUM_DRONES)
    if w.shape == (4 * NUM_DRONES,):
        return w
    raise ValueError(f"{name} must be (position weight, velocity weight) or {4 * NUM_DRONES} values, got {weights!r}.")


class DroneRopeEnv(AnalyticModelMixin, TrajectoryEnv):
    """Three spring-coupled planar point masses relocated as a formation (see the module docstring).

    :param horizon: steps per episode.
    :param dt: seconds per step.
    :param mass: mass of each drone [kg].
    :param stiffness: spring constant k [N/m].
    :param rest_length: spring rest length L0 [m] (also the start spacing); 0 gives a linear system.
    :param damping: relative-velocity damping b of each spring [N·s/m].
    :param max_force: bound on each force component [N].
    :param state_weights: running diagonal weights, (position, velocity) or 12 values.
    :param final_weights: terminal diagonal weights at t = T−1, (position, velocity) or 12 values.
    :param action_weight: weight r on uᵀu.
    :param num_test_conditions: how many test offsets to draw.
    :param test_seed: seed of the test offsets.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    jit_step = staticmethod(drone_rope_step)

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 0.05,
        mass: float = 1.0,
        stiffness: float = 10.0,
        rest_length: float = 0.5,
        damping: float = 0.0,
        max_force: float = 5.0,
        state_weights: Sequence[float] = (0.1, 0.01),
        final_weights: Sequence[float] = (100.0, 10.0),
        action_weight: float = 0.01,
        num_test_conditions: int = 8,
        test_seed: int = 12345,
        render_mode: str | None = None,
    ) -> None:
        limit = float(max_force)
        dU = 2 * NUM_DRONES
        super().__init__(horizon, dt, len(TRAIN_OFFSETS), num_test_conditions, 4 * NUM_DRONES,
                         [-limit] * dU, [limit] * dU, render_mode)
        if rest_length < 0:
            raise ValueError(f"rest_length must be non-negative, got {rest_length}.")
        self.mass, self.stiffness, self.rest_length, self.damping = mass, stiffness, rest_length, damping
        self.max_force = limit
        self.jit_params = np.array([mass, stiffness, rest_length, damping, dt, SPRING_EPS], dtype=np.float64)
        self.state_weights = _expand_weights(state_weights, "state_weights")
        self.final_weights = _expand_weights(final_weights, "final_weights")
        self.action_weight = float(action_weight)
        self.formation = np.array([[(i - 1) * rest_length, 0.0] for i in range(NUM_DRONES)])
        rng = np.random.default_rng(test_seed)
        angles = rng.uniform(0.0, 2 * np.pi, num_test_conditions)
        lengths = rng.uniform(0.5, 1.5, num_test_conditions)
        self.test_offsets = lengths[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
        self.offset = np.zeros(2)
        self.target = np.zeros(4 * NUM_DRONES)

    # ----------------------------------------------------------------- model
    def _springs(self, positions: np.ndarray, order: int):
        """Per spring: the force on its first drone, and for order ≥ 1 / 2 its first / second derivative in d.

        :param positions: ``(..., 3, 2)``.
        :return: lists over springs of ``F (..., 2)``, ``J (..., 2, 2)``, ``H (..., 2, 2, 2)`` as far as ``order``.
        """
        k, rest = self.stiffness, self.rest_length
        forces, jacobians, hessians = [], [], []
        eye = np.eye(2)
        for i, j in SPRINGS:
            d = positions[..., i, :] - positions[..., j, :]
            norm = np.linalg.norm(d, axis=-1)
            r = np.maximum(norm, SPRING_EPS)[..., None]
            outside = (norm >= SPRING_EPS)[..., None, None]  # the radial terms vanish inside the guard ball
            forces.append(-k * (1.0 - rest / r) * d)
            if order >= 1:
                ddT = d[..., :, None] * d[..., None, :]
                radial = np.where(outside, rest * ddT / r[..., None] ** 3, 0.0)
                jacobians.append(-k * ((1.0 - rest / r)[..., None] * eye + radial))
            if order >= 2:
                r3, r5 = r[..., None, None] ** 3, r[..., None, None] ** 5
                dddT = d[..., :, None, None] * ddT[..., None, :, :]  # exactly symmetric in the last two
                sym = (eye[:, :, None] * d[..., None, None, :] + eye[:, None, :] * d[..., None, :, None]
                       + eye[None, :, :] * d[..., :, None, None])
                hessians.append(np.where(outside[..., None], k * rest * (3.0 * dddT / r5 - sym / r3), 0.0))
        return forces, jacobians, hessians

    def _acceleration(self, x, u):
        shape = x.shape[:-1]
        positions = x[..., : 2 * NUM_DRONES].reshape(*shape, NUM_DRONES, 2)
        velocities = x[..., 2 * NUM_DRONES :].reshape(*shape, NUM_DRONES, 2)
        total = u.reshape(*shape, NUM_DRONES, 2).copy()
        (forces, _, _) = self._springs(positions, 0)
        for (i, j), force in zip(SPRINGS, forces, strict=True):
            force = force - self.damping * (velocities[..., i, :] - velocities[..., j, :])
            total[..., i, :] += force
            total[..., j, :] -= force
        return total.reshape(*shape, 2 * NUM_DRONES) / self.mass

    def dynamics(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        n = 2 * NUM_DRONES
        v_next = x[..., n:] + self.dt * self._acceleration(x, u)
        return np.concatenate([x[..., :n] + self.dt * v_next, v_next], axis=-1)

    def dynamics_derivatives(self, x, u):
        x = np.asarray(x, dtype=np.float64)
        shape, n, dt, m = x.shape[:-1], 2 * NUM_DRONES, self.dt, self.mass
        positions = x[..., :n].reshape(*shape, NUM_DRONES, 2)
        _, jacobians, _ = self._springs(positions, 1)
        acc_p = np.zeros((*shape, n, n))
        acc_v = np.zeros((n, n))
        for (i, j), J in zip(SPRINGS, jacobians, strict=True):
            for a, b, sign in ((i, i, 1.0), (i, j, -1.0), (j, i, -1.0), (j, j, 1.0)):
                acc_p[..., 2 * a : 2 * a + 2, 2 * b : 2 * b + 2] += sign * J / m
                acc_v[2 * a : 2 * a + 2, 2 * b : 2 * b + 2] -= sign * self.damping * np.eye(2) / m
        fx = np.zeros((*shape, 2 * n, 2 * n))
        fx[..., n:, :n] = dt * acc_p
        fx[..., n:, n:] = np.eye(n) + dt * acc_v
        fx[..., :n, :] = dt * fx[..., n:, :]
        fx[..., :n, :n] += np.eye(n)
        fu = np.zeros((*shape, 2 * n, n))
        fu[..., :n, :] = dt * dt / m * np.eye(n)
        fu[..., n:, :] = dt / m * np.eye(n)
        return fx, fu

    def dynamics_hessians(self, x, u):
        x = np.asarray(x, dtype=np.float64)
        shape, n, dt, m = x.shape[:-1], 2 * NUM_DRONES, self.dt, self.mass
        positions = x[..., :n].reshape(*shape, NUM_DRONES, 2)
        _, _, hessians = self._springs(positions, 2)
        acc_pp = np.zeros((*shape, n, n, n))
        for (i, j), H in zip(SPRINGS, hessians, strict=True):
            # the force on i is F(p_i − p_j), on j it is −F: each of the three indices flips sign for j
            for a, sa in ((i, 1.0), (j, -1.0)):
                for b, sb in ((i, 1.0), (j, -1.0)):
                    for c, sc in ((i, 1.0), (j, -1.0)):
                        acc_pp[..., 2 * a : 2 * a + 2, 2 * b : 2 * b + 2, 2 * c : 2 * c + 2] += sa * sb * sc * H / m
        fxx = np.zeros((*shape, 2 * n, 2 * n, 2 * n))
        fxx[..., :n, :n, :n] = dt * dt * acc_pp
        fxx[..., n:, :n, :n] = dt * acc_pp
        return fxx, np.zeros((*shape, 2 * n, n, 2 * n)), np.zeros((*shape, 2 * n, n, n))

    # ----------------------------------------------------------------- protocol hooks
    def _set_condition(self, kind, index):
        self.offset = (TRAIN_OFFSETS if kind == "train" else self.test_offsets)[index].copy()
        self.target = np.concatenate([self.formation.ravel(), np.zeros(2 * NUM_DRONES)])
        return np.concatenate([(self.formation - self.offset).ravel(), np.zeros(2 * NUM_DRONES)])

    def _cost_terms(self, X, U, t, derivatives):
        W = schedule_weights(t, self.horizon, self.state_weights, self.final_weights)
        R = np.full((len(t), 2 * NUM_DRONES), self.action_weight)
        return quadratic_cost(X, U, self.target, W, R, derivatives)

    def _success(self, x_final):
        n = 2 * NUM_DRONES
        distances = np.linalg.norm((x_final[:n] - self.target[:n]).reshape(NUM_DRONES, 2), axis=1)
        speeds = np.linalg.norm(x_final[n:].reshape(NUM_DRONES, 2), axis=1)
        return bool(np.all(distances < SUCCESS_DISTANCE) and np.all(speeds < SUCCESS_SPEED))

    def _render_frame(self):
        center = -0.5 * self.offset
        canvas = Canvas(extent=max(1.0, 0.5 * np.linalg.norm(self.offset) + self.rest_length + 0.6),
                        center=(float(center[0]), float(center[1])))
        for target in self.formation:
            canvas.cross(tuple(target), 0.05, color=(40, 160, 60))
        positions = self._state[: 2 * NUM_DRONES].reshape(NUM_DRONES, 2)
        for i, j in SPRINGS:
            canvas.line(tuple(positions[i]), tuple(positions[j]), color=(120, 120, 120), width=0.015)
        for p in positions:
            canvas.circle(tuple(p), 0.05)
        return canvas.to_array()
