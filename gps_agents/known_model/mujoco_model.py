"""Known model of a MuJoCo env: its own ``MjData`` on the env's ``MjModel``, Jacobians from
``mujoco.mjd_transitionFD``.

What the env must offer (``gps/*`` MuJoCo envs do; plain Gymnasium ``MujocoEnv`` subclasses have the first
three): ``model``, ``frame_skip`` (MuJoCo steps per env step, the action held as ``ctrl``), a ``cost(X, U)``
with derivatives, ``initial_state(condition)``, and — when the state x is more than [qpos, qvel] — a map
``state_from_data(model, data) -> x`` with its Jacobian ``state_jacobian(model, data) -> (dX, 2 nv)``
with respect to [qpos, qvel]. The state must begin with qpos and qvel (hinge and slide joints: nq = nv),
so the model can restore the physics from x.

Per env step the Jacobians chain over the ``frame_skip`` MuJoCo steps:
A = A_k ⋯ A_1 and B = Σ_j A_k ⋯ A_{j+1} B_j, then fx = G A S and fu = G B, where G is the state map's
Jacobian and S selects [qpos, qvel] from x. ``mjd_transitionFD`` rejects the RK4 integrator, so the model
must use Euler or an implicit integrator.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from gps_agents.known_model.model import EnvCost, ModelError


class MujocoModel(EnvCost):
    """Adapter over a MuJoCo env (see the module docstring).

    :param env: an unwrapped env owned by the model.
    :param fd_eps: finite-difference step of ``mjd_transitionFD``.
    :param centered: centred differences (twice the cost, more accurate).
    """

    def __init__(self, env: Any, fd_eps: float = 1e-6, centered: bool = False) -> None:
        self.env = env
        self.mj_model = env.model
        if self.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise ValueError(
                f"{type(env).__name__} uses MuJoCo's RK4 integrator, which mujoco.mjd_transitionFD does not support; "
                "set integrator='Euler' or 'implicitfast' in the model XML (or model.opt.integrator) to plan on it."
            )
        m = self.mj_model
        if m.nq != m.nv or m.na != 0:
            raise ValueError("MujocoModel supports hinge and slide joints without actuator activations (nq = nv, na = 0).")
        for name in ("cost", "initial_state"):
            if not callable(getattr(env, name, None)):
                raise TypeError(f"{type(env).__name__} has no {name}(); ILQG needs it to plan on this MuJoCo env.")
        self.data = mujoco.MjData(m)
        self.frame_skip = int(getattr(env, "frame_skip", 1))
        self.fd_eps, self.centered = fd_eps, centered
        self.nv = m.nv
        self.state_dim = env.state_space.shape[0] if hasattr(env, "state_space") else 2 * m.nv
        self.action_dim = m.nu
        self.horizon = int(env.horizon)
        self.action_low = np.asarray(env.action_space.low, dtype=np.float64)
        self.action_high = np.asarray(env.action_space.high, dtype=np.float64)
        self._state_map = getattr(env, "state_from_data", None)
        self._state_jac = getattr(env, "state_jacobian", None)
        if self._state_map is None and self.state_dim != 2 * m.nv:
            raise TypeError(f"{type(env).__name__}'s state has {self.state_dim} entries, not [qpos, qvel]; it needs "
                            "state_from_data(model, data) and state_jacobian(model, data).")
        self.jit_step = None
        self.model_steps = 0

    # ------------------------------------------------------------------ helpers
    def _load(self, x: np.ndarray, u: np.ndarray) -> None:
        d, nv = self.data, self.nv
        mujoco.mj_resetData(self.mj_model, d)
        d.qpos[:] = x[:nv]
        d.qvel[:] = x[nv:2 * nv]
        d.ctrl[:] = u

    def _state(self) -> np.ndarray:
        if self._state_map is None:
            return np.concatenate([self.data.qpos, self.data.qvel])
        return np.asarray(self._state_map(self.mj_model, self.data), dtype=np.float64)

    # ------------------------------------------------------------------ protocol
    def set_condition(self, condition: Any) -> np.ndarray:
        return self.env.initial_state(condition)

    def step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        X, U = np.asarray(X, dtype=np.float64), np.asarray(U, dtype=np.float64)
        flat_x, flat_u = X.reshape(-1, X.shape[-1]), U.reshape(-1, U.shape[-1])
        out = np.empty_like(flat_x)
        for i in range(len(flat_x)):
            self._load(flat_x[i], flat_u[i])
            mujoco.mj_step(self.mj_model, self.data, nstep=self.frame_skip)
            out[i] = self._state()
        self.model_steps += len(flat_x)
        return out.reshape(X.shape)

    def derivatives(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X, U = np.asarray(X, dtype=np.float64), np.asarray(U, dtype=np.float64)
        lead = X.shape[:-1]
        flat_x, flat_u = X.reshape(-1, X.shape[-1]), U.reshape(-1, U.shape[-1])
        m, nv, nu, dX = self.mj_model, self.nv, self.action_dim, self.state_dim
        fx = np.zeros((len(flat_x), dX, dX))
        fu = np.zeros((len(flat_x), dX, nu))
        A, B = np.zeros((2 * nv, 2 * nv)), np.zeros((2 * nv, nu))
        for i in range(len(flat_x)):
            self._load(flat_x[i], flat_u[i])
            A_tot, B_tot = np.eye(2 * nv), np.zeros((2 * nv, nu))
            for _ in range(self.frame_skip):
                mujoco.mjd_transitionFD(m, self.data, self.fd_eps, self.centered, A, B, None, None)
                A_tot, B_tot = A @ A_tot, A @ B_tot + B
                mujoco.mj_step(m, self.data)
            G = np.eye(2 * nv) if self._state_jac is None else np.asarray(self._state_jac(m, self.data))
            fx[i, :, :2 * nv] = G @ A_tot
            fu[i] = G @ B_tot
        if not (np.all(np.isfinite(fx)) and np.all(np.isfinite(fu))):
            raise ModelError("mjd_transitionFD returned non-finite Jacobians; the simulation is unstable there.")
        self.model_steps += len(flat_x) * self.frame_skip
        return fx.reshape(*lead, dX, dX), fu.reshape(*lead, dX, nu)

    def hessians(self, X: np.ndarray, U: np.ndarray) -> None:
        return None  # MuJoCo gives no second derivatives; "ddp" falls back to iLQR terms
