"""Planar 2-link reacher (``gps/Reacher-v0``): bring the fingertip to a target point.

This is the reacher of the PILQR paper's generalisation test: a policy is trained on a few fixed
targets and tested on 300 held-out random ones, so the target is part of the state and of the
observation.

**Model.** MuJoCo, Euler integrator, timestep 0.01 s, ``frame_skip`` 5 (dt = 0.05 s), T = 50 (2.5 s; the
original GPS reacher used T = 50). The arm lies in the horizontal x–y plane (z up) like Gymnasium's and
the original GPS ``reacher.xml``: two links of 0.1 m (capsules of radius 0.01 m, 0.1 kg each) on hinges
about z; the fingertip (site and a 0.01 m visual sphere) sits 0.11 m along the second link, so the tip
reaches radii 0.018–0.21 m from the shoulder at the origin. Gravity is off (it would act along the hinge
axes and do nothing). Shoulder unlimited; elbow limited to ±3.0 rad (as in the original). Joint damping
0.25 N·m·s/rad and armature 0.05 kg·m² per joint; torques within ±1 N·m (``motor``, gear 1). That gives
about 20 rad/s² of acceleration, a top speed of τ_max/damping = 4 rad/s and a velocity time constant of
about 0.2 s: a half turn takes about 1 s. No geom collides with anything (a free arm).

**State** (16-D), the GPS state of :class:`envs.mujoco_base.MujocoTrajectoryEnv` with two EE sites, the
fingertip and the target: x = [q (2), q̇ (2), p_tip (3), p_target (3), ṗ_tip (3), ṗ_target (3)], world
coordinates. The target is a site on a static body, so p_target = (x*, y*, 0) is a constant part of the
state (its Jacobian is zero and ṗ_target ≡ 0): the target is in the state as it was in the original
(whose EE points were the model's sites), and a time-varying linear controller or a network sees it.
The z entries are always 0 (the arm plane); the target entries always come from the condition (a state
given to ``reset(options={"state": x})`` keeps its own only until the first step). **Action**: the two
joint torques.
**Observation**: ``observation="state"`` (default) gives x; ``"blind"`` gives [q, q̇, p_tip, ṗ_tip] (10-D),
no target: every condition then looks the same at t = 0.

**Conditions.** Every condition starts at rest with the arm stretched along +x, q_0 = (0, 0) (tip at
(0.21, 0)); the condition sets the target. Training: 8 fixed targets at angles 22.5° + k·45°
(k = 0..7) with radii alternating 0.09 m and 0.16 m (two rings of four); ``train_rings=n`` gives n staggered
rings of 8 from 0.06 m to 0.18 m instead (:func:`ring_targets`; MDGPS uses 4, 32 targets, for its network to
generalise from). Test (``"test:j"``):
``num_test_conditions`` = 300 targets drawn once from ``test_seed``, uniform by area in the annulus
0.05 m ≤ r ≤ 0.19 m (every one at least 0.02 m from the start tip). Kwargs ``train_targets`` /
``test_targets`` replace either set.

**Cost** (GPS ``CostFK`` with ``evallogl2term`` plus ``CostAction``), d = p_tip − p_target:

    l_t = w_t [½ l2 ‖d‖² + ½ l1 log(α + ‖d‖²)] + ½ wu ‖u‖²,

l1 = 0.1, l2 = 10, α = 1e-5, w_t = 1 for t < T−1 and ``final_multiplier`` = 10 at t = T−1, wu = 0.01;
p_target is the condition's target (the one stored in the state).
``penalty="sqrt"`` swaps the log for l1 √(α + ‖d‖²); with ``l1=1, l2=0`` and a small α that is the
(smoothed) pure L2 norm of the MDGPS reacher (``mjc_reacher_images``). Exact derivatives
(:func:`envs.costs.ee_point_cost`).

**Success** (on x_{T−1}): the fingertip within ``success_radius`` = 0.02 m of the target.

**Feasibility** (known model, ``ILQG(env, seed=0, max_iter=100)``, open loop, no MPC, from zero torques,
``learn`` of two iterations): all eight training targets succeed, the fingertip ending under 0.05 mm from
the target; the first plan converges in 21–62 solver iterations (plan costs −30.9 to −23.0). Test targets
test:0..3 succeed the same way (23–44 iterations). The twelve conditions' plans (two ``learn`` iterations)
took 11–39 s of wall time on the shared 2-core machine (``nice -n 19``), depending on its load. Doing
nothing fails on all 308 conditions (the tip stays at (0.21, 0), at least 0.02 m from every target).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs.costs import ee_point_cost
from envs.mujoco_base import MujocoTrajectoryEnv

XML = """
<mujoco model="reacher">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.8 0.8 0.78" rgb2="0.7 0.7 0.68" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 0 1" damping="{damping}" armature="{armature}"/>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0 -0.3 1.2" dir="0 0.25 -1" directional="true" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
    <camera name="top" pos="0 0 0.62" xyaxes="1 0 0 0 1 0"/>
    <geom name="ground" type="plane" pos="0 0 -0.02" size="0.3 0.3 0.01" material="grid"/>
    <geom name="side_s" type="capsule" fromto="-.25 -.25 -.01 .25 -.25 -.01" size=".01" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_e" type="capsule" fromto=".25 -.25 -.01 .25 .25 -.01" size=".01" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_n" type="capsule" fromto="-.25 .25 -.01 .25 .25 -.01" size=".01" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_w" type="capsule" fromto="-.25 -.25 -.01 -.25 .25 -.01" size=".01" rgba="0.9 0.4 0.6 1"/>
    <geom name="root" type="cylinder" fromto="0 0 -0.015 0 0 0.005" size="0.013" rgba="0.9 0.4 0.6 1"/>
    <body name="link0">
      <joint name="shoulder"/>
      <geom name="link0" type="capsule" fromto="0 0 0 {l0} 0 0" size="0.01" mass="{m0}" rgba="0.0 0.4 0.6 1"/>
      <body name="link1" pos="{l0} 0 0">
        <joint name="elbow" range="-{elbow_limit} {elbow_limit}"/>
        <geom name="link1" type="capsule" fromto="0 0 0 {l1} 0 0" size="0.01" mass="{m1}" rgba="0.0 0.4 0.6 1"/>
        <geom name="fingertip" type="sphere" pos="{tip} 0 0" size="0.01" mass="0.001" rgba="0.0 0.8 0.6 1"/>
        <site name="fingertip" pos="{tip} 0 0" size="0.004" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
    <body name="target" pos="0.1 0.1 0">
      <geom name="target" type="sphere" size="0.008" rgba="0.9 0.15 0.15 1"/>
      <geom name="success_zone" type="cylinder" fromto="0 0 -0.0185 0 0 -0.018" size="{success_radius}"
            rgba="0.9 0.2 0.2 0.35"/>
      <site name="target" size="0.003" rgba="0.9 0.15 0.15 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" ctrlrange="-{torque} {torque}"/>
    <motor name="elbow" joint="elbow" ctrlrange="-{torque} {torque}"/>
  </actuator>
