"""Cart-pole swing-up with a point-mass pole (``gps/CartPole-v0``).

State x = [p, θ, ṗ, θ̇]: cart position p [m] and pole angle θ [rad], with θ = 0 **upright** and θ = π
hanging (as in the pendulum env; θ > 0 tilts the pole towards +p). The pole is a point mass m_p at the end
of a massless rod of length l, at (p + l sin θ, l cos θ). The action is the horizontal force f [N] on the
cart. With s = sin θ, c = cos θ and D = m_c + m_p s², the Lagrangian equations of motion are

    p̈ = (f + m_p s (l θ̇² − g c)) / D,
    θ̈ = ((m_c + m_p) g s − f c − m_p l θ̇² s c) / (l D),

the usual point-mass cart-pole written for the hanging angle θ_d = π − θ. Upright (θ = 0) is an unstable
equilibrium (θ̈ ≈ (m_c + m_p) g θ / (m_c l)), hanging a stable one. The angle is not wrapped, and the cost
pulls θ to 0. Discretisation: semi-implicit (symplectic) Euler,

    v' = v + dt a(x, u),      q' = q + dt v',      q = (p, θ), v = (ṗ, θ̇).

Defaults: m_c = 1, m_p = 0.2, l = 0.5, g = 9.81, T = 100, dt = 0.05 (5 s), |f| ≤ 10 N (``max_force=None``
removes the limit).

Cost (per step, GPS convention): l_t = ½ (x − x*)ᵀ Q_t (x − x*) + ½ r f², with Q_t = diag(state_weights) for
t < T−1 and diag(final_weights) at t = T−1, and the target x* = [0, 0, 0, 0] (pole upright at rest over
the origin).

Conditions: every condition starts hanging at rest, x_0 = [p_0, π, 0, 0]; the condition sets the start
p_0, i.e. how far the cart must travel to the target (as in GPS, the task geometry lives in the state,
so a controller can tell the conditions apart from x_0). Training starts p_0 ∈ (0, −0.5, 0.5, −1); test
starts are drawn once, uniformly in [−1, 1], from ``test_seed``.

Success: on x_{T−1}, |wrap(θ)| < 0.05 rad and |p| < 0.05 m.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from envs.core import AnalyticModelMixin, TrajectoryEnv
from envs.costs import quadratic_cost, schedule_weights
from envs.rendering import Canvas

UNLIMITED_FORCE = 1e4

TRAIN_STARTS = np.array([0.0, -0.5, 0.5, -1.0])


@nb.njit(cache=True)
def cartpole_step(x, u, params, out):
    """One control step for a single state; params = [m_c, m_p, l, g, dt]."""
    mc, mp, l, g, dt = params[0], params[1], params[2], params[3], params[4]
    s, c = np.sin(x[1]), np.cos(x[1])
    w = x[3]
    den = mc + mp * s * s
    acc_p = (u[0] + mp * s * (l * w * w - g * c)) / den
    acc_th = ((mc + mp) * g * s - u[0] * c - mp * l * w * w * s * c) / (l * den)
    out[2] = x[2] + dt * acc_p
    out[3] = x[3] + dt * acc_th
    out[0] = x[0] + dt * out[2]
    out[1] = x[1] + dt * out[3]


@nb.njit(cache=True)
def cartpole_jacobians(X, U, params, fx, fu):
    """fx, fu of ``cartpole_step`` for a batch ``X (P, 4)``, ``U (P, 1)`` (the planner's hot path; the
    vectorised numpy version in ``_acceleration_terms`` gives the same numbers)."""
    mc, mp, l, g, dt = params[0], params[1], params[2], params[3], params[4]
    for i in range(X.shape[0]):
        s, c = np.sin(X[i, 1]), np.cos(X[i, 1])
        w, f = X[i, 3], U[i, 0]
        den = mc + mp * s * s
        inv = 1.0 / den
        c2 = c * c - s * s
        acc_p = (f + mp * s * (l * w * w - g * c)) * inv
        acc_t = ((mc + mp) * g * s - f * c - mp * l * w * w * s * c) / l * inv
        d_th = 2 * mp * s * c  # dD/dθ
        # d(acc)/d(θ, θ̇, f) = (dN − acc dD) / D
        p_th = (mp * l * w * w * c - mp * g * c2 - acc_p * d_th) * inv
        p_w = 2 * mp * l * w * s * inv
        p_f = inv
        t_th = (((mc + mp) * g * c + f * s - mp * l * w * w * c2) / l - acc_t * d_th) * inv
        t_w = -2 * mp * w * s * c * inv
        t_f = -c / l * inv
        fx[i] = 0.0
        for r, (a_th, a_w, a_f) in enumerate(((p_th, p_w, p_f), (t_th, t_w, t_f))):
            fx[i, 2 + r, 1] = dt * a_th
            fx[i, 2 + r, 3] = dt * a_w
            fu[i, 2 + r, 0] = dt * a_f
            fx[i, r, 1] = dt * dt * a_th
            fx[i, r, 3] = dt * dt * a_w
            fu[i, r, 0] = dt * dt * a_f
        fx[i, 2, 2] += 1.0
        fx[i, 3, 3] += 1.0
        fx[i, 0, 0] += 1.0
        fx[i, 1, 1] += 1.0
        fx[i, 0, 2] += dt
        fx[i, 1, 3] += dt


@nb.njit(cache=True)
def cartpole_hessians(X, U, params, fxx, fux, fuu):
    """Second derivatives of :func:`cartpole_step` for states ``X (P, 4)`` and actions ``U (P, 1)``, written into
    ``fxx (P, 4, 4, 4)``, ``fux (P, 4, 1, 4)``, ``fuu (P, 4, 1, 1)`` (index order [output, input, input]).

    Each acceleration is a quotient a = N/D of z = (θ, θ̇, f) with D = m_c + m_p sin²θ, so
    a'' = (N'' − a' D'ᵀ − D' a'ᵀ − a D'')/D, where only ∂D/∂θ and ∂²D/∂θ² are non-zero; the position rows
    of the step get dt² times it, the velocity rows dt. One compiled loop: DDP calls this on every
    iteration (a numpy version cost 8× more than the rest of a cart-pole iteration's model work)."""
    mc, mp, l, g, dt = params[0], params[1], params[2], params[3], params[4]
    a_z = np.empty((2, 3))
    a_zz = np.empty((2, 3, 3))
    n_zz = np.empty((2, 3, 3))
    for i in range(X.shape[0]):
        s, c = np.sin(X[i, 1]), np.cos(X[i, 1])
        w, f = X[i, 3], U[i, 0]
        inv = 1.0 / (mc + mp * s * s)
        c2 = c * c - s * s  # cos 2θ
        acc = ((f + mp * s * (l * w * w - g * c)) * inv, ((mc + mp) * g * s - f * c - mp * l * w * w * s * c) / l * inv)
        d_theta = 2 * mp * s * c  # ∂D/∂θ
        a_z[0, 0] = (mp * l * w * w * c - mp * g * c2 - acc[0] * d_theta) * inv
        a_z[0, 1] = 2 * mp * l * w * s * inv
        a_z[0, 2] = inv
        a_z[1, 0] = (((mc + mp) * g * c + f * s - mp * l * w * w * c2) / l - acc[1] * d_theta) * inv
        a_z[1, 1] = -2 * mp * w * s * c * inv
        a_z[1, 2] = -c / l * inv
        n_zz[:] = 0.0
        n_zz[0, 0, 0] = -mp * l * w * w * s + 4 * mp * g * s * c
        n_zz[0, 0, 1] = n_zz[0, 1, 0] = 2 * mp * l * w * c
        n_zz[0, 1, 1] = 2 * mp * l * s
        n_zz[1, 0, 0] = (-(mc + mp) * g * s + f * c + 4 * mp * l * w * w * s * c) / l
        n_zz[1, 0, 1] = n_zz[1, 1, 0] = -2 * mp * w * c2
        n_zz[1, 1, 1] = -2 * mp * s * c
        n_zz[1, 0, 2] = n_zz[1, 2, 0] = s / l
        for r in range(2):
            for a in range(3):
                for b in range(3):
                    cross = (a_z[r, a] * d_theta if b == 0 else 0.0) + (a_z[r, b] * d_theta if a == 0 else 0.0)
                    curvature = acc[r] * 2 * mp * c2 if a == 0 and b == 0 else 0.0  # a ∂²D/∂θ²
                    a_zz[r, a, b] = (n_zz[r, a, b] - cross - curvature) * inv
        fxx[i] = 0.0
        fux[i] = 0.0
        for row in range(4):
            r, scale = row % 2, (dt * dt if row < 2 else dt)
            fxx[i, row, 1, 1] = scale * a_zz[r, 0, 0]
            fxx[i, row, 1, 3] = scale * a_zz[r, 0, 1]
            fxx[i, row, 3, 1] = scale * a_zz[r, 1, 0]
            fxx[i, row, 3, 3] = scale * a_zz[r, 1, 1]
            fux[i, row, 0, 1] = scale * a_zz[r, 2, 0]
            fux[i, row, 0, 3] = scale * a_zz[r, 2, 1]
            fuu[i, row, 0, 0] = scale * a_zz[r, 2, 2]


class CartPoleEnv(AnalyticModelMixin, TrajectoryEnv):
    """Cart-pole swing-up from a start cart position to the origin (see the module docstring).

    :param horizon: steps per episode.
    :param dt: seconds per step.
    :param cart_mass: cart mass m_c [kg].
    :param pole_mass: point mass m_p at the pole's end [kg].
    :param length: pole length l [m].
    :param gravity: g [m/s²].
    :param max_force: force limit [N]; ``None`` for an (effectively) unlimited force.
    :param state_weights: running diagonal weights on (p, θ, ṗ, θ̇).
    :param final_weights: terminal diagonal weights on (p, θ, ṗ, θ̇) at t = T−1.
    :param action_weight: weight r on f².
    :param num_test_conditions: how many test starts to draw.
    :param test_seed: seed of the test starts.
    :param render_mode: ``None`` or ``"rgb_array"``.
    """

    jit_step = staticmethod(cartpole_step)

    def __init__(
        self,
        horizon: int = 100,
        dt: float = 0.05,
        cart_mass: float = 1.0,
        pole_mass: float = 0.2,
        length: float = 0.5,
        gravity: float = 9.81,
        max_force: float | None = 10.0,
        state_weights: tuple[float, float, float, float] = (0.1, 0.1, 0.01, 0.01),
        final_weights: tuple[float, float, float, float] = (100.0, 100.0, 10.0, 10.0),
        action_weight: float = 0.01,
        num_test_conditions: int = 8,
        test_seed: int = 12345,
        render_mode: str | None = None,
    ) -> None:
        limit = UNLIMITED_FORCE if max_force is None else float(max_force)
        super().__init__(horizon, dt, len(TRAIN_STARTS), num_test_conditions, 4, [-limit], [limit], render_mode)
        self.cart_mass, self.pole_mass, self.length, self.gravity = cart_mass, pole_mass, length, gravity
        self.max_force = max_force
        self.jit_params = np.array([cart_mass, pole_mass, length, gravity, dt], dtype=np.float64)
        self.state_weights = np.asarray(state_weights, dtype=np.float64)
        self.final_weights = np.asarray(final_weights, dtype=np.float64)
        self.action_weight = float(action_weight)
        rng = np.random.default_rng(test_seed)
        self.test_starts = rng.uniform(-1.0, 1.0, num_test_conditions)
        self.target = np.zeros(4)

    # ----------------------------------------------------------------- model
    def _acceleration_terms(self, x, u, order: int):
        """Accelerations a = (p̈, θ̈) and, for order 1, their derivatives in z = (θ, θ̇, f).

        Returns ``a (..., 2)`` and ``a_z (..., 2, 3)`` (only as far as ``order``); the second derivatives
        are in :func:`cartpole_hessians`.
        Each acceleration is a quotient N/D with D = m_c + m_p sin²θ depending on θ only.
        """
        mc, mp, l, g = self.cart_mass, self.pole_mass, self.length, self.gravity
        th, w, f = x[..., 1], x[..., 3], u[..., 0]
        s, c = np.sin(th), np.cos(th)
        den = mc + mp * s * s
        n = np.stack([f + mp * s * (l * w * w - g * c), ((mc + mp) * g * s - f * c - mp * l * w * w * s * c) / l], -1)
        acc = n / den[..., None]
        if order == 0:
            return (acc,)
        zeros, ones = np.zeros_like(th), np.ones_like(th)
        c2 = c * c - s * s  # cos 2θ
        # numerator gradients in (θ, θ̇, f), shape (..., 2, 3)
        n_z = np.stack(
            [
                np.stack([mp * l * w * w * c - mp * g * c2, 2 * mp * l * w * s, ones], -1),
                np.stack([(mc + mp) * g * c + f * s - mp * l * w * w * c2, -2 * mp * l * w * s * c, -c], -1) / l,
            ],
            -2,
        )
        d_z = np.stack([2 * mp * s * c, zeros, zeros], -1)  # (..., 3)
        inv = 1.0 / den
        acc_z = (n_z - acc[..., :, None] * d_z[..., None, :]) * inv[..., None, None]
        return acc, acc_z

    def dynamics(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        (acc,) = self._acceleration_terms(x, u, 0)
        v_next = x[..., 2:] + self.dt * acc
        return np.concatenate([x[..., :2] + self.dt * v_next, v_next], axis=-1)

    def dynamics_derivatives(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        shape = x.shape[:-1]
        X = np.ascontiguousarray(x.reshape(-1, 4))
        U = np.ascontiguousarray(np.broadcast_to(u, (*shape, 1)).reshape(-1, 1))
        fx, fu = np.empty((len(X), 4, 4)), np.empty((len(X), 4, 1))
        cartpole_jacobians(X, U, self.jit_params, fx, fu)
        return fx.reshape(*shape, 4, 4), fu.reshape(*shape, 4, 1)

    def dynamics_hessians(self, x, u):
        x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
        shape = x.shape[:-1]
        X = np.ascontiguousarray(x.reshape(-1, 4))
        U = np.ascontiguousarray(np.broadcast_to(u, (*shape, 1)).reshape(-1, 1))
        fxx, fux, fuu = np.empty((len(X), 4, 4, 4)), np.empty((len(X), 4, 1, 4)), np.empty((len(X), 4, 1, 1))
        cartpole_hessians(X, U, self.jit_params, fxx, fux, fuu)
        return fxx.reshape(*shape, 4, 4, 4), fux.reshape(*shape, 4, 1, 4), fuu.reshape(*shape, 4, 1, 1)

    # ----------------------------------------------------------------- protocol hooks
    def _set_condition(self, kind, index):
        p0 = TRAIN_STARTS[index] if kind == "train" else self.test_starts[index]
        return np.array([p0, np.pi, 0.0, 0.0])

    def _cost_terms(self, X, U, t, derivatives):
        W = schedule_weights(t, self.horizon, self.state_weights, self.final_weights)
        R = np.full((len(t), 1), self.action_weight)
        return quadratic_cost(X, U, self.target, W, R, derivatives)

    def _success(self, x_final):
        theta = (x_final[1] + np.pi) % (2 * np.pi) - np.pi
        return abs(theta) < 0.05 and abs(x_final[0] - self.target[0]) < 0.05

    def _render_frame(self):
        l = self.length
        canvas = Canvas(extent=2.0, center=(0.0, 0.2))
        p, theta = self._state[0], self._state[1]
        canvas.line((-2.0, 0.0), (2.0, 0.0), color=(150, 150, 150), width=0.01)
        canvas.cross((self.target[0], l), 0.05, color=(40, 160, 60))
        canvas.rectangle((p - 0.15, -0.08), (p + 0.15, 0.08))
        tip = (p + l * np.sin(theta), l * np.cos(theta))
        canvas.line((p, 0.0), tip, width=0.03)
        canvas.circle(tip, 0.06, color=(200, 60, 40))
        return canvas.to_array()
