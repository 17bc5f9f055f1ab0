# Hyperparameters of MDGPS (gps_agents.MDGPS), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs; --env-kwargs overrides them).
# Every other key is a constructor argument of MDGPS (see `python -c "import gps_agents; help(gps_agents.MDGPS)"`);
# policy_kwargs go to the network (gps_agents.GaussianMLPPolicy: net_arch, iterations, batch_size, learning_rate,
# weight_decay, init_var). The entries leave the local update's own settings (num_samples, kl_step, step bounds,
# step_rule, noise smoothing) at their per-local defaults, so one entry serves every local update:
#
#   python scripts/train.py --algo mdgps --env gps/Insertion2D-v0 -params local:pilqr      # PILQR-MDGPS
#   python scripts/train.py --algo mdgps --env gps/Insertion2D-v0 -params local:pi2 sample_on_policy:true
#
# One iteration runs num_samples episodes (5 for lqr_flm, 20 for pi2/pilqr) from every training condition.
# evaluate.py acts with the network: `--conditions test` (or `all`) scores the held-out conditions too.

default: &mdgps-defaults
  n_timesteps: 40000            # 20 iterations of 5 samples x 4 conditions x 100 steps (lqr_flm)
  local: lqr_flm
  init: lqr
  init_var: 1.0
  policy_kwargs:
    net_arch: [64, 64]
    iterations: 2000
    batch_size: 64

# 2-link reacher, 8 training targets, 300 held-out ones (the PILQR paper's generalisation test); the target is in
# the observation. Smoke run (5 samples, seed 0, 15 iterations, lqr_flm, 8 targets): the network's cost -15.6 with
# the const rule (4/8 training and 9/50 held-out targets within 0.02 m) against -5.8 with laplace, whose Laplace
# estimates of the linearised policy collapsed the step to its minimum (measured with the linearisation ridge 1e-8;
# not re-measured since). PILQR-MDGPS (10 samples, 12 iterations): -14.7, 3/8 and 6/50. The Must-show needs longer runs.
gps/Reacher-v0:
  <<: *mdgps-defaults
  n_timesteps: 100000           # 50 iterations of 5 x 8 x 50 (lqr_flm); with local:pilqr (20 samples) 12 iterations
  step_rule: const              # PILQR-MDGPS: -params local:pilqr step_rule:res_percent (its own rule)

# Planar peg insertion with a blind policy (joint angles and velocities only: the hole position is not observed),
# trained on the 4 base offsets, tested on the 9 held-out ones (`--conditions test`). Smoke run with the state
# observation (--env-kwargs observation:state), lqr_flm, 5 samples, seed 0, 12 iterations: the network inserts on
# 4/4 training and 9/9 held-out positions; blind, the same run: 1/4 and 5/9 (laplace had shrunk the step to its
# minimum by then; the const rule was erratic there: 1/4, 5/9 with a policy KL of 779 nats at the end).
# PILQR-MDGPS with the state observation (10 samples, 9 iterations): 3/4 and 7/9.
gps/Insertion2D-v0:
  <<: *mdgps-defaults
  n_timesteps: 40000            # 20 iterations
  env_kwargs:
    observation: blind

# PR2-style arm opens a door; the policy sees the arm's joints (and the hinge) only, not the base offset.
gps/Door-v0:
  <<: *mdgps-defaults
  n_timesteps: 40000            # 20 iterations of 5 x 4 x 100 (lqr_flm)
  env_kwargs:
    observation: blind
