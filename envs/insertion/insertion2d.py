"""2-D peg insertion (``gps/Insertion2D-v0``): a planar 3-link arm puts a peg into a slot.

**Model.** MuJoCo, gravity off (as in the original GPS models: a stand-in for gravity compensation),
Euler integrator, timestep 0.01 s, ``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). The arm moves in the
vertical x–z plane: three hinges about the world y axis (shoulder, elbow, wrist; an angle of 0 points a
link along +x, positive angles turn it down). Link 1 and link 2 are 0.4 m long (1.0 kg and 0.8 kg); link 3
is a 0.1 m wrist (0.2 kg) that carries the peg as its distal part: a capsule of radius 0.015 m (30 mm wide)
and length 0.2 m (0.2 kg), rounded tip included. The arm base sits at (0, 0, 0.6) in the nominal condition.
Joint damping (3, 2, 1) N·m·s/rad and armature (0.05, 0.05, 0.02) kg·m² keep the explicit integration
stable (MuJoCo's Euler treats joint damping implicitly); torques are bounded to ±(4, 3, 1.5) N·m, so no joint
is driven faster than about τ_max/damping = 1.3–1.5 rad/s. Joints are unlimited.

**Slot.** A surface with its top at z = 0 made of two 0.1 m-thick, 2 m-long boxes with a slot between them,
centred at x = 0.4, and a floor box whose top, the slot bottom, is at z = −0.1 (depth 0.1 m). The slot is
0.036 m wide: 3 mm of clearance on either side of the 30 mm peg (kwarg ``clearance``). The surface reaches
past the arm's reach on both sides, so the peg cannot get under it. All arm geoms collide with the surface
(not with each other). Contacts: frictionless (``condim=1``, as in the original model; ``condim=3`` with
``friction`` is an option), ``solref = (0.02, 1)`` (time constant 2× the timestep, the stable minimum) and
``solimp = (0.0001, 0.99, 0.005, 0.5, 2)``: the impedance rises smoothly from ~0 to 0.99 over the first 5 mm
of penetration, so a contact force starts at zero instead of jumping, which keeps the finite-difference
Jacobians that planners take through contacts bounded (a constant 0.95–0.99 impedance gave per-step
Jacobian entries of 1e11 and stalled iLQR). No margin. Measured under full-torque pushing into the surface,
the walls and the floor: at most about 5 mm of penetration; the boxes are 0.1 m thick, so the peg cannot
tunnel through them (``tests/test_insertion.py``).

**State** (18-D): x = [q (3), q̇ (3), p_tip (3), p_base (3), ṗ_tip (3), ṗ_base (3)], the EE points in world
coordinates (their y entries are always 0) and their velocities J q̇. **Action**: the three joint torques.
**Observation**: ``observation="state"`` (default) gives x; ``"blind"`` gives [q, q̇] only (6-D): no EE points,
so nothing tells where the slot is relative to the arm.

**Conditions.** Every condition starts at rest in the same joint configuration q_0 = (−0.75, 2.07, 0.75)
(elbow up, the peg tilted 0.5 rad from vertical, tip 0.22 m above the surface and 0.15 m to the left of the
slot in the nominal condition); the condition moves the arm base in the plane by an offset (Δx, Δz).
Training: the four corners (±0.1, ±0.1) m. Test (``"test:j"``): j = 0..4 the centre and the four edge
midpoints of that square, (0, 0), (±0.1, 0), (0, ±0.1) (between the training conditions), j = 5..8 the points
(±0.15, 0), (0, ±0.15) beyond them. Kwargs ``train_offsets`` / ``test_offsets`` replace either set.

**Cost** (see :mod:`envs.insertion.common`): the GPS end-effector penalty on the peg tip (target: the
centre of the slot bottom, (0.4, 0, −0.1)) and the peg base (target (0.4, 0, 0.1), where it is when the
peg stands fully inserted), l1 = 0.1, l2 = 10, α = 1e-5, weight 1 per step and 10 at t = T−1, plus
½ Σ wu u² with wu = 1e-3·(1, 4/3, 8/3) = 1e-3·τ_max,shoulder/τ_max (the inverse relative torque scales).

**Success** (on x_{T−1}): |x_tip − 0.4| ≤ 0.018 (inside the slot) and z_tip ≤ −0.1 + 0.06, i.e. the tip at
most 6 cm above the slot bottom, at least 4 cm deep in the 10 cm slot.
"""

from __future__ import annotations

import numpy as np

from envs.insertion.common import InsertionEnv

