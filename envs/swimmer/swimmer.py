"""Planar swimmer (``gps/Swimmer-v0``): the GPS-2014 3-link snake swims to a target point in a viscous fluid.

**Model.** MuJoCo, gravity off (the swimmer moves in the horizontal x–y plane), Euler integrator, timestep
0.0025 s, ``frame_skip`` 20 (dt = 0.05 s), T = 100 (5 s). ``num_links`` (default 3) capsules of length 0.5 m
and radius 0.05 m (density 1000 kg/m³, 3.67 kg each) in a chain; the body is 1.5 m long for 3 links. The
root of the kinematic tree is the **nose** (the front tip of the head link): two slide joints (x, y) and a
hinge (the heading θ, 0 pointing along +x) move it freely in the plane, so (x, y) in the state are the
nose's world position. Each of the ``num_links − 1`` body joints is a hinge about z with a passive spring
(stiffness 100 N·m/rad to the straight shape: an elastic spine, which keeps the snake from coiling up),
damping 4 N·m·s/rad (muscle viscosity) and armature 0.01 kg·m², unlimited; a motor drives it with
``ctrl`` ∈ [−1, 1] and gear 80 (±80 N·m; full torque bends a joint statically by 0.8 rad). No contacts.

**Fluid.** MuJoCo's inertia-box fluid model (``option density`` 1000 kg/m³, ``viscosity`` 0.1 Pa·s: a
fluid as dense as the body and 100× as viscous as water). Each link feels quadratic drag ½ ρ A_i |v_i| v_i
per body axis with the projected area A_i of its inertia box (a link moving sideways feels several times
the drag of one moving lengthwise: the anisotropy that makes undulation propel the body) plus a small
isotropic Stokes drag. Nothing else moves the body: with zero torque it stays where it is, a bent shape held
still stays put, and only undulation swims.

**Integration.** ``mujoco.mjd_transitionFD`` (the planners' Jacobians) rejects RK4, so the model uses Euler,
and Euler is only first-order accurate for this free-floating chain with fast-turning links. Measured on
24 open-loop sine and square-wave gaits against RK4 at 0.5 ms (the error of the end position relative to
the distance swum): at timestep 0.01 s the median error is 48 % (worst 134 %) for this model, and 168 %
(worst 16×) without the joint damping, where bang-bang gaits "swam" 5.6 m in 5 s against the reference's
0.8 m, an integration artefact that optimisers exploit; ``implicitfast`` and ``implicit`` were no better
(they over-predict the thrust). Hence the 2.5 ms timestep and the joint damping, which bounds the joint
speeds: median error 12 % (worst 34 %), and an iLQR gait's distance is under-predicted by 13 %. Each env
step costs 20 MuJoCo steps.

**State** (10-D for 3 links, GPS 2014): x = [x, y, θ, q_1, q_2, ẋ, ẏ, θ̇, q̇_1, q̇_2] (qpos then qvel, no
end-effector sites: the nose is the root). With ``num_links = n`` the state has 2(n + 2) entries and the
action n − 1. **Action**: the body-joint motor commands in [−1, 1]. **Observation**: ``observation="state"``
(default) gives x; ``"blind"`` drops the nose position (x, y), as Gymnasium's Swimmer does, so only the
heading, the shape and the velocities are seen (2(n + 2) − 2 entries).

**Conditions.** One fixed target, ``target`` = (1.8, 0) m: 1.2 body lengths from the start. Every
condition starts at rest, straight, with the nose at the origin; the condition rotates the start heading θ_0
away from the target's bearing. Training: θ_0 ∈ (0.5, −0.5, 1.0, −1.0) rad. Test (``"test:j"``): θ_0 ∈ (0.25,
−0.25, 0.75, −0.75) between them and (1.25, −1.25) beyond. (θ_0 = 0, pointing straight at the target, is a
saddle of the cost for a gradient-based planner: by symmetry the first-order effect of either torque
vanishes there, so iLQR does not move from it; the conditions avoid it.) Kwargs ``train_headings`` /
``test_headings`` replace either set.

**Cost** (GPS ``CostFK`` + ``CostAction``): the GPS point penalty on the nose, d = (x, y) − target:
l_t = w_t [½ l2 d² + ½ l1 log(α + d²)] + ½ wu Σ u², with l1 = 0.1, l2 = 10, α = 1e-5, a linear ramp
w_t = (t + 1)/T (GPS ``RAMP_LINEAR``) for t < T − 1 and w_{T−1} = ``final_multiplier`` = 10, and wu = 0.01 on
the normalised commands. Exact derivatives (the log term's Hessian is the exact one, see
:func:`envs.costs.point_penalty`).

**Success** (on x_{T−1}): the nose within ``success_radius`` = 0.15 m (a tenth of the body length) of the
target.
"""

from __future__ import annotations

import math

import numpy as np

from envs.core import CostTerms
from envs.costs import point_penalty
from envs.mujoco_base import MujocoTrajectoryEnv

OBSERVATIONS = ("state", "blind")

