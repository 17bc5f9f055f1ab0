"""LQR-FLM pieces: dynamics fits, the GMM prior, the KL step, the step rule, the agent on a small task."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from gps_agents import GPS, LQRFLM, MDGPS, PILQR
from gps_agents.cost import quadratic_expansion
from gps_agents.dynamics import FitWarning, GMMPrior, NIWPrior, fit_dynamics, niw_map_covariance
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.local.kl_step import PDSearchError, kl_constrained_step
from gps_agents.lqr import forward_pass, trajectory_kl


def linear_system_samples(rng, N=40, T=12, dX=3, dU=2, noise=1e-3):
    A = np.eye(dX) + 0.1 * rng.standard_normal((T, dX, dX))
    B = rng.standard_normal((T, dX, dU))
    c = 0.1 * rng.standard_normal((T, dX))
    X = np.zeros((N, T, dX))
    U = rng.standard_normal((N, T, dU))
    X[:, 0] = rng.standard_normal((N, dX))
    for t in range(T - 1):
        X[:, t + 1] = X[:, t] @ A[t].T + U[:, t] @ B[t].T + c[t] + noise * rng.standard_normal((N, dX))
    return X, U, A, B, c


def test_regression_recovers_a_known_linear_system():
    rng = np.random.default_rng(0)
    X, U, A, B, c = linear_system_samples(rng)
    dyn = fit_dynamics(X, U, prior=None)
    np.testing.assert_allclose(dyn.F[:-1, :, :3], A[:-1], atol=2e-3)
    np.testing.assert_allclose(dyn.F[:-1, :, 3:], B[:-1], atol=2e-3)
    np.testing.assert_allclose(dyn.f[:-1], c[:-1], atol=2e-3)
    # the process noise (variance 1e-6 per dimension) is recovered when the fit is not regularised
    unregularised = fit_dynamics(X, U, prior=None, regularization=0.0)
    np.testing.assert_allclose(np.trace(unregularised.D[:-1], axis1=1, axis2=2), 3e-6, rtol=0.5)


def test_niw_estimate_matches_an_explicit_sum_and_its_limits():
    """Σ = [N Σ̂ + Φ + N m/(N+m) (μ̂ − μ0)(μ̂ − μ0)ᵀ] / (N + n0), checked term by term with plain loops."""
    rng = np.random.default_rng(1)
    N, D = 6, 3
    Y = rng.standard_normal((N, 1, D))
    Phi = 2.0 * np.eye(D)[None]
    prior = NIWPrior(np.ones((1, D)), Phi, m=1.5, n0=4.0)
    mean, cov = niw_map_covariance(Y, prior)
    mu_hat = sum(Y[i, 0] for i in range(N)) / N
    scatter = sum(np.outer(Y[i, 0] - mu_hat, Y[i, 0] - mu_hat) for i in range(N))
    shrink = N * 1.5 / (N + 1.5) * np.outer(mu_hat - 1.0, mu_hat - 1.0)
    np.testing.assert_allclose(mean[0], mu_hat, rtol=1e-12)
    np.testing.assert_allclose(cov[0], (scatter + Phi[0] + shrink) / (N + 4.0), rtol=1e-12)
    # no prior: the empirical covariance; an overwhelming prior: its own covariance Φ / n0
    np.testing.assert_allclose(niw_map_covariance(Y, None)[1][0], scatter / N, rtol=1e-12)
    strong = NIWPrior(np.ones((1, D)), 1e9 * Phi, m=1e9, n0=1e9)
    np.testing.assert_allclose(niw_map_covariance(Y, strong)[1][0], Phi[0], rtol=1e-6, atol=1e-7)


def test_gmm_prior_lets_few_samples_fit_what_needs_many():
    """With 3 samples of a 5-D regression, the prior from earlier trajectories makes the fit accurate."""
    rng = np.random.default_rng(2)
    X, U, A, _B, _ = linear_system_samples(rng, N=40, T=12, noise=1e-3)
    prior = GMMPrior(max_clusters=2, min_samples_per_cluster=20, max_samples=40, seed=0)
    prior.update(X[:37], U[:37])
    few_X, few_U = X[37:], U[37:]
    with_prior = fit_dynamics(few_X, few_U, prior.eval(few_X, few_U), x0_prior=prior.initial_state())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        without = fit_dynamics(few_X, few_U, None)
    err_with = np.abs(with_prior.F[:-1, :, :3] - A[:-1]).mean()
    err_without = np.abs(without.F[:-1, :, :3] - A[:-1]).mean()
    assert err_with < 0.5 * err_without


def test_prior_window_keeps_exactly_max_samples():
    rng = np.random.default_rng(3)
    prior = GMMPrior(max_samples=7, seed=0)
    for _ in range(3):
        X, U, *_ = linear_system_samples(rng, N=5, T=6)
        prior.update(X, U)
    assert len(prior.X) == 7  # the original kept max_samples − 1


def test_too_few_samples_warn_or_need_a_prior():
    rng = np.random.default_rng(4)
    X, U, *_ = linear_system_samples(rng, N=3, T=6)
    with pytest.warns(FitWarning, match="without a prior"):
        fit_dynamics(X, U, None)
    with pytest.raises(ValueError, match="at least 2"):
        fit_dynamics(X[:1], U[:1], None)


def random_lg_problem(rng, M=3, T=10, dX=3, dU=2):
    n = dX + dU
    from gps_agents.dynamics import LinearGaussianDynamics

    dyns = []
    for _ in range(M):
        F = np.concatenate([np.eye(dX) + 0.1 * rng.standard_normal((T, dX, dX)), 0.3 * rng.standard_normal((T, dX, dU))],
                           axis=2)
        F[-1] = 0
        dyns.append(LinearGaussianDynamics(F, 0.1 * rng.standard_normal((T, dX)), np.tile(1e-4 * np.eye(dX), (T, 1, 1)),
                                           rng.standard_normal(dX), 1e-4 * np.eye(dX)))
    A = rng.standard_normal((M, T, n, n))
    C = np.einsum("mtij,mtkj->mtik", A, A) / n + 0.3 * np.eye(n)
    c = 3 * rng.standard_normal((M, T, n))
    prev = LinearGaussianController.constant(T, dX, dU, 0.0, 1.0, (M,))
    return dyns, C, c, prev


def test_kl_step_hits_the_bound_within_ten_percent():
    rng = np.random.default_rng(5)
    dyns, C, c, prev = random_lg_problem(rng)
    eps = np.array([0.5, 2.0, 8.0])
    res = kl_constrained_step(prev, dyns, C, c, eps, eta0=np.ones(3))
    assert np.all(res.converged)
    assert np.all(np.abs(res.kl - eps) < 0.1 * eps)
    # the reported KL is the KL of the returned controllers
    for m in range(3):
        d = dyns[m]
        marg = forward_pass(res.controller[m], d.F, d.f, d.D, d.x0_mean, d.x0_cov)
        assert trajectory_kl(res.controller[m], prev[m], marg).sum() == pytest.approx(res.kl[m], rel=1e-10)
    # warm-starting from the solution converges in one pass
    again = kl_constrained_step(prev, dyns, C, c, eps, eta0=res.eta)
    assert np.all(again.passes == 1)


def test_kl_step_names_condition_and_iteration_when_no_pd_solution_exists():
    rng = np.random.default_rng(6)
    dyns, C, c, prev = random_lg_problem(rng)
    C[1, 4, 3:, 3:] = -1e30 * np.eye(2)  # hopelessly concave in u at one step of condition 1
    with pytest.raises(PDSearchError, match="Condition 1 at iteration 7"):
        kl_constrained_step(prev, dyns, C, c, np.ones(3), np.ones(3), max_eta=1e8, iteration=7)


def test_kl_step_can_keep_the_anchor_of_a_condition_without_pd_solution():
    rng = np.random.default_rng(6)
    dyns, C, c, prev = random_lg_problem(rng)
    plain = kl_constrained_step(prev, dyns, C, c, np.ones(3), np.ones(3), max_eta=1e8)
    C[1, 4, 3:, 3:] = -1e30 * np.eye(2)
    kept = kl_constrained_step(prev, dyns, C, c, np.ones(3), np.ones(3), max_eta=1e8, keep_if_no_pd=True)
    for name in ("K", "k", "cov"):  # condition 1 keeps its anchor: the step's limit as η grows without bound
        np.testing.assert_array_equal(getattr(kept.controller, name)[1], getattr(prev, name)[1])
    assert kept.kl[1] == 0.0 and not kept.converged[1] and kept.eta[1] == 1.0  # its warm start, for the next search
    np.testing.assert_array_equal(kept.kept, [False, True, False])
    assert kept.passes[1] > 10  # the passes it spent raising η towards max_eta are counted, not reported as 0
    for m in (0, 2):  # the other conditions take their step as before
        np.testing.assert_array_equal(kept.controller.K[m], plain.controller.K[m])
        assert kept.kl[m] == plain.kl[m] and kept.converged[m]


def test_assigning_selected_conditions_replaces_all_five_arrays_there_only():
    rng = np.random.default_rng(5)
    a = LinearGaussianController.constant(4, 3, 2, variance=1.0)
    a = LinearGaussianController(*(np.stack([x] * 3) for x in (a.K, a.k, a.cov, a.chol, a.precision)))
    b = a.copy()
    b.K += rng.standard_normal(b.K.shape)
    b.k += 1.0
    b.cov *= 4.0
    b.chol *= 2.0
    b.precision /= 4.0
    before = a.copy()
    mask = np.array([False, True, False])
    a[mask] = b[mask]
    for name in ("K", "k", "cov", "chol", "precision"):
        np.testing.assert_array_equal(getattr(a, name)[1], getattr(b, name)[1])
        np.testing.assert_array_equal(getattr(a, name)[[0, 2]], getattr(before, name)[[0, 2]])


def test_quadratic_expansion_is_exact_for_a_quadratic_cost():
    rng = np.random.default_rng(7)
    env = gym.make("gps/DoubleIntegrator-v0").unwrapped
    env.initial_state(0)
    X, U = rng.standard_normal((4, 100, 4)), rng.standard_normal((4, 100, 2))
    q = quadratic_expansion(env.cost(X, U), X, U)
    Y = np.concatenate([X, U], axis=2)
    model = q.cc + np.einsum("nti,ti->nt", Y, q.cv) + 0.5 * np.einsum("nti,tij,ntj->nt", Y, q.Cm, Y)
    np.testing.assert_allclose(model, env.cost_value(X, U), rtol=1e-10, atol=1e-10)


def test_lqr_flm_solves_the_double_integrator_from_few_samples():
    agent = LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=3, seed=0)
    agent.learn(5 * 4 * 3 * 100)
    samples = agent.last_samples
    assert np.all(samples.success == 1.0)
    assert samples.total_cost().mean() < 1.1 * 0.8903  # the ILQG optimum of this task is 0.8903


class GoesUnstable(gym.Wrapper):
    """Produces a NaN state in the middle of chosen episodes (counting the episodes that take steps)."""

    def __init__(self, env, bad_episodes):
        super().__init__(env)
        self.bad_episodes, self.episode = set(bad_episodes), -1

    def step(self, action):
        if self.env.unwrapped._t == 0:
            self.episode += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.episode in self.bad_episodes and self.env.unwrapped._t == 50:
            info["state"] = np.full_like(info["state"], np.nan)
            obs, reward = np.full_like(obs, np.nan), float("nan")
        return obs, reward, terminated, truncated, info


def test_an_unstable_sample_is_dropped_logged_and_drawn_again():
    env = GoesUnstable(gym.make("gps/DoubleIntegrator-v0"), bad_episodes={3})  # condition 1, second sample
    agent = LQRFLM(env=env, num_samples=2, seed=0)
    with pytest.warns(UserWarning, match="Dropped an unstable sample"):
        agent.learn(4 * 2 * 100)
    assert agent.dropped_samples == 1
    assert agent.num_timesteps == 4 * 2 * 100 + 100  # the re-drawn episode is a real one
    assert np.all(np.isfinite(agent.last_samples.X)) and np.all(np.isfinite(agent.last_samples.cost))


def test_a_single_sample_falls_back_on_the_prior_with_a_warning():
    agent = LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=1, seed=0)
    with pytest.warns(FitWarning, match="fall back on the prior"):
        agent.learn(2 * 4 * 100)
    assert np.all(np.isfinite(agent.controllers.K))


def no_pd_step_in_condition_1(agent, monkeypatch):
    """Make condition 1's quadratic cost model hopelessly concave in u at one step: no η gives it a PD step."""
    expand = agent._quadratic_cost

    def concave_in_condition_1(samples):
        cost = expand(samples)
        du = agent.task.action_dim
        cost.Cm[1, 40, -du:, -du:] = -1e30 * np.eye(du)
        return cost

    monkeypatch.setattr(agent, "_quadratic_cost", concave_in_condition_1)


