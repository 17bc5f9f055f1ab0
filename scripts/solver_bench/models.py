"""The envs mirrored for the other solvers (numba and plain-Python closed-form action-model kernels, CasADi
dynamics, all checked against the env) and the benchmark problem built from an env."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numba as nb
import numpy as np

import envs  # noqa: F401  (registers the gps/* envs)
from gps_agents.known_model.ilqr import rollout_open_loop, trajectory_cost
from gps_agents.known_model.model import AnalyticModel
from solver_bench.optional import ca
from solver_bench.settings import CHECK_TOL

# ============================================================================ closed-form kernels
# Derivatives are written from the env's own formulas (envs/classic/*.py); the next state always comes from
# the env's numba ``jit_step``. Every kernel is checked against the env on random points before use.


def make_calc_kernel(step):
    """A numba kernel ``(x, u, params, w, tgt, r, out) -> l``: next state by the env's ``jit_step`` into
    ``out`` and the stage cost ½ Σ w_i (x_i − x*_i)² + ½ Σ r_j u_j²."""

    @nb.njit(cache=False)
    def calc(x, u, params, w, tgt, r, out):
        step(x, u, params, out)
        s = 0.0
        for i in range(x.shape[0]):
            d = x[i] - tgt[i]
            s += w[i] * d * d
        for j in range(u.shape[0]):
            s += r[j] * u[j] * u[j]
        return 0.5 * s

    return calc


@nb.njit(cache=False)
def _cost_grad(x, u, w, tgt, r, Lx, Lu):
    for i in range(x.shape[0]):
        Lx[i] = w[i] * (x[i] - tgt[i])
    for j in range(u.shape[0]):
        Lu[j] = r[j] * u[j]


@nb.njit(cache=False)
def pendulum_diff(x, u, params, w, tgt, r, Fx, Fu, Lx, Lu):
    """Jacobians of the pendulum's second-order step and the cost gradient (params = [m, l, g, μ, dt])."""
    m, l, g, mu, dt = params[0], params[1], params[2], params[3], params[4]
    inertia = m * l * l
    da_dphi = m * g * l * np.cos(x[0]) / inertia
    da_dvel = -mu / inertia
    Fx[0, 0] = 1.0 + 0.5 * dt * dt * da_dphi
    Fx[0, 1] = dt + 0.5 * dt * dt * da_dvel
    Fx[1, 0] = dt * da_dphi
    Fx[1, 1] = 1.0 + dt * da_dvel
    Fu[0, 0] = 0.5 * dt * dt / inertia
    Fu[1, 0] = dt / inertia
    _cost_grad(x, u, w, tgt, r, Lx, Lu)


@nb.njit(cache=False)
def cartpole_diff(x, u, params, w, tgt, r, Fx, Fu, Lx, Lu):
    """Jacobians of the cart-pole's semi-implicit Euler step and the cost gradient (params = [m_c, m_p, l, g, dt])."""
    mc, mp, l, g, dt = params[0], params[1], params[2], params[3], params[4]
    th, om, f = x[1], x[3], u[0]
    s, c = np.sin(th), np.cos(th)
    inv = 1.0 / (mc + mp * s * s)
    a_p = (f + mp * s * (l * om * om - g * c)) * inv
    a_th = ((mc + mp) * g * s - f * c - mp * l * om * om * s * c) / l * inv
    c2 = c * c - s * s
    dd = 2.0 * mp * s * c  # dD/dθ
    ap_th = (mp * l * om * om * c - mp * g * c2 - a_p * dd) * inv
    ap_om = 2.0 * mp * l * om * s * inv
    ap_f = inv
    ath_th = (((mc + mp) * g * c + f * s - mp * l * om * om * c2) / l - a_th * dd) * inv
    ath_om = -2.0 * mp * om * s * c * inv
    ath_f = -c / l * inv
    for i in range(4):
        for j in range(4):
            Fx[i, j] = 0.0
    Fx[2, 2] = 1.0
    Fx[2, 1] = dt * ap_th
    Fx[2, 3] = dt * ap_om
    Fx[3, 1] = dt * ath_th
    Fx[3, 3] = 1.0 + dt * ath_om
    for j in range(4):  # q' = q + dt v'
        Fx[0, j] = dt * Fx[2, j]
        Fx[1, j] = dt * Fx[3, j]
    Fx[0, 0] += 1.0
    Fx[1, 1] += 1.0
    Fu[2, 0] = dt * ap_f
    Fu[3, 0] = dt * ath_f
    Fu[0, 0] = dt * dt * ap_f
    Fu[1, 0] = dt * dt * ath_f
    _cost_grad(x, u, w, tgt, r, Lx, Lu)


