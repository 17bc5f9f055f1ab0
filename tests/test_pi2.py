"""PI2: the temperature meets its KL threshold, the update is the weighted moment it claims, and it learns."""

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from gps_agents import PI2
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.local.pi2 import cost_to_go, kl_to_uniform, pi2_temperature, pi2_weights, weighted_controller


def test_cost_to_go_sums_the_future():
    c = np.arange(12.0).reshape(2, 6)
    S = cost_to_go(c)
    for t in range(6):
        np.testing.assert_allclose(S[:, t], c[:, t:].sum(axis=1))


@pytest.mark.parametrize("kl_threshold", [0.05, 0.5, 1.0, 2.0])
def test_weights_reach_the_kl_threshold_they_were_solved_for(kl_threshold):
    rng = np.random.default_rng(0)
    S = rng.gamma(2.0, 50.0, size=(20, 30)) + rng.normal(0, 1e3, size=30)  # per-step offsets must not matter
    eta = pi2_temperature(S, kl_threshold)
    kl = kl_to_uniform(pi2_weights(S, eta))
    np.testing.assert_allclose(kl, kl_threshold, rtol=1e-6)
    # and η is the minimiser of the REPS dual g(η) = ηε + η log mean exp(−(S − min S)/η) (+ const)
    def dual(e, t):
        z = -(S[:, t] - S[:, t].min()) / e
        return e * kl_threshold + e * (np.log(np.mean(np.exp(z - z.max()))) + z.max())
    for t in range(0, 30, 7):
        assert dual(eta[t], t) <= min(dual(eta[t] * 1.01, t), dual(eta[t] * 0.99, t)) + 1e-12


def test_a_cost_spread_beyond_the_temperature_bound_still_meets_the_threshold():
    # cost-to-go spreads of 1e15-1e18 (a residual replay that diverged through the fitted model): with the bound
    # fixed at 1e12 every admissible η put all weight on the cheapest sample, KL = log N, and zeroed Σ
    S = np.array([0.0, 1.0, 2.0, 3.0, 4.0])[:, None] * np.array([1e15, 1e18, 1.0])
    eta = pi2_temperature(S, kl_threshold=0.5, max_temperature=1e12)
    weights = pi2_weights(S, eta)
    np.testing.assert_allclose(kl_to_uniform(weights), 0.5, rtol=1e-6)
    assert weights.max() < 0.9


def test_weights_on_one_sample_keep_the_covariance_scale():
    rng = np.random.default_rng(3)
    prev = LinearGaussianController.constant(T=6, dX=2, dU=2, variance=0.5)
    actions = rng.normal(size=(5, 6, 2))
    one_hot = np.zeros((5, 6))
    one_hot[2] = 1.0
    new = weighted_controller(prev, actions, one_hot, covariance_damping=2.0)
    np.testing.assert_allclose(new.k, actions[2])
    np.testing.assert_allclose(new.cov, prev.cov)  # no spread is measured on one sample: Σ is kept, not zeroed
    spread = weighted_controller(prev, actions, np.full((5, 6), 0.2), covariance_damping=2.0)
    assert not np.allclose(spread.cov, prev.cov)  # with spread weights it is rescaled as before


def test_an_unreachable_threshold_returns_the_smallest_temperature():
    S = np.random.default_rng(1).normal(size=(8, 5))
    eta = pi2_temperature(S, kl_threshold=np.log(8) + 1.0, min_temperature=1e-3)
    np.testing.assert_allclose(eta, 1e-3, rtol=1e-9)


def test_weighted_controller_is_the_weighted_moment_with_gains_kept():
    rng = np.random.default_rng(2)
    T, dX, dU, N = 4, 3, 2, 50
    prev = LinearGaussianController.from_covariance(rng.normal(size=(T, dU, dX)), rng.normal(size=(T, dU)),
                                                    np.tile(np.eye(dU) * 0.5, (T, 1, 1)))
    u = rng.normal(size=(N, T, dU))
    w = rng.dirichlet(np.ones(N), size=T).T
    new = weighted_controller(prev, u, w, covariance_damping=0.0)
    np.testing.assert_array_equal(new.K, prev.K)
    for t in range(T):
        mean = w[:, t] @ u[:, t]
        np.testing.assert_allclose(new.k[t], mean)
        np.testing.assert_allclose(new.cov[t], (w[:, t, None] * (u[:, t] - mean)).T @ (u[:, t] - mean) + 1e-8 * np.eye(dU))
    damped = weighted_controller(prev, u, w, covariance_damping=2.0)
    for t in range(T):  # the shape of the old covariance, the scale moved by the square root of the trace ratio
        m = np.trace(np.linalg.solve(prev.cov[t], new.cov[t] - 1e-8 * np.eye(dU))) / dU
        np.testing.assert_allclose(damped.cov[t], np.sqrt(m) * prev.cov[t], rtol=1e-6)


def test_pi2_learns_the_double_integrator_without_a_model():
    agent = PI2(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=15, seed=0)
    per_iteration = agent.task.num_conditions * agent.num_samples * agent.task.horizon
    agent.learn(per_iteration)
    first = agent.last_samples.cost.sum(-1).mean()
    agent.learn(12 * per_iteration, reset_num_timesteps=False)
    last = agent.last_samples.cost.sum(-1).mean()
    assert last < 0.2 * first
    assert not hasattr(agent, "dynamics")  # model-free: it never fits one


def test_pi2_rejects_bad_hyperparameters():
    env = gym.make("gps/DoubleIntegrator-v0")
    with pytest.raises(ValueError, match="kl_threshold"):
        PI2(env=env, kl_threshold=0.0)
    with pytest.raises(ValueError, match="at least 2"):
        PI2(env=env, num_samples=1)


def test_pi2_runs_on_a_foreign_env_without_cost_derivatives():
    # Gymnasium's own pendulum: no conditions, no cost(X, U); conditions are reset seeds, the cost is −reward
    agent = PI2(env=gym.make("Pendulum-v1"), num_samples=3, conditions=[0, 1], init="zero", seed=0)
    agent.learn(2 * 2 * 3 * 200)
    assert agent.task.horizon == 200 and agent.iteration == 2
    assert agent.last_samples.cost.shape == (2, 3, 200)
    assert np.all(agent.last_samples.X[0, :, 0] == agent.last_samples.X[0, 0, 0])  # a condition is a fixed start
