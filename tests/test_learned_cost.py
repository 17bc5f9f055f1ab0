"""The quadratic cost fitted to rewards (gps_agents.learned_cost), and the LQR agents on envs without a cost."""

import gymnasium as gym
import numpy as np
import pytest
from resume_helpers import reference_and_resumed

import envs  # noqa: F401
from gps_agents import GPS, LQRFLM, MDGPS, PILQR
from gps_agents.learned_cost import LearnedQuadraticCost, fit_quadratic_cost, psd_part


def _random_quadratic(rng, n, convex=True):
    A = rng.normal(size=(n, n))
    H = A @ A.T if convex else A + A.T
    return H, rng.normal(size=n), float(rng.normal())


def _value(Y, H, g, c):
    return c + Y @ g + 0.5 * np.einsum("...i,ij,...j->...", Y, H, Y)


def test_an_exact_quadratic_is_recovered_for_each_condition():
    rng = np.random.default_rng(0)
    n, K = 5, 400
    truths = [_random_quadratic(rng, n) for _ in range(2)]
    Y = rng.normal(size=(2, K, n)) * rng.uniform(0.01, 10.0, size=n) + rng.normal(size=n)  # badly scaled dimensions
    cost = np.stack([_value(Y[m], *truths[m]) for m in range(2)])
    cc, cv, Cm = fit_quadratic_cost(Y, cost, condition_strength=0.0, ridge=1e-12)
    for m, (H, g, c) in enumerate(truths):
        np.testing.assert_allclose(Cm[m], H, rtol=1e-6, atol=1e-6 * np.abs(H).max())
        np.testing.assert_allclose(cv[m], g, rtol=1e-6, atol=1e-6 * np.abs(g).max())
        np.testing.assert_allclose(cc[m], c, atol=1e-6 * max(1.0, abs(c)))


def test_the_convex_option_keeps_the_positive_semi_definite_part():
    rng = np.random.default_rng(1)
    n = 4
    H, g, c = _random_quadratic(rng, n, convex=False)
    assert np.linalg.eigvalsh(H).min() < 0
    Y = rng.normal(size=(1, 300, n))
    cost = _value(Y[0], H, g, c)[None]
    exact = fit_quadratic_cost(Y, cost, 0.0, 1e-12, convex=False)[2][0]
    clipped = fit_quadratic_cost(Y, cost, 0.0, 1e-12, convex=True)[2][0]
    np.testing.assert_allclose(exact, H, atol=1e-6)
    # clipped where the fit is made, in the standardised coordinates z = (y − μ)/σ: H_z = σ H σ
    sigma = Y[0].std(0)
    np.testing.assert_allclose(clipped, psd_part(H * np.outer(sigma, sigma)) / np.outer(sigma, sigma), atol=1e-6)
    assert np.linalg.eigvalsh(clipped).min() > -1e-9


def test_a_dimension_constant_within_a_condition_does_not_move_the_clipped_minimum():
    # cost (x − target)² + u², the target a state dimension that is constant within each condition (Reacher's):
    # its fit is indefinite in (x, target), and clipping that whole block would pull the minima to the mean target
    rng = np.random.default_rng(4)
    targets = np.array([0.3, -0.2])
    Y = np.zeros((2, 300, 3))
    Y[:, :, 0] = rng.normal(size=(2, 300))
    Y[:, :, 1] = targets[:, None]
    Y[:, :, 2] = rng.normal(size=(2, 300))
    cost = (Y[..., 0] - targets[:, None]) ** 2 + Y[..., 2] ** 2
    cc, cv, Cm = fit_quadratic_cost(Y, cost, condition_strength=0.0, ridge=1e-9, convex=True)
    for m in range(2):
        assert np.linalg.eigvalsh(Cm[m]).min() > -1e-9
        y = np.array([0.0, targets[m], 0.0])  # the gradient along x at x = 0 is −2·target
        np.testing.assert_allclose((cv[m] + Cm[m] @ y)[[0, 2]], [-2 * targets[m], 0.0], atol=1e-5)
        np.testing.assert_allclose(Cm[m][[0, 2]][:, [0, 2]], 2 * np.eye(2), atol=1e-5)
        at_minimum = np.array([targets[m], targets[m], 0.0])
        assert abs(cc[m] + cv[m] @ at_minimum + 0.5 * at_minimum @ Cm[m] @ at_minimum) < 1e-5