XML = """
<mujoco model="insertion2d">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.97" rgb2="0.55 0.62 0.72" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.72 0.72 0.7" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <default>
    <joint type="hinge" axis="0 1 0" limited="false"/>
    <geom contype="0" conaffinity="0" condim="{condim}" friction="{friction} 0.005 0.0001" solref="{solref} 1"
          solimp="{solimp}" margin="0"/>
    <default class="surface"><geom type="box" contype="1" conaffinity="1" rgba="0.45 0.47 0.52 1"/></default>
    <default class="arm"><geom type="capsule" contype="2" conaffinity="1" rgba="0.3 0.5 0.8 1"/></default>
  </default>
  <worldbody>
    <light pos="0.3 -1.2 1.6" dir="0 0.6 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="-0.5 -1 0.5" dir="0.4 1 -0.2" diffuse="0.3 0.3 0.3"/>
    <camera name="side" pos="0.25 -1.5 0.33" xyaxes="1 0 0 0 0 1"/>
    <geom name="ground" type="plane" pos="0 0 -0.2" size="2 2 0.1" material="grid"/>
    <geom name="surface_left" class="surface" pos="{left_x} 0 -0.05" size="{block_hx} 0.05 0.05"/>
    <geom name="surface_right" class="surface" pos="{right_x} 0 -0.05" size="{block_hx} 0.05 0.05"/>
    <geom name="slot_floor" class="surface" pos="{slot_x} 0 -0.15" size="{floor_hx} 0.05 0.05"/>
    <site name="slot_bottom" pos="{slot_x} -0.05 -0.1" size="0.006" rgba="0.1 0.8 0.1 1"/>
    <body name="base" pos="{base_x} 0 {base_z}">
      <geom type="cylinder" fromto="0 -0.04 0 0 0.04 0" size="0.045" rgba="0.2 0.2 0.25 1"/>
      <body name="link1">
        <joint name="shoulder" damping="{d1}" armature="{a1}"/>
        <geom class="arm" fromto="0 0 0 {l1} 0 0" size="0.025" mass="{m1}"/>
        <body name="link2" pos="{l1} 0 0">
          <joint name="elbow" damping="{d2}" armature="{a2}"/>
          <geom class="arm" fromto="0 0 0 {l2} 0 0" size="0.02" mass="{m2}"/>
          <body name="link3" pos="{l2} 0 0">
            <joint name="wrist" damping="{d3}" armature="{a3}"/>
            <geom class="arm" fromto="0 0 0 {wrist} 0 0" size="0.018" mass="{m3}"/>
            <geom name="peg" class="arm" fromto="{peg_from} 0 0 {peg_to} 0 0" size="{peg_r}" mass="{m_peg}"
                  rgba="0.9 0.55 0.15 1"/>
            <site name="peg_tip" pos="{tip} 0 0" size="0.005" rgba="1 0.1 0.1 1"/>
            <site name="peg_base" pos="{wrist} 0 0" size="0.005" rgba="1 0.9 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" ctrlrange="-{t1} {t1}"/>
    <motor name="elbow" joint="elbow" ctrlrange="-{t2} {t2}"/>
    <motor name="wrist" joint="wrist" ctrlrange="-{t3} {t3}"/>
  </actuator>
</mujoco>
"""

LINKS = (0.4, 0.4, 0.1)  #: link 1, link 2, wrist part of link 3 [m]
PEG_RADIUS, PEG_LENGTH = 0.015, 0.2
SLOT_X, SLOT_DEPTH = 0.4, 0.1
BASE = (0.0, 0.6)  #: nominal arm base (x, z)
MASSES = (1.0, 0.8, 0.2, 0.2)  #: link 1, link 2, wrist, peg [kg]
DAMPING = (3.0, 2.0, 1.0)
ARMATURE = (0.05, 0.05, 0.02)
TORQUE_LIMITS = (4.0, 3.0, 1.5)
START_QPOS = (-0.75, 2.07, 0.75)
SOLIMP = (0.0001, 0.99, 0.005, 0.5, 2.0)  #: constant impedance: no penetration-dependent stiffness for the FD Jacobians

TRAIN_OFFSETS = np.array([[-0.1, -0.1], [-0.1, 0.1], [0.1, -0.1], [0.1, 0.1]])
TEST_OFFSETS = np.array([[0.0, 0.0], [-0.1, 0.0], [0.1, 0.0], [0.0, -0.1], [0.0, 0.1],
                         [-0.15, 0.0], [0.15, 0.0], [0.0, -0.15], [0.0, 0.15]])


