"""The GPS-2014 planar swimmer: ``gps/Swimmer-v0`` (an n-link snake swimming to a target point in a viscous
fluid). See :mod:`envs.swimmer.swimmer`."""

from envs.swimmer.swimmer import SwimmerEnv

__all__ = ["SwimmerEnv"]
