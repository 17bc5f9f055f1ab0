"""Door opening: ``gps/Door-v0`` (6-DoF PR2-style arm with a hook, a hinged pull door). See
:mod:`envs.door.door`."""

from envs.door.door import DoorEnv

__all__ = ["DoorEnv"]
