"""Shared machinery of the peg-insertion envs (``gps/Insertion2D-v0``, ``gps/Insertion3D-v0``).

An arm holds a peg with two end-effector sites, ``peg_tip`` and ``peg_base``; a hole (a slot in 2-D)
is fixed in the world. A condition moves the arm's base body by an offset (GPS: "the arm base is shifted
relative to a fixed hole"), so the start joint configuration is the same for every condition while the
start end-effector points, which are part of the state, differ.

Cost (GPS ``CostFK`` with ``evallogl2term``, per point, plus ``CostAction``), on the EE points of the state:

    l_t = w_t Σ_{k ∈ {tip, base}} [½ l2 s_k + ½ l1 log(α + s_k)] + ½ Σ_j wu_j u_j²,   s_k = Σ_i wp_ki d_ki²,

(wp = 1 in 2-D, (2, 2, 1) per point in 3-D) with d_tip = p_tip − (centre of the hole floor) and
d_base = p_base − (the peg base's position when the peg stands fully inserted, i.e. the floor centre
raised by the peg length). w_t = 1 for t < T−1 and
``final_multiplier`` at t = T−1. The Hessian is the exact second derivative (see
:func:`envs.costs.point_penalty`; ``penalty="sqrt"`` swaps the log for the convex √(α + d²) term).

Success, on x_{T−1}: the peg tip is inside the hole's opening (horizontally) and at most
``success_depth`` = 0.06 m above the hole floor (so at least 4 cm deep in the 10 cm hole), and not more
than 2 cm below it (a state the walls make impossible, ruled out for hand-made states).
"""

from __future__ import annotations

import mujoco
import numpy as np

from envs.costs import ee_point_cost
from envs.mujoco_base import MujocoTrajectoryEnv

OBSERVATIONS = ("state", "blind")
UP = np.array([0.0, 0.0, 1.0])


