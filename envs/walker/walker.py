"""Planar biped walking (``gps/Walker-v0``): the GPS-2014 seven-link walker tracks a forward speed.

**Model.** MuJoCo, gravity on (−9.81 m/s²), Euler integrator (``integrator="implicitfast"`` is an
option), timestep 0.01 s, ``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). The biped moves in the vertical
x–z plane. Seven capsule links: a torso (0.4 m long, radius 0.07 m, 8 kg, centre 1.25 m above the ground
when standing straight), and per leg a thigh (0.45 m, r 0.05 m, 3.5 kg), a shin (0.5 m, r 0.04 m, 2.5 kg) and
a foot (a horizontal capsule of radius 0.05 m from 0.06 m behind to 0.14 m in front of the ankle, whose
axis is 0.05 m below the ankle; 1 kg); 22 kg in all. A planarising root joins the torso to the world:
``rootx`` (slide along x), ``rootz`` (slide along z; its ``ref`` makes qpos[1] the torso centre's height)
and ``rooty`` (hinge about −y: the torso pitch, positive = leaning back). Six hinges, all about −y (a
positive angle turns the distal link counter-clockwise in the side view, i.e. forward for a link hanging
down): hips (range [−1, 2] rad, positive = flexion), knees ([−2.6, 0], negative = flexion) and ankles
([−0.8, 0.8], positive = toe up), right leg first. Every hinge has damping 5 N·m·s/rad (treated implicitly by
Euler) and armature 0.1 kg·m², which keeps the light feet stable under torques held for 0.05 s. The joint
limits are soft like the contacts (``solreflimit`` 0.02, ``solimplimit`` (0.0001, 0.99, 0.05, 0.5, 2): the
limit torque ramps up over the first 0.05 rad past the limit); a stiff limit switched on abruptly when a knee
straightened during a step, and a plan's 1e-8 action rounding then grew to a fall within ten steps. Actuators:
``motor`` with ctrlrange [−1, 1] and gear (100, 100, 50) N·m (hip, knee, ankle), so the action is the
torque divided by its bound. The right leg is blue, the left one orange.

**Contacts.** Only body–floor contacts (the legs pass through each other, as in the planar original):
every link collides with the floor plane (so a fall is a real fall), ``condim=3`` with friction 1.0,
``solref`` (0.02, 1) (twice the timestep, the stable minimum), ``solimp`` (0.0001, 0.99, 0.01, 0.5, 2): the
impedance ramps smoothly from ~0 to 0.99 over the first centimetre of penetration, so contact forces start
at zero and the finite-difference Jacobians of ``mjd_transitionFD`` stay bounded; a standing or walking
foot sinks about 1 cm (measured: ≤ 1.1 cm while walking, ≤ 1.5 cm under full-torque pushes into the floor,
≤ 5 cm transiently when a falling body hits it; link centres stay above the floor). The solver's warm start
is disabled, so a step depends only on (qpos, qvel, ctrl):
the env and every planner's copy of the model (which reset their data before each step) compute exactly
the same trajectory, and an open-loop replay of a plan reproduces it.

**State** (19-D): x = [qpos (9), qvel (9), v*] with qpos = (x, z, pitch, hip_r, knee_r, ankle_r, hip_l,
knee_l, ankle_l): the 18-D GPS walker state first, then the condition's target speed v* (constant during
an episode, so a controller can tell the conditions apart at t = 0; the cost uses the condition's v*).
**Action** (6-D): normalised torques (hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l) ∈ [−1, 1].
**Observation**: ``observation="state"`` (default) gives x; ``"blind"`` gives the 18-D physics state only.

**Conditions.** Every episode starts standing straight at rest (all joint angles 0, torso centre at
1.25 m, feet flat on the floor); the condition is the target forward speed v*. Training: v* ∈ (0.6, 0.8,
1.0, 1.2) m/s. Test (``"test:j"``): (0.7, 0.9, 1.1) between them, (0.5, 1.3) beyond. Kwargs
``train_speeds`` / ``test_speeds`` replace either set.

**Cost** (per step, the same at every t; a quadratic with exact derivatives):

    l_t = ½ w_v (ẋ − v*)² + ½ w_z (z − z*)² + ½ w_θ θ² + ½ w_u Σ_j u_j²,

with ẋ the torso's forward velocity (qvel[0]), z the torso centre's height, θ the pitch, w_v = 1,
w_z = 10, z* = 1.2 m (knees slightly bent), w_θ = 1 and w_u = 0.01.

**Success** (on the whole episode, recorded while it runs; :meth:`WalkerEnv.trajectory_success` is the same
rule on a state array): the walker never falls — the torso centre stays above ``fall_height`` = 0.8 m at
every step x_0..x_{T−1} — AND its average forward speed (x_{T−1} − x_0)/((T − 1) dt) is at least
``speed_fraction`` = 80 % of v*.

**Stabilising demonstration.** Walking from a standing start is hard to discover (iLQR from zero torques
falls or shuffles); GPS-2014 started from a demonstration with a known stabilising controller.
:meth:`WalkerEnv.demonstration` builds one for any condition, by code in :mod:`envs.walker.demo`, with no
downloads: a SIMBICON-style finite-state walking controller (Yin, Loken & van de Panne 2007) run on this
model at the env's 20 Hz, which gives a nominal walking trajectory (X̄, Ū), and a time-varying LQR
stabiliser K_t around it (Riccati recursion on the ``mjd_transitionFD`` linearisation of the env step).
The TVLG controller u_t = Ū_t + K_t (x − X̄_t) = K_t x + k_t (covariance ``noise²·I``) walks the whole
episode without falling (average 0.55–0.78 m/s for v* = 0.5–1.3 m/s: a success for v* ≤ 0.7, too slow for
the faster targets), also from perturbed starts and under action noise, and can be any agent's initial
controller. To start ``ILQG`` from it, before ``learn``::

    env = gym.make("gps/Walker-v0")
    agent = ILQG(env=env, max_iter=200)
    for m, c in enumerate(agent.task.conditions):
        demo = env.unwrapped.demonstration(c)
        agent.X_nominal[m], agent.U_nominal[m], agent.gains[m] = demo.X, demo.U, demo.K

**Feasibility** (``ILQG(max_iter=200)``, iLQR, no MPC, one CPU core): started from the demonstration, the
plans walk every training condition without falling, at average speeds 0.584, 0.768, 0.949 and 1.123 m/s
(94–97 % of v*; torso centre ≥ 1.146 m), plan costs 0.56, 1.13, 2.05 and 3.80, 200 iterations (~50 s) per
condition; executed on the env they reproduce the plans exactly. From the standing start with zero torques
(no demonstration), iLQR does not find a gait: it falls (see the project notes). Doing nothing falls on
every condition.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import spaces

from envs.costs import quadratic_cost
from envs.mujoco_base import MujocoTrajectoryEnv

XML = """
<mujoco model="walker">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" integrator="{integrator}"><flag warmstart="disable"/></option>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.97" rgb2="0.55 0.62 0.72" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.83" rgb2="0.7 0.7 0.68" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="120 8"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 -1 0" damping="{damping}" armature="{armature}" limited="true"
           solreflimit="{solref} 1" solimplimit="{solimplimit}"/>
    <geom contype="1" conaffinity="0" condim="3" friction="{friction} 0.005 0.0001" solref="{solref} 1"
          solimp="{solimp}" rgba="0.3 0.5 0.8 1"/>
    <motor ctrlrange="-1 1"/>
  </default>
  <worldbody>
    <light pos="0 -2 4" dir="0 0.4 -1" diffuse="0.8 0.8 0.8" mode="trackcom"/>
    <camera name="side" pos="0 -3.6 1.5" xyaxes="1 0 0 0 0.25 1" mode="trackcom"/>
    <geom name="floor" type="plane" pos="12 0 0" size="30 2 0.1" conaffinity="1" material="grid" rgba="1 1 1 1"/>
    <body name="torso" pos="0 0 {torso_z}">
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" damping="0" armature="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" ref="{torso_z}" limited="false" damping="0" armature="0"/>
      <joint name="rooty" type="hinge" axis="0 -1 0" limited="false" damping="0" armature="0"/>
      <geom name="torso" type="capsule" fromto="0 0 -{torso_h} 0 0 {torso_h}" size="0.07" mass="{m_torso}"
            rgba="0.35 0.35 0.4 1"/>
      {legs}
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""

