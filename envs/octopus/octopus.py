"""Octopus arm reaching (``gps/Octopus-v0``): a planar soft arm of spring chambers and pull-only muscles.

**Model.** MuJoCo, seen from above (the arm lies in the world x–y plane), no gravity (the arm floats with
neutral buoyancy), ``implicitfast`` integrator (``integrator="Euler"`` is an option), timestep 0.01 s,
``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). Lengths are in arm lengths: the arm is 1 long at rest.
It is a chain of ``num_chambers`` = N (default 6) four-sided chambers after Yekutieli et al. (2005) and the
RL octopus benchmark: N + 1 cross-sections at x_i = i/N, i = 0..N, each with two point masses, a *dorsal*
node at y = +w_i/2 and a *ventral* node at y = −w_i/2; the width tapers linearly from w_0 = 0.16 at the base
to w_N = 0.06 at the tip. The base pair (i = 0) is pinned to the world; every other node is a body with
two slide joints (world x and y) and mass 0.05 (so 2N moving nodes). The nodes do not collide.

Edges are MuJoCo ``spatial`` tendons between node sites, each a linear damped spring whose rest length L0 is
its length in the straight rest pose (``springlength`` −1). Stiffness and damping are given per unit strain,
so every edge of a kind strains alike whatever its length: tendon stiffness EA/L0 and damping η/L0 with

* longitudinal edges, dorsal and ventral, between sections i−1 and i: EA = 6.5, η = 0.08 (39 and 0.48);
* transverse edges across every moving section i: EA = 6, η = 0.05 (42 … 100 and 0.35 … 0.83, base to tip);
* two diagonals per chamber (i−1 dorsal to i ventral, i−1 ventral to i dorsal): EA = 4, η = 0.04, passive;
  they keep the chambers from shearing flat.

Water is a linear drag on every node, damping 0.1 on each slide joint. (The benchmark's constant-area
hydrostat constraint is left out: contracting both sides shortens a chamber.)

**Muscles.** Three per chamber, on the chamber's dorsal longitudinal, ventral longitudinal and distal
transverse edges: tendon ``motor`` actuators with ctrlrange [0, 1] and a negative gear, so they can only
pull (shorten their edge): −2.5 · u on a longitudinal edge (up to 2.5/6.5 ≈ 38 % of static strain; one
side fully contracted curls the arm towards that side), −2.0 · u on a transverse one (≈ 33 %). Actions are
ordered per chamber from the base: (dorsal, ventral, transverse) × N, 3N = 18 in all.

**State** (8N + 2 = 50-D): x = [qpos (4N), qvel (4N), target (2)]: per moving node (sections 1..N, dorsal
then ventral) its x and y displacement from the rest pose, then the velocities in the same order, then the
condition's target point (constant in an episode; the cost uses the condition's target). The world
position of a node is its rest position plus its displacement. **Observation**: ``observation="state"``
(default) gives x; ``"blind"`` drops the target (8N-D).

**Conditions.** The arm starts straight and at rest along +x from its base at the origin (tip at (1, 0));
the condition is the target point. Training targets: (0.55, 0.55), (0.8, 0.35), (0.7, −0.4), (0.45, −0.6).
Test (``"test:j"``): (0.7, 0.5), (0.62, −0.52), (0.85, 0.0) between / around them, (0.3, 0.7), (0.35, −0.75)
beyond (closer to the base, more curled). Kwargs ``train_targets`` / ``test_targets`` replace either set.

**Cost** (GPS ``CostFK`` with ``evallogl2term`` on the tip, plus ``CostAction``): with the tip
p_tip = the midpoint of the last section's two nodes and d = p_tip − target,

    l_t = w_t [½ l2 |d|² + ½ l1 log(α + |d|²)] + ½ w_u Σ_j u_j²,

l1 = 0.1, l2 = 10, α = 1e-5, w_t = 1 for t < T−1 and ``final_multiplier`` = 10 at t = T−1, w_u = 0.01 (the
effort). The derivatives are exact (the tip is linear in the state; :func:`envs.costs.point_penalty`).

**Success** (on x_{T−1}): |p_tip − target| < ``success_distance`` = 0.05 (arm lengths).

**Feasibility** (``ILQG(max_iter=300)``, iLQR from zero activations, no MPC, one CPU core): the tip ends
within 2e-5 of the target on all four training conditions (plan costs −35.0, −52.2, −49.0, −26.2; 300, 152,
300 and 300 iterations, 58–194 s per condition, ~0.5 s per iteration on the 50-D state and 18 muscles);
the plans reach the targets after about 1 s and hold them. Doing nothing (the straight arm) fails everywhere.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from envs.core import CostTerms
from envs.costs import point_penalty
from envs.mujoco_base import MujocoTrajectoryEnv

OBSERVATIONS = ("state", "blind")
TRAIN_TARGETS = ((0.55, 0.55), (0.8, 0.35), (0.7, -0.4), (0.45, -0.6))
TEST_TARGETS = ((0.7, 0.5), (0.62, -0.52), (0.85, 0.0), (0.3, 0.7), (0.35, -0.75))
STIFFNESS = (6.5, 6.0, 4.0)  #: EA per unit strain of the (longitudinal, transverse, diagonal) edges
DAMPING = (0.08, 0.05, 0.04)  #: η per unit strain rate

XML = """
<mujoco model="octopus">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="{integrator}" gravity="0 0 0"><flag warmstart="disable"/></option>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="0"/></visual>
  <asset>
    <texture name="water" type="2d" builtin="gradient" rgb1="0.75 0.85 0.92" rgb2="0.55 0.7 0.82" width="256" height="256"/>
    <material name="water" texture="water"/>
  </asset>
  <default>
    <joint type="slide" damping="{drag}" limited="false"/>
    <geom type="sphere" contype="0" conaffinity="0" mass="{node_mass}" rgba="0.75 0.3 0.45 1"/>
    <site type="sphere" size="0.004" rgba="0 0 0 0"/>
    <tendon width="0.006" rgba="0.8 0.45 0.55 1"/>
  </default>
  <worldbody>
    <light pos="0.5 0 3" dir="0 0 -1" diffuse="0.9 0.9 0.9" directional="true"/>
    <camera name="top" pos="{cam_x} 0 1.75" xyaxes="1 0 0 0 1 0"/>
    <geom name="water" type="plane" pos="0.5 0 -0.05" size="1.5 1.5 0.1" material="water" rgba="1 1 1 1"/>
    <geom name="base" type="box" pos="-0.03 0 0" size="0.03 {base_half} 0.02" rgba="0.35 0.35 0.4 1"/>
    <site name="target" pos="1 0 0" size="0.025" rgba="0.1 0.75 0.2 0.8"/>
    <site name="d0" pos="0 {w0} 0"/>
    <site name="v0" pos="0 -{w0} 0"/>
{bodies}
  </worldbody>
  <tendon>
{tendons}
  </tendon>
  <actuator>
{muscles}
  </actuator>