SMALL_NET = {"num_samples": 2, "conditions": [0, 1], "policy_kwargs": {"net_arch": [32, 32], "iterations": 200}}


@pytest.mark.parametrize("agent_class, kwargs", [
    (LQRFLM, {}), (PILQR, {}), (PILQR, {"cons_per_step": False}),
    (GPS, {"method": "dual_gd", **SMALL_NET}), (GPS, {"method": "badmm", **SMALL_NET}),
    (MDGPS, {"local": "lqr_flm", **SMALL_NET}), (MDGPS, {"local": "pilqr", **SMALL_NET})])
def test_a_condition_without_pd_step_keeps_its_lqr_anchor_and_steps_again_after(agent_class, kwargs, monkeypatch):
    agent = agent_class(env=gym.make("gps/DoubleIntegrator-v0"), seed=0, **{"num_samples": 3, **kwargs})
    iteration = agent.task.num_conditions * agent.num_samples * agent.task.horizon
    agent.learn(iteration)
    no_pd_step_in_condition_1(agent, monkeypatch)
    before = agent.controllers.copy()
    with pytest.warns(RuntimeWarning, match=r"Iteration 1: no positive-definite LQR step .* condition\(s\) \[1\]"):
        agent.learn(iteration, reset_num_timesteps=False)
    assert agent.last_update_info["train/controllers_kept"] == 1.0
    if kwargs.get("local") == "lqr_flm":  # MDGPS's shared laplace rule will leave condition 1 out next iteration
        assert agent.prev_kept.tolist() == [False, True]
    # the kept condition's controller is its anchor; PILQR's PI2 half re-weights k and Σ but keeps the gains
    pilqr = agent_class is PILQR or kwargs.get("local") == "pilqr"
    for name in ("K",) if pilqr else ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(agent.controllers, name)[1], getattr(before, name)[1])
    assert not np.allclose(agent.controllers.k[0], before.k[0])  # the other conditions took their step
    monkeypatch.undo()  # the cost is sound again: the kept condition's next search starts from a usable η
    kept, mult = agent.controllers.copy(), agent.step_mult.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        agent.learn(iteration, reset_num_timesteps=False)
    assert agent.last_update_info["train/controllers_kept"] == 0.0
    assert not np.allclose(agent.controllers.K[1], kept.K[1])
    assert np.all(agent.eta < 1e15)
    # laplace step rules: a step not taken says nothing to the rule (MDGPS shares one multiplier over the conditions:
    # test_mdgps's shared-step-rule test covers it)
    if not pilqr and agent_class is not MDGPS:
        assert agent.step_mult[1] == mult[1]


