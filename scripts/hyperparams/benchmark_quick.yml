# The quick grid of scripts/benchmark.py (--quick): one trajectory agent and two baselines on the analytic
# double integrator with tiny budgets, so that the whole pipeline (training, evaluation on every train and
# test condition, CSVs, resume, report, plots) runs in seconds. Its numbers mean nothing; the tests run it.

seeds: [0]
algos: [lqr_flm, ppo, sac]
envs:
  gps/DoubleIntegrator-v0:
    success_threshold: 1.0
    budget: {lqr_flm: 2400, ppo: 512, sac: 300}      # lqr_flm: 2 iterations of 3 samples × 4 conditions × 100 steps
    eval_freq: {trajectory: 1200, baseline: 256}
hyperparams:
  ppo: {n_steps: 256, batch_size: 64, n_epochs: 2}
  sac: {learning_starts: 100, batch_size: 64}
