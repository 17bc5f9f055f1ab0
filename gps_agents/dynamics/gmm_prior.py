"""The sliding-window GMM prior of the dynamics fit (reference/gps_codebase.md §2.5); see :mod:`gps_agents.dynamics`."""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from typing import NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from gps_agents.dynamics.fit import FitError, FitWarning, NIWPrior
from gps_agents.dynamics.kernels import cluster_weights
from gps_agents.linear_gaussian import spd_inverse


def _gaussian_mixture(n_components: int, random_state: int | None, max_iter: int, weights=None, means=None,
                      precisions=None):
    """scikit-learn's full-covariance EM, warm-started across updates (imported lazily: it is slow to import)."""
    from sklearn.mixture import GaussianMixture

    # k-means++ seeding: the first update's initialisation, ten times cheaper than a full k-means here
    return GaussianMixture(n_components=n_components, covariance_type="full", reg_covar=1e-6, max_iter=max_iter,
                           init_params="k-means++", warm_start=True, random_state=random_state, weights_init=weights,
                           means_init=means, precisions_init=precisions)


@contextmanager
def mixture_fitting(limit_threads: bool = True) -> Iterator[None]:
    """The context a :meth:`GMMPrior.update` runs in: one BLAS/OpenMP thread (on these small problems extra
    threads only contend, seen 60x slower on a busy 2-core machine with k-means) and scikit-learn's
    ``ConvergenceWarning`` silenced (a warm-started update stops after ``em_iterations`` on purpose).

    ``update`` enters it itself; a caller that updates several priors in threads enters it once around them
    and passes ``in_context=True``, because neither ``warnings.catch_warnings`` nor ``threadpool_limits`` is
    thread-safe (each saves and restores process-wide state).

    :param limit_threads: limit BLAS/OpenMP to one thread here; ``False`` for a caller that already runs inside
        ``threadpool_limits(1)`` (entering it scans the loaded libraries, about a millisecond each time).
    """
    from sklearn.exceptions import ConvergenceWarning  # imported here: scikit-learn takes seconds to import

    with warnings.catch_warnings(), threadpool_limits(limits=1) if limit_threads else nullcontext():
        warnings.simplefilter("ignore", ConvergenceWarning)
        yield


class _MixtureTerms(NamedTuple):
    """What :meth:`GMMPrior.eval` needs of a mixture, derived once per mixture (not once per evaluation)."""

    source: tuple  #: the mixture's arrays these were computed from
    blocks: list  #: ``(rows, W)`` pairs: [1, y][:, :rows] @ W gives a block of every component's whitened residual
    log_norm: np.ndarray  #: ``(K,)``: log π_k + log det L_k − D/2 log 2π
    second: np.ndarray  #: ``(K, D (D + 1) / 2)``: Σ_k + μ_k μ_kᵀ (symmetrised), upper triangles packed by row


#: column blocks of the whitening: with triangular factors, each block needs only the rows up to its last
#: column (2/3 of a full matmul's flops for 3 blocks; more blocks cost more calls than they save)
_WHITENING_BLOCKS = 3


