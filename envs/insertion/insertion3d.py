"""3-D peg insertion (``gps/Insertion3D-v0``): a 7-DoF PR2-style arm puts a peg into a square hole.

**Model.** MuJoCo, gravity off (as in the original ``pr2_arm3d.xml``), Euler integrator, timestep 0.01 s,
``frame_skip`` 5 (dt = 0.05 s), T = 100 (5 s). The arm follows the PR2's right arm: shoulder pan (about
z), shoulder lift (y, 0.1 m out from the pan axis), upper-arm roll (x), a 0.4 m upper arm, elbow flex (y),
forearm roll (x), a 0.32 m forearm, wrist flex (y), wrist roll (x), and a 0.16 m palm with two fingers.
The peg is a capsule of radius 0.025 m (50 mm thick) held across the gripper (along the tool frame's z
axis, as in the original), 0.25 m from its tip to its base: the tip 0.2 m below the grip, the base 0.05 m
above it. Masses (kg): shoulder 3.0 (pan link) and 1.0 (lift link), upper arm 2.0, elbow 0.5, forearm 1.2,
wrist 0.3, palm 0.5, fingers 0.1 each, peg 0.15. The shoulder sits 0.55 m above the table top, at
(0, 0, 0.55) in the nominal condition, on a (visual) pedestal. Torques are bounded to ±10·PR2_GAINS N·m,
PR2_GAINS = (3.09, 1.08, 0.393, 0.674, 0.111, 0.152, 0.098) (the original's relative torque scales), i.e.
±(30.9, 10.8, 3.93, 6.74, 1.11, 1.52, 0.98); joint damping is the bound / (2 rad/s), i.e.
(15.45, 5.4, 1.965, 3.37, 0.555, 0.76, 0.49) N·m·s/rad, so no joint is driven faster than about 2 rad/s,
and every joint has 0.03 kg·m² armature, which keeps the light distal joints stable under explicit
integration. Joints are unlimited (no joint-limit constraints).

**Table and hole.** The table top is at z = 0 and spans 2.8 m × 2.8 m (beyond the arm's reach). The hole is
centred at (0.65, 0), square, 0.058 m across (half-width 0.029 m: 4 mm of clearance around the 50 mm peg;
kwarg ``clearance``) and 0.1 m deep (floor at z = −0.1), with a 45° chamfer, 15 mm deep, around the mouth
(the opening is 0.088 m across at the table top) that guides the peg in. The table is two layers of
boxes (above and below the chamfer's lower edge), four chamfer plates, and a floor box: 0.1 m of material
everywhere. Every arm geom collides with the table (not with the arm). Contacts: frictionless
(``condim=1``, as in the original; ``condim=3`` with ``friction`` is an option), ``solref = (0.02, 1)``,
``solimp = (0.0001, 0.99, 0.005, 0.5, 2)`` (the impedance rises smoothly over the first 5 mm of
penetration, so contact forces start at zero and the finite-difference Jacobians that planners take
through contacts stay bounded), no margin. Under full-torque pushing into the table, the chamfer, the walls
and the floor the penetration stays below about 5 mm (``tests/test_insertion.py``).

**State** (26-D): x = [q (7), q̇ (7), p_tip (3), p_base (3), ṗ_tip (3), ṗ_base (3)], EE points in world
coordinates. **Action**: the seven joint torques. **Observation**: ``observation="state"`` (default) gives
x; ``"blind"`` gives [q, q̇] (14-D), with no EE points and so no information on where the hole is.

**Conditions.** Every condition starts at rest in q_0 = (−0.1, −0.25, 0.1, 1.8, 0.65, −2.0, 0) (elbow out,
forearm pointing down, the peg tilted 23° from vertical with its tip 0.21 m above the table and 0.16 m from
the hole's axis in the nominal condition); the condition moves the arm base in the table plane by
(Δx, Δy). Training: the four corners (±0.1, ±0.1) m. Test (``"test:j"``): j = 0..4 the centre and the edge
midpoints (0, 0), (±0.1, 0), (0, ±0.1) (between the training conditions), j = 5..8 the points (±0.15, 0),
(0, ±0.15) beyond them. Kwargs ``train_offsets`` / ``test_offsets`` replace either set.

**Cost** (see :mod:`envs.insertion.common`): the GPS end-effector penalty on the peg tip (target: the
centre of the hole floor, (0.65, 0, −0.1)) and the peg base (target (0.65, 0, 0.15), the peg standing fully
inserted), l1 = 0.1, l2 = 10, α = 1e-5, per-coordinate weights wp = (2, 2, 1) on each point (horizontal
errors count double, as in the MDGPS/BADMM peg configs; with wp = 1 iLQR found a local minimum in one test
condition with the peg leaning on the table), weight 1 per step and 10 at t = T−1, plus ½ Σ wu u² with
wu = 1e-3 / PR2_GAINS (as in the MDGPS peg configs).

**Success** (on x_{T−1}): the tip inside the hole (|x_tip − 0.65| ≤ 0.029 and |y_tip| ≤ 0.029) and
z_tip ≤ −0.1 + 0.06: at most 6 cm above the hole floor, at least 4 cm deep in the 10 cm hole.
"""