# ---------------------------------------------------------------------------- plain-Python closed forms
def pendulum_py(x, u, p, want_jac):
    """Pendulum step (and Jacobians) in plain Python floats; x, u, p are lists."""
    m, l, g, mu, dt = p
    inertia = m * l * l
    acc = (-mu * x[1] + m * g * l * math.sin(x[0]) + u[0]) / inertia
    nxt = (x[0] + dt * x[1] + 0.5 * dt * dt * acc, x[1] + dt * acc)
    if not want_jac:
        return nxt
    da = m * g * l * math.cos(x[0]) / inertia
    dv = -mu / inertia
    fx = ((1.0 + 0.5 * dt * dt * da, dt + 0.5 * dt * dt * dv), (dt * da, 1.0 + dt * dv))
    fu = (0.5 * dt * dt / inertia, dt / inertia)
    return nxt, fx, fu


def cartpole_py(x, u, p, want_jac):
    """Cart-pole step (and Jacobians) in plain Python floats; x, u, p are lists."""
    mc, mp, l, g, dt = p
    th, om, f = x[1], x[3], u[0]
    s, c = math.sin(th), math.cos(th)
    inv = 1.0 / (mc + mp * s * s)
    a_p = (f + mp * s * (l * om * om - g * c)) * inv
    a_th = ((mc + mp) * g * s - f * c - mp * l * om * om * s * c) / l * inv
    v0, v1 = x[2] + dt * a_p, x[3] + dt * a_th
    nxt = (x[0] + dt * v0, x[1] + dt * v1, v0, v1)
    if not want_jac:
        return nxt
    c2 = c * c - s * s
    dd = 2.0 * mp * s * c
    ap_th = (mp * l * om * om * c - mp * g * c2 - a_p * dd) * inv
    ap_om = 2.0 * mp * l * om * s * inv
    ath_th = (((mc + mp) * g * c + f * s - mp * l * om * om * c2) / l - a_th * dd) * inv
    ath_om = -2.0 * mp * om * s * c * inv
    r2 = (0.0, dt * ap_th, 1.0, dt * ap_om)
    r3 = (0.0, dt * ath_th, 0.0, 1.0 + dt * ath_om)
    fx = ((1.0, dt * r2[1], dt * r2[2], dt * r2[3]), (0.0, 1.0 + dt * r3[1], 0.0, dt * r3[3]), r2, r3)
    fu_p, fu_th = dt * inv, dt * (-c / l * inv)
    fu = (dt * fu_p, dt * fu_th, fu_p, fu_th)
    return nxt, fx, fu


# ---------------------------------------------------------------------------- CasADi dynamics
def pendulum_casadi(x, u, p):
    """The pendulum env's second-order scheme, φ' = φ + dt φ̇ + ½ dt² φ̈, φ̇' = φ̇ + dt φ̈, in CasADi symbols."""
    m, l, g, mu, dt = (float(v) for v in p)
    acc = (-mu * x[1] + m * g * l * ca.sin(x[0]) + u[0]) / (m * l * l)
    return ca.vertcat(x[0] + dt * x[1] + 0.5 * dt * dt * acc, x[1] + dt * acc)


def cartpole_casadi(x, u, p):
    """The cart-pole env's semi-implicit Euler, v' = v + dt a, q' = q + dt v', in CasADi symbols."""
    mc, mp, l, g, dt = (float(v) for v in p)
    s, c = ca.sin(x[1]), ca.cos(x[1])
    w = x[3]
    den = mc + mp * s * s
    acc_p = (u[0] + mp * s * (l * w * w - g * c)) / den
    acc_th = ((mc + mp) * g * s - u[0] * c - mp * l * w * w * s * c) / (l * den)
    v0, v1 = x[2] + dt * acc_p, x[3] + dt * acc_th
    return ca.vertcat(x[0] + dt * v0, x[1] + dt * v1, v0, v1)


@dataclass(frozen=True)
class EnvSpec:
    angle_index: int  #: which state is the pole / pendulum angle (upright = 0)
    diff_kernel: Any
    python_step: Any
    casadi_step: Any


SPECS = {
    "PendulumEnv": EnvSpec(0, pendulum_diff, pendulum_py, pendulum_casadi),
    "CartPoleEnv": EnvSpec(1, cartpole_diff, cartpole_py, cartpole_casadi),
}


