"""MJCF building blocks the MuJoCo tasks share: camera orientation, number formatting, and the PR2-style
7-DoF arm that holds the peg (Insertion3D) and the plug (Plug)."""

from __future__ import annotations

import numpy as np


def look_at(pos, target) -> np.ndarray:
    """MuJoCo ``xyaxes`` of a camera at ``pos`` looking at ``target`` with world z up."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.concatenate([right, up / np.linalg.norm(up)])


def fmt_vector(v) -> str:
    """A vector as an MJCF attribute value."""
    return " ".join(f"{float(a):.6g}" for a in v)


#: The PR2-style arm from its pedestal to the palm (a ``str.format`` template fragment): shoulder pan (z),
#: shoulder lift (y, 0.1 m out), upper-arm roll (x), the upper arm ``{upper}``, elbow flex (y), forearm roll
#: (x), the forearm ``{forearm}``, wrist flex (y), wrist roll (x) and the palm to ``{palm_end}``; joint
#: dampings ``{d0}``..``{d6}``, masses ``{m_pan}``..``{m_palm}``, the base at ``{base_x} {base_y} {base_z}``.
#: The task adds the fingers and one body the hand holds inside ``wrist_roll_link``, then :data:`PR2_ARM_END`.
PR2_ARM = """    <body name="base" pos="{base_x} {base_y} {base_z}">
      <geom type="cylinder" fromto="0 0 -{base_z} 0 0 -0.1" size="0.07" rgba="0.3 0.3 0.33 1"/>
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
              <body name="forearm_roll_link">
                <joint name="forearm_roll" axis="1 0 0" damping="{d4}"/>
                <geom class="arm" fromto="0 0 0 {forearm} 0 0" size="0.04" mass="{m_forearm}"/>
                <body name="wrist_flex_link" pos="{forearm} 0 0">
                  <joint name="wrist_flex" axis="0 1 0" damping="{d5}"/>
                  <geom class="grip" fromto="0 -0.03 0 0 0.03 0" size="0.03" mass="{m_wrist}"/>
                  <body name="wrist_roll_link">
                    <joint name="wrist_roll" axis="1 0 0" damping="{d6}"/>
                    <geom class="grip" fromto="0.02 0 0 {palm_end} 0 0" size="0.03" mass="{m_palm}"/>
"""

#: Closes the body the hand holds (one level inside ``wrist_roll_link``), the arm's eight bodies and the world,
#: then lists the actuators (``{motors}``) and ends the model.
PR2_ARM_END = """                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""
