"""GPS (Levine & Abbeel 2014) and BADMM: the λ-weighted controller step, the dual updates, the weighted S-step,
save/load and resume, and learning on a small task."""

import pathlib

import gymnasium as gym
import numpy as np
import pytest
import yaml
from helpers_random import random_controller, random_spd
from resume_helpers import reference_and_resumed
from test_mdgps import FAST_POLICY, linear_problem

import envs  # noqa: F401
from gps_agents import GPS, LQRFLM
from gps_agents.local.kl_step import kl_constrained_step, stack_dynamics
from gps_agents.local.policy_dual import (
    MIN_WEIGHT,
    badmm_target_offset,
    fold_mean_duals,
    increment_duals,
    mean_dual_step,
    update_policy_weight,
)
from gps_agents.lqr import backward_pass, forward_pass, policy_log_quadratic, policy_weighted_surrogate, trajectory_kl
from gps_agents.policy_net import closed_form_variance

SMALL = {"num_samples": 2, "conditions": [0, 1], "policy_kwargs": FAST_POLICY}


def di_env():
    return gym.make("gps/DoubleIntegrator-v0")


# ---------------------------------------------------------------------------------------------- the controller step
def test_weighted_surrogate_matches_the_originals_per_step_recursion():
    """One common divisor and a per-step precision factor give what the original computed with (C + η TKL + ν_t PKL)
    / (η + ν_t) per step and the factor (η + ν_{t+1}) / (η + ν_t) on the next step's value."""
    rng = np.random.default_rng(0)
    _, sampler, anchor, dynamics, cost = linear_problem(rng, M=1)
    F, f = dynamics[0].F, dynamics[0].f
    T, dX = F.shape[0], F.shape[1]
    eta, nu = 0.7, rng.uniform(0.0, 5.0, T)
    M, v = policy_log_quadratic(sampler[0])[:2]
    Mp, vp = policy_log_quadratic(anchor[0])[:2]
    C_tilde, c_tilde, factor = policy_weighted_surrogate(cost.Cm[0], cost.cv[0], M, v, eta, Mp, vp, nu)
    ours = backward_pass(F, f, C_tilde, c_tilde)
    Vxx, Vx = np.zeros((dX, dX)), np.zeros(dX)
    for t in reversed(range(T)):
        Q = (cost.Cm[0, t] + eta * M[t] + nu[t] * Mp[t]) / (eta + nu[t])
        q = (cost.cv[0, t] + eta * v[t] + nu[t] * vp[t]) / (eta + nu[t])
        if t < T - 1:
            mult = (eta + nu[t + 1]) / (eta + nu[t])
            Q = Q + mult * F[t].T @ Vxx @ F[t]
            q = q + mult * F[t].T @ (Vx + Vxx @ f[t])
        Quu, Qux = Q[dX:, dX:], Q[dX:, :dX]
        K, k = -np.linalg.solve(Quu, Qux), -np.linalg.solve(Quu, q[dX:])
        np.testing.assert_allclose(ours.K[t], K, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.k[t], k, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.Quu[t] * factor[t], Quu, rtol=1e-9)  # the controller's precision
        Vxx, Vx = Q[:dX, :dX] + Q[:dX, dX:] @ K, q[:dX] + Q[:dX, dX:] @ k


def test_zero_policy_weight_gives_exactly_the_lqr_flm_step():
    rng = np.random.default_rng(1)
    _, sampler, anchor, dynamics, cost = linear_problem(rng)
    epsilon, eta0 = np.array([0.5, 2.0]), np.array([1.0, 0.3])
    plain = kl_constrained_step(sampler, dynamics, cost.Cm, cost.cv, epsilon, eta0)
    weighted = kl_constrained_step(sampler, dynamics, cost.Cm, cost.cv, epsilon, eta0, policy=anchor,
                                   policy_weight=np.zeros((2, sampler.T)))
    for name in ("K", "k", "cov", "precision"):
        np.testing.assert_array_equal(getattr(weighted.controller, name), getattr(plain.controller, name))
    np.testing.assert_array_equal(weighted.eta, plain.eta)
    np.testing.assert_array_equal(weighted.kl, plain.kl)


