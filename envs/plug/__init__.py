"""Power-plug insertion: ``gps/Plug-v0`` (7-DoF PR2-style arm, a two-pin plug, a wall outlet). See
:mod:`envs.plug.plug`."""

from envs.plug.plug import PlugEnv

__all__ = ["PlugEnv"]
