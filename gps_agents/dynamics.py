"""Time-varying linear-Gaussian dynamics fitted from samples, with a GMM normal-inverse-Wishart prior.

Per step t the joint Gaussian of y_t = [x_t; u_t; x_{t+1}] over the N samples is estimated by its MAP
under a normal-inverse-Wishart prior (μ0, Φ, m, n0) (Levine & Abbeel 2014; Levine, Finn et al. 2016,
App. A.3; reference/gps_codebase.md §2.4–2.5):

    Σ = [N Σ̂ + Φ + N m/(N+m) (μ̂ − μ0)(μ̂ − μ0)ᵀ] / (N + n0),    μ = μ̂,

and conditioning gives x_{t+1} ~ N(F_t [x_t; u_t] + f_t, D_t). The prior comes from a Gaussian mixture
over (x_t, u_t, x_{t+1}) tuples of the last ``max_samples`` trajectories of the condition, fitted with
scikit-learn's ``GaussianMixture`` (warm-started from the previous iteration's mixture). At each t the
mixture is collapsed to one Gaussian with cluster weights w_k ∝ Σ_i π_k N(y_i | μ_k, Σ_k) over the
current samples' tuples at t, and counts as ``strength`` pseudo-observations.

Deliberate fixes of the original (cbfinn/gps), each noted where it happens:
* the GMM's EM convergence test had a sign error (it never stopped early on negative log-likelihoods):
  scikit-learn's EM is used instead;
* the sliding window kept ``max_samples − 1`` trajectories (off by one): it keeps ``max_samples``;
* the initial-state covariance added the prior's Φ0 unnormalised (≈ dX·strength × too wide): here the
  initial state gets the same normalised NIW MAP as every other step.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from gps_agents.linear_gaussian import spd_inverse, symmetrize


class FitWarning(UserWarning):
    """A fit had to fall back (too few samples, a non-positive-definite covariance)."""


class FitError(RuntimeError):
    """A dynamics prior could not be fitted at all."""


@dataclass
class LinearGaussianDynamics:
    """x_{t+1} ~ N(F_t [x_t; u_t] + f_t, D_t) and x_0 ~ N(x0_mean, x0_cov); F at t = T-1 is zero."""

    F: np.ndarray  #: ``(T, dX, dX + dU)``
    f: np.ndarray  #: ``(T, dX)``
    D: np.ndarray  #: ``(T, dX, dX)``
    x0_mean: np.ndarray  #: ``(dX,)``
    x0_cov: np.ndarray  #: ``(dX, dX)``


class NIWPrior(NamedTuple):
    """Normal-inverse-Wishart prior per step: mean μ0 ``(K, D)``, scatter Φ ``(K, D, D)``, strengths m, n0."""

    mu0: np.ndarray
    Phi: np.ndarray
    m: float
    n0: float


def niw_map_covariance(Y: np.ndarray, prior: NIWPrior | None) -> tuple[np.ndarray, np.ndarray]:
    """Empirical means and MAP covariances of samples ``Y (N, K, D)`` per index k.

    :return: ``(μ̂ (K, D), Σ (K, D, D))``; without a prior Σ is the empirical (1/N) covariance.
    """
    N = Y.shape[0]
    mean = Y.mean(axis=0)
    centred = np.ascontiguousarray((Y - mean).transpose(1, 0, 2))  # (K, N, D)
    scatter = np.swapaxes(centred, 1, 2) @ centred  # Σ_i (y_i − μ̂)(y_i − μ̂)ᵀ, one batched matmul
    if prior is None:
        return mean, symmetrize(scatter) / N
    diff = mean - prior.mu0
    scatter += prior.Phi
    scatter += (N * prior.m / (N + prior.m)) * (diff[:, :, None] * diff[:, None, :])
    scatter /= N + prior.n0
    return mean, symmetrize(scatter)


def condition_gaussian(mean: np.ndarray, cov: np.ndarray, n_in: int, regularization: float):
    """Linear-Gaussian conditional of the last block on the first ``n_in`` entries, per k.

    :return: ``F (K, d_out, n_in)``, ``f (K, d_out)``, ``D (K, d_out, d_out)``.
    """
    S_in = cov[:, :n_in, :n_in] + regularization * np.eye(n_in)
    S_cross = cov[:, :n_in, n_in:]
    G = np.linalg.solve(S_in, S_cross)  # S_in⁻¹ S_cross = Fᵀ
    F = np.swapaxes(G, -1, -2)
    f = mean[:, n_in:] - (F @ mean[:, :n_in, None])[..., 0]
    D = symmetrize(cov[:, n_in:, n_in:] - np.swapaxes(S_cross, -1, -2) @ G)  # F S_in Fᵀ = S_crossᵀ S_in⁻¹ S_cross
    return F, f, D


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: NIWPrior | None = None, regularization: float = 1e-6,
                 x0_prior: NIWPrior | None = None, initial_state_var: float = 1e-6) -> LinearGaussianDynamics:
    """Fit TVLG dynamics to N trajectories of one condition.

    :param X: states ``(N, T, dX)``.
    :param U: actions ``(N, T, dU)``.
    :param prior: per-step NIW prior over [x_t; u_t; x_{t+1}] for t = 0..T-2 (``None``: plain regression).
    :param regularization: added to the xu-xu block before conditioning.
    :param x0_prior: NIW prior of x_0 (one step).
    :param initial_state_var: floor of the initial-state variance.
    :raises ValueError: without a prior and with fewer than 2 samples.
    """
    N, T, dX = X.shape
    dU = U.shape[2]
    if prior is None and N < 2:
        raise ValueError(f"Plain regression needs at least 2 samples per condition, got {N}; use a prior.")
    if prior is not None and N < 2:
        warnings.warn(f"Only {N} sample for this condition: its dynamics fall back on the prior.", FitWarning,
                      stacklevel=2)
    if prior is None and N <= dX + dU:
        warnings.warn(f"{N} samples cannot pin down {dX + dU}-dimensional regressions without a prior; the fit "
                      "leans on the regularisation only.", FitWarning, stacklevel=2)
    Y = np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2)  # (N, T-1, 2dX+dU)
    mean, cov = niw_map_covariance(Y, prior)
    F = np.zeros((T, dX, dX + dU))
    f = np.zeros((T, dX))
    D = np.zeros((T, dX, dX))
    F[:-1], f[:-1], D[:-1] = condition_gaussian(mean, cov, dX + dU, regularization)
    x0_mean, x0_cov = niw_map_covariance(X[:, :1], x0_prior)
    x0_cov = x0_cov[0]
    x0_cov[np.diag_indices(dX)] = np.maximum(np.diag(x0_cov), initial_state_var)
    return LinearGaussianDynamics(F, f, D, x0_mean[0], x0_cov)


def _gaussian_mixture(n_components: int, random_state: int | None, max_iter: int, weights=None, means=None,
                      precisions=None):
    """scikit-learn's full-covariance EM, warm-started across updates (imported lazily: it is slow to import)."""
    from sklearn.mixture import GaussianMixture

    # k-means++ seeding: the first update's initialisation, ten times cheaper than a full k-means here
    return GaussianMixture(n_components=n_components, covariance_type="full", reg_covar=1e-6, max_iter=max_iter,
                           init_params="k-means++", warm_start=True, random_state=random_state, weights_init=weights,
                           means_init=means, precisions_init=precisions)


