"""Planar biped walking, ``gps/Walker-v0``: the GPS-2014 seven-link walker tracks a target speed; a
SIMBICON-style gait with a time-varying LQR stabiliser gives its stabilising demonstration. See
:mod:`envs.walker.walker` and :mod:`envs.walker.demo`."""

from envs.walker.demo import Demonstration, GaitParameters, stabilizing_demonstration
from envs.walker.walker import WalkerEnv

__all__ = ["Demonstration", "GaitParameters", "WalkerEnv", "stabilizing_demonstration"]
