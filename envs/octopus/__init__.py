"""Octopus arm reaching, ``gps/Octopus-v0``: a planar soft arm of spring chambers driven by pull-only
muscles brings its tip to a target. See :mod:`envs.octopus.octopus`."""

from envs.octopus.octopus import OctopusEnv

__all__ = ["OctopusEnv"]
