# Hyperparameters of ILQG (gps_agents.ILQG), RL-Zoo style: one entry per env id, `default` for the rest.
#
# Script keys: n_timesteps (env steps; -n overrides it), env_kwargs (gym.make kwargs).
# Every other key is a constructor argument of ILQG (see `python -c "import gps_agents; help(gps_agents.ILQG)"`).
# One ILQG iteration runs num_samples episodes from each of the 4 training conditions (horizon 100), so
# 400 env steps per iteration with num_samples: 1. With solver_iterations: null each planning call runs
# the solver to convergence (at most max_iter), so ILQG is the known-model reference line after one update;
# the extra iterations show that it stays there (and are cheap: the plans are warm-started).

default: &ilqg-defaults
  n_timesteps: 4000
  method: ilqr
  num_samples: 1
  solver_iterations: null
  max_iter: 200
  tol_rel_cost: 1.0e-7
  tol_grad: 1.0e-4

# Swing-up from (near) hanging, ±5 N·m torque.
gps/Pendulum-v0:
  <<: *ilqg-defaults
  n_timesteps: 4000

# Swing-up from cart positions p_0 in (0, -0.5, 0.5, -1) to upright over the origin.
gps/CartPole-v0:
  <<: *ilqg-defaults
  n_timesteps: 4000
  max_iter: 300

# Linear dynamics, quadratic cost: iLQR converges in a couple of solver iterations.
gps/DoubleIntegrator-v0:
  <<: *ilqg-defaults
  n_timesteps: 2000

# Three drones joined by springs, shift the formation.
gps/DroneRope-v0:
  <<: *ilqg-defaults
  n_timesteps: 4000