</mujoco>
"""

LINKS = (0.1, 0.1)  #: link lengths [m]
TIP = 0.11  #: fingertip distance along the second link [m]
MASSES = (0.1, 0.1)  #: link masses [kg]
DAMPING, ARMATURE, TORQUE, ELBOW_LIMIT = 0.25, 0.05, 1.0, 3.0
START_QPOS = (0.0, 0.0)
WORKSPACE = (0.05, 0.19)  #: radii of the annulus the test targets are drawn from [m]
OBSERVATIONS = ("state", "blind")
_ZERO3 = np.zeros(3)


def _train_targets() -> np.ndarray:
    angles = np.radians(22.5 + 45.0 * np.arange(8))
    radii = np.where(np.arange(8) % 2 == 0, 0.09, 0.16)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


TRAIN_TARGETS = _train_targets()


def ring_targets(rings: int, per_ring: int = 8, r_min: float = 0.06, r_max: float = 0.18) -> np.ndarray:
    """``(rings * per_ring, 2)`` targets on ``rings`` rings evenly spaced in radius from ``r_min`` to ``r_max``,
    ``per_ring`` evenly spaced angles on each, ring i turned by i/rings of the angular spacing (a staggered grid
    that covers the test annulus for a network to interpolate over).

    :param rings: number of rings (1 puts one ring at the mean radius).
    :param per_ring: targets per ring.
    :param r_min: radius of the innermost ring [m].
    :param r_max: radius of the outermost ring [m].
    """
    if rings < 1 or per_ring < 1:
        raise ValueError(f"rings and per_ring must be positive, got {rings}, {per_ring}.")
    radii = np.linspace(r_min, r_max, rings) if rings > 1 else np.array([(r_min + r_max) / 2])
    spacing = 2 * np.pi / per_ring
    angles = spacing * (np.arange(per_ring)[None, :] + np.arange(rings)[:, None] / rings)
    return np.stack([radii[:, None] * np.cos(angles), radii[:, None] * np.sin(angles)], axis=-1).reshape(-1, 2)


def random_targets(n: int, seed: int, r_min: float = WORKSPACE[0], r_max: float = WORKSPACE[1]) -> np.ndarray:
    """``(n, 2)`` targets uniform by area in the annulus r_min ≤ r ≤ r_max around the shoulder.

    :param n: how many.
    :param seed: seed of the draw.
    :param r_min: inner radius [m].
    :param r_max: outer radius [m].
    """
    rng = np.random.default_rng(seed)
    radii = np.sqrt(rng.uniform(r_min ** 2, r_max ** 2, n))
    angles = rng.uniform(0.0, 2 * np.pi, n)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


def reacher_xml(width: int = 480, height: int = 480, success_radius: float = 0.02, damping: float = DAMPING,
                armature: float = ARMATURE, torque: float = TORQUE) -> str:
    """The MJCF model (see the module docstring for the figures)."""
    return XML.format(width=width, height=height, damping=damping, armature=armature, l0=LINKS[0], l1=LINKS[1],
                      tip=TIP, m0=MASSES[0], m1=MASSES[1], elbow_limit=ELBOW_LIMIT, torque=torque,
                      success_radius=success_radius)


class ReacherEnv(MujocoTrajectoryEnv):
    """Planar 2-link reacher with the target in the state (see the module docstring).

    :param horizon: steps per episode, T.
    :param train_targets: ``(M, 2)`` target positions (x, y) of the training conditions [m].
    :param test_targets: ``(M', 2)`` target positions of the test conditions; default: drawn from ``test_seed``.
    :param num_test_conditions: how many test targets to draw (ignored when ``test_targets`` is given).
    :param test_seed: seed of the test targets.
    :param l1: weight of the log (or square-root) term of the fingertip cost.
    :param l2: weight of the quadratic term.
    :param alpha: α inside the log (or square root).
    :param final_multiplier: weight of the fingertip cost at t = T−1 (1 before).
    :param action_weight: wu, the torque-cost weight per joint.
    :param penalty: ``"log"`` (GPS, default) or ``"sqrt"`` (l1 √(α + d²) instead of the log).
    :param success_radius: the fingertip must end this close to the target [m].
    :param damping: joint damping [N·m·s/rad].
    :param armature: joint armature [kg·m²].
    :param torque: symmetric torque bound of both joints [N·m].
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (no target entries).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    :param train_rings: instead, :func:`ring_targets` with this many rings of 8 (e.g. 4: 32 targets, radii
        0.06–0.18 m); ignored when ``train_targets`` is given.
    """

    def __init__(self, horizon: int = 50, train_targets=None, test_targets=None, num_test_conditions: int = 300,
                 test_seed: int = 12345, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 0.01, penalty: str = "log",
                 success_radius: float = 0.02, damping: float = DAMPING, armature: float = ARMATURE,
                 torque: float = TORQUE, observation: str = "state", render_mode: str | None = None,
                 width: int = 480, height: int = 480, train_rings: int | None = None) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        if penalty not in ("log", "sqrt"):
            raise ValueError(f"Unknown penalty {penalty!r}; use 'log' or 'sqrt'.")
        if train_targets is not None:
            train = train_targets
        else:
            train = TRAIN_TARGETS if train_rings is None else ring_targets(int(train_rings))
        test = random_targets(num_test_conditions, test_seed) if test_targets is None else test_targets
        self.train_targets = np.atleast_2d(np.asarray(train, dtype=np.float64))
        self.test_targets = np.atleast_2d(np.asarray(test, dtype=np.float64))
        for name, tg in (("train_targets", self.train_targets), ("test_targets", self.test_targets)):
            if tg.ndim != 2 or tg.shape[1] != 2 or len(tg) == 0:
                raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got {tg.shape}.")
        xml = reacher_xml(width, height, success_radius, damping, armature, torque)
        super().__init__(xml, 5, horizon, ["fingertip", "target"], len(self.train_targets), len(self.test_targets),
                         render_mode, width, height, "top", 10 if observation == "blind" else None)
        self.observation = observation
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.final_multiplier = float(final_multiplier)
        self.action_weights = np.full(self.model.nu, float(action_weight))
        self.penalty = penalty
        self.success_radius = float(success_radius)
        self.start_qpos = np.array(START_QPOS, dtype=np.float64)
        self.point_index = 2 * self.model.nv  #: index of p_tip in the state; p_target follows it
        self.target_body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "target")
        self.target = np.zeros(3)  #: the current condition's target point (x*, y*, 0)
        self._target_floats = (0.0, 0.0, 0.0)
        self._tip_id, self._target_id = self.ee_site_ids
        if self.ee_site_ids != list(range(self.model.nsite)):
            raise ValueError("The model's sites must be exactly the EE sites, in order.")
        self._blind_index = np.r_[0:7, 10:13]
        self._wu = float(action_weight)

    # ----------------------------------------------------------------- conditions
    def target_of(self, kind: str, index: int) -> np.ndarray:
        """The target (x, y) of a condition."""
        return (self.train_targets if kind == "train" else self.test_targets)[index].copy()

    def _configure_condition(self, kind, index):
        self.target = np.array([*self.target_of(kind, index), 0.0])
        self._target_floats = tuple(self.target.tolist())
        self.model.body_pos[self.target_body_id] = self.target
        return self.start_qpos.copy(), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- state (lean versions of the base's)
    def state_from_data(self, model, data) -> np.ndarray:
        """x = [q, q̇, p_tip, p_target, ṗ_tip, ṗ_target = 0] from a MuJoCo data (the base's map, fewer calls)."""
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, self._jac, None, self._tip_id)
        # the model's sites are exactly (fingertip, target); the target is static (velocity 0)
        return np.concatenate((data.qpos, data.qvel, data.site_xpos.ravel(), self._jac @ data.qvel, _ZERO3))

    def _warning_count(self) -> int:
        n = self.data.warning.number
        return int(n[3] + n[4] + n[5])  # mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC

    # ----------------------------------------------------------------- cost and success
    def _cost_terms(self, X, U, t, derivatives):
        if not derivatives and X.shape[0] == 1 and X.shape[1] == 1:  # one env step: plain floats
            px, py, pz = X[0, 0, 4:7].tolist()
            tx, ty, tz = self._target_floats
            u0, u1 = U[0, 0].tolist()
            s = (px - tx) ** 2 + (py - ty) ** 2 + (pz - tz) ** 2
            w = self.final_multiplier if t[0] == self.horizon - 1 else 1.0
            tail = 0.5 * self.l1 * math.log(self.alpha + s) if self.penalty == "log" else \
                self.l1 * math.sqrt(self.alpha + s)
            return np.array([[w * (0.5 * self.l2 * s + tail) + 0.5 * self._wu * (u0 * u0 + u1 * u1)]])
        wt = np.where(np.asarray(t) == self.horizon - 1, self.final_multiplier, 1.0)
        return ee_point_cost(X, U, self.point_index, self.target[None], wt, self.action_weights, self.l1, self.l2,
                             self.alpha, None, self.penalty, derivatives)

    def tip_distance(self, X: np.ndarray) -> np.ndarray:
        """Distance from the fingertip to the target stored in states ``X (..., dX)``."""
        X = np.asarray(X)
        return np.linalg.norm(X[..., 4:7] - X[..., 7:10], axis=-1)

    def _success(self, x_final):
        return bool(self.tip_distance(x_final) <= self.success_radius)

    def _observation(self, x):
        if self.observation == "blind":
            return x[self._blind_index]
        return x.copy()

    # ----------------------------------------------------------------- helpers
    def reach_qpos(self, point, elbow: float = 1.0) -> np.ndarray:
        """Joint angles that put the fingertip on the plane point ``point`` (x, y) (closed-form IK).

        :param point: the fingertip position (its distance from the shoulder must be reachable).
        :param elbow: sign of the elbow angle (+1 or −1).
        """
        x, y = float(point[0]), float(point[1])
        a, b = LINKS[0], TIP
        c = (x * x + y * y - a * a - b * b) / (2 * a * b)
        if abs(c) > 1:
            raise ValueError(f"The point {point} is out of reach.")
        q1 = math.copysign(1.0, elbow) * math.acos(c)
        q0 = math.atan2(y, x) - math.atan2(b * math.sin(q1), a + b * math.cos(q1))
        return np.array([q0, q1])

    def state_at(self, qpos, qvel=None) -> np.ndarray:
        """The state x of the joint configuration ``qpos`` (velocities ``qvel``, default 0) in the current condition."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = qpos
        data.qvel[:] = 0.0 if qvel is None else qvel
        return self.state_from_data(self.model, data)
