# Hyperparameters of PI2 (gps_agents.PI2), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs).
# Every other key is a constructor argument of PI2 (see `python -c "import gps_agents; help(gps_agents.PI2)"`).
# One iteration runs num_samples episodes from each training condition, i.e. 4 · num_samples · 100 env steps
# on the 4-condition, T = 100 envs; the defaults are the original's TRAJ_OPT_PI2 (kl_threshold 1,
# covariance_damping 2, min_temperature 1e-3) with 20 samples per condition and unsmoothed noise, as PILQR's
# configs use it.

default: &pi2-defaults
  n_timesteps: 400000         # 50 iterations of 20 samples × 4 conditions × 100 steps
  num_samples: 20
  kl_threshold: 1.0
  covariance_damping: 2.0
  min_temperature: 0.001
  init: lqr
  init_var: 1.0
  smooth_noise: false

gps/DoubleIntegrator-v0:
  <<: *pi2-defaults
  n_timesteps: 240000         # 30 iterations

gps/PointMassWall-v0:
  <<: *pi2-defaults
  n_timesteps: 800000         # 100 iterations
  init_var: 4.0               # std 2 m/s²: exploration that reaches the wall's gap

gps/Insertion2D-v0:
  <<: *pi2-defaults
  n_timesteps: 400000         # 50 iterations (1000 episodes per condition)

gps/Plug-v0:
  <<: *pi2-defaults
  n_timesteps: 400000         # 50 iterations (1000 episodes per condition)

gps/Pusher-v0:
  <<: *pi2-defaults
  n_timesteps: 400000         # 50 iterations (1000 episodes per condition)
