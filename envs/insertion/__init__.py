"""Peg-insertion tasks: ``gps/Insertion2D-v0`` (planar 3-link arm, slot) and ``gps/Insertion3D-v0``
(7-DoF PR2-style arm, square hole with a funnel). See each module's docstring."""

from envs.insertion.insertion2d import Insertion2DEnv
from envs.insertion.insertion3d import Insertion3DEnv

__all__ = ["Insertion2DEnv", "Insertion3DEnv"]
