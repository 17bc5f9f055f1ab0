"""The MJCF model of ``gps/Plug-v0`` and its dimensions (see :mod:`envs.plug.plug` for the task)."""

from __future__ import annotations

import numpy as np

from envs.mjcf import PR2_ARM, PR2_ARM_END, fmt_vector, look_at

OBSERVATIONS = ("state", "blind")
JOINTS = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll", "wrist_flex", "wrist_roll")
PR2_GAINS = np.array([3.09, 1.08, 0.393, 0.674, 0.111, 0.152, 0.098])
TORQUE_SCALE = 10.0  #: torque bound = TORQUE_SCALE · PR2_GAINS
MAX_JOINT_SPEED = 2.0  #: damping = torque bound / MAX_JOINT_SPEED
ARMATURE = 0.03
UPPER_ARM, FOREARM, TOOL = 0.4, 0.32, 0.16
SITES = ("tip_left", "tip_right", "plug_face")
BASE = (0.0, 0.0, 0.75)
WALL_X, OUTLET_Z = 0.8, 0.45
PIN_RADIUS, PIN_LENGTH, PIN_SPACING = 0.002, 0.019, 0.019
HOUSING = (0.03, 0.04, 0.024)  #: housing box size (x, y, z) [m]
HOLE_DEPTH = 0.025
SUCCESS_DEPTH = 0.015  #: the tips must be at least this deep in the holes
MASSES = dict(m_pan=3.0, m_lift=1.0, m_upper=2.0, m_elbow=0.5, m_forearm=1.2, m_wrist=0.3, m_palm=0.5, m_finger=0.1,
              m_plug=0.1)
SOLIMP = (0.0001, 0.99, 0.001, 0.5, 2.0)
START_QPOS = (0.45, 1.24, 0.64, -1.46, -0.27, 0.01, 0.07)
CAMERA_POS, CAMERA_TARGET = (0.52, -0.32, 0.62), (0.78, -0.05, 0.42)

TRAIN_OFFSETS = np.array([[-0.05, -0.05], [-0.05, 0.05], [0.05, -0.05], [0.05, 0.05]])
TEST_OFFSETS = np.array([[0.0, 0.0], [-0.05, 0.0], [0.05, 0.0], [0.0, -0.05], [0.0, 0.05],
                         [-0.08, 0.0], [0.08, 0.0], [0.0, -0.08], [0.0, 0.08]])

XML = """
<mujoco model="plug">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <visual><global offwidth="{width}" offheight="{height}"/><quality shadowsize="2048"/>
    <map znear="0.005"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.97" rgb2="0.55 0.62 0.72" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.72 0.72 0.7" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <default>
    <joint type="hinge" limited="false" armature="{armature}"/>
    <geom contype="0" conaffinity="0" condim="{condim}" friction="{friction} 0.005 0.0001" solref="{solref} 1"
          solimp="{solimp}" margin="0"/>
    <default class="wall"><geom type="box" contype="1" conaffinity="1" rgba="0.88 0.86 0.8 1"/></default>
    <default class="outlet"><geom type="box" contype="1" conaffinity="1" rgba="0.88 0.86 0.8 1"/></default>
    <default class="arm"><geom type="capsule" contype="2" conaffinity="1" rgba="0.55 0.57 0.62 1"/></default>
    <default class="grip"><geom type="capsule" contype="2" conaffinity="1" rgba="0.25 0.25 0.28 1"/></default>
    <default class="plug"><geom contype="2" conaffinity="1" rgba="0.15 0.15 0.17 1"/></default>
  </default>
  <worldbody>
    <light pos="0.2 -0.8 1.6" dir="0.3 0.5 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="0.0 0.8 1.0" dir="0.5 -0.5 -0.5" diffuse="0.3 0.3 0.3"/>
    <camera name="view" pos="{cam_pos}" xyaxes="{cam_xyaxes}"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="grid"/>{face_geoms}
    <geom name="wall_back" class="wall" rgba="0.15 0.15 0.15 1" pos="{back_x} 0 {outlet_z}" size="0.025 {extent} {extent}"/>
    <geom name="cover_top" type="box" pos="{cover_x} 0 {cover_top_z}" size="0.001 0.035 0.012" rgba="0.98 0.98 0.96 1"/>
    <geom name="cover_bottom" type="box" pos="{cover_x} 0 {cover_bottom_z}" size="0.001 0.035 0.012" rgba="0.98 0.98 0.96 1"/>
    <geom name="cover_left" type="box" pos="{cover_x} 0.0275 {outlet_z}" size="0.001 0.0075 0.019" rgba="0.98 0.98 0.96 1"/>
    <geom name="cover_right" type="box" pos="{cover_x} -0.0275 {outlet_z}" size="0.001 0.0075 0.019" rgba="0.98 0.98 0.96 1"/>
{chamfer_geoms}    <site name="hole_left" pos="{target_x} {hole_y} {outlet_z}" size="0.0015" rgba="0.1 0.8 0.1 1"/>
    <site name="hole_right" pos="{target_x} -{hole_y} {outlet_z}" size="0.0015" rgba="0.1 0.8 0.1 1"/>
""" + PR2_ARM + """\
                    <geom class="grip" fromto="{palm_end} {finger_y} 0 {tool} {finger_y} 0" size="0.008" mass="{m_finger}"/>
                    <geom class="grip" fromto="{palm_end} -{finger_y} 0 {tool} -{finger_y} 0" size="0.008" mass="{m_finger}"/>
                    <body name="plug" pos="{tool} 0 0">
                      <geom name="housing" class="plug" type="box" pos="{housing_cx} 0 0" size="{housing_h}" mass="{m_plug}"/>
                      <geom name="pin_left" class="plug" type="capsule" fromto="{pin_root} {pin_y} 0 {pin_end} {pin_y} 0"
                            size="{pin_r}" mass="0.005" rgba="0.85 0.7 0.3 1"/>
                      <geom name="pin_right" class="plug" type="capsule" fromto="{pin_root} -{pin_y} 0 {pin_end} -{pin_y} 0"
                            size="{pin_r}" mass="0.005" rgba="0.85 0.7 0.3 1"/>
                      <site name="tip_left" pos="{tip_x} {pin_y} 0" size="0.0015" rgba="1 0.1 0.1 1"/>
                      <site name="tip_right" pos="{tip_x} -{pin_y} 0" size="0.0015" rgba="1 0.1 0.1 1"/>
                      <site name="plug_face" pos="{face_site_x} 0 0" size="0.0015" rgba="1 0.9 0.1 1"/>
""" + PR2_ARM_END


