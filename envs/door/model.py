"""The MJCF model of ``gps/Door-v0`` and its dimensions (see :mod:`envs.door.door` for the task)."""

from __future__ import annotations

import numpy as np

from envs.mjcf import fmt_vector, look_at

OBSERVATIONS = ("state", "blind")
JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "wrist_flex", "wrist_roll")
PR2_GAINS = np.array([3.09, 1.08, 0.393, 0.674, 0.152, 0.098])  #: the PR2 gains of these joints (no forearm roll)
TORQUE_SCALE = 10.0  #: torque bound = TORQUE_SCALE · PR2_GAINS
MAX_JOINT_SPEED = 2.0  #: damping = torque bound / MAX_JOINT_SPEED
ARMATURE = 0.03
SITES = ("finger_top", "finger_tip", "above_handle", "handle_top", "handle_bottom")
BASE = (0.0, 0.0, 1.05)
UPPER_ARM, FOREARM = 0.45, 0.4
HINGE = (0.62, -0.1)  #: (x, y) of the hinge axis
DOOR_BOTTOM, DOOR_WIDTH, DOOR_HEIGHT, DOOR_THICKNESS = 0.02, 1.0, 1.2, 0.04
HANDLE_FROM_HINGE, HANDLE_Z, HANDLE_HALF_LENGTH = 0.8, 0.9, 0.125
BAR_RADIUS, BAR_OFFSET, STANDOFF_RADIUS = 0.015, 0.085, 0.012  #: bar axis BAR_OFFSET in front of the door's mid-plane
HOOK_RADIUS, HOOK_REACH, HOOK_DROP, PALM = 0.012, 0.15, 0.12, 0.08
GRIP_PRESS = 0.005  #: the grip targets sit this far into the bar (from the hook touching it)
DOOR_GAP = 0.005  #: clearance between the door and the doorway
DOOR_MASS, HINGE_DAMPING, HINGE_RANGE = 15.0, 5.0, (-2.0, 0.0)
#: waypoint pairs (a, b, offset) with indices into SITES: the cost pulls p_a to p_b + offset; first the
#: approach (the hook hanging in the gap's plane, its tip 0.15 m above the bar), then the grip
APPROACH_PAIRS = ((1, 2, (0.0, 0.0, 0.0)), (0, 2, (0.0, 0.0, HOOK_DROP)))
GRIP_PAIRS = ((0, 3, (0.0, 0.0, 0.0)), (1, 4, (0.0, 0.0, 0.0)))
START_QPOS = (-1.1, 0.5, 0.0, -2.2, 1.7, 0.0)
SOLIMP = (0.0001, 0.99, 0.005, 0.5, 2.0)
MASSES = dict(m_pan=3.0, m_lift=1.0, m_upper=2.0, m_elbow=0.5, m_forearm=1.2, m_wrist=0.3, m_palm=0.4,
              m_hook=0.1)
CAMERA_POS, CAMERA_TARGET = (-1.8, -1.0, 2.3), (0.3, -0.5, 0.8)  #: beside the arm: the door swings toward it

TRAIN_OFFSETS = np.array([[0.0, 0.0], [0.0, 0.1], [0.1, 0.0], [0.1, 0.1]])
TEST_OFFSETS = np.array([[0.05, 0.05], [0.05, 0.0], [0.0, 0.05], [0.1, 0.05], [0.05, 0.1],
                         [-0.05, 0.05], [-0.05, -0.05], [0.05, -0.05], [0.05, 0.15]])