from __future__ import annotations

import numpy as np

from envs.insertion.common import InsertionEnv
from envs.mjcf import PR2_ARM, PR2_ARM_END, fmt_vector, look_at

XML = """
<mujoco model="insertion3d">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.97" rgb2="0.55 0.62 0.72" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.72 0.72 0.7" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <default>
    <joint type="hinge" limited="false" armature="{armature}"/>
    <geom contype="0" conaffinity="0" condim="{condim}" friction="{friction} 0.005 0.0001" solref="{solref} 1"
          solimp="{solimp}" margin="0"/>
    <default class="table"><geom type="box" contype="1" conaffinity="1" rgba="0.62 0.5 0.38 1"/></default>
    <default class="chamfer"><geom type="box" contype="1" conaffinity="1" rgba="0.3 0.3 0.33 1"/></default>
    <default class="arm"><geom type="capsule" contype="2" conaffinity="1" rgba="0.55 0.57 0.62 1"/></default>
    <default class="grip"><geom type="capsule" contype="2" conaffinity="1" rgba="0.25 0.25 0.28 1"/></default>
  </default>
  <worldbody>
    <light pos="0.6 -1.0 1.8" dir="-0.1 0.5 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="-0.5 1 1.2" dir="0.5 -0.5 -1" diffuse="0.3 0.3 0.3"/>
    <camera name="view" pos="{cam_pos}" xyaxes="{cam_xyaxes}"/>
    <geom name="ground" type="plane" pos="0 0 -0.6" size="3 3 0.1" material="grid"/>
    <geom name="table_east" class="table" pos="{east_x} 0 {top_z}" size="{east_hx} {table_hy} {top_hz}"/>
    <geom name="table_west" class="table" pos="{west_x} 0 {top_z}" size="{west_hx} {table_hy} {top_hz}"/>
    <geom name="table_north" class="table" pos="{hole_x} {north_y} {top_z}" size="{top_half} {side_hy} {top_hz}"/>
    <geom name="table_south" class="table" pos="{hole_x} -{north_y} {top_z}" size="{top_half} {side_hy} {top_hz}"/>
    <geom name="wall_east" class="table" pos="{low_east_x} 0 {low_z}" size="{low_east_hx} {table_hy} {low_hz}"/>
    <geom name="wall_west" class="table" pos="{low_west_x} 0 {low_z}" size="{low_west_hx} {table_hy} {low_hz}"/>
    <geom name="wall_north" class="table" pos="{hole_x} {low_north_y} {low_z}" size="{half} {low_side_hy} {low_hz}"/>
    <geom name="wall_south" class="table" pos="{hole_x} -{low_north_y} {low_z}" size="{half} {low_side_hy} {low_hz}"/>
    <geom name="hole_floor" class="table" pos="{hole_x} 0 {floor_z}" size="0.2 0.2 0.05" rgba="0.35 0.28 0.2 1"/>
    <geom name="chamfer_east" class="chamfer" pos="{ch_x_east} 0 {ch_z}" euler="0 {tilt} 0" size="{ch_t} {ch_l} {ch_h}"/>
    <geom name="chamfer_west" class="chamfer" pos="{ch_x_west} 0 {ch_z}" euler="0 -{tilt} 0" size="{ch_t} {ch_l} {ch_h}"/>
    <geom name="chamfer_north" class="chamfer" pos="{hole_x} {ch_off} {ch_z}" euler="-{tilt} 0 0" size="{ch_l} {ch_t} {ch_h}"/>
    <geom name="chamfer_south" class="chamfer" pos="{hole_x} -{ch_off} {ch_z}" euler="{tilt} 0 0" size="{ch_l} {ch_t} {ch_h}"/>
    <site name="hole_bottom" pos="{hole_x} 0 -0.1" size="0.008" rgba="0.1 0.8 0.1 1"/>
""" + PR2_ARM + """\
                    <geom class="grip" fromto="{palm_end} 0.03 0 {tool} 0.03 0" size="0.01" mass="{m_finger}"/>
                    <geom class="grip" fromto="{palm_end} -0.03 0 {tool} -0.03 0" size="0.01" mass="{m_finger}"/>
                    <body name="tool" pos="{tool} 0 0">
                      <geom name="peg" class="arm" fromto="0 0 {peg_lo} 0 0 {peg_hi}" size="{peg_r}" mass="{m_peg}"
                            rgba="0.9 0.55 0.15 1"/>
                      <site name="peg_tip" pos="0 0 -{tip_below}" size="0.008" rgba="1 0.1 0.1 1"/>
                      <site name="peg_base" pos="0 0 {base_above}" size="0.008" rgba="1 0.9 0.1 1"/>
""" + PR2_ARM_END

JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll", "wrist_flex", "wrist_roll")
PR2_GAINS = np.array([3.09, 1.08, 0.393, 0.674, 0.111, 0.152, 0.098])
TORQUE_SCALE = 10.0  #: torque bound = TORQUE_SCALE · PR2_GAINS
MAX_JOINT_SPEED = 2.0  #: damping = torque bound / MAX_JOINT_SPEED
ARMATURE = 0.03
UPPER_ARM, FOREARM, TOOL = 0.4, 0.32, 0.16
PEG_RADIUS, TIP_BELOW_GRIP, BASE_ABOVE_GRIP = 0.025, 0.2, 0.05
PEG_LENGTH = TIP_BELOW_GRIP + BASE_ABOVE_GRIP
HOLE_X, HOLE_DEPTH = 0.65, 0.1
BASE = (0.0, 0.0, 0.55)
MASSES = dict(m_pan=3.0, m_lift=1.0, m_upper=2.0, m_elbow=0.5, m_forearm=1.2, m_wrist=0.3, m_palm=0.5, m_finger=0.1,
              m_peg=0.15)
SOLIMP = (0.0001, 0.99, 0.005, 0.5, 2.0)
POINT_WEIGHTS = ((2.0, 2.0, 1.0), (2.0, 2.0, 1.0))  #: wp of the MDGPS/BADMM peg configs: horizontal errors count double
CHAMFER, CHAMFER_THICKNESS = 0.015, 0.02  #: 45° chamfer around the mouth: depth (= width) and plate thickness [m]
START_QPOS = (-0.1, -0.25, 0.1, 1.8, 0.65, -2.0, 0.0)
CAMERA_POS, CAMERA_TARGET = (1.35, -1.1, 1.0), (0.38, 0.0, 0.18)

TRAIN_OFFSETS = np.array([[-0.1, -0.1], [-0.1, 0.1], [0.1, -0.1], [0.1, 0.1]])
TEST_OFFSETS = np.array([[0.0, 0.0], [-0.1, 0.0], [0.1, 0.0], [0.0, -0.1], [0.0, 0.1],
                         [-0.15, 0.0], [0.15, 0.0], [0.0, -0.15], [0.0, 0.15]])


def insertion3d_xml(clearance: float = 0.004, condim: int = 1, friction: float = 0.3, solref: float = 0.02,
                    solimp=SOLIMP, torque_limits=None, width: int = 480, height: int = 480) -> str:
    """The MJCF model of the 3-D task (see the module docstring for the figures)."""
    limits = TORQUE_SCALE * PR2_GAINS if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)
    damping = limits / MAX_JOINT_SPEED
    half = PEG_RADIUS + clearance
    c = CHAMFER
    extent = 1.4  # the table reaches well beyond the arm's reach in every direction
    top = half + c  # the opening of the top layer, at the upper edge of the chamfer
    east_hx = (extent - top) / 2
    west_hx = (HOLE_X + extent - top) / 2
    side_hy = (extent - top) / 2
    low_east_hx, low_west_hx, low_side_hy = (extent - half) / 2, (HOLE_X + extent - half) / 2, (extent - half) / 2
    t = CHAMFER_THICKNESS / 2
    # chamfer plate: its inner face is the 45° slope from (top, 0) down to (half, -c); the plate lies under it
    ch_off = half + c / 2 + t / np.sqrt(2)
    geom = dict(top_z=-c / 2, top_hz=c / 2, low_z=-(c + HOLE_DEPTH) / 2, low_hz=(HOLE_DEPTH - c) / 2,
                floor_z=-HOLE_DEPTH - 0.05, east_x=HOLE_X + top + east_hx, east_hx=east_hx,
                west_x=HOLE_X - top - west_hx, west_hx=west_hx, table_hy=extent, north_y=top + side_hy,
                top_half=top, side_hy=side_hy, low_east_x=HOLE_X + half + low_east_hx, low_east_hx=low_east_hx,
                low_west_x=HOLE_X - half - low_west_hx, low_west_hx=low_west_hx, low_north_y=half + low_side_hy,
                low_side_hy=low_side_hy, ch_x_east=HOLE_X + ch_off,
                ch_x_west=HOLE_X - ch_off, ch_off=ch_off, ch_z=-c / 2 - t / np.sqrt(2), ch_t=t, ch_l=top,
                ch_h=c / np.sqrt(2), tilt=np.pi / 4)
    motors = "\n    ".join(f'<motor name="{j}" joint="{j}" ctrlrange="{-lim:.6g} {lim:.6g}"/>'
                           for j, lim in zip(JOINTS, limits, strict=True))
    fmt = dict(width=width, height=height, armature=ARMATURE, condim=condim, friction=friction, solref=solref,
               solimp=" ".join(str(float(v)) for v in solimp), cam_pos=fmt_vector(CAMERA_POS),
               cam_xyaxes=fmt_vector(look_at(CAMERA_POS, CAMERA_TARGET)),
               hole_x=HOLE_X, half=half, base_x=BASE[0], base_y=BASE[1], base_z=BASE[2], upper=UPPER_ARM, forearm=FOREARM,
               palm_end=TOOL - 0.07, tool=TOOL, peg_lo=-TIP_BELOW_GRIP + PEG_RADIUS,
               peg_hi=BASE_ABOVE_GRIP - PEG_RADIUS, peg_r=PEG_RADIUS, tip_below=TIP_BELOW_GRIP,
               base_above=BASE_ABOVE_GRIP, motors=motors, **MASSES, **geom)
    fmt.update({f"d{i}": damping[i] for i in range(7)})
    return XML.format(**fmt)


