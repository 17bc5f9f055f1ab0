# SB3 PPO on the gps/* envs (scripts/benchmark.py), RL Zoo style: one entry per env id, `default` for the rest.
#
# Copied from the RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo @ 22e3ff24, hyperparams/ppo.yml):
# * `default`: its generic MuJoCo block `Ant-v4: &mujoco-defaults` (normalize, MlpPolicy, PPO's defaults:
#   n_steps 2048, batch 64, 10 epochs, lr 3e-4, gamma 0.99, gae_lambda 0.95, clip 0.2);
# * gps/Reacher-v0: the zoo's `Reacher-v2` entry, its only tuned entry for a reaching arm
#   (../shared/reference/sb3_gymnasium_conventions.md §3.2).
# The zoo tunes only v4 (and this one v2) id and has no entry for Pusher or insertion. n_timesteps is not
# copied: the benchmark grid sets each run's budget. Zoo keys the benchmark consumes itself: n_envs and
# normalize (VecNormalize of observations and rewards, gamma = the agent's; evaluation reads the
# observation statistics frozen at that moment).

default:
  policy: MlpPolicy
  normalize: true

gps/Reacher-v0:
  policy: MlpPolicy
  normalize: true
  n_envs: 1
  batch_size: 32
  n_steps: 512
  gamma: 0.9
  learning_rate: 1.04019e-4
  ent_coef: 7.52585e-8
  clip_range: 0.3
  n_epochs: 5
  gae_lambda: 1.0
  max_grad_norm: 0.9
  vf_coef: 0.950368