def test_policy_weight_pulls_the_step_towards_the_policy_within_the_bound():
    rng = np.random.default_rng(2)
    _, sampler, anchor, dynamics, cost = linear_problem(rng)
    F, f, D, x0m, x0c = stack_dynamics(dynamics)
    epsilon = np.full(2, 3.0)
    to_policy = []
    for weight in (0.0, 0.1, 1.0, 10.0):
        step = kl_constrained_step(sampler, dynamics, cost.Cm, cost.cv, epsilon, np.ones(2), tol=0.01, policy=anchor,
                                   policy_weight=np.full((2, sampler.T), weight))
        marginals = forward_pass(step.controller, F, f, D, x0m, x0c)
        kl_prev = trajectory_kl(step.controller, sampler, marginals).sum(-1)
        assert np.all(kl_prev < 1.01 * epsilon + 1e-9)  # the bound to the previous controller holds
        to_policy.append(trajectory_kl(step.controller, anchor, marginals).sum(-1))
    assert np.all(np.diff(to_policy, axis=0) < 0)  # a larger weight, a step closer to π̄


def test_policy_and_weight_go_together():
    rng = np.random.default_rng(3)
    _, sampler, anchor, dynamics, cost = linear_problem(rng)
    with pytest.raises(ValueError, match="together"):
        kl_constrained_step(sampler, dynamics, cost.Cm, cost.cv, np.ones(2), np.ones(2), policy=anchor)


# ---------------------------------------------------------------------------------------------- the duals
def test_increment_adds_alpha_kl_where_positive_and_nothing_where_zero():
    dual = np.array([[0.5, 0.01, 2.0, 1.0]])
    kl = np.array([[0.3, 0.0, 4.0, -1e-17]])  # the last: rounding below zero
    new = increment_duals(dual, kl, 0.25)
    np.testing.assert_array_equal(new, [[0.5 + 0.25 * 0.3, 0.01, 2.0 + 1.0, 1.0]])


@pytest.mark.parametrize("rule", ["kl", "fixed", "ratio", "spread"])
def test_policy_weight_rules(rule):
    nu = np.ones((1, 8))
    kl = np.array([[0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 8.0]])
    prev = np.array([[1.0, 2.0, 4.0, 2.2, 2.0, 2.0, 2.0, 1.0]])
    new = update_policy_weight(nu, kl, prev, rule, 10.0)
    expected = {"kl": nu + 10.0 * kl, "fixed": nu + 10.0,
                "ratio": [[0.5, 2.0, 0.5, 1.0, 2.0, 2.0, 2.0, 2.0]],  # KL/prev: 0, 1, 0.5, 0.91, 1, 1, 1, 8
                "spread": [[0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0]]}[rule]  # mean 2.5, std 2.18: < 0.32, ≥ 3.59
    np.testing.assert_allclose(new, np.maximum(expected, MIN_WEIGHT))
    if rule in ("ratio", "spread"):  # the multiplicative rules wait for a previous KL
        np.testing.assert_array_equal(update_policy_weight(nu, kl, None, rule, 10.0), nu)
    assert np.all(update_policy_weight(np.full((1, 8), 1e-9), kl, prev, rule, 10.0) >= MIN_WEIGHT)


def test_badmm_targets_minimise_the_policys_lagrangian_and_the_cost_carries_the_opposite_term():
    rng = np.random.default_rng(5)
    M, N, T, dX, dU = 2, 3, 4, 3, 2
    controller = random_controller(rng, T, dX, dU)
    controller = type(controller)(*(np.stack([a, a]) for a in (controller.K, controller.k, controller.cov,
                                                                 controller.chol, controller.precision)))
    X = rng.standard_normal((M, N, T, dX))
    nu = rng.uniform(0.1, 3.0, (M, T))
    lam_k, lam_K = rng.standard_normal((M, T, dU)), rng.standard_normal((M, T, dU, dX))
    target = (np.einsum("mtij,mntj->mnti", controller.K, X) + controller.k[:, None]
              + badmm_target_offset(controller, X, nu, lam_k, lam_K))
    # the gradient of ν KL(π ‖ p) + (λ_K x + λ_k)ᵀ μ_π in the network's mean vanishes at the target
    mean_p = np.einsum("mtij,mntj->mnti", controller.K, X) + controller.k[:, None]
    grad = (nu[:, None, :, None] * np.einsum("mtij,mntj->mnti", controller.precision, target - mean_p)
            + np.einsum("mtij,mntj->mnti", lam_K, X) + lam_k[:, None])
    np.testing.assert_allclose(grad, 0.0, atol=1e-12)
    # the controllers' cost gains −(λ_K x + λ_k)ᵀ u
    n = dX + dU
    C, c = random_spd(rng, M, T, n), rng.standard_normal((M, T, n))
    C2, c2 = fold_mean_duals(C, c, lam_k, lam_K)
    y = rng.standard_normal((M, T, n))
    x, u = y[..., :dX], y[..., dX:]

    def value(C, c):
        return 0.5 * np.einsum("mti,mtij,mtj->mt", y, C, y) + np.einsum("mti,mti->mt", c, y)

    lagrange = np.einsum("mti,mtij,mtj->mt", u, lam_K, x) + np.einsum("mti,mti->mt", lam_k, u)
    np.testing.assert_allclose(value(C2, c2) - value(C, c), -lagrange, atol=1e-12)


