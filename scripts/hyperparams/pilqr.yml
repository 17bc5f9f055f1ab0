# Hyperparameters of PILQR (gps_agents.PILQR), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs).
# Every other key is a constructor argument of PILQR (see `python -c "import gps_agents; help(gps_agents.PILQR)"`).
# One iteration runs num_samples episodes from each training condition, i.e. 4 · num_samples · 100 env steps
# on the 4-condition, T = 100 envs. The defaults are the original's ALG_PILQR / TRAJ_OPT_PILQR: 20 samples,
# kl_step 0.4 → 0.2 over the horizon, step multipliers within [0.01 → 0.5, 10 → 5], the res_percent rule
# (0.05 / 0.2), PI2 with kl_threshold 1 and unsmoothed noise.

default: &pilqr-defaults
  n_timesteps: 160000         # 20 iterations of 20 samples × 4 conditions × 100 steps
  num_samples: 20
  kl_step: [0.4, 0.2]
  min_step_mult: [0.01, 0.5]
  max_step_mult: [10.0, 5.0]
  step_rule: res_percent
  res_ratio_dec: 0.2
  res_ratio_inc: 0.05
  kl_threshold: 1.0
  covariance_damping: 2.0
  init: lqr
  init_var: 1.0
  smooth_noise: false

# A smaller LQR step than the default keeps the exploration that finds the wall's gap: the LQR part cannot
# see the wall, and a bold first step (30 nats) collapses the covariance onto the straight path.
gps/PointMassWall-v0:
  <<: *pilqr-defaults
  init_var: 4.0
  kl_step: [0.1, 0.05]

gps/Insertion2D-v0:
  <<: *pilqr-defaults

gps/DoubleIntegrator-v0:
  <<: *pilqr-defaults
  n_timesteps: 80000
  num_samples: 10

# Run to convergence: the Plug target is the success rate *at convergence*. For 80 iterations the entry is the
# original's PILQR; its residual rule keeps the LQR steps large (104-235 nats at iteration 80), so the controllers never
# settle and their noisy rollouts keep failing now and then: 0.94 +- 0.055 at 80 iterations, 0.964 +- 0.034 at 160
# and 0.96, 0.98 at 240 without a phase (results/pilqr.md, Reading). After iteration 80 the convergence phase
# (converge_after, an option the original does not have) caps the step multiplier at 1, so each step is bounded by the
# kl_step schedule itself (11-30 nats per iteration) and the exploration covariance shrinks (tr to 4-16 % by 160); the
# noise-free controllers succeed in all 4 conditions at 78-80 of the 80 phase iterations. At 160 iterations all 25
# noisy rollouts per condition insert on seeds 0-4 and on seeds 5-7, new to this setting (--tag converge80_it160; at
# 120 iterations 4 of 5 seeds; capped at 0.2, 6 of 7).
# To rebuild the entry as it was before: --iterations 80 -params converge_after:null (the runs tagged it80).
# With the holes chamfered 1 mm (--env-kwargs chamfer:0.001 --tag chamfer1mm) or the reference design's socket
# (--env-kwargs clearance:0.0004 chamfer:0.001 insertion_steps:20 --tag socket04), without a phase: 0.976 +- 0.027 and
# 0.974 +- 0.052 at 80 iterations.
gps/Plug-v0:
  <<: *pilqr-defaults
  n_timesteps: 1280000        # 160 iterations: 80 as the original, then 80 in the convergence phase
  converge_after: 80
  converge_max_step_mult: 1.0

gps/Pusher-v0:
  <<: *pilqr-defaults
