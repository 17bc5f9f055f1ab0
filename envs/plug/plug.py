"""Power-plug insertion (``gps/Plug-v0``): a 7-DoF PR2-style arm pushes a two-pin plug into a wall outlet.

PILQR's real PR2 task (the PR2, plug already in its gripper, inserts it into a wall socket), as a MuJoCo
model written for this project (the MJCF and its dimensions are in :mod:`envs.plug.model`).

**Model.** MuJoCo, gravity off (the PR2's gravity compensation), Euler integrator, timestep 0.01 s,
``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). The arm follows the PR2's right arm (as the peg task's
arm): shoulder pan (about z), shoulder lift (y, 0.1 m out from the pan axis), upper-arm roll (x), a 0.4 m
upper arm, elbow flex (y), forearm roll (x), a 0.32 m forearm, wrist flex (y), wrist roll (x), and a
0.16 m gripper (palm and two fingers) whose tool frame points along the hand's x axis. Masses (kg):
shoulder 3.0 (pan link) and 1.0 (lift link), upper arm 2.0, elbow 0.5, forearm 1.2, wrist 0.3, palm 0.5,
fingers 0.1 each, plug 0.11. The shoulder sits at (0, 0, 0.75) in the nominal condition, on a pedestal.
Torques are bounded to ±10·PR2_GAINS N·m, PR2_GAINS = (3.09, 1.08, 0.393, 0.674, 0.111, 0.152, 0.098),
i.e. ±(30.9, 10.8, 3.93, 6.74, 1.11, 1.52, 0.98); joint damping is the bound / (2 rad/s) and every joint
has 0.03 kg·m² armature (as the peg task). Joints are unlimited.

**Plug.** Held in the gripper, pins along the tool's x axis: a housing box 30 × 40 × 24 mm (x × y × z)
between the fingertips, and two round pins (capsules of radius 2 mm: 4 mm pins, Europlug-like) 19 mm
long and 19 mm apart (side by side, along the tool's y), tips rounded. Three EE sites: ``tip_left`` and
``tip_right`` (the pin tips) and ``plug_face`` (the centre of the housing's front face, between the pins'
roots).

**Wall and outlet.** A wall whose face is the plane x = 0.8 (facing the arm), the outlet centred at
(0.8, 0, 0.45): two square holes ("slots"), 19 mm apart like the pins, (4 + 2c) mm across with
c = ``clearance`` = 0.25 mm between the pin and each hole wall (kwarg), 25 mm deep (deeper than the pins,
so the plug is fully inserted when its housing meets the wall). The face around and between the holes is
made of five boxes, 25 mm thick, on a 5 cm back wall; the wall reaches 0.6 m beyond the outlet in every
direction (a 70 × 62 mm cover plate round the outlet is drawn only). ``chamfer`` (kwarg, default 0: square
edges) bevels each hole's mouth at 45°, as real outlets are: the opening is ``chamfer`` wider on every side at the
face and narrows to the hole ``chamfer`` deep (four rotated boxes per hole on face boxes round the wider opening;
the design note's "optional 1 mm chamfer"). Every arm and plug geom collides with
the wall (not with the arm). Contacts (``condim=1``, frictionless by default; ``condim=3`` with
``friction`` is an option): ``solref = (0.02, 1)`` and ``solimp = (0.0001, 0.99, 0.001, 0.5, 2)``: the
impedance rises over the first 1 mm of penetration, five times faster than in the peg tasks (whose 5 mm
ramp lets pins sink millimetres into a wall, which would make a sub-millimetre clearance meaningless).

*How tight.* The time constant cannot go below two timesteps (0.02 s) at dt 0.01, and with it the contact
gives way by about 0.35–0.6 mm under the arm's full torque whatever the impedance ramp (1 mm, 0.5 mm,
0.2 mm and dmax 0.999 all measured alike): that compliance, not the geometry, bounds how tight the fit
can be. We take c = 0.25 mm (a 4.5 mm hole for a 4 mm pin; real sockets leave about 0.4 mm), below
that compliance, so the fit is as tight as the contact can resolve. Smaller clearances (0.1, 0.05 mm)
simulate just as stably but are not tighter in effect. A 0.5 mm ramp made iLQR jam in one training
condition, the 1 mm one did not. ``tests/test_plug.py`` pushes at full torque for whole episodes: inserted
pins pushed sideways or twisted press ≤ 0.9 mm into the hole walls and stay in their holes; pins pushed onto
the face, the divider between the holes or a hole's rim sink ≤ 1.9 mm (the face is 25 mm thick) and do not
go in; the plug pushed home stops at its housing. Nothing tunnels; states stay finite.

**State** (32-D, the PR2 interface's layout): x = [q (7), q̇ (7), p_tip_left, p_tip_right, p_face (9),
ṗ (9)], world coordinates. **Action**: the seven joint torques. **Observation**: ``observation="state"``
(default) gives x; ``"blind"`` gives [q, q̇] (14-D): nothing tells where the outlet is relative to the arm.

**Conditions.** Every condition starts at rest in q_0 = (0.45, 1.24, 0.64, −1.46, −0.27, 0.01, 0.07): in
the nominal condition the plug stands in front of the outlet, its tips 8 cm from the wall, turned 0.2 rad
(yaw) and 0.15 rad (pitch) away from the insertion axis. A condition moves the arm base parallel to the
wall by (Δy, Δz). Training: the four corners (±0.05, ±0.05) m. Test (``"test:j"``): j = 0..4 the centre
and the edge midpoints (0, 0), (±0.05, 0), (0, ±0.05) (between), j = 5..8 the points (±0.08, 0),
(0, ±0.08) (beyond). Kwargs ``train_offsets`` / ``test_offsets`` replace either set.

**Cost** (GPS ``CostFK`` with ``evallogl2term`` plus ``CostAction``):

    l_t = w_t Σ_k [½ l2 ‖d_k‖² + ½ l1 log(α + ‖d_k‖²)] + ½ Σ_j wu_j u_j²,   d_k = p_k − p*_k,t

on the two pin tips (targets: their positions when fully inserted, 19 mm deep on the holes' axes) and the
housing face (target: the outlet face between the holes; it keeps the plug square to the wall, which two
points alone do not), l1 = 0.1, l2 = 10, α = 1e-5, w_t = 1 for t < T−1 and ``final_multiplier`` = 10 at
t = T−1, wu = 1e-3 / PR2_GAINS. For the first ``approach_steps`` = 40 steps the targets are moved
``standoff`` = 5 mm in front of the wall (a pre-insertion waypoint: the plug square and aligned just in
front of the outlet): without it iLQR brought the plug in at an angle and jammed one pin on a rim in one
or two of the four training conditions. From t = ``approach_steps`` the targets are the inserted ones; with
``insertion_steps`` = n > 0 (kwarg, default 0) they move there from the waypoint in n equal steps instead
(``PIN_LENGTH + standoff``, 24 mm by default, in n·dt: an insertion path; why it was tried, and what it did and did
not do for PILQR: results/pilqr.md, Reading). Exact derivatives (:func:`envs.costs.ee_point_cost`, whose targets may
move per step).

**Success** (on x_{T−1}): both pin tips inside their holes (each within 2 + c mm of its hole's axis in y
and z) and at least 15 mm deep (within 4 mm of full insertion), not beyond the 25 mm hole.

**Feasibility** (known model, from zero torques, one agent per condition, ``learn`` of two iterations:
plan, then execute). With MPC, ``ILQG(env, seed=0, max_iter=200, mpc_replan_every=10, mpc_iterations=20)``,
all four training conditions succeed, both pins ending fully inserted (19.0 mm deep, within 0.02 mm of the
hole axes; executed costs −183.4, −133.0, −183.3, −169.1; 23–62 s of wall time per condition on the shared
2-core machine, ``nice -n 19``), and so do all nine test conditions. Open loop (``mpc_replan_every=None``)
three succeed: in condition 1 the line search stalls at iteration 58 with the plug still 3 cm out at
t = 39, and the right pin ends 14.6 mm deep, 0.4 mm short (the first plans: 109, 58, 94 and 200
iterations, only the first and third converged). The contact
matters: open loop, test:1 and test:4 jam with the pins 6.5–10.5 mm deep pressed ~1 mm into the hole
walls (test:4's plan converged there: a local minimum), the other seven test conditions succeed. (An
earlier version of the solver succeeded open loop in all four training conditions and jammed in
test:1 and test:8.) Doing nothing fails in all 13 conditions (the plug stays 7–8 cm in front of the wall).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs.costs import ee_point_cost
from envs.mujoco_base import MujocoTrajectoryEnv
from envs.plug.model import (
    HOLE_DEPTH,
    JOINTS,
    OBSERVATIONS,
    OUTLET_Z,
    PIN_LENGTH,
    PIN_RADIUS,
    PIN_SPACING,
    PR2_GAINS,
    SITES,
    SOLIMP,
    START_QPOS,
    SUCCESS_DEPTH,
    TEST_OFFSETS,
    TRAIN_OFFSETS,
    WALL_X,
    plug_xml,
)


class PlugEnv(MujocoTrajectoryEnv):
    """7-DoF PR2-style power-plug insertion (see the module docstring).

    :param horizon: steps per episode, T.
    :param clearance: gap between a pin and each wall of its hole [m] (the holes are 2·(0.002 + clearance) across).
    :param train_offsets: ``(M, 2)`` arm-base offsets (Δy, Δz) of the training conditions [m].
    :param test_offsets: ``(M', 2)`` arm-base offsets of the test conditions [m].
    :param torque_limits: symmetric torque bounds of the seven joints [N·m] (default 10·PR2_GAINS); the joint
        damping is these bounds / 2 rad/s.
    :param l1: weight of the log term of the EE cost.
    :param l2: weight of the quadratic term of the EE cost.
    :param alpha: α inside the log.
    :param final_multiplier: weight of the EE cost at t = T−1 (1 before).
    :param action_weight: torque-cost scale; wu = action_weight / PR2_GAINS.
    :param face_weight: weight of the housing-face point relative to the pin tips (0: tips only).
    :param approach_steps: for t < approach_steps the targets are the inserted ones moved ``standoff`` in front
        of the wall face (the tips ``standoff`` in front of the holes), a pre-insertion waypoint; 0: none.
    :param standoff: the approach waypoint's distance from the wall [m].
    :param penalty: ``"log"`` (GPS, default) or ``"sqrt"`` (convex √(α + d²) instead of the log).
    :param success_depth: the tips must be at least this deep in the holes [m].
    :param condim: MuJoCo contact dimensionality (1: frictionless, 3: with friction).
    :param friction: sliding friction coefficient (used with ``condim=3``).
    :param solref: contact time constant [s] (≥ 2 timesteps for stability).
    :param solimp: MuJoCo contact impedance (dmin, dmax, width, midpoint, power).
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (joint angles and velocities only).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    :param chamfer: 45° bevel of the holes' mouths [m] (0: square edges, the default; at most 5 mm and less than
        half the divider between the holes): a mouth ``2·chamfer`` wider than the hole, narrowing to it ``chamfer``
        deep, as real outlets have.
    :param insertion_steps: after the approach, the targets move from the approach waypoint to full insertion in
        equal steps over this many steps (an insertion path, as a scripted robot plug-in follows) instead of jumping
        there at once (0, the default).
    """

    def __init__(self, horizon: int = 100, clearance: float = 0.00025, train_offsets=None, test_offsets=None,
                 torque_limits=None, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 1e-3, face_weight: float = 1.0,
                 approach_steps: int = 40, standoff: float = 0.005,
                 penalty: str = "log", success_depth: float = SUCCESS_DEPTH, condim: int = 1, friction: float = 0.3,
                 solref: float = 0.02, solimp=SOLIMP, observation: str = "state", render_mode: str | None = None,
                 width: int = 480, height: int = 480, chamfer: float = 0.0, insertion_steps: int = 0) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        if penalty not in ("log", "sqrt"):
            raise ValueError(f"Unknown penalty {penalty!r}; use 'log' or 'sqrt'.")
        self.train_offsets = np.atleast_2d(np.asarray(TRAIN_OFFSETS if train_offsets is None else train_offsets,
                                                      dtype=np.float64))
        self.test_offsets = np.atleast_2d(np.asarray(TEST_OFFSETS if test_offsets is None else test_offsets,
                                                     dtype=np.float64))
        for name, off in (("train_offsets", self.train_offsets), ("test_offsets", self.test_offsets)):
            if off.ndim != 2 or off.shape[1] != 2 or len(off) == 0:
                raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got {off.shape}.")
        xml = plug_xml(clearance, condim, friction, solref, solimp, torque_limits, width, height, chamfer)
        super().__init__(xml, 5, horizon, list(SITES), len(self.train_offsets), len(self.test_offsets), render_mode,
                         width, height, "view", None if observation == "state" else 2 * len(JOINTS))
        self.observation = observation
        self.clearance, self.chamfer = float(clearance), float(chamfer)
        self.hole_half_width = PIN_RADIUS + self.clearance
        self.base_body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.base_position = self.model.body_pos[self.base_body_id].copy()
        self.start_qpos = np.asarray(START_QPOS, dtype=np.float64)
        #: the hole axes' points at the wall face, (2, 3): left, right
        self.hole_mouths = np.array([[WALL_X, PIN_SPACING / 2, OUTLET_Z], [WALL_X, -PIN_SPACING / 2, OUTLET_Z]])
        #: target EE points (tip_left, tip_right, plug_face): the plug fully inserted
        self.targets = np.vstack([self.hole_mouths + np.array([PIN_LENGTH, 0.0, 0.0]), [[WALL_X, 0.0, OUTLET_Z]]])
        #: the approach targets (for t < approach_steps): the same points ``standoff`` in front of the wall
        self.approach_steps, self.standoff = int(approach_steps), float(standoff)
        self.approach_targets = self.targets - np.array([PIN_LENGTH + self.standoff, 0.0, 0.0])
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.final_multiplier = float(final_multiplier)
        self.action_weights = np.broadcast_to(action_weight / PR2_GAINS, (self.model.nu,)).copy()
        self.point_weights = np.array([[1.0] * 3, [1.0] * 3, [face_weight] * 3])
        self.penalty = penalty
        self.success_depth = float(success_depth)
        self.point_index = 2 * self.model.nv
        steps = np.arange(self.horizon)
        self._wt = np.where(steps == self.horizon - 1, self.final_multiplier, 1.0)  #: w_t
        if int(insertion_steps) != insertion_steps or insertion_steps < 0:
            raise ValueError(f"insertion_steps must be a whole number >= 0 (0: the targets jump to full insertion), got "
                             f"{insertion_steps!r}.")
        self.insertion_steps = int(insertion_steps)
        #: the share of the way from the approach targets to the inserted ones at each step: 0 during the approach,
        #: then 1/n, 2/n, ..., 1 over ``insertion_steps`` = n steps (1 at once for n = 0)
        share = np.clip((steps - self.approach_steps + 1) / max(self.insertion_steps, 1), 0.0, 1.0)
        self._targets_t = self.approach_targets + share[:, None, None] * (self.targets - self.approach_targets)
        self._targets_t[share == 1.0] = self.targets  # exact at full insertion (a + 1·(b − a) may miss b by a bit)
        # the same tables as Python floats for the one-step cost of env.step
        self._targets_list, self._wt_list = self._targets_t.reshape(self.horizon, 9).tolist(), self._wt.tolist()
        self._point_w_list, self._wu_list = self.point_weights.ravel().tolist(), self.action_weights.tolist()

    # ----------------------------------------------------------------- conditions
    def base_offset(self, kind: str, index: int) -> np.ndarray:
        """The world displacement ``(3,)`` of the arm base in a condition (parallel to the wall)."""
        off = self.train_offsets[index] if kind == "train" else self.test_offsets[index]
        return np.array([0.0, off[0], off[1]])

    def _configure_condition(self, kind, index):
        self.model.body_pos[self.base_body_id] = self.base_position + self.base_offset(kind, index)
        return self.start_qpos.copy(), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- cost and success
    def _step_cost(self, x, u, t: int) -> float:
        """l_t of one state and action in plain floats (env.step's path; the same sum as the vectorised one)."""
        p = x[self.point_index:self.point_index + 9].tolist()
        target, w = self._targets_list[t], self._point_w_list
        pen = 0.0
        for k in (0, 3, 6):
            s = sum(w[k + i] * (p[k + i] - target[k + i]) ** 2 for i in range(3))
            tail = 0.5 * self.l1 * math.log(self.alpha + s) if self.penalty == "log" else self.l1 * math.sqrt(self.alpha + s)
            pen += 0.5 * self.l2 * s + tail
        effort = sum(wu * v * v for wu, v in zip(self._wu_list, u.tolist(), strict=True))
        return self._wt_list[t] * pen + 0.5 * effort

    def _cost_terms(self, X, U, t, derivatives):
        t = np.asarray(t)
        if not derivatives and X.shape[0] == 1 and X.shape[1] == 1:
            return np.array([[self._step_cost(X[0, 0], U[0, 0], int(t[0]))]])
        if not derivatives:  # the same sum without the derivative arrays
            N, K = X.shape[:2]
            D = X[..., self.point_index:self.point_index + 9].reshape(N, K, 3, 3) - self._targets_t[t]
            sq = (self.point_weights * D * D).sum(-1)
            psi = self.alpha + sq
            pen = 0.5 * self.l2 * sq + (0.5 * self.l1 * np.log(psi) if self.penalty == "log" else self.l1 * np.sqrt(psi))
            return self._wt[t] * pen.sum(-1) + 0.5 * ((U * U) @ self.action_weights)
        return ee_point_cost(X, U, self.point_index, self._targets_t[t], self._wt[t], self.action_weights, self.l1,
                             self.l2, self.alpha, self.point_weights, self.penalty, derivatives)

    def inserted(self, X: np.ndarray) -> np.ndarray:
        """The success rule on states ``(..., dX)``: both tips inside their holes and ≥ ``success_depth`` deep."""
        tips = np.asarray(X)[..., self.point_index:self.point_index + 6].reshape(*np.shape(X)[:-1], 2, 3)
        rel = tips - self.hole_mouths
        inside = np.all(np.abs(rel[..., 1:]) <= self.hole_half_width, axis=-1)
        deep = (rel[..., 0] >= self.success_depth) & (rel[..., 0] <= HOLE_DEPTH)
        return np.all(inside & deep, axis=-1)

    def _success(self, x_final):
        return bool(self.inserted(x_final))

    def _observation(self, x):
        if self.observation == "blind":
            return x[:2 * self.model.nv].copy()
        return x.copy()

    # ----------------------------------------------------------------- helpers
    def plug_qpos(self, depth: float, lateral=(0.0, 0.0), q_init=None, iterations: int = 300) -> np.ndarray:
        """Joint angles with the plug square to the wall, its pins ``depth`` deep in the holes (0: tips at the
        wall face; ``PIN_LENGTH``: fully inserted; negative: in front of the wall), shifted by ``lateral`` (Δy, Δz)
        from the holes' axes, for the current condition (damped least squares on the three EE sites).

        :param depth: insertion depth of the pin tips [m].
        :param lateral: (Δy, Δz) offset of the plug from the outlet's axis [m].
        :param q_init: initial guess (default: an inserted posture of the nominal condition).
        :param iterations: iteration limit.
        """
        shift = np.array([depth - PIN_LENGTH, lateral[0], lateral[1]])
        goal = self.targets + shift
        q = np.array(INSERTED_SEED if q_init is None else q_init, dtype=np.float64)
        data = mujoco.MjData(self.model)
        for _ in range(iterations):
            data.qpos[:] = q
            pos, jacs = self._site_kinematics(self.model, data)
            err = (goal - pos).ravel()
            if np.max(np.abs(err)) < 1e-11:
                break
            q = q + np.linalg.lstsq(jacs.reshape(9, -1), err, rcond=1e-10)[0]
        return q

    def state_at(self, qpos, qvel=None) -> np.ndarray:
        """The state x of the joint configuration ``qpos`` (velocities ``qvel``, default 0) in the current condition."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        data.qvel[:] = 0.0 if qvel is None else qvel
        return self.state_from_data(self.model, data)


#: an inserted posture of the nominal condition (the seed of :meth:`PlugEnv.plug_qpos`)
INSERTED_SEED = (0.0, 0.3, 0.0, -1.0, 0.0, 0.7, 0.0)