def insertion2d_xml(clearance: float = 0.003, condim: int = 1, friction: float = 0.3, solref: float = 0.02, solimp=SOLIMP,
                    torque_limits=TORQUE_LIMITS, width: int = 480, height: int = 480) -> str:
    """The MJCF model of the 2-D task (see the module docstring for the figures)."""
    half = PEG_RADIUS + clearance
    block = 1.0
    l1, l2, wrist = LINKS
    t1, t2, t3 = torque_limits
    return XML.format(
        width=width, height=height, condim=condim, friction=friction, solref=solref,
        solimp=" ".join(str(float(v)) for v in solimp),
        left_x=SLOT_X - half - block, right_x=SLOT_X + half + block, block_hx=block, slot_x=SLOT_X,
        floor_hx=half + 2 * block, base_x=BASE[0], base_z=BASE[1], l1=l1, l2=l2, wrist=wrist,
        peg_from=wrist + PEG_RADIUS, peg_to=wrist + PEG_LENGTH - PEG_RADIUS, peg_r=PEG_RADIUS,
        tip=wrist + PEG_LENGTH, m1=MASSES[0], m2=MASSES[1], m3=MASSES[2], m_peg=MASSES[3],
        d1=DAMPING[0], d2=DAMPING[1], d3=DAMPING[2], a1=ARMATURE[0], a2=ARMATURE[1], a3=ARMATURE[2],
        t1=t1, t2=t2, t3=t3)


class Insertion2DEnv(InsertionEnv):
    """Planar 3-link peg insertion (see the module docstring).

    :param horizon: steps per episode, T.
    :param clearance: gap between the peg and each slot wall [m] (the slot is 2·(0.015 + clearance) wide).
    :param train_offsets: ``(M, 2)`` arm-base offsets (Δx, Δz) of the training conditions [m].
    :param test_offsets: ``(M', 2)`` arm-base offsets of the test conditions [m].
    :param torque_limits: symmetric torque bounds of (shoulder, elbow, wrist) [N·m].
    :param l1: weight of the log term of the EE cost.
    :param l2: weight of the quadratic term of the EE cost.
    :param alpha: α inside the log.
    :param final_multiplier: weight of the EE cost at t = T−1 (1 before).
    :param action_weight: overall torque-cost weight; wu = action_weight / (relative torque scale).
    :param point_weights: per-coordinate EE weights, broadcastable to ``(2, 3)`` (tip, base).
    :param penalty: ``"log"`` (GPS, default) or ``"sqrt"`` (convex √(α + d²) instead of the log).
    :param success_depth: the tip must end at most this far above the slot bottom [m].
    :param condim: MuJoCo contact dimensionality of the peg contacts (1: frictionless, 3: with friction).
    :param friction: sliding friction coefficient (used with ``condim=3``).
    :param solref: contact time constant [s] (≥ 2 timesteps for stability).
    :param solimp: MuJoCo contact impedance (dmin, dmax, width, midpoint, power).
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (joint angles and velocities only).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    def __init__(self, horizon: int = 100, clearance: float = 0.003, train_offsets=None, test_offsets=None,
                 torque_limits=TORQUE_LIMITS, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 1e-3, point_weights=1.0,
                 penalty: str = "log", success_depth: float = 0.06, condim: int = 1, friction: float = 0.3,
                 solref: float = 0.02, solimp=SOLIMP, observation: str = "state", render_mode: str | None = None,
                 width: int = 480, height: int = 480) -> None:
        limits = np.asarray(torque_limits, dtype=np.float64)
        xml = insertion2d_xml(clearance, condim, friction, solref, solimp, limits, width, height)
        self.clearance = float(clearance)
        super().__init__(
            xml, "base", START_QPOS, hole_floor=[SLOT_X, 0.0, -SLOT_DEPTH],
            hole_half_widths=[PEG_RADIUS + clearance, np.inf], peg_length=PEG_LENGTH,
            offset_axes=[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            train_offsets=TRAIN_OFFSETS if train_offsets is None else train_offsets,
            test_offsets=TEST_OFFSETS if test_offsets is None else test_offsets,
            horizon=horizon, frame_skip=5, l1=l1, l2=l2, alpha=alpha, final_multiplier=final_multiplier,
            action_weights=action_weight * np.max(limits) / limits, point_weights=point_weights, penalty=penalty,
            success_depth=success_depth, observation=observation, render_mode=render_mode, width=width,
            height=height, camera="side")