class Insertion3DEnv(InsertionEnv):
    """7-DoF PR2-style peg insertion (see the module docstring).

    :param horizon: steps per episode, T.
    :param clearance: gap between the peg and each hole wall [m] (the hole is 2·(0.025 + clearance) across).
    :param train_offsets: ``(M, 2)`` arm-base offsets (Δx, Δy) of the training conditions [m].
    :param test_offsets: ``(M', 2)`` arm-base offsets of the test conditions [m].
    :param torque_limits: symmetric torque bounds of the seven joints [N·m] (default 10·PR2_GAINS); the joint
        damping is these bounds / 2 rad/s.
    :param l1: weight of the log term of the EE cost.
    :param l2: weight of the quadratic term of the EE cost.
    :param alpha: α inside the log.
    :param final_multiplier: weight of the EE cost at t = T−1 (1 before).
    :param action_weight: torque-cost scale; wu = action_weight / PR2_GAINS.
    :param point_weights: per-coordinate EE weights, broadcastable to ``(2, 3)`` (tip, base).
    :param penalty: ``"log"`` (GPS, default) or ``"sqrt"`` (convex √(α + d²) instead of the log).
    :param success_depth: the tip must end at most this far above the hole floor [m].
    :param condim: MuJoCo contact dimensionality (1: frictionless, 3: with friction).
    :param friction: sliding friction coefficient (used with ``condim=3``).
    :param solref: contact time constant [s] (≥ 2 timesteps for stability).
    :param solimp: MuJoCo contact impedance (dmin, dmax, width, midpoint, power).
    :param observation: ``"state"`` (obs = state) or ``"blind"`` (joint angles and velocities only).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param width: rendered image width.
    :param height: rendered image height.
    """

    ik_seed = (0.0, 0.3, 0.0, 1.0, 0.0, -1.3, 0.0)

    def __init__(self, horizon: int = 100, clearance: float = 0.004, train_offsets=None, test_offsets=None,
                 torque_limits=None, l1: float = 0.1, l2: float = 10.0, alpha: float = 1e-5,
                 final_multiplier: float = 10.0, action_weight: float = 1e-3, point_weights=POINT_WEIGHTS,
                 penalty: str = "log", success_depth: float = 0.06, condim: int = 1, friction: float = 0.3,
                 solref: float = 0.02, solimp=SOLIMP, observation: str = "state", render_mode: str | None = None,
                 width: int = 480, height: int = 480) -> None:
        xml = insertion3d_xml(clearance, condim, friction, solref, solimp, torque_limits, width, height)
        self.clearance = float(clearance)
        half = PEG_RADIUS + clearance
        super().__init__(
            xml, "base", START_QPOS, hole_floor=[HOLE_X, 0.0, -HOLE_DEPTH], hole_half_widths=[half, half],
            peg_length=PEG_LENGTH, offset_axes=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            train_offsets=TRAIN_OFFSETS if train_offsets is None else train_offsets,
            test_offsets=TEST_OFFSETS if test_offsets is None else test_offsets,
            horizon=horizon, frame_skip=5, l1=l1, l2=l2, alpha=alpha, final_multiplier=final_multiplier,
            action_weights=action_weight / PR2_GAINS, point_weights=point_weights, penalty=penalty,
            success_depth=success_depth, observation=observation, render_mode=render_mode, width=width,
            height=height, camera="view", mouth_half_widths=[half + CHAMFER, half + CHAMFER])