</mujoco>
"""


def octopus_xml(num_chambers: int = 6, base_width: float = 0.16, tip_width: float = 0.06, node_mass: float = 0.05,
                stiffness=STIFFNESS, damping=DAMPING, drag: float = 0.1, strength=(2.5, 2.0),
                integrator: str = "implicitfast", width: int = 480, height: int = 480) -> str:
    """The MJCF model (see the module docstring). ``stiffness`` and ``damping`` are per unit strain,
    (longitudinal, transverse, diagonal): an edge of rest length L0 gets tendon stiffness EA/L0 and damping
    η/L0. ``strength`` holds the muscle force bounds (longitudinal, transverse)."""
    N = int(num_chambers)
    half = np.linspace(base_width, tip_width, N + 1) / 2
    rest = {f"d{i}": (i / N, half[i]) for i in range(N + 1)} | {f"v{i}": (i / N, -half[i]) for i in range(N + 1)}

    def spring(name, a, b, kind, extra=""):
        L0 = float(np.hypot(rest[a][0] - rest[b][0], rest[a][1] - rest[b][1]))
        k, c = stiffness[kind] / L0, damping[kind] / L0
        return (f'    <spatial name="{name}" stiffness="{k:.12g}" damping="{c:.12g}" springlength="-1"{extra}>'
                f'<site site="{a}"/><site site="{b}"/></spatial>')

    bodies, tendons, muscles = [], [], []
    for i in range(1, N + 1):
        r = min(0.018, 0.3 * half[i])
        for side in "dv":
            x, y = rest[f"{side}{i}"]
            bodies.append(f'    <body name="{side}{i}" pos="{x:.12g} {y:.12g} 0">\n'
                          f'      <joint name="{side}{i}_x" axis="1 0 0"/><joint name="{side}{i}_y" axis="0 1 0"/>\n'
                          f'      <geom size="{r:.4g}"/><site name="{side}{i}"/>\n    </body>')
    FL, FT = strength
    for i in range(1, N + 1):
        tendons += [spring(f"long_d{i}", f"d{i - 1}", f"d{i}", 0), spring(f"long_v{i}", f"v{i - 1}", f"v{i}", 0),
                    spring(f"trans{i}", f"d{i}", f"v{i}", 1)]
        for a, b in (("d", "v"), ("v", "d")):
            tendons.append(spring(f"diag_{a}{b}{i}", f"{a}{i - 1}", f"{b}{i}", 2, ' rgba="0.85 0.7 0.75 0.6" width="0.003"'))
        muscles += [f'    <motor name="dorsal{i}" tendon="long_d{i}" gear="{-FL}" ctrlrange="0 1"/>',
                    f'    <motor name="ventral{i}" tendon="long_v{i}" gear="{-FL}" ctrlrange="0 1"/>',
                    f'    <motor name="transverse{i}" tendon="trans{i}" gear="{-FT}" ctrlrange="0 1"/>']
    return XML.format(integrator=integrator, width=width, height=height, drag=drag, node_mass=node_mass,
                      w0=f"{half[0]:.12g}", base_half=f"{half[0] + 0.03:.12g}", cam_x=0.45,
                      bodies="\n".join(bodies), tendons="\n".join(tendons), muscles="\n".join(muscles))


class OctopusEnv(MujocoTrajectoryEnv):
    """A planar soft octopus arm that reaches a target with its tip (see the module docstring).

    :param num_chambers: N, the number of chambers (state 8N + 2, actions 3N).
    :param horizon: steps per episode, T.
    :param train_targets: ``(M, 2)`` target points of the training conditions (arm lengths).
    :param test_targets: ``(M', 2)`` target points of the test conditions.
    :param l1: weight of the log term of the tip cost.
    :param l2: weight of the quadratic term of the tip cost.
    :param alpha: α inside the log.
    :param final_multiplier: weight of the tip cost at t = T−1 (1 before).
    :param action_weight: w_u, the effort weight per squared activation.
    :param success_distance: the tip must end closer than this to the target.
    :param base_width: arm width at the base.
    :param tip_width: arm width at the tip.
    :param node_mass: mass of each node.
    :param stiffness: stiffness per unit strain EA of the (longitudinal, transverse, diagonal) edges; an edge of
        rest length L0 gets a tendon stiffness EA/L0.
    :param damping: damping per unit strain rate η of the (longitudinal, transverse, diagonal) edges (tendon
        damping η/L0).
    :param drag: linear water drag on each node's slide joints.
    :param strength: force bound of the (longitudinal, transverse) muscles.
    :param integrator: ``"implicitfast"`` or ``"Euler"``.
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (without the target).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    def __init__(self, num_chambers: int = 6, horizon: int = 100, train_targets=TRAIN_TARGETS,
                 test_targets=TEST_TARGETS, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 1e-2, success_distance: float = 0.05,
                 base_width: float = 0.16, tip_width: float = 0.06, node_mass: float = 0.05,
                 stiffness=STIFFNESS, damping=DAMPING, drag: float = 0.1, strength=(2.5, 2.0),
                 integrator: str = "implicitfast", observation: str = "state", render_mode: str | None = None,
                 width: int = 480, height: int = 480) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        if integrator not in ("Euler", "implicitfast"):
            raise ValueError(f"integrator must be 'implicitfast' or 'Euler' (mjd_transitionFD rejects RK4), "
                             f"got {integrator!r}.")
        if int(num_chambers) < 1:
            raise ValueError(f"num_chambers must be at least 1, got {num_chambers}.")
        self.train_targets = np.atleast_2d(np.asarray(train_targets, dtype=np.float64))
        self.test_targets = np.atleast_2d(np.asarray(test_targets, dtype=np.float64))
        for name, tg in (("train_targets", self.train_targets), ("test_targets", self.test_targets)):
            if tg.ndim != 2 or tg.shape[1] != 2 or len(tg) == 0:
                raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got {tg.shape}.")
        self.num_chambers = N = int(num_chambers)
        xml = octopus_xml(N, base_width, tip_width, node_mass, stiffness, damping, drag, strength, integrator,
                          width, height)
        super().__init__(xml, 5, horizon, [], len(self.train_targets), len(self.test_targets), render_mode, width,
                         height, "top")
        nv = self.model.nv
        dX = 2 * nv + 2
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(dX,), dtype=np.float64)
        obs_dim = dX if observation == "state" else 2 * nv
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self._state = np.zeros(dX)
        self.observation = observation
        #: rest positions of the moving nodes ``(2N, 2)``, in qpos order (section 1 dorsal, ventral, ...)
        self.rest_positions = np.array([self.model.body_pos[b, :2] for b in range(1, self.model.nbody)])
        #: qpos indices of the tip nodes' (x, y): the last section's dorsal and ventral node
        self.tip_qpos = np.array([[nv - 4, nv - 3], [nv - 2, nv - 1]])
        self.tip_rest = self.rest_positions[-2:].mean(0)
        self.target_index = 2 * nv
        self.target_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "target")
        self.target = self.train_targets[0].copy()
        self.l1, self.l2, self.alpha = float(l1), float(l2), float(alpha)
        self.final_multiplier = float(final_multiplier)
        self.action_weights = np.full(self.model.nu, float(action_weight))
        self.success_distance = float(success_distance)
        self._scratch: mujoco.MjData | None = None
        # the tip as a linear map of the state: p_tip = tip_rest + J x
        self._tip_jac = np.zeros((2, dX))
        for node in self.tip_qpos:
            self._tip_jac[0, node[0]] += 0.5
            self._tip_jac[1, node[1]] += 0.5

    # ----------------------------------------------------------------- state map
    def state_from_data(self, model, data) -> np.ndarray:
        """x = [qpos, qvel, target] (the target of the current condition)."""
        nv = model.nv
        x = np.empty(2 * nv + 2)
        x[:nv] = data.qpos
        x[nv:2 * nv] = data.qvel
        x[2 * nv:] = self.target
        return x

    def state_jacobian(self, model, data, eps: float = 1e-6) -> np.ndarray:
        """∂x/∂[qpos, qvel]: the identity on top of two zero rows for the constant target."""
        return np.eye(2 * model.nv + 2, 2 * model.nv)

    # ----------------------------------------------------------------- geometry
    def node_positions(self, X: np.ndarray) -> np.ndarray:
        """World (x, y) of the moving nodes ``(..., 2N, 2)`` for states ``(..., dX)``."""
        X = np.asarray(X, dtype=np.float64)
        nv = self.model.nv
        return self.rest_positions + X[..., :nv].reshape(*X.shape[:-1], nv // 2, 2)

    def tip_position(self, X: np.ndarray) -> np.ndarray:
        """World (x, y) of the tip (midpoint of the last section) ``(..., 2)`` for states ``(..., dX)``."""
        return self.tip_rest + np.asarray(X, dtype=np.float64) @ self._tip_jac.T

    def step_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One env step from state x with action u on a private MjData (the episode is not touched);
        the same computation as :meth:`step` (and as a planner's model)."""
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        d, nv = self._scratch, self.model.nv
        d.qpos[:], d.qvel[:] = x[:nv], x[nv:2 * nv]
        d.ctrl[:] = np.clip(u, self.action_space.low, self.action_space.high)
        mujoco.mj_step(self.model, d, nstep=self.frame_skip)
        return self.state_from_data(self.model, d)

    def state_at(self, qpos, qvel=None) -> np.ndarray:
        """The state of node displacements ``qpos`` (velocities ``qvel``, default 0) in the current condition."""
        nv = self.model.nv
        x = np.zeros(2 * nv + 2)
        x[:nv] = qpos
        x[nv:2 * nv] = 0.0 if qvel is None else qvel
        x[2 * nv:] = self.target
        return x

    # ----------------------------------------------------------------- conditions
    def target_of(self, kind: str, index: int) -> np.ndarray:
        """The target point of a condition."""
        return (self.train_targets if kind == "train" else self.test_targets)[index].copy()

    def _configure_condition(self, kind, index):
        self.target = self.target_of(kind, index)
        self.model.site_pos[self.target_site, :2] = self.target
        return np.zeros(self.model.nv), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- cost and success
    def _cost_terms(self, X, U, t, derivatives):
        N, K, dX = X.shape
        wu = self.action_weights
        if not derivatives and N == 1 and K == 1:  # env.step's case: the same sum on 1-D arrays
            d = self._tip_jac @ X[0, 0] + (self.tip_rest - self.target)
            s, u = float(d @ d), U[0, 0]
            wt = self.final_multiplier if int(t[0]) == self.horizon - 1 else 1.0
            return np.array([[wt * (0.5 * self.l2 * s + 0.5 * self.l1 * math.log(self.alpha + s))
                              + 0.5 * float(np.dot(u * u, wu))]])
        wt = np.where(np.asarray(t) == self.horizon - 1, self.final_multiplier, 1.0)
        d = X @ self._tip_jac.T + (self.tip_rest - self.target)  # p_tip − target, (N, K, 2)
        s = np.einsum("nki,nki->nk", d, d)
        l = wt * (0.5 * self.l2 * s + 0.5 * self.l1 * np.log(self.alpha + s)) + 0.5 * np.einsum("nkj,j,nkj->nk", U, wu, U)
        if not derivatives:
            return l
        P = np.zeros((N, K, 1, 3))
        P[..., 0, :2] = d
        _, g, H = point_penalty(P, np.zeros(3), self.l1, self.l2, self.alpha)  # exact gradient and Hessian in d
        J = self._tip_jac
        lx = wt[:, None] * (g[..., 0, :2] @ J)
        lxx = wt[:, None, None] * np.einsum("ai,nkab,bj->nkij", J, H[..., 0, :2, :2], J)
        dU = U.shape[2]
        luu = np.zeros((N, K, dU, dU))
        luu[..., np.arange(dU), np.arange(dU)] = wu
        return CostTerms(l, lx, wu * U, lxx, luu, np.zeros((N, K, dU, dX)))

    def tip_distance(self, X: np.ndarray) -> np.ndarray:
        """Distance of the tip to the current condition's target, for states ``(..., dX)``."""
        return np.linalg.norm(self.tip_position(X) - self.target, axis=-1)

    def _success(self, x_final):
        return bool(self.tip_distance(x_final) < self.success_distance)

    def _observation(self, x):
        if self.observation == "blind":
            return x[:2 * self.model.nv].copy()
        return x.copy()