LEG = """
      <body name="thigh_{s}" pos="0 0 -{torso_h}">
        <joint name="hip_{s}" range="{hip_range}"/>
        <geom name="thigh_{s}" type="capsule" fromto="0 0 0 0 0 -{thigh}" size="0.05" mass="{m_thigh}" rgba="{rgba}"/>
        <body name="shin_{s}" pos="0 0 -{thigh}">
          <joint name="knee_{s}" range="{knee_range}"/>
          <geom name="shin_{s}" type="capsule" fromto="0 0 0 0 0 -{shin}" size="0.04" mass="{m_shin}" rgba="{rgba}"/>
          <body name="foot_{s}" pos="0 0 -{shin}">
            <joint name="ankle_{s}" range="{ankle_range}"/>
            <geom name="foot_{s}" type="capsule" fromto="-{heel} 0 -{foot_r} {toe} 0 -{foot_r}" size="{foot_r}"
                  mass="{m_foot}" rgba="{rgba}"/>
          </body>
        </body>
      </body>"""

TORSO_HALF, THIGH, SHIN, ANKLE_HEIGHT = 0.2, 0.45, 0.5, 0.1  #: [m]
FOOT_RADIUS, HEEL, TOE = 0.05, 0.06, 0.14  #: [m]
MASSES = (8.0, 3.5, 2.5, 1.0)  #: torso, thigh, shin, foot [kg]
GEARS = (100.0, 100.0, 50.0)  #: torque bounds of hip, knee, ankle [N·m]
RANGES = ((-1.0, 2.0), (-2.6, 0.0), (-0.8, 0.8))  #: hip, knee, ankle [rad]
TORSO_Z = ANKLE_HEIGHT + SHIN + THIGH + TORSO_HALF  #: torso centre height standing straight (1.25 m)
SOLIMP = (0.0001, 0.99, 0.01, 0.5, 2.0)
SOLIMP_LIMIT = (0.0001, 0.99, 0.05, 0.5, 2.0)  #: joint limits: the same smooth onset, over 0.05 rad
JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")
OBSERVATIONS = ("state", "blind")

