# Per-env settings of the feasibility check (scripts/env_feasibility.py): ILQG on the known model, one
# agent per training condition, seed 0. Keys:
#   ilqg:          constructor arguments of gps_agents.ILQG (method, max_iter, mpc_replan_every, mpc_iterations, ...)
#   env_kwargs:    gym.make kwargs (none are needed: every env is checked with its registered defaults)
#   demonstration: start the planner from env.unwrapped.demonstration(condition) (the walker's stabilising
#                  demonstration, see envs/walker/walker.py) instead of zero actions
#   note:          a remark printed in the summary of results/envs.md
# The entries follow the settings each env's author measured (module docstrings, scripts/hyperparams/ilqg.yml).
# Order = run order: the cheap envs first.

gps/DoubleIntegrator-v0:
  ilqg: {max_iter: 200}
gps/Pendulum-v0:
  ilqg: {max_iter: 200}
gps/CartPole-v0:
  ilqg: {max_iter: 300}  # scripts/hyperparams/ilqg.yml
gps/DroneRope-v0:
  ilqg: {max_iter: 200}
gps/PointMassWall-v0:
  # by design (envs/classic/point_mass_wall.py) the wall's cost has zero derivatives: iLQR does not see it and
  # is expected to fail here; the row documents that, it is not a feasibility target
  ilqg: {max_iter: 200}
  note: "fails by design: the wall's cost has zero derivatives (PILQR's test task; PI2 and PILQR solve it, results/pilqr.md)"
gps/Insertion2D-v0:
  ilqg: {max_iter: 200}  # envs/README.md: 89-115 iterations
gps/Swimmer-v0:
  ilqg: {max_iter: 200}
gps/Hockey-v0:
  ilqg: {max_iter: 150}  # envs/hockey/hockey.py: "iLQR from zero torques (150 iterations) scored"
gps/Insertion3D-v0:
  ilqg: {max_iter: 200}  # envs/README.md: 89-200 iterations
gps/Pusher-v0:
  # envs/pusher/pusher.py: open loop succeeds in 3 of 4 layouts; MPC (replan every 10 steps, 20 iterations) in 4
  ilqg: {max_iter: 200, mpc_replan_every: 10, mpc_iterations: 20}
  note: "MPC (open loop: 3 / 4 layouts)"
gps/Walker-v0:
  ilqg: {max_iter: 200}  # envs/walker/walker.py: from the demonstration, 200 iterations per condition
  demonstration: true
  note: "from the stabilising demonstration; speed below"
gps/Octopus-v0:
  ilqg: {max_iter: 300}  # envs/octopus/octopus.py: 152-300 iterations, 58-194 s per condition
gps/Reacher-v0:
  ilqg: {max_iter: 100}  # tests/test_reacher.py; envs-rdp's docstring has the measured call
gps/Door-v0:
  ilqg: {max_iter: 200}
gps/Plug-v0:
  # MPC: open loop, condition 1's plan stalls (line search, iteration 58) with the right pin 0.4 mm short
  ilqg: {max_iter: 200, mpc_replan_every: 10, mpc_iterations: 20}
  note: "MPC (open loop: 3 / 4, condition 1 stalls 0.4 mm short)"