XML = """
<mujoco model="door">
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
    <geom contype="0" conaffinity="0" condim="1" solref="{solref} 1" solimp="{solimp}" margin="0"/>
    <default class="arm"><geom type="capsule" contype="2" conaffinity="0" rgba="0.55 0.57 0.62 1"/></default>
    <default class="hook"><geom type="capsule" contype="2" conaffinity="0" rgba="0.2 0.2 0.25 1"/></default>
    <default class="static"><geom type="box" contype="0" conaffinity="2" rgba="0.86 0.84 0.78 1"/></default>
    <default class="door"><geom contype="0" conaffinity="2" rgba="0.55 0.32 0.2 1"/></default>
    <default class="handle"><geom type="capsule" contype="0" conaffinity="2" rgba="0.75 0.75 0.78 1"/></default>
  </default>
  <worldbody>
    <light pos="-0.5 0.5 2.6" dir="0.4 -0.3 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="-1 -1.5 1.5" dir="0.5 0.6 -0.4" diffuse="0.3 0.3 0.3"/>
    <camera name="view" pos="{cam_pos}" xyaxes="{cam_xyaxes}"/>
    <geom name="floor" class="static" type="plane" size="3 3 0.1" material="grid" rgba="1 1 1 1"/>
    <geom name="wall_hinge_side" class="static" pos="{wall_x} {wall_hinge_y} {wall_z}"
          size="{wall_hx} {wall_side_hy} {wall_hz}"/>
    <geom name="wall_free_side" class="static" pos="{wall_x} {wall_free_y} {wall_z}"
          size="{wall_hx} {wall_side_hy} {wall_hz}"/>
    <geom name="wall_top" class="static" pos="{wall_x} {door_mid_y} {lintel_z}" size="{wall_hx} {lintel_hy} {lintel_hz}"/>
    <body name="base" pos="{base_x} {base_y} {base_z}">
      <geom name="pedestal" class="arm" type="cylinder" fromto="0 0 -{base_z} 0 0 -0.12" size="0.08" rgba="0.3 0.3 0.33 1"/>
      <body name="shoulder_pan_link">
        <joint name="shoulder_pan" axis="0 0 1" damping="{d0}"/>
        <geom class="arm" fromto="0 0 -0.12 0 0 0.12" size="0.08" mass="{m_pan}"/>
        <body name="shoulder_lift_link" pos="0.1 0 0">
          <joint name="shoulder_lift" axis="0 1 0" damping="{d1}"/>
          <geom class="arm" fromto="0 -0.07 0 0 0.07 0" size="0.07" mass="{m_lift}"/>
          <body name="upper_arm_roll_link">
            <joint name="upper_arm_roll" axis="1 0 0" damping="{d2}"/>
            <geom class="arm" fromto="0 0 0 {upper} 0 0" size="0.05" mass="{m_upper}"/>
            <body name="elbow_flex_link" pos="{upper} 0 0">
              <joint name="elbow_flex" axis="0 1 0" damping="{d3}"/>
              <geom class="arm" fromto="0 -0.045 0 0 0.045 0" size="0.05" mass="{m_elbow}"/>
              <geom class="arm" fromto="0 0 0 {forearm} 0 0" size="0.04" mass="{m_forearm}"/>
              <body name="wrist_flex_link" pos="{forearm} 0 0">
                <joint name="wrist_flex" axis="0 1 0" damping="{d4}"/>
                <geom class="arm" fromto="0 -0.03 0 0 0.03 0" size="0.03" mass="{m_wrist}"/>
                <body name="wrist_roll_link">
                  <joint name="wrist_roll" axis="1 0 0" damping="{d5}"/>
                  <geom name="palm" class="arm" fromto="0.02 0 0 {palm} 0 0" size="0.03" mass="{m_palm}"/>
                  <geom name="hook_reach" class="hook" fromto="{palm} 0 0 {knuckle} 0 0" size="{hook_r}" mass="{m_hook}"/>
                  <geom name="hook_drop" class="hook" fromto="{knuckle} 0 0 {knuckle} 0 -{drop}" size="{hook_r}"
                        mass="{m_hook}"/>
                  <site name="finger_top" pos="{knuckle} 0 0" size="0.012" rgba="1 0.15 0.1 1"/>
                  <site name="finger_tip" pos="{knuckle} 0 -{drop}" size="0.012" rgba="1 0.85 0.1 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="door" pos="{hinge_x} {hinge_y} {door_z}">
      <joint name="door_hinge" axis="0 0 1" limited="true" range="{hinge_lo} {hinge_hi}" damping="{hinge_damping}"
             armature="0"/>
      <geom name="door" class="door" type="box" pos="0 -{door_hw} 0" size="{door_ht} {door_hw} {door_hh}"
            mass="{door_mass}"/>
      <geom name="bar" class="handle" fromto="-{bar_x} -{bar_y0} {bar_z} -{bar_x} -{bar_y1} {bar_z}" size="{bar_r}"
            mass="0.2"/>
      <geom name="standoff_free" class="handle" fromto="-{door_ht} -{bar_y0} {bar_z} -{bar_x} -{bar_y0} {bar_z}"
            size="{stand_r}" mass="0.05"/>
      <geom name="standoff_hinge" class="handle" fromto="-{door_ht} -{bar_y1} {bar_z} -{bar_x} -{bar_y1} {bar_z}"
            size="{stand_r}" mass="0.05"/>
      <site name="above_handle" pos="-{gap_mid} -{handle_y} {above_z}" size="0.012" rgba="0.1 0.8 0.1 1"/>
      <site name="handle_top" pos="-{grip_x} -{handle_y} {grip_top_z}" size="0.012" rgba="0.1 0.3 1 1"/>
      <site name="handle_bottom" pos="-{grip_x} -{handle_y} {grip_bottom_z}" size="0.012" rgba="0.1 0.8 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""


def door_xml(torque_limits=None, door_mass: float = DOOR_MASS, hinge_damping: float = HINGE_DAMPING,
             grip_press: float = GRIP_PRESS, solref: float = 0.02, solimp=SOLIMP, width: int = 480,
             height: int = 480) -> str:
    """The MJCF model of the door task (see the module docstring for the figures)."""
    limits = TORQUE_SCALE * PR2_GAINS if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)
    damping = limits / MAX_JOINT_SPEED
    hx, hy = HINGE
    door_z = DOOR_BOTTOM + DOOR_HEIGHT / 2
    wall_hx, wall_top = 0.1, 2.2
    wall_side_hy = 1.0
    lintel_lo = DOOR_BOTTOM + DOOR_HEIGHT + DOOR_GAP
    touch = BAR_OFFSET - BAR_RADIUS - HOOK_RADIUS  # hook axis touching the bar's back (from the mid-plane)
    motors = "\n    ".join(f'<motor name="{j}" joint="{j}" ctrlrange="{-lim:.6g} {lim:.6g}"/>'
                           for j, lim in zip(JOINTS, limits, strict=True))
    fmt = dict(
        width=width, height=height, armature=ARMATURE, solref=solref,
        solimp=" ".join(str(float(v)) for v in solimp), cam_pos=fmt_vector(CAMERA_POS),
        cam_xyaxes=fmt_vector(look_at(CAMERA_POS, CAMERA_TARGET)),
        # the wall: its robot-side face is the door's robot-side face; 5 mm round the door
        wall_x=hx - DOOR_THICKNESS / 2 + wall_hx, wall_hx=wall_hx, wall_z=wall_top / 2, wall_hz=wall_top / 2,
        wall_side_hy=wall_side_hy, wall_hinge_y=hy + DOOR_GAP + wall_side_hy,
        wall_free_y=hy - DOOR_WIDTH - DOOR_GAP - wall_side_hy, door_mid_y=hy - DOOR_WIDTH / 2,
        lintel_hy=DOOR_WIDTH / 2 + DOOR_GAP, lintel_z=(lintel_lo + wall_top) / 2, lintel_hz=(wall_top - lintel_lo) / 2,
        base_x=BASE[0], base_y=BASE[1], base_z=BASE[2], upper=UPPER_ARM, forearm=FOREARM, palm=PALM,
        knuckle=PALM + HOOK_REACH, drop=HOOK_DROP, hook_r=HOOK_RADIUS,
        hinge_x=hx, hinge_y=hy, door_z=door_z, hinge_lo=HINGE_RANGE[0], hinge_hi=HINGE_RANGE[1],
        hinge_damping=hinge_damping, door_hw=DOOR_WIDTH / 2, door_ht=DOOR_THICKNESS / 2, door_hh=DOOR_HEIGHT / 2,
        door_mass=door_mass, bar_x=BAR_OFFSET, bar_y0=HANDLE_FROM_HINGE + HANDLE_HALF_LENGTH,
        bar_y1=HANDLE_FROM_HINGE - HANDLE_HALF_LENGTH, bar_z=HANDLE_Z - door_z, bar_r=BAR_RADIUS,
        stand_r=STANDOFF_RADIUS, handle_y=HANDLE_FROM_HINGE,
        gap_mid=(DOOR_THICKNESS / 2 + BAR_OFFSET - BAR_RADIUS) / 2, above_z=HANDLE_Z - door_z + 0.15,
        grip_x=touch + grip_press, grip_top_z=HANDLE_Z - door_z + HOOK_DROP / 2,
        grip_bottom_z=HANDLE_Z - door_z - HOOK_DROP / 2, motors=motors, **MASSES)
    fmt.update({f"d{i}": damping[i] for i in range(len(JOINTS))})
    return XML.format(**fmt)