TRAIN_SPEEDS = (0.6, 0.8, 1.0, 1.2)  #: [m/s]
TEST_SPEEDS = (0.7, 0.9, 1.1, 0.5, 1.3)  #: [m/s] three between the training speeds, two beyond


def walker_xml(integrator: str = "Euler", damping: float = 5.0, armature: float = 0.1, friction: float = 1.0,
               solref: float = 0.02, solimp=SOLIMP, gears=GEARS, width: int = 640, height: int = 480,
               solimplimit=SOLIMP_LIMIT) -> str:
    """The MJCF model (see the module docstring for the figures)."""
    legs = ""
    for s, rgba in (("r", "0.25 0.45 0.85 1"), ("l", "0.9 0.5 0.2 1")):
        legs += LEG.format(s=s, rgba=rgba, torso_h=TORSO_HALF, thigh=THIGH, shin=SHIN, heel=HEEL, toe=TOE,
                           foot_r=FOOT_RADIUS, m_thigh=MASSES[1], m_shin=MASSES[2], m_foot=MASSES[3],
                           hip_range="{:g} {:g}".format(*RANGES[0]), knee_range="{:g} {:g}".format(*RANGES[1]),
                           ankle_range="{:g} {:g}".format(*RANGES[2]))
    motors = "\n    ".join(f'<motor name="{j}" joint="{j}" gear="{gears[i % 3]:g}"/>' for i, j in enumerate(JOINTS))
    return XML.format(integrator=integrator, width=width, height=height, damping=damping, armature=armature,
                      friction=friction, solref=solref, solimp=" ".join(str(float(v)) for v in solimp),
                      solimplimit=" ".join(str(float(v)) for v in solimplimit),
                      torso_z=TORSO_Z, torso_h=TORSO_HALF, m_torso=MASSES[0], legs=legs, motors=motors)


