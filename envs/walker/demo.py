"""The walker's stabilising demonstration: a SIMBICON-style gait plus a time-varying LQR stabiliser.

GPS-2014 initialised walking from a demonstration "assumed to have a known stabilizing controller". This
module makes one from the env's own model, with no data files:

1. **Nominal gait** (:func:`simbicon_rollout`). A finite-state walking controller after SIMBICON (Yin,
   Loken & van de Panne 2007) runs on the env at its control rate (20 Hz, actions held for 0.05 s) from the
   condition's standing start. Each stance has two states: *early swing* (a fixed ``swing_time``) and *late
   swing* (until the swing foot touches the floor, at most ``max_step_time``); then the legs swap roles (the
   left leg swings first). In every state, PD laws drive the swing knee, swing ankle, stance knee and stance
   ankle to the state's target angles; the swing thigh tracks a world-frame angle
   θ_sw = θ_0 + c_d d + c_v v (d: horizontal distance from the stance ankle to the centre of mass, v: the
   torso's forward velocity), which places the foot where it keeps the gait balanced; the torso tracks a
   forward lean through the stance hip, τ_stance hip = −τ_torso − τ_swing hip. The lean is set once per
   condition, lean = lean_1 + lean_slope (v* − 1 m/s) (clipped to [−0.55, −0.1] rad), so faster targets give
   faster gaits: average speeds 0.55–0.78 m/s for v* = 0.5–1.3 m/s, upright all the way (speed feedback
   inside an episode made the 20 Hz gait fall for some targets; a fixed lean never did in a scan over
   [−0.1, −0.55] rad).
   Gains (N·m/rad, N·m·s/rad): 100/5 for hips and knees, 30/1 for ankles, 200/10 for the torso; early swing
   lasts 0.25 s; torques are clipped to their bounds (:class:`GaitParameters` has every figure). The recorded
   states and actions (X̄, Ū) are a walking trajectory of the env itself: replaying Ū open-loop from x_0
   reproduces X̄ exactly (the model has no solver warm start).
2. **Stabiliser** (:func:`tvlqr`). The env step is linearised along (X̄, Ū) with ``mujoco.mjd_transitionFD``
   (chained over the ``frame_skip`` MuJoCo steps), and the Riccati recursion of a time-varying LQR with
   diagonal weights Q on the deviation of [qpos, qvel] (1 on x, 10 on height and pitch, 1 on the joint
   angles, 1 on the root velocities, 0.1 on the joint velocities) and R = 1 on the actions gives gains K_t. The controller
   u_t = clip(Ū_t + K_t (x_t − X̄_t)) follows the nominal gait from perturbed states; the K_t column of the
   constant v* entry is zero.

:class:`Demonstration` holds the result as a TVLG controller, u ~ N(K_t x + k_t, Σ_t) with k_t = Ū_t − K_t X̄_t
and Σ_t = noise²·I, for the agents' initial controllers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

#: TVLQR weights on the deviation of (x, z, pitch, 6 joint angles) and of the 9 velocities
TVLQR_Q = np.array([1.0, 10.0, 10.0] + [1.0] * 6 + [1.0, 1.0, 1.0] + [0.1] * 6)
TVLQR_R = 1.0


@dataclass(frozen=True)
class GaitParameters:
    """Targets and gains of the SIMBICON-style controller (angles in rad, gains in N·m/rad, N·m·s/rad).

    ``early`` and ``late`` hold, for early and late swing: the swing thigh's world angle θ_0 (from the
    vertical, positive forward), the swing knee, swing ankle, stance knee and stance ankle targets, and the
    balance gains c_d and c_v.
    """

    swing_time: float = 0.25  #: duration of early swing [s]
    max_step_time: float = 1.0  #: late swing ends at foot contact or after this long [s]
    early: tuple[float, ...] = (0.5, -1.1, 0.2, -0.05, 0.0, 0.0, 0.2)
    late: tuple[float, ...] = (-0.1, -0.05, 0.15, -0.1, 0.0, 2.2, 0.0)
    lean: float = -0.4  #: torso pitch target for v* = 1 m/s (negative: leaning forward)
    lean_slope: float = -0.5  #: change of the lean per m/s of v*
    lean_limits: tuple[float, float] = (-0.55, -0.1)
    kp: float = 100.0  #: hips and knees
    kd: float = 5.0
    kp_ankle: float = 30.0
    kd_ankle: float = 1.0
    kp_torso: float = 200.0
    kd_torso: float = 10.0


class Demonstration(NamedTuple):
    """A nominal trajectory with a stabilising time-varying linear-Gaussian controller.

    u_t ~ N(K_t x_t + k_t, covariance_t) = N(U_t + K_t (x_t − X_t), covariance_t).
    """

    X: np.ndarray  #: nominal states x̄_0..x̄_{T−1} ``(T, dX)``
    U: np.ndarray  #: nominal actions ū_0..ū_{T−1} ``(T, dU)``
    K: np.ndarray  #: feedback gains ``(T, dU, dX)``
    k: np.ndarray  #: feed-forward terms ``(T, dU)``, k_t = ū_t − K_t x̄_t
    covariance: np.ndarray  #: action noise covariances ``(T, dU, dU)``

    def act(self, t: int, x: np.ndarray, low: np.ndarray | float = -1.0, high: np.ndarray | float = 1.0) -> np.ndarray:
        """The controller's mean action at step t in state x, clipped to the bounds."""
        return np.clip(self.K[t] @ x + self.k[t], low, high)