def test_mean_dual_step_ascends_on_the_gap_between_network_and_controller():
    rng = np.random.default_rng(6)
    M, N, T, dX, dU = 1, 5, 3, 2, 2
    base = random_controller(rng, T, dX, dU)
    controller = type(base)(*(a[None] for a in (base.K, base.k, base.cov, base.chol, base.precision)))
    X = rng.standard_normal((M, N, T, dX))
    gap = rng.standard_normal((M, T, dU))
    policy_mean = np.einsum("mtij,mntj->mnti", controller.K, X) + controller.k[:, None] + gap[:, None]
    nu = np.full((M, T), 2.0)
    pol_K = controller.K + 1.0
    lam_k, lam_K = mean_dual_step(np.zeros((M, T, dU)), np.zeros((M, T, dU, dX)), controller, policy_mean, pol_K,
                                  X, nu, 0.1, 0.5)
    np.testing.assert_allclose(lam_k, 0.1 * 2.0 * np.einsum("mtij,mtj->mti", controller.precision, gap))
    np.testing.assert_allclose(lam_K, 0.5 * 2.0 * controller.precision @ np.ones((M, T, dU, dX)))


def test_weighted_closed_form_variance_minimises_the_weighted_kl():
    rng = np.random.default_rng(7)
    B, dU = 30, 2
    precision = random_spd(rng, B, dU)
    weights = rng.uniform(0.0, 2.0, B)
    var = closed_form_variance(precision, weights)

    def cov_terms(v):  # the weighted KL's terms in Σπ = diag(v)
        return np.sum(weights * (np.einsum("bjj,j->b", precision, v) - np.log(v).sum()))

    for j in range(dU):
        for factor in (0.95, 1.05):
            other = var.copy()
            other[j] *= factor
            assert cov_terms(other) > cov_terms(var)


# ---------------------------------------------------------------------------------------------- the agent
def test_dual_gd_raises_lambda_by_exactly_alpha_times_the_measured_kl():
    agent = GPS(env=di_env(), seed=0, dual_rate=0.3, **SMALL)
    steps = 2 * 2 * 100
    agent.learn(steps)
    before, sampler = agent.policy_dual.copy(), agent.controllers
    agent.learn(steps, reset_num_timesteps=False)
    # the KL of the constraint, KL(π_θ ‖ p) on the states that p drew, recomputed from the network after the S-step
    kl = agent.policy_kl(agent.last_samples, sampler)
    np.testing.assert_array_equal(agent.dual_kl, kl)
    assert np.all(kl > 0)
    np.testing.assert_array_equal(agent.policy_dual, before + 0.3 * kl)
    assert agent.last_update_info["train/dual_kl"] == pytest.approx(kl.sum(-1).mean())


def test_without_duals_the_first_iteration_is_lqr_flm():
    gps = GPS(env=di_env(), seed=3, init_dual=0.0, dual_rate=0.0, **SMALL)
    lqr = LQRFLM(env=di_env(), seed=3, num_samples=2, conditions=[0, 1])
    for agent in (gps, lqr):
        agent.learn(2 * 2 * 100)
    np.testing.assert_array_equal(gps.last_samples.U, lqr.last_samples.U)
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(gps.controllers, name), getattr(lqr.controllers, name))


@pytest.mark.parametrize("method", ["dual_gd", "badmm"])
def test_policy_kl_to_the_local_controllers_falls_over_iterations(method):
    agent = GPS(env=di_env(), method=method, num_samples=3, seed=0, policy_kwargs={"iterations": 200})
    kl, cost = [], []
    for _ in range(8):
        agent.learn(4 * 3 * 100, reset_num_timesteps=False)
        kl.append(agent.last_update_info["train/policy_kl"])
        cost.append(agent.last_samples.total_cost().mean())
    assert np.mean(kl[-3:]) < 0.3 * np.mean(kl[:3])
    assert cost[-1] < 0.2 * cost[0]