class InsertionEnv(MujocoTrajectoryEnv):
    """Peg insertion behind the trajectory protocol (see the module docstring).

    :param xml: the MJCF model; it must have sites ``peg_tip`` and ``peg_base`` and the base body.
    :param base_body: name of the body that the conditions move.
    :param start_qpos: the start joint configuration (the same for every condition), at rest.
    :param hole_floor: world position of the centre of the hole floor (the tip's target).
    :param hole_half_widths: half the opening of the hole along world x and y (the success test).
    :param peg_length: distance from ``peg_tip`` to ``peg_base``.
    :param offset_axes: ``(2, 3)`` world directions of the two offset coordinates of a condition.
    :param train_offsets: ``(M, 2)`` base offsets of the training conditions.
    :param test_offsets: ``(M', 2)`` base offsets of the test conditions.
    :param horizon: steps per episode.
    :param frame_skip: MuJoCo steps per env step.
    :param l1: weight of the log term.
    :param l2: weight of the quadratic term.
    :param alpha: α of the log term.
    :param final_multiplier: w_{T−1}.
    :param action_weights: ``wu`` per actuator.
    :param point_weights: per-coordinate weights of the two points, broadcastable to ``(2, 3)``.
    :param penalty: ``"log"`` (GPS) or ``"sqrt"`` (convex variant).
    :param success_depth: the tip must end at most this high above the hole floor.
    :param observation: ``"state"`` or ``"blind"`` (joint angles and velocities only).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: image width.
    :param height: image height.
    :param camera: camera name.
    :param mouth_half_widths: half the opening at the surface (wider than the hole where a chamfer widens
        the mouth); default ``hole_half_widths``.
    """

    def __init__(self, xml: str, base_body: str, start_qpos, hole_floor, hole_half_widths, peg_length: float,
                 offset_axes, train_offsets, test_offsets, horizon: int, frame_skip: int, l1: float, l2: float,
                 alpha: float, final_multiplier: float, action_weights, point_weights, penalty: str,
                 success_depth: float, observation: str, render_mode: str | None, width: int, height: int,
                 camera: str, mouth_half_widths=None) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        if penalty not in ("log", "sqrt"):
            raise ValueError(f"Unknown penalty {penalty!r}; use 'log' or 'sqrt'.")
        self.train_offsets = np.atleast_2d(np.asarray(train_offsets, dtype=np.float64))
        self.test_offsets = np.atleast_2d(np.asarray(test_offsets, dtype=np.float64))
        for name, off in (("train_offsets", self.train_offsets), ("test_offsets", self.test_offsets)):
            if off.ndim != 2 or off.shape[1] != 2 or len(off) == 0:
                raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got {off.shape}.")
        probe = mujoco.MjModel.from_xml_string(xml)
        obs_dim = None if observation == "state" else 2 * probe.nv
        super().__init__(xml, frame_skip, horizon, ["peg_tip", "peg_base"], len(self.train_offsets),
                         len(self.test_offsets), render_mode, width, height, camera, obs_dim)
        self.observation = observation
        self.base_body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, base_body)
        if self.base_body_id < 0:
            raise ValueError(f"The model has no body {base_body!r}.")
        self.base_position = self.model.body_pos[self.base_body_id].copy()
        self.offset_axes = np.asarray(offset_axes, dtype=np.float64)
        self.start_qpos = np.asarray(start_qpos, dtype=np.float64)
        self.hole_floor = np.asarray(hole_floor, dtype=np.float64)
        self.hole_half_widths = np.asarray(hole_half_widths, dtype=np.float64)
        self.mouth_half_widths = self.hole_half_widths if mouth_half_widths is None else \
            np.asarray(mouth_half_widths, dtype=np.float64)
        self.peg_length = float(peg_length)
        #: target EE points (tip, base): the peg standing fully inserted
        self.targets = np.stack([self.hole_floor, self.hole_floor + self.peg_length * UP])
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.final_multiplier = float(final_multiplier)
        #: w_t of every step (a table, so the one-step cost of env.step indexes it instead of computing it)
        self._time_weights = np.where(np.arange(self.horizon) == self.horizon - 1, self.final_multiplier, 1.0)
        self.action_weights = np.broadcast_to(np.asarray(action_weights, dtype=np.float64), (self.model.nu,)).copy()
        self.point_weights = np.broadcast_to(np.asarray(point_weights, dtype=np.float64), (2, 3)).copy()
        self.penalty = penalty
        self.success_depth = float(success_depth)
        self.point_index = 2 * self.model.nv

    # ----------------------------------------------------------------- conditions
    def base_offset(self, kind: str, index: int) -> np.ndarray:
        """The world displacement ``(3,)`` of the arm base in a condition."""
        off = self.train_offsets[index] if kind == "train" else self.test_offsets[index]
        return off @ self.offset_axes

    def _configure_condition(self, kind, index):
        self.model.body_pos[self.base_body_id] = self.base_position + self.base_offset(kind, index)
        return self.start_qpos.copy(), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- cost and success
    def _cost_terms(self, X, U, t, derivatives):
        return ee_point_cost(X, U, self.point_index, self.targets, self._time_weights[t], self.action_weights, self.l1,
                             self.l2, self.alpha, self.point_weights, self.penalty, derivatives)

    def tip_in_hole(self, X: np.ndarray) -> np.ndarray:
        """The success rule on states ``(..., dX)``: tip inside the opening, ≤ ``success_depth`` above the floor."""
        tip = np.asarray(X)[..., self.point_index:self.point_index + 3]
        rel = tip - self.hole_floor
        inside = np.all(np.abs(rel[..., :2]) <= self.hole_half_widths, axis=-1)
        return inside & (rel[..., 2] <= self.success_depth) & (rel[..., 2] >= -0.02)

    def _success(self, x_final):
        return bool(self.tip_in_hole(x_final))

    def _observation(self, x):
        if self.observation == "blind":
            return x[:2 * self.model.nv].copy()
        return x.copy()

    # ----------------------------------------------------------------- helpers
    #: initial guess of :meth:`upright_qpos` (subclasses set one near their inserted posture)
    ik_seed: tuple[float, ...] | None = None

    def upright_qpos(self, tip, q_init=None, iterations: int = 300) -> np.ndarray:
        """Joint angles that hold the peg upright with its tip at the world point ``tip``, for the current
        condition (damped least squares on both EE sites; check :meth:`site_positions` if it matters).

        :param tip: world position ``(3,)`` of the peg tip.
        :param q_init: initial guess (default :attr:`ik_seed`, else the start configuration).
        :param iterations: iteration limit.
        """
        tip = np.asarray(tip, dtype=np.float64)
        goal = np.stack([tip, tip + self.peg_length * UP])
        seed = self.ik_seed if self.ik_seed is not None else self.start_qpos
        q = np.array(seed if q_init is None else q_init, dtype=np.float64)
        data = mujoco.MjData(self.model)
        for _ in range(iterations):
            data.qpos[:] = q
            pos, jacs = self._site_kinematics(self.model, data)
            err = (goal - pos).ravel()
            if np.max(np.abs(err)) < 1e-10:
                break
            J = jacs.reshape(6, -1)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
        return q

    def inserted_qpos(self, depth: float = 0.0, q_init=None) -> np.ndarray:
        """Joint angles with the peg upright in the hole, its tip ``depth`` above the floor (0: fully inserted)."""
        return self.upright_qpos(self.hole_floor + depth * UP, q_init)

    def state_at(self, qpos, qvel=None) -> np.ndarray:
        """The state x of the joint configuration ``qpos`` (velocities ``qvel``, default 0) in the current condition."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        data.qvel[:] = 0.0 if qvel is None else qvel
        return self.state_from_data(self.model, data)