class GMMPrior:
    """Sliding-window GMM over (x_t, u_t, x_{t+1}) tuples of one condition, as a per-step NIW prior.

    :param max_clusters: upper bound on mixture components.
    :param min_samples_per_cluster: components = max(2, min(max_clusters, points // this)).
    :param max_samples: trajectories kept in the window.
    :param strength: pseudo-observations the prior counts as.
    :param seed: seed of the mixture's initialisation (used when the number of components changes).
    :param max_points: fit the mixture on at most this many tuples (every k-th of the window's, which are
        strongly correlated in time); ``None`` uses all of them.
    :param em_iterations: EM iterations per update at most (fewer if EM converges). The mixture is
        warm-started from the last update, also when the window's growth changes the number of components
        (see :meth:`_regrown`), so iterations accumulate across updates as in incremental EM; the first
        update starts from k-means++ seeds.
    """

    def __init__(self, max_clusters: int = 20, min_samples_per_cluster: int = 40, max_samples: int = 20,
                 strength: float = 1.0, seed: int | None = None, em_iterations: int = 100,
                 max_points: int | None = None) -> None:
        if em_iterations < 1:
            raise ValueError(f"em_iterations must be at least 1, got {em_iterations}.")
        self.em_iterations = int(em_iterations)
        self.max_points = max_points
        self.max_clusters = max_clusters
        self.min_samples_per_cluster = min_samples_per_cluster
        self.max_samples = max_samples
        self.strength = strength
        self.seed = seed
        self.X: np.ndarray | None = None
        self.U: np.ndarray | None = None
        self.gmm = None  # sklearn.mixture.GaussianMixture once fitted
        self.n_points = 0
        self.updates = 0

    @staticmethod
    def tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2)

    def update(self, X: np.ndarray, U: np.ndarray) -> None:
        """Add trajectories ``(N, T, ·)`` to the window (keeping the last ``max_samples``) and refit."""
        self.X = X if self.X is None else np.concatenate([self.X, X])
        self.U = U if self.U is None else np.concatenate([self.U, U])
        self.X, self.U = self.X[-self.max_samples:], self.U[-self.max_samples:]  # fixes the original's off-by-one
        from sklearn.exceptions import ConvergenceWarning  # imported here: scikit-learn takes seconds to import
        points = self.tuples(self.X, self.U).reshape(-1, 2 * X.shape[2] + U.shape[2])
        if self.max_points is not None and len(points) > self.max_points:
            points = points[::-(-len(points) // self.max_points)]
        K = int(max(2, min(self.max_clusters, len(points) // self.min_samples_per_cluster)))
        seed = None if self.seed is None else (self.seed + self.updates) % 2**32
        if self.gmm is None:
            self.gmm = _gaussian_mixture(K, seed, self.em_iterations)
        elif self.gmm.n_components != K:
            self.gmm = self._regrown(K, points, seed)
        # One thread (BLAS and OpenMP, which k-means uses): on these small problems extra threads only
        # contend, seen 60x slower on a busy 2-core machine. (LQRFLM's whole update runs so, too.)
        with warnings.catch_warnings(), threadpool_limits(limits=1):
            warnings.simplefilter("ignore", ConvergenceWarning)
            for attempt in range(4):
                try:
                    self.gmm.fit(points)
                    break
                except ValueError as err:  # a component collapsed onto too few (or degenerate) tuples
                    if attempt == 3:
                        raise FitError(f"The GMM prior could not be fitted even with reg_covar "
                                       f"{self.gmm.reg_covar:g}: {err}") from err
                    reg = self.gmm.reg_covar * 100.0
                    self.gmm = _gaussian_mixture(K, seed, max(self.em_iterations, 10))
                    self.gmm.reg_covar = reg
            else:  # pragma: no cover - the loop always breaks or raises
                pass
        if self.gmm.reg_covar > 1e-6:
            warnings.warn(f"GMM prior: a component collapsed; refitted from scratch with reg_covar "
                          f"{self.gmm.reg_covar:g}.", FitWarning, stacklevel=2)
        self.n_points = len(points)
        self.updates += 1

    def _regrown(self, K: int, points: np.ndarray, seed: int | None):
        """A K-component mixture that starts from the current one instead of a fresh k-means: components
        are kept (the heaviest ones when shrinking) and new ones start at random data points with the mixture's
        average covariance, so the window's growth does not cost a full refit."""
        g = self.gmm
        rng = np.random.default_rng(seed)
        order = np.argsort(g.weights_)[::-1][:K]
        means, covariances, weights = g.means_[order], g.covariances_[order], g.weights_[order]
        extra = K - len(order)
        if extra > 0:
            average = np.einsum("k,kij->ij", g.weights_, g.covariances_)
            means = np.concatenate([means, points[rng.choice(len(points), extra, replace=False)]])
            covariances = np.concatenate([covariances, np.repeat(average[None], extra, axis=0)])
            weights = np.concatenate([weights * len(order) / K, np.full(extra, 1.0 / K)])
        precisions = spd_inverse(covariances)  # sklearn checks that they are exactly symmetric
        return _gaussian_mixture(K, seed, self.em_iterations, weights / weights.sum(), means, precisions)

    def _log_joint(self, points: np.ndarray) -> np.ndarray:
        """log π_k N(y | μ_k, Σ_k) for points ``(P, D)`` → ``(P, K)``."""
        g = self.gmm
        P, D = points.shape
        L = g.precisions_cholesky_  # (K, D, D)
        K = len(L)
        # z_k = (y − μ_k) L_k for every component in one matmul: y [L_1 … L_K] − [μ_1 L_1 … μ_K L_K]
        z = (points @ L.transpose(1, 0, 2).reshape(D, K * D)).reshape(P, K, D)
        z -= np.einsum("ki,kij->kj", g.means_, L)
        logdet = np.log(np.diagonal(L, axis1=1, axis2=2)).sum(-1)
        maha = np.einsum("pkd,pkd->pk", z, z)
        return np.log(g.weights_) + logdet - 0.5 * (maha + D * np.log(2 * np.pi))

    def _collapse(self, log_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-row mixture moments with weights w ∝ Σ_i exp(log_joint[i]): ``log_joint (R, P, K)``."""
        log_w = np.logaddexp.reduce(log_joint, axis=1)
        w = np.exp(log_w - log_w.max(axis=1, keepdims=True))
        w /= w.sum(axis=1, keepdims=True)
        mu, cov = self.gmm.means_, self.gmm.covariances_
        mu0 = w @ mu
        second = np.einsum("rk,kij->rij", w, cov + np.einsum("ki,kj->kij", mu, mu))
        return mu0, symmetrize(second - np.einsum("ri,rj->rij", mu0, mu0))

    def eval(self, X: np.ndarray, U: np.ndarray) -> NIWPrior:
        """The per-step prior (t = 0..T-2) at the current samples ``X (N, T, dX)``, ``U (N, T, dU)``."""
        if self.gmm is None:
            raise RuntimeError("The GMM prior has no data yet; call update() first.")
        pts = self.tuples(X, U)  # (N, T-1, D)
        N, Tm1, D = pts.shape
        log_joint = self._log_joint(pts.reshape(-1, D)).reshape(N, Tm1, -1).transpose(1, 0, 2)
        mu0, Phi = self._collapse(log_joint)
        n0 = (self.n_points - 2 - D) / self.n_points * self.strength
        m = self.strength
        return NIWPrior(mu0, Phi * m, m, max(n0, 1e-8))

    def initial_state(self) -> NIWPrior:
        """NIW prior of x_0 from the window's initial states, normalised like every other step."""
        x0 = self.X[:, 0]
        dX = x0.shape[1]
        mu0 = x0.mean(0)
        var = np.maximum(x0.var(0), 1e-6)
        strength = dX * self.strength
        return NIWPrior(mu0[None], (np.diag(var) * strength)[None], strength, strength)

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, np.ndarray]:
        if self.gmm is None:
            return {}
        g = self.gmm
        return {"X": self.X, "U": self.U, "weights": g.weights_, "means": g.means_, "covariances": g.covariances_,
                "precisions_cholesky": g.precisions_cholesky_, "counters": np.array([self.n_points, self.updates]),
                # EM's convergence test starts from the last lower bound when warm-started
                "em_state": np.array([g.lower_bound_, g.n_iter_, float(g.converged_)])}

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if not arrays:
            return
        self.X, self.U = arrays["X"], arrays["U"]
        self.n_points, self.updates = (int(v) for v in arrays["counters"])
        K = len(arrays["weights"])
        seed = None if self.seed is None else (self.seed + self.updates) % 2**32
        g = _gaussian_mixture(K, seed, self.em_iterations)
        g.weights_, g.means_, g.covariances_ = arrays["weights"], arrays["means"], arrays["covariances"]
        g.precisions_cholesky_ = arrays["precisions_cholesky"]
        g.precisions_ = np.einsum("kij,klj->kil", g.precisions_cholesky_, g.precisions_cholesky_)
        lower_bound, n_iter, converged = arrays["em_state"]
        g.lower_bound_, g.n_iter_, g.converged_ = float(lower_bound), int(n_iter), bool(converged)
        g.n_features_in_ = g.means_.shape[1]
        self.gmm = g