@pytest.mark.parametrize("method", ["dual_gd", "badmm"])
def test_save_load_keeps_the_duals_and_the_predictions(method, tmp_path):
    agent = GPS(env=di_env(), method=method, seed=1, **SMALL)
    agent.learn(2 * 2 * 2 * 100)
    assert np.any(agent.policy_dual != agent.hyper["init_dual"])  # the duals moved (BADMM's spread rule both ways)
    if method == "badmm":
        assert np.any(agent.lambda_k != 0)
    agent.save(tmp_path / "gps")
    loaded = GPS.load(tmp_path / "gps")
    for name in ("policy_dual", "lambda_k", "lambda_K", "eta", "step_mult"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(agent, name), err_msg=name)
    assert loaded.hyper == agent.hyper
    obs = np.random.default_rng(0).standard_normal((7, 4))
    np.testing.assert_array_equal(agent.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_s_step_history_fits_earlier_states_with_the_samplers_actions_and_their_steps_duals():
    """dual_gd with ``s_step_history=2``: the second iteration's S-step fits the first iteration's states too, stacked
    before its own, each with the sampling controllers' mean action and the λ_{i,t} of its condition and step; with
    the default only its own, weighted alike."""
    def second_fit(history):
        agent = GPS(env=di_env(), seed=2, s_step_history=history, **SMALL)
        calls, fit = [], agent.policy.fit

        def recording_fit(obs, target, precision, rng, weights=None):
            calls.append((obs.copy(), target.copy(), None if weights is None else np.array(weights)))
            return fit(obs, target, precision, rng, weights)

        agent.policy.fit = recording_fit
        agent.learn(2 * 2 * 100)
        first_states = agent.last_samples.X.copy()
        sampler, duals = agent.controllers, agent.policy_dual.copy()  # what the next S-step fits to and weighs by
        agent.learn(2 * 2 * 100, reset_num_timesteps=False)
        return calls[-1], first_states, agent.last_samples.X, sampler, duals

    (obs, target, weights), old_X, new_X, sampler, duals = second_fit(2)
    assert obs.shape[:3] == (2, 4, 100)  # 2 conditions, 2 + 2 samples, T
    X = np.concatenate([old_X, new_X], axis=1)
    np.testing.assert_allclose(target, np.einsum("mtij,mntj->mnti", sampler.K, X) + sampler.k[:, None], atol=1e-12)
    np.testing.assert_array_equal(weights, np.broadcast_to(duals[:, None], (2, 4, 100)))
    (obs, _, weights), *_ = second_fit(1)
    assert obs.shape[:3] == (2, 2, 100) and weights.shape == (2, 2, 100)


@pytest.mark.parametrize("method, history", [("dual_gd", 1), ("badmm", 1), ("dual_gd", 3)])
def test_checkpoint_resumes_exactly(method, history, tmp_path):
    kwargs = {"method": method, "num_samples": 3, "seed": 5, "prior_max_samples": 6, "policy_kwargs": FAST_POLICY,
              "conditions": [0, 1], "s_step_history": history}
    reference, resumed = reference_and_resumed(GPS, di_env, kwargs, 2 * 3 * 100, tmp_path)
    np.testing.assert_array_equal(resumed.controllers.K, reference.controllers.K)
    for name in ("policy_dual", "lambda_k", "step_mult", "eta"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(reference, name), err_msg=name)
    for (name, a), b in zip(reference.policy.state_dict().items(), resumed.policy.state_dict().values(), strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy(), err_msg=name)


def test_bad_arguments_are_refused_clearly():
    env = di_env()
    with pytest.raises(ValueError, match="method"):
        GPS(env=env, method="admm")
    with pytest.raises(ValueError, match="weight_rule"):
        GPS(env=env, method="dual_gd", weight_rule="spread")
    with pytest.raises(ValueError, match="positive"):
        GPS(env=env, method="badmm", init_dual=0.0)
    with pytest.raises(ValueError, match="step_rule"):
        GPS(env=env, step_rule="mc")
    for bad in ({"method": "badmm"}, {"inner_iterations": 2}):
        with pytest.raises(ValueError, match="s_step_history=2 needs method='dual_gd' with inner_iterations=1"):
            GPS(env=env, s_step_history=2, **bad)
    with pytest.raises(ValueError, match="s_step_history must be a whole number"):
        GPS(env=env, s_step_history=0)


def test_every_hyperparameter_entry_builds_the_agent_with_both_methods():
    path = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "hyperparams" / "gps.yml"
    entries = yaml.safe_load(path.read_text())
    for env_id, entry in entries.items():
        if env_id == "default":
            continue
        kwargs = {k: v for k, v in entry.items() if k not in ("n_timesteps", "env_kwargs")}
        for method in ("dual_gd", "badmm"):
            override = {"method": method}
            agent = GPS(env=gym.make(env_id, **entry.get("env_kwargs", {})), **{**kwargs, **override})
            assert agent.policy.observation_space == agent.observation_space
