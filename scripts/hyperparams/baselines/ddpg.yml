# SB3 DDPG on the gps/* envs (scripts/benchmark.py), RL Zoo style: one entry per env id, `default` for the rest.
#
# Copied from the RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo @ 22e3ff24, hyperparams/ddpg.yml): its MuJoCo
# block `HalfCheetah-v4: &mujoco-defaults`, which Ant/Hopper/Walker2d/Humanoid/Swimmer-v4 share. The zoo
# tunes only v4 ids and has no entry for Reacher or Pusher, so every gps/* env gets that block
# (../shared/reference/sb3_gymnasium_conventions.md §3.2). n_timesteps is not copied: the benchmark grid
# (scripts/hyperparams/benchmark.yml) sets each run's budget. policy_kwargs is a mapping here, not the
# zoo's eval'd string. Zoo keys the benchmark consumes itself: noise_type, noise_std (NormalActionNoise in
# SB3's [-1, 1] action scale), n_envs, normalize.

default:
  policy: MlpPolicy
  learning_starts: 10000
  noise_type: normal
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  learning_rate: 1.0e-3
  batch_size: 256
  policy_kwargs: {net_arch: [400, 300]}
