"""Registered Gymnasium environments for the gps-agents project (``import envs`` registers them).

See ``envs/README.md`` for the table of tasks and ``envs/core.py`` for the trajectory protocol.
When you change an env's ``horizon`` kwarg, pass the same ``max_episode_steps`` to ``gym.make``.
"""

from gymnasium.envs.registration import register, registry

from envs.core import AnalyticModelMixin, CostTerms, TrajectoryEnv, parse_condition

__all__ = ["ENV_IDS", "AnalyticModelMixin", "CostTerms", "TrajectoryEnv", "parse_condition"]

# id -> (entry point, horizon)
_ENVS = {
    "gps/Pendulum-v0": ("envs.classic.pendulum:PendulumEnv", 100),
    "gps/CartPole-v0": ("envs.classic.cartpole:CartPoleEnv", 100),
    "gps/DoubleIntegrator-v0": ("envs.classic.double_integrator:DoubleIntegratorEnv", 100),
    "gps/DroneRope-v0": ("envs.classic.drone_rope:DroneRopeEnv", 100),
    "gps/PointMassWall-v0": ("envs.classic.point_mass_wall:PointMassWallEnv", 100),
    "gps/Insertion2D-v0": ("envs.insertion.insertion2d:Insertion2DEnv", 100),
    "gps/Insertion3D-v0": ("envs.insertion.insertion3d:Insertion3DEnv", 100),
    "gps/Walker-v0": ("envs.walker.walker:WalkerEnv", 100),
    "gps/Octopus-v0": ("envs.octopus.octopus:OctopusEnv", 100),
    "gps/Reacher-v0": ("envs.reacher.reacher:ReacherEnv", 50),
    "gps/Pusher-v0": ("envs.pusher.pusher:PusherEnv", 100),
    "gps/Door-v0": ("envs.door.door:DoorEnv", 100),
    "gps/Plug-v0": ("envs.plug.plug:PlugEnv", 100),
    "gps/Hockey-v0": ("envs.hockey.hockey:HockeyEnv", 100),
    "gps/Swimmer-v0": ("envs.swimmer.swimmer:SwimmerEnv", 100),
}

ENV_IDS = tuple(_ENVS)

for _env_id, (_entry_point, _horizon) in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_horizon)