class _Walker:
    """Indices and a private MjData for the controller."""

    def __init__(self, env) -> None:
        m = env.model
        self.model, self.data = m, mujoco.MjData(m)
        self.nv, self.frame_skip = m.nv, env.frame_skip
        name = mujoco.mj_name2id
        self.floor = name(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.foot_geom = {s: name(m, mujoco.mjtObj.mjOBJ_GEOM, f"foot_{s}") for s in "rl"}
        self.foot_body = {s: name(m, mujoco.mjtObj.mjOBJ_BODY, f"foot_{s}") for s in "rl"}
        joint = {j: m.jnt_qposadr[name(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for s in "rl"
                 for j in (f"hip_{s}", f"knee_{s}", f"ankle_{s}")}
        self.qadr = joint
        act = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        self.act = act
        self.gear = m.actuator_gear[:, 0].copy()

    def load(self, x: np.ndarray) -> None:
        self.data.qpos[:] = x[:self.nv]
        self.data.qvel[:] = x[self.nv:2 * self.nv]
        mujoco.mj_forward(self.model, self.data)

    def touching(self, side: str) -> bool:
        d, foot = self.data, self.foot_geom[side]
        for i in range(d.ncon):
            g = d.contact[i].geom
            if (g[0] == foot and g[1] == self.floor) or (g[1] == foot and g[0] == self.floor):
                return True
        return False


def simbicon_rollout(env, target_speed: float, params: GaitParameters | None = None,
                     x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run the finite-state gait controller on ``env``'s model for one episode (see the module docstring).

    :param env: an unwrapped :class:`~envs.walker.walker.WalkerEnv` (its condition sets v* in the state).
    :param target_speed: v*, which sets the torso lean [m/s].
    :param params: the controller's :class:`GaitParameters`.
    :param x0: start state (default: the env's current condition's x_0).
    :return: states ``(T, dX)`` x_0..x_{T−1} and the applied actions ``(T, dU)``.
    """
    p = params or GaitParameters()
    w = _Walker(env)
    q = w.qadr
    T, dt = env.horizon, env.dt
    x = np.array(env.initial_state(env.condition) if x0 is None else x0, dtype=np.float64)
    X, U = np.zeros((T, x.size)), np.zeros((T, w.model.nu))
    stance, late, clock = "r", False, 0.0
    d = w.data
    lean = float(np.clip(p.lean + p.lean_slope * (target_speed - 1.0), *p.lean_limits))
    for t in range(T):
        w.load(x)
        swing = "l" if stance == "r" else "r"
        if not late and clock >= p.swing_time - 1e-9:
            late = True
        elif late and (w.touching(swing) or clock >= p.max_step_time):
            stance, swing, late, clock = swing, stance, False, 0.0
        th0, swk, swa, stk, sta, cd, cv = p.late if late else p.early
        pitch, omega, v = x[2], x[w.nv + 2], x[w.nv]
        com_offset = d.subtree_com[1, 0] - d.xpos[w.foot_body[stance], 0]
        qv = x[w.nv:2 * w.nv]
        tau = np.zeros(w.model.nu)
        # swing thigh in the world frame (torso pitch + hip angle)
        hip = q[f"hip_{swing}"]
        theta = th0 + cd * com_offset + cv * v
        tau_swing = p.kp * (theta - (pitch + x[hip])) - p.kd * (omega + qv[hip])
        tau[w.act[f"hip_{swing}"]] = tau_swing
        for joint, target, kp, kd in ((f"knee_{swing}", swk, p.kp, p.kd), (f"ankle_{swing}", swa, p.kp_ankle, p.kd_ankle),
                                      (f"knee_{stance}", stk, p.kp, p.kd), (f"ankle_{stance}", sta, p.kp_ankle, p.kd_ankle)):
            tau[w.act[joint]] = kp * (target - x[q[joint]]) - kd * qv[q[joint]]
        tau_torso = p.kp_torso * (lean - pitch) - p.kd_torso * omega
        tau[w.act[f"hip_{stance}"]] = -tau_torso - tau_swing
        u = np.clip(tau / w.gear, env.action_space.low, env.action_space.high)
        X[t], U[t] = x, u
        if t < T - 1:
            x = env.step_state(x, u)
        clock += dt
    return X, U


def linearise(env, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the env step on [qpos, qvel] along a trajectory, ``(T−1, 2nv, 2nv)`` and ``(T−1, 2nv, nu)``,
    from ``mujoco.mjd_transitionFD`` (centred differences) chained over the ``frame_skip`` MuJoCo steps."""
    m = env.model
    d = mujoco.MjData(m)
    nv, nu = m.nv, m.nu
    A, B = np.zeros((2 * nv, 2 * nv)), np.zeros((2 * nv, nu))
    As, Bs = np.zeros((len(X) - 1, 2 * nv, 2 * nv)), np.zeros((len(X) - 1, 2 * nv, nu))
    for t in range(len(X) - 1):
        d.qpos[:], d.qvel[:], d.ctrl[:] = X[t, :nv], X[t, nv:2 * nv], U[t]
        A_t, B_t = np.eye(2 * nv), np.zeros((2 * nv, nu))
        for _ in range(env.frame_skip):
            mujoco.mjd_transitionFD(m, d, 1e-6, True, A, B, None, None)
            A_t, B_t = A @ A_t, A @ B_t + B
            mujoco.mj_step(m, d)
        As[t], Bs[t] = A_t, B_t
    return As, Bs


def tvlqr(env, X: np.ndarray, U: np.ndarray, Q: np.ndarray = TVLQR_Q, R: float = TVLQR_R) -> np.ndarray:
    """Time-varying LQR gains ``(T, dU, dX)`` that keep the env near the trajectory (X, U).

    Minimises Σ_t ½ δzᵀ diag(Q) δz + ½ R |δu|² on the linearised step δz' = A_t δz + B_t δu, δz the deviation of
    [qpos, qvel]; K_{T−1} = 0 (the last action affects no recorded state).

    :param env: an unwrapped walker env.
    :param X: nominal states ``(T, dX)``.
    :param U: nominal actions ``(T, dU)``.
    :param Q: diagonal state weights ``(2 nv,)``.
    :param R: action weight.
    """
    As, Bs = linearise(env, X, U)
    n, nu = As.shape[1], Bs.shape[2]
    K = np.zeros((len(X), nu, X.shape[1]))
    Qm = np.diag(Q)
    P = Qm.copy()
    for t in range(len(X) - 2, -1, -1):
        A, B = As[t], Bs[t]
        BP = B.T @ P
        K_t = -np.linalg.solve(R * np.eye(nu) + BP @ B, BP @ A)
        K[t, :, :n] = K_t
        P = Qm + A.T @ P @ (A + B @ K_t)
        P = 0.5 * (P + P.T)
    return K


def stabilizing_demonstration(env, condition, params: GaitParameters | None = None, noise: float = 0.05) -> Demonstration:
    """The demonstration of one condition: the gait of :func:`simbicon_rollout` and its :func:`tvlqr` gains.

    :param env: an unwrapped :class:`~envs.walker.walker.WalkerEnv`; it is switched to ``condition``.
    :param condition: the condition label.
    :param params: gait parameters (default :class:`GaitParameters`).
    :param noise: action-noise standard deviation of the TVLG controller.
    """
    env.initial_state(condition)
    X, U = simbicon_rollout(env, env.target_speed, params)
    K = tvlqr(env, X, U)
    k = U - np.einsum("tij,tj->ti", K, X)
    cov = np.tile(noise ** 2 * np.eye(U.shape[1]), (len(X), 1, 1))
    return Demonstration(X, U, K, k, cov)
