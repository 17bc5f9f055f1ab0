"""The compiled dynamics fit and the batched GMM prior against plain per-step reference implementations.

The references below follow reference/gps_codebase.md §2.4–2.5 literally, one time step at a time: the NIW MAP
covariance, conditioning by an LU solve, and the mixture collapse from the components' covariances (not the
precision factors the fast path whitens with). Tolerances are round-off tolerances of double precision.
"""

import numpy as np
import pytest

from gps_agents.dynamics import FitWarning, GMMPrior, NIWPrior, fit_dynamics


def reference_fit(X, U, prior, reg, conditioning=None):
    """Per-step NIW MAP regression, written out; ``conditioning`` (a list) receives each step's condition
    number of the regularised xu-xu block, which bounds how far two stable solvers may differ."""
    N, T, dX = X.shape
    n = dX + U.shape[2]
    F, f, D = np.zeros((T, dX, n)), np.zeros((T, dX)), np.zeros((T, dX, dX))
    for t in range(T - 1):
        Y = np.concatenate([X[:, t], U[:, t], X[:, t + 1]], axis=1)
        mu = Y.mean(axis=0)
        scatter = (Y - mu).T @ (Y - mu)
        if prior is None:
            sigma = scatter / N
        else:
            d = mu - prior.mu0[t]
            sigma = (scatter + prior.Phi[t] + N * prior.m / (N + prior.m) * np.outer(d, d)) / (N + prior.n0)
            sigma = 0.5 * (sigma + sigma.T)
        A = sigma[:n, :n] + reg * np.eye(n)
        if conditioning is not None:
            conditioning.append(np.linalg.cond(A))
        F[t] = np.linalg.solve(A, sigma[:n, n:]).T
        f[t] = mu[n:] - F[t] @ mu[:n]
        D[t] = sigma[n:, n:] - F[t] @ A @ F[t].T
        D[t] = 0.5 * (D[t] + D[t].T)
    return F, f, D


def reference_prior(prior, X, U):
    """Mixture collapse per step from the components' covariances: w_k ∝ Σ_i π_k N(y_i | μ_k, Σ_k)."""
    g = prior.gmm
    Y = prior.tuples(X, U)  # (N, T-1, D)
    N, Tm1, D = Y.shape
    mu0, Phi, weights = np.zeros((Tm1, D)), np.zeros((Tm1, D, D)), np.zeros((Tm1, len(g.weights_)))
    for t in range(Tm1):
        log_p = np.zeros((N, len(g.weights_)))
        for k, (pi, mu, cov) in enumerate(zip(g.weights_, g.means_, g.covariances_, strict=True)):
            r = Y[:, t] - mu
            maha = np.einsum("id,id->i", r, np.linalg.solve(cov, r.T).T)
            log_p[:, k] = np.log(pi) - 0.5 * (maha + np.linalg.slogdet(cov)[1] + D * np.log(2 * np.pi))
        log_w = np.logaddexp.reduce(log_p, axis=0)
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        weights[t] = w
        mu0[t] = w @ g.means_
        Phi[t] = sum(wk * (cov + np.outer(mu - mu0[t], mu - mu0[t]))
                     for wk, mu, cov in zip(w, g.means_, g.covariances_, strict=True))
    n0 = (prior.n_points - 2 - D) / prior.n_points * prior.strength
    return NIWPrior(mu0, prior.strength * Phi, prior.strength, max(n0, 1e-8)), weights


def clustered_trajectories(rng, N, T, dX, dU, centres):
    """States and actions scattered around a few shared centres, so that mixture responsibilities overlap."""
    pick = rng.integers(len(centres), size=(N, T))
    Z = centres[pick] + 0.7 * rng.standard_normal((N, T, dX + dU))
    return Z[..., :dX], Z[..., dX:]


def fitted_prior(rng, dX, dU, T=12, window=8, clusters=4):
    centres = rng.standard_normal((3, dX + dU))
    prior = GMMPrior(max_clusters=clusters, min_samples_per_cluster=5, max_samples=window, seed=0, em_iterations=100)
    prior.update(*clustered_trajectories(rng, window, T, dX, dU, centres))
    return prior, centres


def overlapping_mixture(prior, rng, spread):
    """Replace the fitted mixture by near-identical components, so that cluster weights stay mixed even at
    D ≈ 60, where a fitted mixture's responsibilities are all but 0 or 1 (and would test little)."""
    g = prior.gmm
    K, D = g.means_.shape
    B = rng.standard_normal((K, D, D))
    g.covariances_ = np.eye(D) + spread * (B @ np.swapaxes(B, 1, 2)) / D
    g.means_ = g.means_.mean(axis=0) + spread * rng.standard_normal((K, D))
    g.weights_ = rng.dirichlet(np.ones(K))
    # scikit-learn's factor: the transposed inverse of the covariance's lower Cholesky factor (upper triangular)
    g.precisions_cholesky_ = np.swapaxes(np.linalg.inv(np.linalg.cholesky(g.covariances_)), 1, 2)


