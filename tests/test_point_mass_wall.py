"""gps/PointMassWall-v0: the wall costs what no quadratic model sees, and success needs the gap."""

import gymnasium as gym
import numpy as np

import envs  # noqa: F401


def make():
    return gym.make("gps/PointMassWall-v0").unwrapped


def run_open_loop(env, U, condition=0):
    env.reset(options={"condition": condition})
    X, info = [], {}
    for u in U:
        X.append(env._state.copy())
        _, _, _, _, info = env.step(u)
    return np.array(X), info


def through(env, waypoint_y):
    """Open-loop actions along a smooth path from the start to (wall centre, waypoint_y), then to the origin at rest."""
    T, dt = env.horizon, env.dt
    start = env.initial_state(0)[:2]
    mid = np.array([np.mean(env.wall_x), waypoint_y])
    half = T // 2
    a = 3 * np.linspace(0, 1, half + 1) ** 2 - 2 * np.linspace(0, 1, half + 1) ** 3
    b = 3 * np.linspace(0, 1, T - half + 1) ** 2 - 2 * np.linspace(0, 1, T - half + 1) ** 3
    path = np.vstack([start + (mid - start) * a[:, None], (mid - mid * b[:, None])[1:]])
    x = env.initial_state(0).copy()
    U = []
    for t in range(T):  # the acceleration that lands on the next path point under the exact discrete dynamics
        U.append(np.clip((path[t + 1] - x[:2] - dt * x[2:]) / (0.5 * dt * dt), -env.max_accel, env.max_accel))
        x = env.dynamics(x, U[-1])
    return np.array(U)


def test_cost_is_quadratic_plus_a_wall_penalty_with_zero_derivatives():
    env = make()
    env.reset(options={"condition": 0})
    X = np.array([[[-0.5, 0.0, 0.0, 0.0], [-0.5, 0.3, 0.0, 0.0], [-0.8, 0.0, 0.0, 0.0]]])
    U = np.zeros((1, 3, 2))
    l, lx = env.cost(X, U)[:2]
    quad = 0.5 * (0.1 * X[0, :, 0] ** 2 + 0.1 * X[0, :, 1] ** 2)
    np.testing.assert_allclose(l[0], quad + np.array([env.wall_cost, 0.0, 0.0]))  # in the wall, in the gap, before
    np.testing.assert_allclose(lx[0, 0], lx[0, 2] * X[0, 0, 0] / X[0, 2, 0])  # the penalty adds no gradient


def test_through_the_gap_succeeds_and_through_the_wall_fails():
    env = make()
    _, info = run_open_loop(env, through(env, 0.3))
    assert info["is_success"]
    X, info = run_open_loop(env, through(env, 0.0))
    assert env.in_wall(X[:, :2]).any() and not info["is_success"]
    # just below the gap's edge is a near miss
    _, info = run_open_loop(env, through(env, env.gap_y[0] - 0.03))
    assert not info["is_success"]


def test_the_quadratic_model_misses_exactly_the_wall():
    from gps_agents.cost import quadratic_expansion

    env = make()
    U = np.stack([through(env, 0.0), through(env, 0.3)])
    X = np.stack([run_open_loop(env, u)[0] for u in U])
    model = quadratic_expansion(env.cost(X, U), X, U)
    Y = np.concatenate([X, U], -1)
    predicted = model.cc + np.einsum("nti,ti->nt", Y, model.cv) + 0.5 * np.einsum("nti,tij,ntj->nt", Y, model.Cm, Y)
    residual = env.cost_value(X, U) - predicted
    inside = env.in_wall(X[..., :2])
    # the model's constant holds the mean penalty; what is left is ± half the penalty, only where the two differ
    differ = inside[0] != inside[1]
    np.testing.assert_allclose(np.abs(residual[:, differ]), 0.5 * env.wall_cost, rtol=1e-9)
    np.testing.assert_allclose(residual[:, ~differ], 0.0, atol=1e-9)