def test_conditions_are_pulled_towards_the_pooled_fit():
    rng = np.random.default_rng(2)
    n, K = 3, 200
    Y = rng.normal(size=(2, K, n))
    cost = np.stack([_value(Y[m], *_random_quadratic(rng, n)) for m in range(2)])
    gaps = [np.abs(np.diff(fit_quadratic_cost(Y, cost, s, 1e-9)[2], axis=0)).max() for s in (0.0, 1.0, 100.0)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 0.05 * gaps[0]


def test_the_model_keeps_only_its_last_iterations_and_repeats_over_the_steps():
    rng = np.random.default_rng(3)
    model = LearnedQuadraticCost(num_conditions=2, iterations=2)
    for _ in range(3):
        model.add(rng.normal(size=(2, 4, 7, 3)), rng.normal(size=(2, 4, 7, 1)), rng.normal(size=(2, 4, 7)))
    assert len(model._points) == 2
    q = model.fit()
    assert q.Cm.shape == (2, 7, 4, 4) and q.cv.shape == (2, 7, 4) and q.cc.shape == (2, 7)
    np.testing.assert_array_equal(q.Cm[:, 0], q.Cm[:, -1])
    restored = LearnedQuadraticCost(num_conditions=2, iterations=2)
    restored.load_state_arrays(model.state_arrays())
    np.testing.assert_array_equal(restored.fit().Cm, q.Cm)


@pytest.mark.parametrize("kwargs, match", [
    ({"cost": "reward"}, "cost must be one of"),
    ({"cost_kwargs": {"window": 3}}, "Unknown cost_kwargs"),
    ({"cost_kwargs": {"iterations": 0}}, "whole number"),
    ({"cost_kwargs": {"ridge": 0}}, "singular"),
    ({"cost_kwargs": {"iterations": None}}, "whole number"),
    ({"cost_kwargs": {"convex": "yes"}}, "True or False"),
    ({"cost": "env", "cost_kwargs": {"iterations": 2}}, "no learned cost|there is none"),
])
def test_bad_cost_arguments_say_what_is_wrong(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), **kwargs)


def test_an_env_without_a_cost_is_refused_at_once_when_its_cost_is_asked_for():
    with pytest.raises(TypeError, match="cost='learned'"):
        LQRFLM(env=gym.make("Pendulum-v1"), cost="env")
    MDGPS(env=gym.make("Pendulum-v1"), local="pi2", cost="env", conditions=[0])  # PI2 updates need no cost model


FAST_NET = {"policy_kwargs": {"net_arch": [16], "iterations": 50}}


@pytest.mark.parametrize("agent_cls, kwargs", [(LQRFLM, {}), (PILQR, {}), (MDGPS, FAST_NET), (GPS, FAST_NET)])
def test_lqr_agents_learn_gymnasiums_reacher_from_its_rewards_alone(agent_cls, kwargs):
    # Gymnasium's Reacher-v5: no cost(X, U), conditions are reset seeds (each a target), the cost is −reward
    agent = agent_cls(env=gym.make("Reacher-v5"), conditions=[0, 1], init="zero", seed=0, **kwargs)
    per_iteration = 2 * agent.num_samples * 50
    agent.learn(per_iteration)
    first = agent.last_samples.total_cost().mean()
    agent.learn(7 * per_iteration, reset_num_timesteps=False)
    assert agent.learned_cost is not None and agent.iteration == 8
    assert agent.last_samples.total_cost().mean() < 0.6 * first


def test_a_gps_env_uses_its_own_cost_unless_told_to_learn_one():
    env_cost = LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), conditions=[0], seed=0)
    env_cost.learn(2 * 5 * 100)
    assert env_cost.learned_cost is None
    learned = LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), conditions=[0], seed=0, cost="learned")
    learned.learn(2 * 5 * 100)
    assert learned.learned_cost is not None and learned.task.horizon == 100
    # the first iteration's samples are the same; the update from them differs
    assert not np.array_equal(env_cost.controllers.k, learned.controllers.k)


def test_a_learned_cost_run_resumes_exactly(tmp_path):
    kwargs = {"num_samples": 3, "seed": 5, "conditions": [0, 1], "cost": "learned", "cost_kwargs": {"iterations": 2}}
    reference, resumed = reference_and_resumed(LQRFLM, lambda: gym.make("gps/DoubleIntegrator-v0"), kwargs,
                                               2 * 3 * 100, tmp_path)
    assert resumed.hyper["cost"] == "learned" and len(resumed.learned_cost._points) == 2
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(resumed.controllers, name), getattr(reference.controllers, name))


def test_the_horizon_of_a_foreign_env_can_be_set_and_is_saved(tmp_path):
    agent = LQRFLM(env=gym.make("Reacher-v5"), conditions=[0], horizon=20, init="zero", seed=0)
    agent.learn(2 * 5 * 20)
    assert agent.task.horizon == 20 and agent.last_samples.X.shape == (1, 5, 20, 10)
    agent.save(tmp_path / "agent.zip")
    loaded = LQRFLM.load(tmp_path / "agent.zip", env=gym.make("Reacher-v5"))
    assert loaded.task.horizon == 20 and loaded.hyper["cost"] == "auto"