def assert_close_to(actual, reference, rtol=1e-11):
    """Elementwise agreement up to ``rtol`` of the reference's largest entry (round-off, not a loose tolerance)."""
    np.testing.assert_allclose(actual, reference, rtol=rtol, atol=rtol * np.abs(reference).max())


@pytest.mark.parametrize("dX, dU, designed", [(3, 2, False), (3, 2, True), (26, 7, True)])
def test_gmm_prior_matches_the_per_step_reference(dX, dU, designed):
    rng = np.random.default_rng(0)
    prior, centres = fitted_prior(rng, dX, dU)
    if designed:
        overlapping_mixture(prior, rng, 0.05)
    X, U = clustered_trajectories(rng, 5, 12, dX, dU, centres)
    fast = prior.eval(X, U)
    ref, weights = reference_prior(prior, X, U)
    # the comparison means something only if the cluster weights are genuinely mixed at some steps
    assert (weights.max(axis=1) < 0.9).any()
    assert_close_to(fast.mu0, ref.mu0)
    assert_close_to(fast.Phi, ref.Phi)
    assert np.array_equal(fast.Phi, np.swapaxes(fast.Phi, 1, 2))  # exactly symmetric
    assert (fast.m, fast.n0) == (ref.m, ref.n0)


def test_gmm_prior_handles_precision_factors_that_are_not_upper_triangular():
    """scikit-learn's factors are upper triangular (whitened in column blocks); lower ones take the full matmul."""
    rng = np.random.default_rng(1)
    prior, centres = fitted_prior(rng, 3, 2)
    X, U = clustered_trajectories(rng, 4, 12, 3, 2, centres)
    upper = prior.eval(X, U)
    g = prior.gmm
    g.precisions_cholesky_ = np.linalg.cholesky(np.linalg.inv(g.covariances_))  # lower: P = L Lᵀ
    lower = prior.eval(X, U)  # a new array: the cached whitening terms are recomputed
    assert len(prior._derived().blocks) == 1  # the full-matmul path, not the triangular column blocks
    assert_close_to(lower.mu0, upper.mu0)
    assert_close_to(lower.Phi, upper.Phi)


def test_gmm_prior_terms_follow_updates_and_loads():
    rng = np.random.default_rng(2)
    prior, centres = fitted_prior(rng, 3, 2)
    X, U = clustered_trajectories(rng, 4, 12, 3, 2, centres)
    before = prior.eval(X, U)
    prior.update(*clustered_trajectories(rng, 4, 12, 3, 2, centres))
    after = prior.eval(X, U)
    assert not np.allclose(after.Phi, before.Phi)
    assert_close_to(after.Phi, reference_prior(prior, X, U)[0].Phi)
    clone = GMMPrior(max_clusters=4, min_samples_per_cluster=5, max_samples=8, seed=0, em_iterations=100)
    clone.load_state_arrays(prior.state_arrays())
    again = clone.eval(X, U)
    # bit-exact after a load, as a resumed run needs
    assert np.array_equal(again.mu0, after.mu0) and np.array_equal(again.Phi, after.Phi)


@pytest.mark.parametrize("dX, dU, designed", [(3, 2, False), (26, 7, False), (26, 7, True)])
def test_fit_with_the_gmm_prior_matches_the_reference(dX, dU, designed):
    rng = np.random.default_rng(3)
    prior, centres = fitted_prior(rng, dX, dU)
    if designed:
        overlapping_mixture(prior, rng, 0.05)
    X, U = clustered_trajectories(rng, 5, 12, dX, dU, centres)
    niw = prior.eval(X, U)
    dyn = fit_dynamics(X, U, niw, 1e-6, x0_prior=prior.initial_state())
    kappa = []
    F, f, D = reference_fit(X, U, niw, 1e-6, kappa)
    # the fitted 59-dimensional mixture is nearly singular (condition numbers ~1e7): LU and Cholesky then agree
    # to κ·ε, the round-off bound of either, and no better
    rtol = max(1e-11, 10 * max(kappa) * np.finfo(float).eps)
    assert_close_to(dyn.F, F, rtol)
    assert_close_to(dyn.f, f, rtol)
    assert_close_to(dyn.D, D, rtol)
    assert np.array_equal(dyn.D, np.swapaxes(dyn.D, 1, 2))
    assert not dyn.F[-1].any() and not dyn.f[-1].any() and not dyn.D[-1].any()
    again = fit_dynamics(X, U, niw, 1e-6, x0_prior=prior.initial_state())
    assert all(np.array_equal(getattr(dyn, k), getattr(again, k)) for k in ("F", "f", "D", "x0_mean", "x0_cov"))


