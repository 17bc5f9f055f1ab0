"""Door opening (``gps/Door-v0``): a 6-DoF PR2-style arm hooks a door handle and pulls the door open.

The PILQR door task (``mjc_door_opening_pilqr`` of the GPS code base), as a MuJoCo model written for this
project (only the original ``pr2_arm3d_door.xml``'s dimensions were consulted; the MJCF and its dimensions
are in :mod:`envs.door.model`).

**Model.** MuJoCo, gravity off (as in the original: a stand-in for the PR2's gravity compensation), Euler
integrator, timestep 0.01 s, ``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). The arm follows the PR2's
right arm without its forearm roll (as the original): shoulder pan (about z), shoulder lift (y, 0.1 m out
from the pan axis), upper-arm roll (x), a 0.45 m upper arm, elbow flex (y), a 0.4 m forearm, wrist flex
(y), wrist roll (x), then the gripper: a 0.08 m palm and an L-shaped hook finger (the original's finger and
finger-tip links), 0.15 m forward and 0.12 m down, 12 mm in radius, with two sites, ``finger_top`` (the
knuckle of the L) and ``finger_tip`` (its end). The links are longer than the PR2's 0.4 m and 0.321 m: with
the PR2's lengths no base position lets the arm both reach the closed door's handle and follow it past
1.2 rad without folding the elbow flat (the original let the door pass through the robot; here it
cannot). Masses (kg): shoulder 3.0 (pan link) and 1.0 (lift link), upper arm 2.0, elbow 0.5, forearm 1.2,
wrist 0.3, palm 0.4, hook 0.2. The shoulder sits at (0, 0, 1.05) in the nominal condition, on a pedestal
(a cylinder of radius 0.08 m, which the door can hit). Torques are bounded to ±10·PR2_GAINS N·m with the
PR2's relative torque scales of these six joints, PR2_GAINS = (3.09, 1.08, 0.393, 0.674, 0.152, 0.098),
i.e. ±(30.9, 10.8, 3.93, 6.74, 1.52, 0.98); joint damping is the bound / (2 rad/s), so no joint is driven
faster than about 2 rad/s, and every arm joint has 0.03 kg·m² armature (explicit integration of the light
distal joints). Arm joints are unlimited.

**Door.** A 1.0 m × 1.2 m × 0.04 m box of 15 kg (an interior door; 5 kg·m² about its hinge) in a doorway
of a 0.2 m-thick wall whose face is the door's face (5 mm of clearance all round), hinged on a vertical
axis along its +y edge at (x, y) = (0.62, −0.1), bottom 2 cm above the floor. The hinge angle θ has the
original's range [−2, 0] rad and damping 5 N·m·s/rad; θ = 0 is closed, against its stop (the joint
limit), and θ < 0 swings the door toward the arm: a pull door. The handle is a horizontal bar (a capsule of
radius 15 mm, 0.25 m long, centre 0.8 m from the hinge, 0.9 m above the floor) on two standoffs, its axis
85 mm in front of the door's mid-plane: a 50 mm gap between the bar and the door face, into which the
24 mm hook fits with 13 mm to spare on either side. Five EE sites: the two finger sites, and three sites
fixed to the door (they move with it): ``above_handle`` (the middle of the gap, 0.15 m above the bar's
axis), ``handle_top`` and ``handle_bottom`` (0.06 m above and below the bar's axis, 5 mm nearer the bar
than where the hook's axis touches the bar's back: a hook holding them presses on the bar, so the contact
that pulls the door is part of the plan, and iLQR's finite-difference Jacobians see the door move with the
hand; with 2 mm, iLQR often found no coupling and left the door shut).

**Contacts.** Every arm geom collides with the door, the handle, the wall and the floor (not with the arm);
the door does not collide with the wall (it swings through its doorway), but it does with the arm and the
pedestal. Contacts are frictionless (``condim=1``, as the original), ``solref = (0.02, 1)`` and
``solimp = (0.0001, 0.99, 0.005, 0.5, 2)`` as in the peg tasks (smoothly rising impedance, bounded
finite-difference Jacobians through contacts), no margin. *Why only the hook can open the door:* pushing the
door's face presses it onto its stop; there is no friction to drag it open; it is flush with the wall,
which leaves 5 mm round it, too little for the hook to get behind an edge; so the door moves only when
something behind the handle bar pulls it, and the hook is the only part of the arm that fits there
(``tests/test_door.py`` pushes the door's face and edge at full torque and pulls on the hooked handle).
Under full-torque pushing into the door's face, onto and behind the bar, into a standoff and into the wall,
for whole episodes, the penetration stays below 6 mm (``tests/test_door.py`` asserts < 1 cm), far less
than the door's 4 cm, the bar's 3 cm or the wall's 20 cm; nothing tunnels.

**State** (44-D, as the original): x = [q (6 arm joints + the hinge θ), q̇ (7), p (5 sites × 3), ṗ (15)], the
sites in the order ``finger_top, finger_tip, above_handle, handle_top, handle_bottom``, world coordinates.
**Action**: the six arm torques. **Observation**: ``observation="state"`` (default) gives x;
``"blind"`` gives [q, q̇] (14-D, the hinge angle included): the door-opening generalisation experiment,
where the policy sees joints only, so nothing but the arm's own motion tells where the door is.

**Conditions.** Every condition starts at rest, the door closed, the arm in q_0 = (−1.1, 0.5, 0, −2.2, 1.7,
0) with the hook hanging 0.4 m from its approach point above the handle (nominal condition); a condition
moves the arm base in the floor plane by (Δx, Δy), toward the door and toward the hinge side: training,
the four offsets (0, 0), (0, 0.1), (0.1, 0), (0.1, 0.1) m (the original's). Test (``"test:j"``): j = 0..4
between the training ones, (0.05, 0.05), (0.05, 0), (0, 0.05), (0.1, 0.05), (0.05, 0.1); j = 5..8 beyond
them, (−0.05, 0.05), (−0.05, −0.05), (0.05, −0.05), (0.05, 0.15). (Beyond Δx = 0.1 the base is so close
to the door that the arm cannot follow the handle past about 0.7 rad.) Kwargs ``train_offsets`` /
``test_offsets`` replace either set.

**Cost** (the original's three terms; every derivative exact):

    l_t = ½ Σ_j wu_j u_j² + w_door r_t ½ (θ − θ*)² + w_ee,t Σ_(a,b) φ(p_a − p_b − o_ab),
    φ(d) = ½ l2 ‖d‖² + l1 √(α + ‖d‖²)      (``penalty="sqrt"``, default)
    φ(d) = ½ l2 ‖d‖² + ½ l1 log(α + ‖d‖²)  (``penalty="log"``),

with wu = 0.1 · 5e-5 / PR2_GAINS (the original's 0.1 × CostAction), w_door = 5, the quadratic ramp
r_t = ((t+1)/T)², θ* = −1.2 rad (the original aims at −1.0, which is the success threshold itself: a plan
that stops just short of its target would end on the threshold; we aim 0.2 rad beyond it); the waypoints
(the original's CostLinWP, l1 = 0.1, l2 = 1, α = 1e-5, w_ee = 1): for the first 25 % of the episode
(t < T/4) the approach, finger_tip → above_handle and finger_top → above_handle + (0, 0, 0.12) (the hook
hanging in the gap's plane; ×10 on its last step, t = T/4 − 1), afterwards the grip, finger_top →
handle_top and finger_tip → handle_bottom. The original states only "gripper tip → above the handle" for
the approach; the second point keeps the hook upright (with the tip alone iLQR brought the hook in
sideways, under the bar). CostLinWP offers both penalties; the default is the convex square-root one: with
the log one (``penalty="log"``), whose pull vanishes away from the target, iLQR got stuck in 1–2 of the 4
training conditions with the hook under the bar. The waypoint targets are door sites, so they move with
the door; the Hessian is exact.

**Success** (on x_{T−1}): the door open past 1 rad, θ < −1.0.

**Feasibility** (known model, ``ILQG(env, seed=0, max_iter=200)``, open loop, no MPC, from zero torques,
``learn`` of two iterations): all four training conditions succeed, the door ending at θ = −1.20, −1.21,
−1.18 and −1.21 rad (it passes −1 rad at t = 44, 75, 44 and 45; the hook reaches the handle and the door
starts moving at t ≈ 27). The first plans stopped at the 200-iteration limit, unconverged but successful
(plan costs 7.20, 11.86, 7.13, 8.46). All nine test conditions succeed the same way (111–200 iterations,
plan costs 6.2–9.4). On the shared, loaded 2-core machine (``nice -n 19``) the six plans of the four
training conditions and test:0..1 (two ``learn`` iterations each) took 402 s of wall time. Doing nothing
fails in all 13 conditions (the door stays shut, θ = 0).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs.core import CostTerms
from envs.door.model import (
    APPROACH_PAIRS,
    DOOR_MASS,
    GRIP_PAIRS,
    GRIP_PRESS,
    HINGE_DAMPING,
    HOOK_DROP,
    JOINTS,
    OBSERVATIONS,
    PR2_GAINS,
    SITES,
    SOLIMP,
    START_QPOS,
    TEST_OFFSETS,
    TRAIN_OFFSETS,
    door_xml,
)
from envs.mujoco_base import MujocoTrajectoryEnv

#: all waypoint pairs stacked (approach first): indices a, b and offsets, for one vectorised evaluation
PAIRS = APPROACH_PAIRS + GRIP_PAIRS
PAIR_A = np.array([a for a, _, _ in PAIRS])
PAIR_B = np.array([b for _, b, _ in PAIRS])
PAIR_OFFSET = np.array([off for _, _, off in PAIRS], dtype=np.float64)


class DoorEnv(MujocoTrajectoryEnv):
    """6-DoF PR2-style door opening (see the module docstring).

    :param horizon: steps per episode, T.
    :param train_offsets: ``(M, 2)`` arm-base offsets (Δx, Δy) of the training conditions [m].
    :param test_offsets: ``(M', 2)`` arm-base offsets of the test conditions [m].
    :param torque_limits: symmetric torque bounds of the six arm joints [N·m] (default 10·PR2_GAINS); the
        joint damping is these bounds / 2 rad/s.
    :param door_mass: mass of the door leaf [kg].
    :param hinge_damping: damping of the door hinge [N·m·s/rad].
    :param grip_press: how far the grip targets sit into the bar, from where the hook's axis would touch it [m].
    :param hinge_target: θ* of the door term [rad] (the door opens toward negative angles).
    :param door_weight: w_door, the weight of the door term (times the quadratic ramp).
    :param ee_weight: w_ee, the weight of the waypoint terms.
    :param approach_fraction: the share of the episode with the approach waypoint (then the grip waypoints).
    :param approach_multiplier: the approach weight's multiplier on its last step.
    :param l1: weight of the square-root (or log) term of the waypoint penalty.
    :param l2: weight of the quadratic term of the waypoint penalty.
    :param alpha: α inside the square root (or log).
    :param penalty: ``"sqrt"`` (convex ½ l2 d² + l1 √(α + d²), GPS ``evall1l2term``, default) or ``"log"``
        (½ l2 d² + ½ l1 log(α + d²), GPS ``evallogl2term``).
    :param action_weight: torque-cost scale; wu = action_weight / PR2_GAINS.
    :param success_angle: success needs θ < −success_angle at x_{T−1} [rad].
    :param solref: contact time constant [s] (≥ 2 timesteps for stability).
    :param solimp: MuJoCo contact impedance (dmin, dmax, width, midpoint, power).
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (joint angles and velocities only).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    def __init__(self, horizon: int = 100, train_offsets=None, test_offsets=None, torque_limits=None,
                 door_mass: float = DOOR_MASS, hinge_damping: float = HINGE_DAMPING, grip_press: float = GRIP_PRESS,
                 hinge_target: float = -1.2,
                 door_weight: float = 5.0, ee_weight: float = 1.0, approach_fraction: float = 0.25,
                 approach_multiplier: float = 10.0,
                 l1: float = 0.1, l2: float = 1.0, alpha: float = 1e-5, penalty: str = "sqrt",
                 action_weight: float = 5e-6,
                 success_angle: float = 1.0, solref: float = 0.02, solimp=SOLIMP, observation: str = "state",
                 render_mode: str | None = None, width: int = 480, height: int = 480) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        self.train_offsets = np.atleast_2d(np.asarray(TRAIN_OFFSETS if train_offsets is None else train_offsets,
                                                      dtype=np.float64))
        self.test_offsets = np.atleast_2d(np.asarray(TEST_OFFSETS if test_offsets is None else test_offsets,
                                                     dtype=np.float64))
        for name, off in (("train_offsets", self.train_offsets), ("test_offsets", self.test_offsets)):
            if off.ndim != 2 or off.shape[1] != 2 or len(off) == 0:
                raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got {off.shape}.")
        if penalty not in ("log", "sqrt"):
            raise ValueError(f"Unknown penalty {penalty!r}; use 'log' or 'sqrt'.")
        if not 0.0 < approach_fraction < 1.0:
            raise ValueError(f"approach_fraction must lie in (0, 1), got {approach_fraction}.")
        xml = door_xml(torque_limits, door_mass, hinge_damping, grip_press, solref, solimp, width, height)
        nv = len(JOINTS) + 1
        super().__init__(xml, 5, horizon, list(SITES), len(self.train_offsets), len(self.test_offsets), render_mode,
                         width, height, "view", None if observation == "state" else 2 * nv)
        self.observation = observation
        self.base_body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.base_position = self.model.body_pos[self.base_body_id].copy()
        self.hinge_index = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "door_hinge")
        self.start_qpos = np.array([*START_QPOS, 0.0])
        self.hinge_target = float(hinge_target)
        self.door_weight, self.ee_weight = float(door_weight), float(ee_weight)
        self.approach_steps = round(approach_fraction * self.horizon)
        self.approach_multiplier = float(approach_multiplier)
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.penalty = penalty
        self.action_weights = np.broadcast_to(action_weight / PR2_GAINS, (self.model.nu,)).copy()
        self.success_angle = float(success_angle)
        self.point_index = 2 * self.model.nv
        self._sl = slice(self.point_index, self.point_index + 3 * len(SITES))
        self._ramp, self._pair_w = self._weights(np.arange(self.horizon))
        # the same tables as Python floats for the one-step cost of env.step
        self._ramp_list, self._pair_w_list = self._ramp.tolist(), self._pair_w.tolist()
        self._pair_list = [(3 * int(a), 3 * int(b), tuple(off)) for a, b, off in zip(PAIR_A, PAIR_B, PAIR_OFFSET.tolist(),
                                                                                   strict=True)]
        self._wu_list = self.action_weights.tolist()

    # ----------------------------------------------------------------- conditions
    def base_offset(self, kind: str, index: int) -> np.ndarray:
        """The world displacement ``(3,)`` of the arm base in a condition."""
        off = self.train_offsets[index] if kind == "train" else self.test_offsets[index]
        return np.array([off[0], off[1], 0.0])

    def _configure_condition(self, kind, index):
        self.model.body_pos[self.base_body_id] = self.base_position + self.base_offset(kind, index)
        return self.start_qpos.copy(), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- cost and success
    def _weights(self, t: np.ndarray):
        """Per-step weights: the door ramp ``(K,)`` and the waypoint weight of each pair ``(K, 4)`` (the two
        approach pairs before T/4, ×``approach_multiplier`` on the last approach step, then the two grip pairs)."""
        t = np.asarray(t)
        ramp = self.door_weight * ((t + 1.0) / self.horizon) ** 2
        approach = t < self.approach_steps
        w_app = np.where(t == self.approach_steps - 1, self.approach_multiplier * self.ee_weight, self.ee_weight)
        w_app = np.where(approach, w_app, 0.0)
        w_grip = np.where(approach, 0.0, self.ee_weight)
        n_app = len(APPROACH_PAIRS)
        pair_w = np.concatenate([np.repeat(w_app[:, None], n_app, 1), np.repeat(w_grip[:, None], len(PAIRS) - n_app, 1)],
                                axis=1)
        return ramp, pair_w

    def _step_cost(self, x, u, t: int) -> float:
        """l_t of one state and action in plain floats (env.step's path; the same sum as the vectorised one)."""
        p = x[self._sl].tolist()
        l = 0.0
        for (ia, ib, off), w in zip(self._pair_list, self._pair_w_list[t], strict=True):
            if w == 0.0:
                continue
            s = sum((p[ia + i] - p[ib + i] - off[i]) ** 2 for i in range(3))
            tail = 0.5 * self.l1 * math.log(self.alpha + s) if self.penalty == "log" else self.l1 * math.sqrt(self.alpha + s)
            l += w * (0.5 * self.l2 * s + tail)
        dth = float(x[self.hinge_index]) - self.hinge_target
        effort = sum(w * v * v for w, v in zip(self._wu_list, u.tolist(), strict=True))
        return 0.5 * self._ramp_list[t] * dth * dth + l + 0.5 * effort

    def _cost_terms(self, X, U, t, derivatives):
        N, K, dX = X.shape
        if not derivatives and N == 1 and K == 1:
            return np.array([[self._step_cost(X[0, 0], U[0, 0], int(t[0]))]])
        ramp, pair_w = self._ramp[t], self._pair_w[t]  # per-step weights, tabulated at construction
        P = X[..., self._sl].reshape(N, K, len(SITES), 3)
        D = P[..., PAIR_A, :] - P[..., PAIR_B, :] - PAIR_OFFSET  # (N, K, pairs, 3)
        s = (D * D).sum(-1)
        psi = self.alpha + s
        log = self.penalty == "log"
        phi = 0.5 * self.l2 * s + (0.5 * self.l1 * np.log(psi) if log else self.l1 * np.sqrt(psi))
        dth = X[..., self.hinge_index] - self.hinge_target
        wu = self.action_weights
        l = 0.5 * ramp * dth * dth + (phi * pair_w).sum(-1) + 0.5 * ((U * U) @ wu)
        if not derivatives:
            return l
        # φ(d) with s = ‖d‖²: ∇φ = d·scale, ∇²φ = I·scale − outer·d dᵀ (exact, as envs.costs.point_penalty)
        if log:
            scale, outer = self.l2 + self.l1 / psi, 2.0 * self.l1 / psi ** 2
        else:
            root = np.sqrt(psi)
            scale, outer = self.l2 + self.l1 / root, self.l1 / (psi * root)
        scale, outer = scale * pair_w, outer * pair_w
        g = D * scale[..., None]
        H = np.eye(3) * scale[..., None, None] - outer[..., None, None] * D[..., :, None] * D[..., None, :]
        dU = U.shape[2]
        lx = np.zeros((N, K, dX))
        lxx = np.zeros((N, K, dX, dX))
        lx[..., self.hinge_index] = ramp * dth
        lxx[..., self.hinge_index, self.hinge_index] = ramp
        for j, (a, b) in enumerate(zip(PAIR_A, PAIR_B, strict=True)):
            ia, ib = self.point_index + 3 * a, self.point_index + 3 * b
            lx[..., ia:ia + 3] += g[..., j, :]
            lx[..., ib:ib + 3] -= g[..., j, :]
            lxx[..., ia:ia + 3, ia:ia + 3] += H[..., j, :, :]
            lxx[..., ib:ib + 3, ib:ib + 3] += H[..., j, :, :]
            lxx[..., ia:ia + 3, ib:ib + 3] -= H[..., j, :, :]
            lxx[..., ib:ib + 3, ia:ia + 3] -= H[..., j, :, :]
        luu = np.zeros((N, K, dU, dU))
        luu[..., np.arange(dU), np.arange(dU)] = wu
        return CostTerms(l, lx, wu * U, lxx, luu, np.zeros((N, K, dU, dX)))

    def door_open(self, X: np.ndarray) -> np.ndarray:
        """The success rule on states ``(..., dX)``: the hinge past −``success_angle``."""
        return np.asarray(X)[..., self.hinge_index] < -self.success_angle

    def _success(self, x_final):
        return bool(self.door_open(x_final))

    def _observation(self, x):
        if self.observation == "blind":
            return x[:2 * self.model.nv].copy()
        return x.copy()

    # ----------------------------------------------------------------- helpers
    def state_at(self, qpos, qvel=None) -> np.ndarray:
        """The state x of the joint configuration ``qpos`` (7: arm + hinge; velocities ``qvel``, default 0)
        in the current condition."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        data.qvel[:] = 0.0 if qvel is None else qvel
        return self.state_from_data(self.model, data)

    def hook_qpos(self, tip, hinge: float = 0.0, q_init=None, iterations: int = 300) -> np.ndarray:
        """Joint angles (7: arm + hinge) with the door at ``hinge`` and the hook hanging upright with its tip at
        the world point ``tip`` (``finger_top`` straight above it), for the current condition (damped least
        squares; contacts are not considered, check :meth:`site_positions` if it matters).

        :param tip: world position ``(3,)`` of ``finger_tip``.
        :param hinge: the door angle θ [rad].
        :param q_init: initial guess for the six arm joints (default: a grip posture of the nominal condition).
        :param iterations: iteration limit.
        """
        tip = np.asarray(tip, dtype=np.float64)
        goal = np.stack([tip + np.array([0.0, 0.0, HOOK_DROP]), tip])
        q = np.array(GRIP_SEED if q_init is None else q_init, dtype=np.float64)
        data = mujoco.MjData(self.model)
        data.qpos[6] = hinge
        for _ in range(iterations):
            data.qpos[:6] = q
            pos, jacs = self._site_kinematics(self.model, data)
            err = (goal - pos[:2]).ravel()
            if np.max(np.abs(err)) < 1e-10:
                break
            J = jacs[:2, :, :6].reshape(6, 6)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
        return np.array([*q, hinge])

    def door_sites(self, hinge: float) -> np.ndarray:
        """World positions ``(3, 3)`` of ``above_handle``, ``handle_top`` and ``handle_bottom`` with the door at
        ``hinge``."""
        data = mujoco.MjData(self.model)
        data.qpos[6] = hinge
        return self._site_kinematics(self.model, data)[0][2:]

    def grip_qpos(self, hinge: float, q_init=None) -> np.ndarray:
        """Joint angles (7) with the door at ``hinge`` and the hook on its grip targets (``finger_top`` on
        ``handle_top``, ``finger_tip`` on ``handle_bottom``), for the current condition.

        :param hinge: the door angle θ [rad].
        :param q_init: initial guess for the six arm joints.
        """
        return self.hook_qpos(self.door_sites(hinge)[2], hinge, q_init)


#: a grip posture of the nominal condition with the door closed (the seed of :meth:`DoorEnv.grip_qpos`)
GRIP_SEED = (-0.99, 0.62, 0.05, -1.06, 0.44, -0.04)