#: the five boxes of the outlet's face, the holes' sides of half width {half} between them (format fields: name, the
#: boxes' x centre and half thickness, and the hole half width); each geom starts a line, as the XML places them
FACE_BOXES = """
    <geom name="{name}_top" class="outlet" pos="{x} 0 {top_z}" size="{hx} {extent} {top_hz}"/>
    <geom name="{name}_bottom" class="outlet" pos="{x} 0 {bottom_z}" size="{hx} {extent} {bottom_hz}"/>
    <geom name="{name}_left" class="outlet" pos="{x} {side_y} {outlet_z}" size="{hx} {side_hy} {half}"/>
    <geom name="{name}_right" class="outlet" pos="{x} -{side_y} {outlet_z}" size="{hx} {side_hy} {half}"/>
    <geom name="{name}_divider" class="outlet" pos="{x} 0 {outlet_z}" size="{hx} {divider_hy} {half}"/>"""
MAX_CHAMFER = 0.005  #: at most this, and less than half the divider between the holes (7.25 mm at 0.25 mm clearance)


def face_boxes(name: str, x: float, hx: float, half: float, extent: float) -> str:
    """The outlet face's five boxes (top, bottom, the two sides and the divider) around two square holes of half
    width ``half`` on the holes' axes, spanning ``x ± hx``."""
    hole_y = PIN_SPACING / 2
    side_lo = hole_y + half  # the side boxes start here (|y|)
    return FACE_BOXES.format(
        name=name, x=x, hx=hx, extent=extent, outlet_z=OUTLET_Z, half=half,
        top_z=OUTLET_Z + (half + extent) / 2, top_hz=(extent - half) / 2,
        bottom_z=OUTLET_Z - (half + extent) / 2, bottom_hz=(extent - half) / 2,
        side_y=(side_lo + extent) / 2, side_hy=(extent - side_lo) / 2, divider_hy=hole_y - half)


