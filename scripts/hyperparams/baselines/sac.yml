# SB3 SAC on the gps/* envs (scripts/benchmark.py), RL Zoo style: one entry per env id, `default` for the rest.
#
# Copied from the RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo @ 22e3ff24, hyperparams/sac.yml): its MuJoCo
# block `HalfCheetah-v4: &mujoco-defaults` (MlpPolicy, learning_starts 10000, otherwise SAC's defaults:
# lr 3e-4, batch 256, tau 0.005, gamma 0.99, ent_coef auto, net_arch [256, 256]). The zoo tunes only v4 ids
# and has no entry for Reacher or Pusher, so every gps/* env gets that block
# (../shared/reference/sb3_gymnasium_conventions.md §3.2). n_timesteps is not copied: the benchmark grid
# sets each run's budget.

default:
  policy: MlpPolicy
  learning_starts: 10000