# ============================================================================ problems
@dataclass
class Problem:
    label: str
    env_id: str
    kwargs: dict
    benchmark: bool
    env: Any
    model: AnalyticModel
    spec: EnvSpec
    x0: np.ndarray
    T: int
    dX: int
    dU: int
    W: np.ndarray  #: (T, dX) diagonal state weights per step (terminal weights at T-1)
    R: np.ndarray  #: (T, dU) diagonal action weights per step
    target: np.ndarray  #: (T, dX) target per step
    limited: bool
    checks: list[str] = field(default_factory=list)
    calc_kernel: Any = None

    @property
    def kw_text(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.kwargs.items()) or "defaults"

    def cost(self, U: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """OUR cost of an action sequence: roll it out with the env's dynamics, cost with the env's cost."""
        X, Uc = rollout_open_loop(self.model, self.x0, np.asarray(U, dtype=np.float64).reshape(self.T, self.dU))
        return float(trajectory_cost(self.model, X, Uc)), X, Uc


def extract_cost(model: AnalyticModel, T: int, dX: int, dU: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read the env's quadratic cost back from its derivatives: W_t = diag(lxx_t), R_t = diag(luu_t),
    x*_t = x − lx_t / W_t; then check that it reproduces the env's cost on fresh random trajectories."""
    X, U = rng.normal(size=(1, T, dX)), rng.normal(size=(1, T, dU))
    terms = model.cost(X, U)
    lxx, luu, lux = terms.lxx[0], terms.luu[0], terms.lux[0]
    W = np.diagonal(lxx, axis1=1, axis2=2).copy()
    R = np.diagonal(luu, axis1=1, axis2=2).copy()
    if np.abs(lux).max() > 0 or np.abs(lxx - W[:, :, None] * np.eye(dX)).max() > 0 or \
            np.abs(luu - R[:, :, None] * np.eye(dU)).max() > 0 or np.abs(terms.lu[0] - R * U[0]).max() > 1e-12:
        raise RuntimeError("The env's cost is not a diagonal quadratic; this benchmark cannot mirror it.")
    with np.errstate(divide="ignore", invalid="ignore"):
        target = np.where(W > 0, X[0] - terms.lx[0] / W, 0.0)
    X2, U2 = rng.normal(size=(3, T, dX)), rng.normal(size=(3, T, dU))
    mine = 0.5 * np.einsum("nti,ti->nt", (X2 - target) ** 2, W) + 0.5 * np.einsum("ntj,tj->nt", U2 ** 2, R)
    ref = model.cost_value(X2, U2)
    if np.abs(mine - ref).max() > 1e-9 * max(1.0, np.abs(ref).max()):
        raise RuntimeError("Extracted cost does not reproduce the env's cost.")
    return W, R, target


def make_problem(label, env_id, kwargs, benchmark, rng) -> Problem:
    env = gym.make(env_id, **kwargs).unwrapped
    model = AnalyticModel(env)
    x0 = model.set_condition(0)
    T, dX, dU = env.horizon, model.state_dim, model.action_dim
    spec = SPECS[type(env).__name__]
    W, R, target = extract_cost(model, T, dX, dU, rng)
    limited = bool(np.any(model.action_high < 1e3))
    p = Problem(label, env_id, dict(kwargs), benchmark, env, model, spec, x0, T, dX, dU, W, R, target, limited)
    verify_dynamics(p, rng)
    return p


def verify_dynamics(p: Problem, rng) -> None:
    """Assert that jit_step, the closed-form kernels and the CasADi scheme all equal the env's dynamics."""
    n = 200
    Xr = rng.normal(size=(n, p.dX)) * 3.0
    Ur = rng.normal(size=(n, p.dU)) * 5.0
    ref = p.env.dynamics(Xr, Ur)
    fx_ref, fu_ref = p.env.dynamics_derivatives(Xr, Ur)
    out = np.empty(p.dX)
    Fx, Fu = np.empty((p.dX, p.dX), order="F"), np.empty((p.dX, p.dU))
    Lx, Lu = np.empty(p.dX), np.empty(p.dU)
    e_jit = e_fx = e_py = e_pyfx = 0.0
    prm = p.env.jit_params.tolist()
    for i in range(n):
        p.env.jit_step(Xr[i], Ur[i], p.env.jit_params, out)
        e_jit = max(e_jit, np.abs(out - ref[i]).max())
        p.spec.diff_kernel(Xr[i], Ur[i], p.env.jit_params, p.W[0], p.target[0], p.R[0], Fx, Fu, Lx, Lu)
        e_fx = max(e_fx, np.abs(Fx - fx_ref[i]).max(), np.abs(Fu - fu_ref[i]).max())
        nxt, fx, fu = p.spec.python_step(Xr[i].tolist(), Ur[i].tolist(), prm, True)
        e_py = max(e_py, np.abs(np.array(nxt) - ref[i]).max())
        e_pyfx = max(e_pyfx, np.abs(np.array(fx) - fx_ref[i]).max(), np.abs(np.array(fu) - fu_ref[i, :, 0]).max())
    checks = [("env.jit_step vs env.dynamics", e_jit), ("numba Jacobians vs env.dynamics_derivatives", e_fx),
              ("plain-Python step vs env.dynamics", e_py), ("plain-Python Jacobians vs env", e_pyfx)]
    if ca is not None:
        xs, us = ca.SX.sym("x", p.dX), ca.SX.sym("u", p.dU)
        f = ca.Function("f", [xs, us], [p.spec.casadi_step(xs, us, p.env.jit_params)])
        got = np.array(f.map(n)(Xr.T, Ur.T)).T
        checks.append(("CasADi step vs env.dynamics", float(np.abs(got - ref).max())))
    for name, err in checks:
        if not err <= CHECK_TOL:
            raise AssertionError(f"{p.label}: {name} differs by {err:.3g} (> {CHECK_TOL:g})")
        p.checks.append(f"{name}: max |Δ| = {err:.1e} on {n} random points")

