"""Base class of the MuJoCo envs of the trajectory protocol.

The state is the GPS state: x = [qpos, qvel, p_1..p_k, ṗ_1..ṗ_k] with p_i the world positions of the
end-effector sites and ṗ_i = J_i(q) q̇ their velocities (exact, so the state stays Markov; the original
code used finite differences of p over a step). The action is MuJoCo's ``ctrl``, held for ``frame_skip``
MuJoCo steps. ``state_from_data`` and ``state_jacobian`` let planners (``ILQG``'s MuJoCo model) restore
and linearise this state. The integrator must be Euler or implicit so ``mujoco.mjd_transitionFD`` works.

Subclasses pass the model XML and implement ``_configure_condition`` (move bodies, return the start
qpos/qvel), ``_cost_terms`` and ``_success``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from envs.core import TrajectoryEnv


class MujocoTrajectoryEnv(TrajectoryEnv):
    """A MuJoCo model behind the trajectory protocol.

    :param xml: the MJCF model as a string.
    :param frame_skip: MuJoCo steps per env step.
    :param horizon: steps per episode.
    :param ee_sites: names of the end-effector sites whose positions and velocities join the state.
    :param num_conditions: training conditions.
    :param num_test_conditions: test conditions.
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    :param camera: name of the camera to render from (default: the free camera).
    :param observation_dim: observation size if it is not the state.
    """

    def __init__(self, xml: str, frame_skip: int, horizon: int, ee_sites: list[str], num_conditions: int,
                 num_test_conditions: int, render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera: str | None = None, observation_dim: int | None = None) -> None:
        self.model = mujoco.MjModel.from_xml_string(xml)
        if self.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise ValueError("Use the Euler or an implicit integrator: mujoco.mjd_transitionFD rejects RK4.")
        if self.model.nq != self.model.nv:
            raise ValueError("MujocoTrajectoryEnv supports hinge and slide joints only (nq = nv).")
        self.data = mujoco.MjData(self.model)
        self.frame_skip = int(frame_skip)
        self.ee_site_ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, s) for s in ee_sites]
        if min(self.ee_site_ids, default=0) < 0:
            raise ValueError(f"Unknown end-effector site among {ee_sites}.")
        nv, k = self.model.nv, len(ee_sites)
        ctrl = self.model.actuator_ctrlrange
        super().__init__(horizon, self.model.opt.timestep * frame_skip, num_conditions, num_test_conditions,
                         2 * nv + 6 * k, ctrl[:, 0], ctrl[:, 1], render_mode, observation_dim)
        self.width, self.height, self.camera = width, height, camera
        self._renderer: mujoco.Renderer | None = None
        self._warnings_before_step = self._warnings_after_step = 0
        self._jac = np.zeros((3, nv))
        self._site_index = np.array(self.ee_site_ids, dtype=np.intp)
        self._state_jacs = np.zeros((k, 3, nv))  # state_from_data's scratch (its result is always a new array)

    # ----------------------------------------------------------------- state map
    def _site_kinematics(self, model, data) -> tuple[np.ndarray, np.ndarray]:
        """Site positions ``(k, 3)`` and translational Jacobians ``(k, 3, nv)`` at data's qpos."""
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        pos = np.array([data.site_xpos[i] for i in self.ee_site_ids])
        jacs = np.zeros((len(self.ee_site_ids), 3, model.nv))
        for j, sid in enumerate(self.ee_site_ids):
            mujoco.mj_jacSite(model, data, jacs[j], None, sid)
        return pos, jacs

    def state_from_data(self, model, data) -> np.ndarray:
        """x = [qpos, qvel, site positions, site velocities J q̇] from a MuJoCo data.

        The same MuJoCo calls and arithmetic as :meth:`_site_kinematics`, with its Jacobians in a scratch
        buffer (this runs on every env step and every planner step)."""
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jacs = self._state_jacs
        for j, sid in enumerate(self.ee_site_ids):
            mujoco.mj_jacSite(model, data, jacs[j], None, sid)
        qvel = data.qvel
        return np.concatenate((data.qpos, qvel, data.site_xpos[self._site_index].ravel(), (jacs @ qvel).ravel()))

    def state_jacobian(self, model, data, eps: float = 1e-6) -> np.ndarray:
        """∂x/∂[qpos, qvel] ``(dX, 2 nv)``; the d(J q̇)/dq block by central differences."""
        nv, k = model.nv, len(self.ee_site_ids)
        qpos, qvel = data.qpos.copy(), data.qvel.copy()
        G = np.zeros((2 * nv + 6 * k, 2 * nv))
        G[:2 * nv, :2 * nv] = np.eye(2 * nv)
        _, jacs = self._site_kinematics(model, data)
        G[2 * nv:2 * nv + 3 * k, :nv] = jacs.reshape(3 * k, nv)
        G[2 * nv + 3 * k:, nv:] = jacs.reshape(3 * k, nv)
        for i in range(nv):
            data.qpos[i] = qpos[i] + eps
            _, jp = self._site_kinematics(model, data)
            data.qpos[i] = qpos[i] - eps
            _, jm = self._site_kinematics(model, data)
            data.qpos[i] = qpos[i]
            G[2 * nv + 3 * k:, i] = ((jp - jm) @ qvel).ravel() / (2 * eps)
        self._site_kinematics(model, data)
        return G

    def site_positions(self, X: np.ndarray) -> np.ndarray:
        """The end-effector points ``(..., k, 3)`` stored in states ``X (..., dX)``."""
        nv, k = self.model.nv, len(self.ee_site_ids)
        return X[..., 2 * nv:2 * nv + 3 * k].reshape(*X.shape[:-1], k, 3)

    # ----------------------------------------------------------------- protocol hooks
    def _configure_condition(self, kind: str, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Set up the condition's layout on ``self.model``; return the start qpos and qvel."""
        raise NotImplementedError

    def _set_condition(self, kind: str, index: int) -> np.ndarray:
        qpos, qvel = self._configure_condition(kind, index)
        mujoco.mj_resetData(self.model, self.data)
        self._warnings_after_step = self._warning_count()
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        return self.state_from_data(self.model, self.data)

    _INSTABILITY_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                             mujoco.mjtWarning.mjWARN_BADQACC)

    _WARNING_INDEX = tuple(int(w) for w in _INSTABILITY_WARNINGS)

    def _warning_count(self) -> int:
        n = self.data.warning.number  # every warning's count in one array (indexing the list costs ~1 µs each)
        i, j, k = self._WARNING_INDEX
        return int(n[i]) + int(n[j]) + int(n[k])

    def _step_was_unstable(self) -> bool:
        return self._warnings_after_step > self._warnings_before_step

    def _next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        self._warnings_before_step = self._warnings_after_step  # the count after the last step (or reset)
        nv = self.model.nv
        self.data.qpos[:] = x[:nv]
        self.data.qvel[:] = x[nv:2 * nv]
        self.data.ctrl[:] = u
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._warnings_after_step = self._warning_count()
        return self.state_from_data(self.model, self.data)

    def _render_frame(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        nv = self.model.nv  # draw the current state (reset(options={"state": x}) does not touch self.data)
        self.data.qpos[:] = self._state[:nv]
        self.data.qvel[:] = self._state[nv:2 * nv]
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera if self.camera is not None else -1)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
