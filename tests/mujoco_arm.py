"""A tiny MuJoCo task for testing the MuJoCo known model: a planar 2-link arm reaching targets."""

import numpy as np

from envs.core import CostTerms
from envs.mujoco_base import MujocoTrajectoryEnv

ARM_XML = """
<mujoco model="arm2">
  <option timestep="0.01" integrator="{integrator}" gravity="0 0 0"/>
  <worldbody>
    <body name="upper" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 0 1" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
      <body name="lower" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" damping="0.05"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
        <site name="tip" pos="0.3 0 0" size="0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-1 1"/>
    <motor joint="elbow" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""

TARGETS = np.array([[0.3, 0.3, 0.0], [-0.2, 0.4, 0.0]])


class ArmReachEnv(MujocoTrajectoryEnv):
    """Reach a target with the tip; state [q (2), q̇ (2), tip (3), tip velocity (3)]."""

    def __init__(self, horizon: int = 40, integrator: str = "Euler", render_mode=None):
        super().__init__(ARM_XML.format(integrator=integrator), frame_skip=5, horizon=horizon, ee_sites=["tip"],
                         num_conditions=len(TARGETS), num_test_conditions=1, render_mode=render_mode,
                         width=96, height=96)
        self.target = TARGETS[0]

    def _configure_condition(self, kind, index):
        self.target = TARGETS[index] if kind == "train" else np.array([0.0, 0.5, 0.0])
        return np.array([0.2, 0.3]), np.zeros(2)

    def _cost_terms(self, X, U, t, derivatives):
        terminal = (t == self.horizon - 1).astype(float)
        w_pos = 1.0 + 99.0 * terminal  # (K,)
        d = X[..., 4:7] - self.target
        l = 0.5 * w_pos * (d ** 2).sum(-1) + 0.5 * 1e-3 * (U ** 2).sum(-1)
        if not derivatives:
            return l
        N, K, dX = X.shape
        lx = np.zeros((N, K, dX))
        lx[..., 4:7] = w_pos[:, None] * d
        lxx = np.zeros((N, K, dX, dX))
        for i in range(4, 7):
            lxx[..., i, i] = w_pos
        luu = np.broadcast_to(1e-3 * np.eye(2), (N, K, 2, 2)).copy()
        return CostTerms(l, lx, 1e-3 * U, lxx, luu, np.zeros((N, K, 2, dX)))

    def _success(self, x_final):
        return bool(np.linalg.norm(x_final[4:7] - self.target) < 0.02)
