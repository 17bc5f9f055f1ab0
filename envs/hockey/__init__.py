"""PILQR's real-robot hockey task in simulation: ``gps/Hockey-v0`` (a planar arm with a stick shoots a puck into
a goal). See :mod:`envs.hockey.hockey`."""

from envs.hockey.hockey import HockeyEnv

__all__ = ["HockeyEnv"]
