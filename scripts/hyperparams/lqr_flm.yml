# Hyperparameters of LQR-FLM (gps_agents.LQRFLM), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs).
# Every other key is a constructor argument of LQRFLM (see `python -c "import gps_agents; help(gps_agents.LQRFLM)"`).
# One iteration runs num_samples episodes from each training condition (4 conditions × horizon 100 here),
# i.e. 4 · num_samples · 100 env steps; the defaults are the original's mjc_example settings
# (kl_step 0.2, init_lqr holding x_0 with init_var 1, GMM prior over a 20-trajectory window).

default: &lqr-flm-defaults
  n_timesteps: 30000          # 15 iterations of 5 samples × 4 conditions × 100 steps
  num_samples: 5
  kl_step: 0.2
  init: lqr
  init_var: 1.0
  dynamics_prior: gmm
  prior_max_samples: 20
  prior_em_iterations: 1
  prior_max_points: 1000

# Planar 3-link arm, peg into a slot: every condition inserts within ~5-8 iterations (results/insertion.md).
gps/Insertion2D-v0:
  <<: *lqr-flm-defaults

# 7-DoF PR2-style arm, peg into a chamfered hole.
gps/Insertion3D-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 40000          # 20 iterations

# 8 targets, T = 50: 50 iterations of 5 samples x 8 x 50 (MDGPS's Reacher budget). With the default 30000 steps
# (15 iterations) no seed of the benchmark grid had all 8 targets (final success 0.21 +- 0.21).
gps/Reacher-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 100000

# Linear system: a few iterations suffice.
gps/DoubleIntegrator-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 12000
  num_samples: 3

gps/DroneRope-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 20000

# The wall's cost has zero derivatives: LQR-FLM cannot see it (a baseline for PILQR, results/pilqr.md).
gps/PointMassWall-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 40000          # 20 iterations
  init_var: 4.0               # the same exploration as PI2 and PILQR there

# PILQR's tasks (results/pilqr.md): the defaults, 20 iterations.
# 80 iterations, as PILQR's Plug entry, so that both are compared at convergence (at 20 the cost still fell).
gps/Plug-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 160000         # 80 iterations

gps/Pusher-v0:
  <<: *lqr-flm-defaults
  n_timesteps: 40000
