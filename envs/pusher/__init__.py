"""The PILQR gripper pusher: ``gps/Pusher-v0`` (see :mod:`envs.pusher.pusher`)."""

from envs.pusher.pusher import PusherEnv

__all__ = ["PusherEnv"]
