# Hyperparameters of GPS (gps_agents.GPS), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs; --env-kwargs overrides them).
# Every other key is a constructor argument of GPS (see `python -c "import gps_agents; help(gps_agents.GPS)"`);
# policy_kwargs go to the network (gps_agents.GaussianMLPPolicy). The entries leave the method's own settings
# (dual_rate, inner_iterations, weight_rule) at their per-method defaults, so one entry serves both methods:
#
#   python scripts/train.py --algo gps --env gps/Insertion2D-v0                       # Levine & Abbeel 2014
#   python scripts/train.py --algo gps --env gps/Insertion2D-v0 -params method:badmm  # BADMM (4 S-steps/iteration)
#
# One iteration runs num_samples episodes from every training condition from the local controllers (never from the
# network). evaluate.py acts with the network: `--conditions test` (or `all`) scores the held-out conditions too.

default: &gps-defaults
  n_timesteps: 40000            # 20 iterations of 5 samples x 4 conditions x 100 steps
  method: dual_gd
  num_samples: 5
  init: lqr
  init_var: 1.0
  policy_kwargs:
    net_arch: [64, 64]
    iterations: 2000
    batch_size: 64

# 2-link reacher, 8 training targets, 300 held-out ones; the target is in the observation. Smoke runs (seed 0,
# 15 iterations = -n 30000, this entry; the network, deterministic): dual_gd cost -11.8 on the training targets,
# 1/8 within 0.02 m, 14/300 held-out; badmm -14.5, 4/8, 46/300 (MDGPS's smoke run, mdgps.yml: -15.6, 4/8).
gps/Reacher-v0:
  <<: *gps-defaults
  n_timesteps: 100000           # 50 iterations of 5 x 8 x 50

# Planar peg insertion with a blind policy (joint angles and velocities only), trained on the 4 base offsets,
# tested on the 9 held-out ones (`--conditions test`): the generalisation experiment of GPS 2014. Smoke runs (seed 0,
# 12 iterations = -n 24000, blind): the network inserts on 2/4 training and 5/9 held-out positions with dual_gd
# (λ grew to 1.2 on average: the blind network cannot follow four controllers), 2/4 and 3/9 with badmm (MDGPS's
# smoke run, mdgps.yml: 1/4 and 5/9). Measured over 3 seeds (30 iterations, scripts/bench_mdgps.py --env
# gps/Insertion2D-v0 --variants gps gps_net40): 0.44 +- 0.08 of the 5 held-out positions inside the training square
# with this entry; with policy_kwargs net_arch [40] 0.75 +- 0.03 over 5 seeds of 60 iterations
# (results/mdgps_Insertion2D-v0.md). With net_arch [40], learning_rate_decay and weight_decay 0.05 (10x the default)
# 0.8 at 34 of the 40 evaluations after 160 episodes per condition (19 without the weight decay), but final 0.73 +- 0.06;
# with max_step_mult 1 as well, final 0.76 +- 0.05; and with dual_rate 0.3 (λ raised 3x faster) as well, 0.8 at every
# evaluation after 160 episodes per condition on 10 of 10 seeds (final 0.8 +- 0), but 0.74 +- 0.10 on 16 further
# positions inside the square (scripts/mdgps_fresh_positions.py). This entry stays as it is: the bench's variants
# are built over it, so each committed run keeps its meaning.
gps/Insertion2D-v0:
  <<: *gps-defaults
  n_timesteps: 40000            # 20 iterations
  env_kwargs:
    observation: blind

# PR2-style arm opens a door; the policy sees the arm's joints (and the hinge) only, not the base offset. Not run yet.
gps/Door-v0:
  <<: *gps-defaults
  n_timesteps: 40000            # 20 iterations of 5 x 4 x 100
  env_kwargs:
    observation: blind
