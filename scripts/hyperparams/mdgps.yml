# Hyperparameters of MDGPS (gps_agents.MDGPS), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs; --env-kwargs overrides them).
# Every other key is a constructor argument of MDGPS (see `python -c "import gps_agents; help(gps_agents.MDGPS)"`);
# policy_kwargs go to the network (gps_agents.GaussianMLPPolicy: net_arch, iterations, batch_size, learning_rate,
# weight_decay, learning_rate_decay, init_var). `learning_rate_decay: true` anneals each fit's Adam step size to 0;
# it is off in the entries below so that the committed runs keep their settings, but it made the network faster
# and steadier on Reacher, blind Insertion2D and Door (scripts/bench_mdgps.py's `_decay` variants,
# results/mdgps*.md), e.g. -params "policy_kwargs:{net_arch: [64, 64], iterations: 2000, learning_rate_decay: true}"
# (a -params policy_kwargs replaces the entry's whole dict).
# The entries leave the local update's own settings (num_samples, kl_step, step bounds,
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

# 2-link reacher, 300 held-out targets (the PILQR paper's generalisation test); the target is in the observation.
# Trained on the env's 8 default targets the network generalised poorly (PILQR-MDGPS, seed 0, 30 iterations: 7/8
# training but 40 % of 50 held-out targets within 0.02 m; 24 targets: 92 % and 74 % after 25), so the entry trains on
# 4 staggered rings of 8 (train_rings: 4, 32 targets, radii 0.06-0.18 m). Measured by scripts/bench_mdgps.py
# (results/mdgps.md). lqr_flm with laplace collapsed its step to the minimum here (8-target smoke run), hence const.
gps/Reacher-v0:
  <<: *mdgps-defaults
  n_timesteps: 400000           # 50 iterations of 5 x 32 x 50 (lqr_flm); with local:pilqr (20 samples) 12 iterations
  env_kwargs:
    train_rings: 4
  step_rule: const              # PILQR-MDGPS: -params local:pilqr step_rule:res_percent (its own rule)

# Planar peg insertion with a blind policy (joint angles and velocities only: the hole position is not observed),
# trained on the 4 base offsets, tested on the 9 held-out ones (`--conditions test`). Smoke run with the state
# observation (--env-kwargs observation:state), lqr_flm, 5 samples, seed 0, 12 iterations: the network inserts on
# 4/4 training and 9/9 held-out positions; blind, the same run: 1/4 and 5/9 (laplace had shrunk the step to its
# minimum by then; the const rule was erratic there: 1/4, 5/9 with a policy KL of 779 nats at the end).
# PILQR-MDGPS with the state observation (10 samples, 9 iterations): 3/4 and 7/9. Measured over 3 seeds (30
# iterations, scripts/bench_mdgps.py --env gps/Insertion2D-v0): 0.67 +- 0.19 of the 5 held-out positions inside the
# training square, 0.42 of the training ones; with policy_kwargs net_arch [40] 0.75 +- 0.07 over 5 seeds of 60
# iterations, 0.8 on every seed at 28 and 32 (results/mdgps_Insertion2D-v0.md).
gps/Insertion2D-v0:
  <<: *mdgps-defaults
  n_timesteps: 40000            # 20 iterations
  env_kwargs:
    observation: blind

# PR2-style arm opens a door; the policy sees the arm's joints (and the hinge) only, not the base offset.
# PILQR-MDGPS with the original door config's settings (scripts/bench_mdgps.py --env gps/Door-v0 --variants
# door_pilqr door_pilqr_onpolicy ...): single evaluations open the door from 4/4 training and >= 8/9 held-out
# positions on 6 of 12 runs, none holds it to the end of 1000 episodes per condition (results/mdgps_Door-v0.md).
# Sampling from the network with the annealed fit (variant door_pilqr_onpolicy_decay, 9 seeds, 3000 episodes per
# condition) ends opening it from 4/4 training and >= 80 % of the held-out positions on 7 of 9 seeds (held-out
# 0.868 +- 0.025; the other two miss one training position); the same settings here:
#   python scripts/train.py --algo mdgps --env gps/Door-v0 -n 1200000 -params local:pilqr step_rule:res_percent \
#     covariance_damping:10.0 kl_threshold:0.5 init_var:10.0 sample_on_policy:true \
#     "policy_kwargs:{net_arch: [64, 64], iterations: 2000, batch_size: 64, learning_rate_decay: true}"
# Off-policy for the first 50 iterations and acting with the running average of the weights (variant
# door_pilqr_decay_onpolicy1000_avg: the command above with on_policy_start:50, and average_rate: 0.1 in its
# policy_kwargs): 4/4 training at every evaluation after 2000 episodes per condition on all 9 first seeds, the target
# met on 8 of them (held-out 0.864 +- 0.039; seed 4 ends at 7 of 9); on another machine 1 of 4 new seeds meets it
# (9 of 13 in all). With min_action_var: [4.0, 3.1, 2.5, 3.4, 1.25, 0.8] as well (door_pilqr_decay_onpolicy1000_avg_var,
# a floor on the controllers' noise) 10 of 13 seeds meet it, with as many late evaluations meeting it as without.
# Aiming the door deeper (door_pilqr_decay_onpolicy1000_avg_deep: --env-kwargs hinge_target:-1.5) 8 of 13 meet it at
# the end, 13 of 13 with the evaluation of least training cost (EvalCallback's best model on the training conditions,
# the best_model.zip train.py saves: with --eval-freq 16000 it keeps the same one, checked on seeds 6-10).
gps/Door-v0:
  <<: *mdgps-defaults
  n_timesteps: 40000            # 20 iterations of 5 x 4 x 100 (lqr_flm)
  env_kwargs:
    observation: blind
