"""Planar 2-link reacher with the target in the state: ``gps/Reacher-v0`` (see :mod:`envs.reacher.reacher`)."""

from envs.reacher.reacher import ReacherEnv

__all__ = ["ReacherEnv"]