def chamfer_wedges(half: float, chamfer: float) -> str:
    """Four 45° wedges per hole that bevel its mouth: the opening narrows from ``half + chamfer`` at the wall face
    to ``half`` at ``chamfer`` deep. Each is a box rotated 45° whose face towards the hole is the bevel; its body
    lies in the solid behind it, so only the corners where two bevels meet are left as a square countersink's."""
    r = chamfer / np.sqrt(2)  # the bevel's half length and the box's half thickness
    mid = half + chamfer / 2  # the bevel's midpoint from the hole axis
    # the box centre: the bevel's midpoint moved r/√2 into the solid, along x and away from the hole axis
    depth, off = WALL_X + chamfer / 2 + r / np.sqrt(2), mid + r / np.sqrt(2)
    q = np.pi / 4  # the model's angles are in radians
    lines = []
    for side, y0 in (("left", PIN_SPACING / 2), ("right", -PIN_SPACING / 2)):
        for edge, dy, dz, axis, angle in (("top", 0, 1, "0 1 0", -q), ("bottom", 0, -1, "0 1 0", q),
                                          ("ypos", 1, 0, "0 0 1", q), ("yneg", -1, 0, "0 0 1", -q)):
            size = f"{r:.9g} {half + chamfer:.9g} {r:.9g}" if dz else f"{r:.9g} {r:.9g} {half + chamfer:.9g}"
            lines.append(f'    <geom name="chamfer_{side}_{edge}" class="outlet" pos="{depth:.9g} {y0 + dy * off:.9g} '
                         f'{OUTLET_Z + dz * off:.9g}" axisangle="{axis} {angle:.12g}" size="{size}"/>')
    return "".join("\n" + line for line in lines)


def plug_xml(clearance: float = 0.00025, condim: int = 1, friction: float = 0.3, solref: float = 0.02, solimp=SOLIMP,
             torque_limits=None, width: int = 480, height: int = 480, chamfer: float = 0.0) -> str:
    """The MJCF model of the plug task (see the module docstring for the figures); ``chamfer`` > 0 bevels the
    holes' mouths by that much at 45° (:func:`chamfer_wedges`)."""
    if not 0.0 <= chamfer <= MAX_CHAMFER:
        raise ValueError(f"chamfer must be in [0, {MAX_CHAMFER}] m, got {chamfer}.")
    divider_half = PIN_SPACING / 2 - PIN_RADIUS - clearance
    if chamfer >= divider_half:
        raise ValueError(f"chamfer {chamfer} m would cut through the {2 * divider_half:.4g} m divider between the holes "
                         f"at clearance {clearance} m; use a chamfer below {divider_half:.4g} m.")
    limits = TORQUE_SCALE * PR2_GAINS if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)
    damping = limits / MAX_JOINT_SPEED
    half = PIN_RADIUS + clearance  # half the hole's side
    extent = 0.6
    hole_y = PIN_SPACING / 2
    # a chamfer: the face's boxes start `chamfer` deep, boxes round holes `chamfer` wider make the face in front of
    # that, and the wedges bevel the step between the two. Those wider boxes span the whole depth (overlapping the
    # face's): 1 mm thick, the housing pushed home sank 3.7 mm through them
    face_geoms = face_boxes("face", WALL_X + chamfer + (HOLE_DEPTH - chamfer) / 2, (HOLE_DEPTH - chamfer) / 2, half,
                            extent)
    # (after the cover plate: the order the chamfered runs in results/pilqr/ were made with; a line each)
    chamfer_geoms = "" if chamfer == 0 else (
        face_boxes("mouth", WALL_X + HOLE_DEPTH / 2, HOLE_DEPTH / 2, half + chamfer, extent)
        + chamfer_wedges(half, chamfer))[1:] + "\n"
    motors = "\n    ".join(f'<motor name="{j}" joint="{j}" ctrlrange="{-lim:.6g} {lim:.6g}"/>'
                           for j, lim in zip(JOINTS, limits, strict=True))
    hx, hy, hz = HOUSING
    fmt = dict(
        width=width, height=height, armature=ARMATURE, condim=condim, friction=friction, solref=solref,
        solimp=" ".join(str(float(v)) for v in solimp), cam_pos=fmt_vector(CAMERA_POS),
        cam_xyaxes=fmt_vector(look_at(CAMERA_POS, CAMERA_TARGET)),
        face_geoms=face_geoms, chamfer_geoms=chamfer_geoms, extent=extent, outlet_z=OUTLET_Z, cover_x=WALL_X - 0.001,
        cover_top_z=OUTLET_Z + 0.031,
        cover_bottom_z=OUTLET_Z - 0.031, back_x=WALL_X + HOLE_DEPTH + 0.025, target_x=WALL_X + PIN_LENGTH, hole_y=hole_y,
        base_x=BASE[0], base_y=BASE[1], base_z=BASE[2], upper=UPPER_ARM, forearm=FOREARM, palm_end=TOOL - 0.06,
        tool=TOOL, finger_y=hy / 2 + 0.008, housing_cx=hx / 2, housing_h=fmt_vector((hx / 2, hy / 2, hz / 2)),
        pin_root=hx, pin_end=hx + PIN_LENGTH - PIN_RADIUS, pin_y=hole_y, pin_r=PIN_RADIUS, tip_x=hx + PIN_LENGTH,
        face_site_x=hx, motors=motors, **MASSES)
    fmt.update({f"d{i}": damping[i] for i in range(7)})
    return XML.format(**fmt)
