"""Solver settings, tolerances and the benchmark problems."""

from __future__ import annotations

ILQR_TOL_REL_COST = 1e-10
ILQR_MAX_ITER = 1000
CROC_MAX_ITER = 1000
IPOPT_TOL = 1e-10
RELS = (1e-3, 1e-6)
CHECK_TOL = 1e-12

PROBLEMS = (  # (label, env id, kwargs, benchmark case?)
    ("pendulum", "gps/Pendulum-v0", {"max_torque": None}, True),
    ("cartpole", "gps/CartPole-v0", {"max_force": None}, True),
    ("pendulum, torque ≤ 5", "gps/Pendulum-v0", {}, False),
    ("cartpole, force ≤ 10", "gps/CartPole-v0", {}, False),
)