def test_packed_and_full_priors_fit_identically():
    """GMMPrior.eval's prior holds Φ packed; the fit must not depend on which form it reads."""
    rng = np.random.default_rng(9)
    prior, centres = fitted_prior(rng, 4, 2)
    overlapping_mixture(prior, rng, 0.05)
    X, U = clustered_trajectories(rng, 5, 12, 4, 2, centres)
    packed = prior.eval(X, U)
    full = NIWPrior(packed.mu0, packed.Phi.copy(), packed.m, packed.n0)
    a, b = fit_dynamics(X, U, packed, 1e-6), fit_dynamics(X, U, full, 1e-6)
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("F", "f", "D"))
    mu0, Phi, m, n0 = packed  # still unpacks like the NamedTuple it was
    assert mu0 is packed.mu0
    assert Phi is packed.Phi and (m, n0) == (packed.m, packed.n0)


def test_fit_without_a_prior_matches_the_reference():
    rng = np.random.default_rng(4)
    N, T, dX, dU = 12, 9, 3, 2  # N > dX + dU: well posed without the prior
    X, U = rng.standard_normal((N, T, dX)), rng.standard_normal((N, T, dU))
    for reg in (0.0, 1e-6):
        dyn = fit_dynamics(X, U, None, reg)
        for actual, ref in zip((dyn.F, dyn.f, dyn.D), reference_fit(X, U, None, reg), strict=True):
            assert_close_to(actual, ref)


def test_fit_symmetrises_a_non_symmetric_scatter_prior():
    rng = np.random.default_rng(5)
    N, T, dX, dU = 4, 6, 3, 2
    D = 2 * dX + dU
    X, U = rng.standard_normal((N, T, dX)), rng.standard_normal((N, T, dU))
    B = rng.standard_normal((T - 1, D, D))
    Phi = B @ np.swapaxes(B, 1, 2) + 0.3 * rng.standard_normal((T - 1, D, D))  # positive definite part + noise
    prior = NIWPrior(rng.standard_normal((T - 1, D)), Phi, 1.5, 2.0)
    dyn = fit_dynamics(X, U, prior, 1e-6)
    for actual, ref in zip((dyn.F, dyn.f, dyn.D), reference_fit(X, U, prior, 1e-6), strict=True):
        assert_close_to(actual, ref)


def test_fit_falls_back_on_lu_where_the_block_is_not_positive_definite():
    """An indefinite prior makes the xu-xu block indefinite at some steps: those take the LU path, the rest stay."""
    rng = np.random.default_rng(6)
    N, T, dX, dU = 4, 6, 2, 1
    D = 2 * dX + dU
    X, U = rng.standard_normal((N, T, dX)), rng.standard_normal((N, T, dU))
    Phi = np.repeat(np.eye(D)[None], T - 1, axis=0)
    Phi[1:3, 0, 0] = -50.0  # steps 1 and 2: a negative pivot
    prior = NIWPrior(np.zeros((T - 1, D)), Phi, 1.0, 1.0)
    dyn = fit_dynamics(X, U, prior, 1e-6)
    for actual, ref in zip((dyn.F, dyn.f, dyn.D), reference_fit(X, U, prior, 1e-6), strict=True):
        assert_close_to(actual, ref)
    # a block that is singular, not only indefinite, raises as an LU solve does
    Phi[1] = 0.0
    Phi[1, 0, 0] = -1.0
    X[:, 1, :] = X[0, 1, :]  # no spread in x_1 over the samples: the regularised xu block stays singular-ish
    U[:, 1, :] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        fit_dynamics(X, U, NIWPrior(np.zeros((T - 1, D)), Phi, 1.0, 1.0), 0.0)


def test_fit_accepts_non_contiguous_float32_input():
    rng = np.random.default_rng(7)
    XU = rng.standard_normal((12, 9, 7)).astype(np.float32)
    X, U = XU[..., :4], XU[..., 4:]  # views, not contiguous
    dyn = fit_dynamics(X, U, None)
    ref = reference_fit(X.astype(np.float64), U.astype(np.float64), None, 1e-6)
    for actual, expected in zip((dyn.F, dyn.f, dyn.D), ref, strict=True):
        assert actual.dtype == np.float64
        assert_close_to(actual, expected)


def test_too_few_samples_without_a_prior_still_warns():
    rng = np.random.default_rng(8)
    with pytest.warns(FitWarning):
        fit_dynamics(rng.standard_normal((3, 5, 4)), rng.standard_normal((3, 5, 2)), None)


def test_mismatched_shapes_raise_instead_of_reaching_the_compiled_loop():
    rng = np.random.default_rng(10)
    X, U = rng.standard_normal((4, 6, 3)), rng.standard_normal((4, 6, 2))
    with pytest.raises(ValueError, match="first two"):
        fit_dynamics(X, U[:, :5], None)
    with pytest.raises(ValueError, match="mu0"):
        fit_dynamics(X, U, NIWPrior(np.zeros((6, 8)), np.zeros((6, 8, 8)), 1.0, 1.0))
    with pytest.raises(ValueError, match="scatter"):
        fit_dynamics(X, U, NIWPrior(np.zeros((5, 8)), np.zeros((5, 7, 7)), 1.0, 1.0))
    with pytest.raises(ValueError, match="scatter"):
        fit_dynamics(X, U, NIWPrior.from_moments(np.zeros((5, 8)), np.zeros((5, 35)), 1.0, 1.0, 1.0))