def test_plain_regression_with_one_sample_is_a_clear_error():
    agent = LQRFLM(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=1, dynamics_prior=None, seed=0)
    with pytest.raises(ValueError, match="at least 2 samples"):
        agent.learn(4 * 100)


def test_threaded_update_equals_the_serial_loop(monkeypatch):
    """Conditions fitted and solved in threads give exactly what one thread gives (each touches its own state),
    and reusing the last update's Laplace estimate as this one's j_prev changes nothing."""
    import gps_agents.algorithms.lqr_flm as lqr_flm_module
    import gps_agents.local.kl_step as kl_step_module
    import gps_agents.parallel as parallel

    def train():
        agent = LQRFLM(env=gym.make("gps/Insertion2D-v0"), num_samples=3, seed=3)
        agent.learn(4 * 4 * 3 * 100)  # four iterations: the last two reuse the cached estimate
        return agent

    threaded = train()
    assert len(set(threaded.step_mult)) == 4  # the step rule acted per condition (a shared value would hide a mix-up)
    assert parallel.condition_map(lambda i: i * i, 4) == [0, 1, 4, 9]

    def serial(fn, count):
        return [fn(i) for i in range(count)]

    monkeypatch.setattr(lqr_flm_module, "condition_map", serial)
    monkeypatch.setattr(kl_step_module, "condition_map", serial)
    monkeypatch.setattr(LQRFLM, "_adjust_step", _adjust_step_without_cache)
    reference = train()
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(threaded.controllers, name), getattr(reference.controllers, name))
    np.testing.assert_array_equal(threaded.step_mult, reference.step_mult)
    np.testing.assert_array_equal(threaded.eta, reference.eta)


_cached_adjust_step = LQRFLM._adjust_step


def _adjust_step_without_cache(self, dynamics, cost):
    self._laplace_cache = None  # every j_prev computed afresh
    return _cached_adjust_step(self, dynamics, cost)


def test_condition_map_raises_the_first_error():
    from gps_agents.parallel import condition_map

    def work(i):
        if i >= 2:
            raise ValueError(f"condition {i} failed")
        return i

    with pytest.raises(ValueError, match="condition 2 failed"):
        condition_map(work, 4)