LINK_LENGTH, LINK_RADIUS = 0.5, 0.05
BODY_DENSITY = 1000.0
FLUID_DENSITY, FLUID_VISCOSITY = 1000.0, 0.1
STIFFNESS, DAMPING, ARMATURE = 100.0, 4.0, 0.01
TIMESTEP, FRAME_SKIP = 0.0025, 20  #: MuJoCo step [s] and steps per env step (dt = 0.05 s)
GEAR = 80.0
TARGET = (1.8, 0.0)
TRAIN_HEADINGS = (0.5, -0.5, 1.0, -1.0)
TEST_HEADINGS = (0.25, -0.25, 0.75, -0.75, 1.25, -1.25)

XML = """
<mujoco model="swimmer">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="{timestep}" gravity="0 0 0" integrator="Euler" density="{rho}" viscosity="{mu}"/>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="water" type="2d" builtin="checker" rgb1="0.62 0.76 0.86" rgb2="0.56 0.70 0.81" width="256"
             height="256"/>
    <material name="water" texture="water" texrepeat="16 16"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 0 1" limited="false" stiffness="{stiffness}" damping="{damping}" armature="{armature}"/>
    <geom type="capsule" size="{radius}" density="{body_rho}" contype="0" conaffinity="0" rgba="0.85 0.55 0.25 1"/>
  </default>
  <worldbody>
    <light directional="true" pos="0 0 5" dir="0.1 0.2 -1" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"
           castshadow="false"/>
    <camera name="top" pos="{cam_x} 0 5" xyaxes="1 0 0 0 1 0" fovy="{cam_height}" projection="orthographic"/>
    <geom name="water" type="plane" pos="0 0 -0.2" size="8 8 0.1" material="water" rgba="1 1 1 1"/>
    <site name="target" pos="{target_x} {target_y} 0" size="{success_radius}" rgba="0.1 0.75 0.2 0.45"
          type="cylinder" zaxis="0 0 1"/>
    <site name="start" pos="0 0 -0.05" size="0.03" rgba="0.2 0.2 0.2 0.6"/>
{bodies}
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def swimmer_xml(num_links: int = 3, target=TARGET, success_radius: float = 0.15, width: int = 640,
                height: int = 480) -> str:
    """The MJCF model of an ``num_links``-link swimmer (see the module docstring for the figures)."""
    if num_links < 2:
        raise ValueError(f"num_links must be at least 2, got {num_links}.")
    L, r = LINK_LENGTH, LINK_RADIUS
    seg = f'fromto="{-r} 0 0 {-L + r} 0 0"'
    lines = ['    <body name="link1" pos="0 0 0">',
             '      <joint name="x" type="slide" axis="1 0 0" stiffness="0" damping="0" armature="0"/>',
             '      <joint name="y" type="slide" axis="0 1 0" stiffness="0" damping="0" armature="0"/>',
             '      <joint name="heading" type="hinge" stiffness="0" damping="0" armature="0"/>',
             f'      <geom name="head" {seg} rgba="0.9 0.35 0.2 1"/>',
             '      <site name="nose" pos="0 0 0" size="0.02" rgba="1 1 1 1"/>']
    for i in range(2, num_links + 1):
        pad = "  " * (i - 1)
        lines += [f'{pad}      <body name="link{i}" pos="{-L} 0 0">',
                  f'{pad}        <joint name="joint{i - 1}"/>',
                  f'{pad}        <geom name="link{i}" {seg}/>']
    for i in range(num_links, 1, -1):
        lines.append("  " * (i - 1) + "      </body>")
    lines.append("    </body>")
    motors = [f'    <motor name="joint{i}" joint="joint{i}" ctrlrange="-1 1" gear="{GEAR}"/>' for i in range(1, num_links)]
    body_length = num_links * L
    span = abs(target[0]) + body_length  # the start pose and the target side by side
    return XML.format(
        timestep=TIMESTEP, rho=FLUID_DENSITY, mu=FLUID_VISCOSITY, width=width, height=height, stiffness=STIFFNESS,
        damping=DAMPING, armature=ARMATURE, radius=r, body_rho=BODY_DENSITY,
        cam_x=(target[0] - body_length) / 2 + 0.1, cam_height=0.75 * (span + 1.0),
        target_x=target[0], target_y=target[1], success_radius=success_radius, bodies="\n".join(lines),
        motors="\n".join(motors))


class SwimmerEnv(MujocoTrajectoryEnv):
    """The GPS planar swimmer swimming to a target point (see the module docstring).

    :param num_links: number of links (≥ 2); the body has ``num_links − 1`` actuated joints.
    :param horizon: steps per episode, T.
    :param target: the target point (x, y) of the nose [m].
    :param train_headings: start headings θ_0 of the training conditions [rad].
    :param test_headings: start headings θ_0 of the test conditions [rad].
    :param l1: weight of the log term of the nose cost.
    :param l2: weight of the quadratic term of the nose cost.
    :param alpha: α inside the log.
    :param final_multiplier: time weight of the nose cost at t = T−1 (a linear ramp (t+1)/T before).
    :param action_weight: wu of the torque cost ½ wu Σ u² on the normalised commands.
    :param success_radius: the nose must end within this distance of the target [m].
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (the state without the nose position).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    def __init__(self, num_links: int = 3, horizon: int = 100, target=TARGET, train_headings=TRAIN_HEADINGS,
                 test_headings=TEST_HEADINGS, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 0.01, success_radius: float = 0.15,
                 observation: str = "state", render_mode: str | None = None, width: int = 640,
                 height: int = 480) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        self.train_headings = np.atleast_1d(np.asarray(train_headings, dtype=np.float64))
        self.test_headings = np.atleast_1d(np.asarray(test_headings, dtype=np.float64))
        for name, h in (("train_headings", self.train_headings), ("test_headings", self.test_headings)):
            if h.ndim != 1 or len(h) == 0:
                raise ValueError(f"{name} must be a non-empty sequence of angles, got shape {h.shape}.")
        self.target = np.asarray(target, dtype=np.float64)
        if self.target.shape != (2,):
            raise ValueError(f"target must be a point (x, y), got {target!r}.")
        self.num_links = int(num_links)
        self.success_radius = float(success_radius)
        xml = swimmer_xml(self.num_links, self.target, self.success_radius, width, height)
        nq = self.num_links + 2
        super().__init__(xml, FRAME_SKIP, horizon, [], len(self.train_headings), len(self.test_headings), render_mode,
                         width, height, "top", None if observation == "state" else 2 * nq - 2)
        self.observation = observation
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.final_multiplier = float(final_multiplier)
        self.action_weight = float(action_weight)
        self.body_length = self.num_links * LINK_LENGTH
        self._target3 = np.array([*self.target, 0.0])
        self._wt_table = self.time_weights(np.arange(self.horizon))  # the schedule, per step

    # ----------------------------------------------------------------- state map (no end-effector sites)
    def state_from_data(self, model, data) -> np.ndarray:
        """x = [qpos, qvel] (the nose is the root, so the state needs no site kinematics)."""
        return np.concatenate([data.qpos, data.qvel])

    def state_jacobian(self, model, data, eps: float = 1e-6) -> np.ndarray:
        """∂x/∂[qpos, qvel] = I."""
        return np.eye(2 * model.nv)

    # ----------------------------------------------------------------- conditions
    def start_heading(self, kind: str, index: int) -> float:
        """θ_0 of a condition [rad]."""
        return float(self.train_headings[index] if kind == "train" else self.test_headings[index])

    def _configure_condition(self, kind, index):
        qpos = np.zeros(self.model.nq)
        qpos[2] = self.start_heading(kind, index)
        return qpos, np.zeros(self.model.nv)

    # ----------------------------------------------------------------- cost and success
    def time_weights(self, t: np.ndarray) -> np.ndarray:
        """w_t of the nose cost: (t + 1)/T, and ``final_multiplier`` at t = T−1."""
        t = np.asarray(t)
        return np.where(t == self.horizon - 1, self.final_multiplier, (t + 1.0) / self.horizon)

    def _cost_terms(self, X, U, t, derivatives):
        if not derivatives and X.shape[:2] == (1, 1):  # the env step's path, in plain floats
            x, u = X[0, 0], U[0, 0]
            dx, dy = float(x[0]) - self.target[0], float(x[1]) - self.target[1]
            sq = dx * dx + dy * dy
            wt = self._wt_table[int(t[0])]
            l = wt * (0.5 * self.l2 * sq + 0.5 * self.l1 * math.log(self.alpha + sq)) + 0.5 * self.action_weight * float(u @ u)
            return np.array([[l]])
        wt = self._wt_table[t]
        wu = self.action_weight
        l_u = 0.5 * wu * (U * U).sum(-1)
        d = X[..., :2] - self.target
        if not derivatives:  # the lean path of every env step
            sq = (d * d).sum(-1)
            return wt * (0.5 * self.l2 * sq + 0.5 * self.l1 * np.log(self.alpha + sq)) + l_u
        N, K, dX = X.shape
        P = np.zeros((N, K, 1, 3))
        P[..., 0, :2] = d
        lp, g, H = point_penalty(P, 0.0, self.l1, self.l2, self.alpha, None, "log", True)
        dU = U.shape[2]
        lx = np.zeros((N, K, dX))
        lx[..., :2] = wt[:, None] * g[..., 0, :2]
        lxx = np.zeros((N, K, dX, dX))
        lxx[..., :2, :2] = wt[:, None, None] * H[..., 0, :2, :2]
        luu = np.zeros((N, K, dU, dU))
        luu[..., np.arange(dU), np.arange(dU)] = wu
        return CostTerms(wt * lp + l_u, lx, wu * U, lxx, luu, np.zeros((N, K, dU, dX)))

    def nose_distance(self, X: np.ndarray) -> np.ndarray:
        """Distance of the nose to the target for states ``(..., dX)``."""
        return np.linalg.norm(np.asarray(X)[..., :2] - self.target, axis=-1)

    def _success(self, x_final):
        return bool(self.nose_distance(x_final) <= self.success_radius)

    def _observation(self, x):
        if self.observation == "blind":
            return x[2:].copy()
        return x.copy()