def _whitening_blocks(L: np.ndarray, mu: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Split z_k = (y − μ_k) L_k = [1, y] [[−μ_k L_k], [L_k]] over all components k into column blocks.

    For upper-triangular L_k (scikit-learn's precision Cholesky factors) column j depends on y_0..y_j only, so
    a block of columns lo..hi-1 multiplies only the first hi + 1 entries of [1, y]; otherwise one full block.
    """
    K, D, _ = L.shape
    offsets = -(mu[:, None, :] @ L)[:, 0]  # (K, D): −μ_k L_k
    below = np.tril_indices(D, -1)
    upper = not L[:, below[0], below[1]].any()
    edges = np.linspace(0, D, _WHITENING_BLOCKS + 1).round().astype(int) if upper else np.array([0, D])
    blocks = []
    for lo, hi in itertools.pairwise(edges):
        rows = int(hi) if upper else D
        W = np.empty((rows + 1, K, hi - lo))
        W[0] = offsets[:, lo:hi]
        W[1:] = L[:, :rows, lo:hi].transpose(1, 0, 2)
        blocks.append((rows + 1, W.reshape(rows + 1, K * (hi - lo))))
    return blocks


def _parameters(gmm) -> tuple:
    return gmm.weights_, gmm.means_, gmm.covariances_, gmm.precisions_cholesky_


def mixture_terms(gmm) -> _MixtureTerms:
    """What every evaluation of a fitted ``GaussianMixture`` reuses: whitening blocks, log normalisers, packed
    second moments (computed once per mixture update, not once per evaluation)."""
    L, mu, cov = gmm.precisions_cholesky_, gmm.means_, gmm.covariances_
    D = mu.shape[1]
    log_norm = np.log(gmm.weights_) + np.log(np.diagonal(L, axis1=1, axis2=2)).sum(-1) - 0.5 * D * np.log(2 * np.pi)
    i, j = np.triu_indices(D)
    second = 0.5 * (cov[:, i, j] + cov[:, j, i]) + mu[:, i] * mu[:, j]  # E_k[y yᵀ], symmetrised and packed
    return _MixtureTerms(_parameters(gmm), _whitening_blocks(L, mu), log_norm, second)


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
        self._terms: _MixtureTerms | None = None
        self.n_points = 0
        self.updates = 0

    @staticmethod
    def tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The mixture's data points per sample and step, ``(N, steps, D)``: here (x_t, u_t, x_{t+1}), t < T−1
        (a subclass over other tuples overrides this and :meth:`_eval_points`)."""
        return np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2)

    @staticmethod
    def _eval_points(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """:meth:`tuples` with a leading column of ones, ``(N, steps, D + 1)``, written in place (no concatenate)."""
        N, T, dX = X.shape
        dU = U.shape[2]
        pts = np.empty((N, T - 1, 2 * dX + dU + 1))  # [1, x_t, u_t, x_{t+1}]: the 1 picks up the components' offsets
        pts[..., 0] = 1.0
        pts[..., 1:dX + 1], pts[..., dX + 1:dX + dU + 1], pts[..., dX + dU + 1:] = X[:, :-1], U[:, :-1], X[:, 1:]
        return pts

    def update(self, X: np.ndarray, U: np.ndarray, in_context: bool = False) -> None:
        """Add trajectories ``(N, T, ·)`` to the window (keeping the last ``max_samples``) and refit.

        :param X: states ``(N, T, dX)``.
        :param U: actions ``(N, T, dU)``.
        :param in_context: the caller already entered :func:`mixture_fitting` (for updates in threads).
        """
        self.X = X if self.X is None else np.concatenate([self.X, X])
        self.U = U if self.U is None else np.concatenate([self.U, U])
        self.X, self.U = self.X[-self.max_samples:], self.U[-self.max_samples:]  # fixes the original's off-by-one
        self.refit(in_context)

    def refit(self, in_context: bool = False) -> None:
        """Fit the mixture again to the window's tuples (warm-started from the last fit).

        :param in_context: the caller already entered :func:`mixture_fitting`.
        """
        if not in_context:
            with mixture_fitting():
                return self.refit(in_context=True)
        tuples = self.tuples(self.X, self.U)
        points = tuples.reshape(-1, tuples.shape[-1])
        if self.max_points is not None and len(points) > self.max_points:
            points = points[::-(-len(points) // self.max_points)]
        K = int(max(2, min(self.max_clusters, len(points) // self.min_samples_per_cluster)))
        seed = None if self.seed is None else (self.seed + self.updates) % 2**32
        if self.gmm is None:
            self.gmm = _gaussian_mixture(K, seed, self.em_iterations)
        elif self.gmm.n_components != K:
            self.gmm = self._regrown(K, points, seed)
        for attempt in range(4):
            try:
                self.gmm.fit(points)
                # A warm start never reads the initial values again, but every fit re-validates them
                # (half an e-step's time at dX=26); a loaded mixture has none either.
                self.gmm.weights_init = self.gmm.means_init = self.gmm.precisions_init = None
                break
            except ValueError as err:  # a component collapsed onto too few (or degenerate) tuples
                if attempt == 3:
                    raise FitError(f"The GMM prior could not be fitted even with reg_covar "
                                   f"{self.gmm.reg_covar:g}: {err}") from err
                reg = self.gmm.reg_covar * 100.0
                self.gmm = _gaussian_mixture(K, seed, max(self.em_iterations, 10))
                self.gmm.reg_covar = reg
        if self.gmm.reg_covar > 1e-6:
            warnings.warn(f"GMM prior: a component collapsed; refitted from scratch with reg_covar "
                          f"{self.gmm.reg_covar:g}.", FitWarning, stacklevel=2)
        self.n_points = len(points)
        self.updates += 1
        self._terms = mixture_terms(self.gmm)  # here, with the mixture, rather than in the first evaluation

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

    def _derived(self) -> _MixtureTerms:
        """The mixture's evaluation terms (:func:`mixture_terms`), derived again only if the mixture changed.

        scikit-learn replaces (never mutates) its parameter arrays on every fit, and loading a state sets new
        ones, so holding on to the arrays the terms came from and comparing identities detects every change.
        """
        g = self.gmm
        if self._terms is None or not all(a is b for a, b in zip(self._terms.source, _parameters(g), strict=True)):
            self._terms = mixture_terms(g)
        return self._terms

    def _log_joint(self, points: np.ndarray) -> np.ndarray:
        """log π_k N(y | μ_k, Σ_k) for points ``(P, D + 1)`` whose first column is 1 → ``(P, K)``."""
        terms = self._derived()
        P, K = len(points), len(terms.log_norm)
        maha = np.zeros((P, K))
        for rows, W in terms.blocks:
            z = (points[:, :rows] @ W).reshape(P, K, -1)
            maha += np.einsum("pkd,pkd->pk", z, z)
        return terms.log_norm - 0.5 * maha

    def _collapse(self, log_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-row mixture moments with weights w ∝ Σ_i exp(log_joint[i]), ``log_joint (P, R, K)`` for P points
        per row: the mean ``(R, D)`` and E[y yᵀ] ``(R, D (D + 1) / 2)``, upper triangles packed by row."""
        w = np.empty(log_joint.shape[1:])
        cluster_weights(log_joint, w)
        return w @ self.gmm.means_, w @ self._derived().second

    def eval(self, X: np.ndarray, U: np.ndarray) -> NIWPrior:
        """The per-step prior (t = 0..T-2) at the current samples ``X (N, T, dX)``, ``U (N, T, dU)``.

        :param X: states ``(N, T, dX)``.
        :param U: actions ``(N, T, dU)``.
        :return: μ0 ``(T-1, D)`` and Φ ``(T-1, D, D)`` over y = [x_t; u_t; x_{t+1}], with m and n0; Φ is held as
            packed mixture moments until read (:meth:`NIWPrior.from_moments <gps_agents.dynamics.NIWPrior.from_moments>`).
        """
        if self.gmm is None:
            raise RuntimeError("The GMM prior has no data yet; call update() first.")
        pts = self._eval_points(X, U)
        N, steps, D = pts.shape[0], pts.shape[1], pts.shape[2] - 1
        log_joint = self._log_joint(pts.reshape(-1, D + 1)).reshape(N, steps, -1)
        mu0, second = self._collapse(log_joint)
        n0 = (self.n_points - 2 - D) / self.n_points * self.strength
        m = self.strength
        return NIWPrior.from_moments(mu0, second, m, m, max(n0, 1e-8))  # Φ = m · the mixture covariance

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
        self._terms = mixture_terms(g)