class WalkerEnv(MujocoTrajectoryEnv):
    """Planar seven-link biped that walks at a target speed (see the module docstring).

    :param horizon: steps per episode, T.
    :param train_speeds: target forward speeds v* of the training conditions [m/s].
    :param test_speeds: target forward speeds of the test conditions [m/s].
    :param speed_weight: w_v, weight of (ẋ − v*)².
    :param height_weight: w_z, weight of (z − z*)² on the torso centre's height.
    :param height_target: z*, the torso centre's target height [m].
    :param pitch_weight: w_θ, weight of the squared torso pitch.
    :param action_weight: w_u, weight of each squared normalised torque.
    :param fall_height: the walker has fallen when the torso centre is at or below this height [m].
    :param speed_fraction: success needs an average speed of at least this fraction of v*.
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (the 18-D physics state, without v*).
    :param integrator: ``"Euler"`` or ``"implicitfast"``.
    :param damping: joint damping of the six hinges [N·m·s/rad].
    :param armature: armature of the six hinges [kg·m²].
    :param friction: sliding friction coefficient of the floor contacts.
    :param solref: contact time constant [s] (≥ 2 timesteps for stability).
    :param solimp: MuJoCo contact impedance (dmin, dmax, width, midpoint, power).
    :param gears: torque bounds (hip, knee, ankle) [N·m]; the action is torque / bound.
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    def __init__(self, horizon: int = 100, train_speeds=TRAIN_SPEEDS, test_speeds=TEST_SPEEDS,
                 speed_weight: float = 1.0, height_weight: float = 10.0, height_target: float = 1.2,
                 pitch_weight: float = 1.0, action_weight: float = 1e-2, fall_height: float = 0.8,
                 speed_fraction: float = 0.8, observation: str = "state", integrator: str = "Euler",
                 damping: float = 5.0, armature: float = 0.1, friction: float = 1.0, solref: float = 0.02,
                 solimp=SOLIMP, gears=GEARS, render_mode: str | None = None, width: int = 640,
                 height: int = 480) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"Unknown observation {observation!r}; use one of {OBSERVATIONS}.")
        if integrator not in ("Euler", "implicitfast"):
            raise ValueError(f"integrator must be 'Euler' or 'implicitfast' (mjd_transitionFD rejects RK4), "
                             f"got {integrator!r}.")
        self.train_speeds = np.atleast_1d(np.asarray(train_speeds, dtype=np.float64))
        self.test_speeds = np.atleast_1d(np.asarray(test_speeds, dtype=np.float64))
        if self.train_speeds.ndim != 1 or self.test_speeds.ndim != 1 or not (len(self.train_speeds) and
                                                                              len(self.test_speeds)):
            raise ValueError("train_speeds and test_speeds must be non-empty sequences of speeds.")
        xml = walker_xml(integrator, damping, armature, friction, solref, solimp, gears, width, height)
        super().__init__(xml, 5, horizon, [], len(self.train_speeds), len(self.test_speeds), render_mode, width,
                         height, "side")
        nv = self.model.nv
        dX = 2 * nv + 1
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(dX,), dtype=np.float64)
        obs_dim = dX if observation == "state" else 2 * nv
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self._state = np.zeros(dX)
        self.observation = observation
        #: index of v* in the state
        self.speed_index = 2 * nv
        self.target_speed = float(self.train_speeds[0])
        self.height_target = float(height_target)
        self.fall_height = float(fall_height)
        self.speed_fraction = float(speed_fraction)
        self.state_weights = np.zeros(dX)
        self.state_weights[[1, 2, nv]] = height_weight, pitch_weight, speed_weight
        self.action_weights = np.full(self.model.nu, float(action_weight))
        self._x_target = np.zeros(dX)
        self._x_target[1] = self.height_target
        self.start_qpos = np.zeros(nv)
        self.start_qpos[1] = TORSO_Z
        self._min_height = np.inf
        self._start_x = 0.0
        self._demos: dict = {}
        self._scratch: mujoco.MjData | None = None

    # ----------------------------------------------------------------- state map
    def state_from_data(self, model, data) -> np.ndarray:
        """x = [qpos, qvel, v*] (v* of the current condition)."""
        x = np.empty(2 * model.nv + 1)
        x[:model.nv] = data.qpos
        x[model.nv:2 * model.nv] = data.qvel
        x[-1] = self.target_speed
        return x

    def state_jacobian(self, model, data, eps: float = 1e-6) -> np.ndarray:
        """∂x/∂[qpos, qvel]: the identity on top of a zero row for the constant v*."""
        return np.eye(2 * model.nv + 1, 2 * model.nv)

    # ----------------------------------------------------------------- conditions
    def speed_of(self, kind: str, index: int) -> float:
        """The target speed v* of a condition."""
        return float((self.train_speeds if kind == "train" else self.test_speeds)[index])

    def _configure_condition(self, kind, index):
        self.target_speed = self.speed_of(kind, index)
        self._x_target[self.model.nv] = self.target_speed  # the target of qvel[0]
        return self.start_qpos.copy(), np.zeros(self.model.nv)

    # ----------------------------------------------------------------- episode bookkeeping
    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self._min_height = np.inf
        self._start_x = float(self._state[0])
        return obs, info

    def _next_state(self, x, u):
        self._min_height = min(self._min_height, float(x[1]))  # x_t, t = 0..T−2 (x_{T−1} joins in _success)
        return super()._next_state(x, u)

    # ----------------------------------------------------------------- cost and success
    def _cost_terms(self, X, U, t, derivatives):
        K = len(t)
        if K == 1:  # env.step's case: views, not np.broadcast_to (which cost half of a step's Python time)
            return quadratic_cost(X, U, self._x_target, self.state_weights[None], self.action_weights[None], derivatives)
        return quadratic_cost(X, U, self._x_target, np.broadcast_to(self.state_weights, (K, X.shape[-1])),
                              np.broadcast_to(self.action_weights, (K, U.shape[-1])), derivatives)

    def average_speed(self, x_start: np.ndarray | float, x_final: np.ndarray) -> np.ndarray:
        """(x_{T−1} − x_0) / ((T − 1) dt) from the start x position (or state) and final state(s)."""
        x0 = x_start if np.ndim(x_start) == 0 else np.asarray(x_start)[..., 0]
        return (np.asarray(x_final)[..., 0] - x0) / ((self.horizon - 1) * self.dt)

    def trajectory_success(self, X: np.ndarray) -> np.ndarray:
        """The success rule on whole trajectories ``(..., T, dX)`` (x_0..x_{T−1}) under the current condition:
        the torso centre above ``fall_height`` at every step and an average speed ≥ ``speed_fraction``·v*."""
        X = np.asarray(X, dtype=np.float64)
        upright = np.all(X[..., 1] > self.fall_height, axis=-1)
        fast = self.average_speed(X[..., 0, :], X[..., -1, :]) >= self.speed_fraction * self.target_speed
        return upright & fast

    def _success(self, x_final):
        upright = min(self._min_height, float(x_final[1])) > self.fall_height
        fast = self.average_speed(self._start_x, x_final) >= self.speed_fraction * self.target_speed
        return bool(upright and fast)

    def _observation(self, x):
        if self.observation == "blind":
            return x[:2 * self.model.nv].copy()
        return x.copy()

    # ----------------------------------------------------------------- demonstration
    def demonstration(self, condition=None, noise: float = 0.05):
        """The stabilising demonstration of a condition (default: the current one); see
        :func:`envs.walker.demo.stabilizing_demonstration`. Built on first use and cached per condition.

        :param condition: a condition label (``i`` or ``"test:j"``); switches the env to it, as
            :meth:`initial_state` does.
        :param noise: standard deviation of the controller's Gaussian action noise (its covariance is noise²·I).
        :return: a :class:`envs.walker.demo.Demonstration`.
        """
        from envs.walker.demo import stabilizing_demonstration

        condition = self.condition if condition is None else condition
        self.initial_state(condition)
        key = (self.condition, float(noise))
        if key not in self._demos:
            self._demos[key] = stabilizing_demonstration(self, condition, noise=noise)
        return self._demos[key]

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
        """The state x of a configuration (velocities ``qvel``, default 0) in the current condition."""
        x = np.zeros(self.state_space.shape)
        x[:self.model.nv] = qpos
        x[self.model.nv:2 * self.model.nv] = 0.0 if qvel is None else qvel
        x[-1] = self.target_speed
        return x
