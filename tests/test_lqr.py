"""The linear-Gaussian core against independent solutions: KKT, DARE, Monte Carlo, brute force."""

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from helpers_random import random_controller, random_spd

from gps_agents.box_qp import box_qp
from gps_agents.lqr import (
    anchor_surrogate,
    backward_pass,
    controller_from_backward,
    expected_cost,
    forward_pass,
    trajectory_kl,
)


def random_problem(rng, T=8, dX=3, dU=2, noise=0.0):
    n = dX + dU
    F = np.concatenate([np.eye(dX) + 0.2 * rng.standard_normal((T, dX, dX)), 0.5 * rng.standard_normal((T, dX, dU))],
                       axis=2)
    f = 0.1 * rng.standard_normal((T, dX))
    C = np.stack([random_spd(rng, n, jitter=0.5) for _ in range(T)])
    c = rng.standard_normal((T, n))
    D = np.stack([noise * random_spd(rng, dX, jitter=0.5) for _ in range(T)])
    return F, f, C, c, D


def kkt_solution(F, f, C, c, x0):
    """Solve the same finite-horizon QP as one equality-constrained KKT system."""
    T, dX, n = F.shape
    dU = n - dX
    # variables z = [u_0, (x_1, u_1), ..., (x_{T-1}, u_{T-1})]; y_0 = [x0; u_0]
    nz = dU + (T - 1) * n
    Hz = np.zeros((nz, nz))
    gz = np.zeros(nz)
    # t = 0: only u_0 is free
    Hz[:dU, :dU] = C[0][dX:, dX:]
    gz[:dU] = c[0][dX:] + C[0][dX:, :dX] @ x0
    for t in range(1, T):
        s = dU + (t - 1) * n
        Hz[s:s + n, s:s + n] = C[t]
        gz[s:s + n] = c[t]
    A = np.zeros(((T - 1) * dX, nz))
    b = np.zeros((T - 1) * dX)
    for t in range(T - 1):
        r = slice(t * dX, (t + 1) * dX)
        # x_{t+1} - F_x x_t - F_u u_t = f_t
        s_next = dU + t * n
        A[r, s_next:s_next + dX] = np.eye(dX)
        if t == 0:
            A[r, :dU] = -F[0][:, dX:]
            b[r] = f[0] + F[0][:, :dX] @ x0
        else:
            s = dU + (t - 1) * n
            A[r, s:s + n] = -F[t]
            b[r] = f[t]
    kkt = np.block([[Hz, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    sol = np.linalg.solve(kkt, np.concatenate([-gz, b]))[:nz]
    U = [sol[:dU]] + [sol[dU + (t - 1) * n + dX: dU + t * n] for t in range(1, T)]
    return np.array(U)


def rollout_mean(controller, F, f, x0):
    T = controller.T
    x = x0.copy()
    U = []
    for t in range(T):
        u = controller.mean_action(t, x)
        U.append(u)
        x = F[t] @ np.concatenate([x, u]) + f[t]
    return np.array(U)


def test_finite_horizon_lqr_equals_kkt_solution():
    rng = np.random.default_rng(0)
    F, f, C, c, _ = random_problem(rng, T=10, dX=4, dU=2)
    x0 = rng.standard_normal(4)
    result = backward_pass(F, f, C, c)
    assert result.ok
    U_lqr = rollout_mean(controller_from_backward(result), F, f, x0)
    np.testing.assert_allclose(U_lqr, kkt_solution(F, f, C, c, x0), rtol=1e-9, atol=1e-10)


def test_long_horizon_gains_match_discrete_are():
    rng = np.random.default_rng(1)
    dX, dU, T = 4, 2, 400
    A = np.eye(dX) + 0.1 * rng.standard_normal((dX, dX))
    Bm = rng.standard_normal((dX, dU))
    Q, R = random_spd(rng, dX, jitter=0.5), random_spd(rng, dU, jitter=0.5)
    C = np.tile(scipy.linalg.block_diag(Q, R), (T, 1, 1))
    F = np.tile(np.hstack([A, Bm]), (T, 1, 1))
    result = backward_pass(F, np.zeros((T, dX)), C, np.zeros((T, dX + dU)))
    P = scipy.linalg.solve_discrete_are(A, Bm, Q, R)
    K_inf = -np.linalg.solve(R + Bm.T @ P @ Bm, Bm.T @ P @ A)
    np.testing.assert_allclose(result.K[0], K_inf, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(result.Vxx[0], P, rtol=1e-8)


def sample_trajectories(controller, F, f, D, x0_mean, x0_cov, N, rng):
    T, dU, dX = controller.K.shape
    X = np.zeros((N, T, dX))
    U = np.zeros((N, T, dU))
    x = rng.multivariate_normal(x0_mean, x0_cov, size=N)
    for t in range(T):
        u = controller.act(t, x, rng.standard_normal((N, dU)))
        X[:, t], U[:, t] = x, u
        if t < T - 1:
            x = np.concatenate([x, u], 1) @ F[t].T + f[t] + rng.multivariate_normal(np.zeros(dX), D[t], size=N)
    return X, U


N_MC = 100_000


def test_forward_marginals_match_monte_carlo():
    """Tolerance: 5 standard errors of each Monte Carlo moment (1e5 samples)."""
    rng = np.random.default_rng(2)
    T, dX, dU = 6, 3, 2
    F, f, _, _, D = random_problem(rng, T, dX, dU, noise=0.05)
    ctrl = random_controller(rng, T, dX, dU, scale=0.3, jitter=0.5)
    x0_mean, x0_cov = rng.standard_normal(dX), random_spd(rng, dX, scale=0.1, jitter=0.5)
    marg = forward_pass(ctrl, F, f, D, x0_mean, x0_cov)
    X, U = sample_trajectories(ctrl, F, f, D, x0_mean, x0_cov, N_MC, rng)
    Y = np.concatenate([X, U], axis=2)
    mean_mc = Y.mean(0)
    se_mean = Y.std(0) / np.sqrt(N_MC)
    assert np.all(np.abs(marg.mean - mean_mc) < 5 * se_mean)
    centred = Y - mean_mc
    outer = np.einsum("nti,ntj->ntij", centred, centred)
    cov_mc = outer.mean(0)
    se_cov = outer.std(0) / np.sqrt(N_MC)
    assert np.all(np.abs(marg.cov - cov_mc) < 5 * se_cov + 1e-12)


def test_trajectory_kl_matches_monte_carlo_and_is_zero_on_itself():
    """Tolerance: 5 standard errors of the Monte Carlo mean of log p_new(τ) − log p_old(τ)."""
    rng = np.random.default_rng(3)
    T, dX, dU = 6, 3, 2
    F, f, _, _, D = random_problem(rng, T, dX, dU, noise=0.05)
    new, old = (random_controller(rng, T, dX, dU, scale=0.3, jitter=0.5) for _ in range(2))
    x0_mean, x0_cov = rng.standard_normal(dX), random_spd(rng, dX, scale=0.1, jitter=0.5)
    marg = forward_pass(new, F, f, D, x0_mean, x0_cov)
    kl = trajectory_kl(new, old, marg).sum()
    X, U = sample_trajectories(new, F, f, D, x0_mean, x0_cov, N_MC, rng)
    log_ratio = (new.log_prob(X, U) - old.log_prob(X, U)).sum(1)
    assert kl > 0.1
    assert abs(kl - log_ratio.mean()) < 5 * log_ratio.std() / np.sqrt(N_MC)
    assert trajectory_kl(new, new, marg).sum() == pytest.approx(0.0, abs=1e-12)


def test_expected_cost_matches_monte_carlo():
    rng = np.random.default_rng(4)
    T, dX, dU = 5, 3, 2
    F, f, C, c, D = random_problem(rng, T, dX, dU, noise=0.05)
    ctrl = random_controller(rng, T, dX, dU, scale=0.3, jitter=0.5)
    x0_mean, x0_cov = rng.standard_normal(dX), random_spd(rng, dX, scale=0.1, jitter=0.5)
    J = expected_cost(forward_pass(ctrl, F, f, D, x0_mean, x0_cov), C, c, 1.5)
    X, U = sample_trajectories(ctrl, F, f, D, x0_mean, x0_cov, N_MC, rng)
    Y = np.concatenate([X, U], axis=2)
    l = 0.5 * np.einsum("nti,tij,ntj->nt", Y, C, Y) + np.einsum("nti,ti->nt", Y, c) + 1.5
    assert np.all(np.abs(J - l.mean(0)) < 5 * l.std(0) / np.sqrt(N_MC))


def test_anchor_form_with_huge_eta_returns_the_anchor():
    rng = np.random.default_rng(5)
    T, dX, dU = 7, 3, 2
    F, f, C, c, _ = random_problem(rng, T, dX, dU)
    anchor = random_controller(rng, T, dX, dU, scale=0.3, jitter=0.5)
    Ct, ct = anchor_surrogate(C, c, anchor, eta=1e9)
    new = controller_from_backward(backward_pass(F, f, Ct, ct))
    np.testing.assert_allclose(new.K, anchor.K, atol=1e-6)
    np.testing.assert_allclose(new.k, anchor.k, atol=1e-6)
    np.testing.assert_allclose(new.cov, anchor.cov, atol=1e-6)
    # ... while eta -> 0 recovers the plain LQR solution of the cost.
    Ct0, ct0 = anchor_surrogate(C, c, anchor, eta=1e-12)
    np.testing.assert_allclose(backward_pass(F, f, Ct0, ct0).K, backward_pass(F, f, C, c).K, atol=1e-8)


def test_batched_pass_equals_individual_passes():
    rng = np.random.default_rng(6)
    problems = [random_problem(rng, 9, 4, 2) for _ in range(5)]
    stacked = [np.stack(p) for p in zip(*problems, strict=True)]
    batch = backward_pass(stacked[0], stacked[1], stacked[2], stacked[3], reg=np.linspace(0, 1, 5))
    for i, (F, f, C, c, _) in enumerate(problems):
        single = backward_pass(F, f, C, c, reg=np.linspace(0, 1, 5)[i])
        np.testing.assert_allclose(batch.K[i], single.K, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(batch.Vxx[i], single.Vxx, rtol=1e-12, atol=1e-14)


def test_non_positive_definite_quu_is_reported_with_its_step():
    rng = np.random.default_rng(7)
    F, f, C, c, _ = random_problem(rng, 6, 3, 2)
    C[4, 3:, 3:] = -np.eye(2)  # concave in u at t = 4 (no future value at t = 5 can fix it here)
    C[5, 3:, 3:] = np.eye(2)
    assert backward_pass(F, f, C, c).failed_step == 4
    assert backward_pass(F, f, C, c, reg=0.0).ok is False
    assert backward_pass(F, f, C, c, reg=50.0).ok


def test_box_qp_matches_a_bounded_reference_solver():
    rng = np.random.default_rng(8)
    for _ in range(20):
        n = rng.integers(1, 6)
        H = random_spd(rng, n, jitter=0.5)
        g = 3 * rng.standard_normal(n)
        lo, hi = -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)
        x, free = np.zeros(n), np.empty(n, dtype=bool)
        assert box_qp(H, g, lo, hi, x, free, np.empty((n, 3 * n + 4)))
        ref = scipy.optimize.minimize(
            lambda z, H=H, g=g: 0.5 * z @ H @ z + g @ z, np.zeros(n), jac=lambda z, H=H, g=g: H @ z + g,
            bounds=list(zip(lo, hi, strict=True)), method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12},
        )
        np.testing.assert_allclose(x, ref.x, atol=1e-6)
        strictly_inside = (x > lo + 1e-9) & (x < hi - 1e-9)
        assert np.all(free[strictly_inside])


def test_box_limits_hold_and_clamped_gains_vanish():
    rng = np.random.default_rng(9)
    F, f, C, c, _ = random_problem(rng, 8, 3, 2)
    c[:, 3:] += 20.0  # push u hard against its lower bound
    lower, upper = -0.5 * np.ones((8, 2)), 0.5 * np.ones((8, 2))
    res = backward_pass(F, f, C, c, u_lower=lower, u_upper=upper)
    assert res.ok
    assert np.all(res.k >= lower - 1e-12) and np.all(res.k <= upper + 1e-12)
    at_bound = np.isclose(res.k, lower)
    assert at_bound.any()
    assert np.all(res.K[at_bound] == 0.0)


def test_dynamics_hessian_term_enters_q():
    """With V_T = 0 only the second-to-last step sees Vx' · H; compare that step with numpy."""
    rng = np.random.default_rng(10)
    T, dX, dU = 2, 3, 1
    F, f, C, c, _ = random_problem(rng, T, dX, dU)
    n = dX + dU
    H = np.zeros((T, dX, n, n))
    H[0] = np.stack([0.3 * random_spd(rng, n, jitter=0.5) for _ in range(dX)])
    res = backward_pass(F, f, C, c, dynamics_hessians=H)
    Vx1, Vxx1 = res.Vx[1], res.Vxx[1]
    Qyy = C[0] + F[0].T @ Vxx1 @ F[0] + np.einsum("i,ijk->jk", Vx1, H[0])
    Qy = c[0] + F[0].T @ (Vx1 + Vxx1 @ f[0])
    k_ref = -np.linalg.solve(Qyy[dX:, dX:], Qy[dX:])
    np.testing.assert_allclose(res.k[0], k_ref, rtol=1e-10)
