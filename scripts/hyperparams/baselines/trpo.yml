# sb3-contrib TRPO on the gps/* envs (scripts/benchmark.py), RL Zoo style: one entry per env id, `default`
# for the rest.
#
# Copied from the RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo @ 22e3ff24, hyperparams/trpo.yml): its MuJoCo
# block `Ant-v4: &mujoco-defaults`, which inherits `&pybullet-defaults` and is shared by HalfCheetah/Hopper/
# Walker2d/Humanoid/Swimmer-v4 (HalfCheetah adds target_kl 0.04, Swimmer gamma 0.9999; neither is copied).
# The zoo tunes only v4 ids and has no entry for Reacher or Pusher, so every gps/* env gets that block
# (../shared/reference/sb3_gymnasium_conventions.md §3.2). n_timesteps is not copied: the benchmark grid
# sets each run's budget. Zoo keys the benchmark consumes itself: n_envs (DummyVecEnv of that many envs,
# each drawing random training conditions) and normalize (VecNormalize of observations and rewards,
# gamma = the agent's; evaluation reads the observation statistics frozen at that moment).

default:
  policy: MlpPolicy
  normalize: true
  n_envs: 2
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: 1.0e-3
