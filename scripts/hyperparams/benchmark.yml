# The default grid of scripts/benchmark.py: trajectory agents against the SB3 / sb3-contrib baselines on
# three of the papers' tasks, 3 seeds each. Keys: scripts/bench_grid/grid.py. Hyperparameters: each
# trajectory agent's scripts/hyperparams/<algo>.yml (the env's entry, else `default`), each baseline's
# scripts/hyperparams/baselines/<algo>.yml (the RL Zoo's tuned MuJoCo blocks).
#
# Budgets (env steps per run) are per family, sized so that the whole grid (108 runs) runs in about 4.5-5 h on
# 2 quiet cores with --workers 2. Measured with 1 torch thread per run on this project's 2-core machine
# (short runs, steps/s of training only; evaluation comes on top):
#   SAC 83 / 56 / 74, TD3 78 / 78 / 72, DDPG 68 / 79 / 76 steps/s after learning_starts (Reacher / Insertion2D
#   / Pusher); PPO 765 / 1048 / 1177, TRPO 1389 / 1829 / 2004 steps/s. Under load from other processes
#   (load average 3.4) SAC fell to 34 steps/s: the estimate assumes the cores are free.
# Estimated CPU time: DDPG/TD3/SAC 50k steps ~ 9 min a run (27 runs, 4.3 h), PPO/TRPO 300k steps ~ 3-8 min
#   (18 runs, 1.5 h), the TVLG agents with their own budgets ~ 1-10 min (36 runs, ~1.8 h; ILQG's first
#   iteration plans to convergence on the known model, 25-100 s), MDGPS, PILQR-MDGPS and GPS ~ 1-6 min (27 runs,
#   ~1.6 h; Insertion2D's took 50-60 s), i.e. ~9.2 h CPU, ~4.6 h wall with 2 workers. Measured (the runs' JSON
#   wall_s, partly under load from other work): about 11 h in all, ~5.5 h with 2 workers.
# One evaluation (all training + all test conditions, one deterministic episode each) takes ~0.6 s on
#   Insertion2D (4 + 9) and Pusher (4 + 8), ~3.4 s on Reacher (8 + 300).
#
# Trajectory agents have no budget here: each runs its hyperparameter file's n_timesteps (ILQG 4000, LQR-FLM
# 30000 / Pusher 40000 / Reacher 100000, PILQR and PILQR-MDGPS 160000, PI2 400000, MDGPS and GPS 40000, on Reacher
# 100000). They are evaluated at every iteration (eval_freq below one iteration: LQR-FLM, MDGPS and GPS 2000 env
# steps, PILQR, PILQR-MDGPS and PI2 8000, ILQG 400); the baselines every 2500 (off-policy) or
# 10000 (on-policy) env steps. Steps to the threshold are known to that resolution (the first evaluation
# at or above it).

seeds: [0, 1, 2]
algos:
  - ilqg          # known-model reference (plans on the true dynamics; env steps exclude its model queries)
  - lqr_flm
  - pilqr
  - pi2
  - mdgps         # the neural-network policies (LQR-FLM local updates by default), evaluated through the network
  - mdgps_pilqr   # PILQR-MDGPS (the variant below): the method of the PILQR paper's reacher comparison
  - gps
  - trpo
  - ddpg
  - td3
  - sac
  - ppo
known_model: [ilqg]

# PILQR-MDGPS with the original's settings (ALG_MDGPS_PILQR: 20 samples, kl_step 0.4 -> 0.2, the res_percent rule)
# at PILQR's budgets (20 iterations). Not the 5-sample variant that did best on 32-target Reacher in
# results/mdgps.md: its PI2 covariance collapses from sampling noise and one of its three seeds stopped with a PD
# failure at iteration 31. It reads mdgps.yml; env_kwargs {} keeps every env's default task for it too.
variants:
  mdgps_pilqr:
    algo: mdgps
    hyperparams: {local: pilqr, step_rule: res_percent, env_kwargs: {}, n_timesteps: 160000}

envs:
  gps/Insertion2D-v0:
    success_threshold: 1.0      # every training condition inserts (LQR-FLM: 26 ± 6 episodes per condition)
    budget: &budget {ddpg: 50000, td3: 50000, sac: 50000, ppo: 300000, trpo: 300000}
    eval_freq: &eval_freq {trajectory: 400, ddpg: 2500, td3: 2500, sac: 2500, ppo: 10000, trpo: 10000}
    # the networks see the same (full-state) observation as every other method here; their files' entries are for
    # the blind-policy experiment of issue 6
    hyperparams: {mdgps: {env_kwargs: {}}, gps: {env_kwargs: {}}}
  gps/Reacher-v0:
    success_threshold: 1.0      # all 8 training targets reached (ILQG: 8 / 8)
    report_thresholds: [0.5, 0.75]  # 4 and 6 of the 8: most seeds of most methods never reach all 8 in budget
    budget: *budget
    eval_freq: *eval_freq
    # the 8 default targets for every method (mdgps.yml's entry trains on 32 for the held-out experiment of
    # issue 6): 50 iterations of 5 samples x 8 targets x 50 steps
    hyperparams: {mdgps: {env_kwargs: {}, n_timesteps: 100000}}
  gps/Pusher-v0:
    success_threshold: 0.75     # 3 of the 4 layouts: open-loop ILQG pushes 3 / 4, PILQR ends at 0.77 ± 0.25
    report_thresholds: [0.5]
    budget: *budget
    eval_freq: *eval_freq
