"""The per-step NIW MAP fit of TVLG dynamics (reference/gps_codebase.md §2.4); see :mod:`gps_agents.dynamics`."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from gps_agents.dynamics.kernels import collapse_scatter, fit_steps
from gps_agents.linear_gaussian import symmetrize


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


class NIWPrior:
    """Normal-inverse-Wishart prior per step: mean μ0 ``(K, D)``, scatter Φ ``(K, D, D)``, strengths m, n0.

    :param mu0: prior means ``(K, D)``.
    :param Phi: prior scatter matrices ``(K, D, D)``.
    :param m: strength of the mean.
    :param n0: strength (degrees of freedom) of the scatter.

    A prior made by :meth:`from_moments` (as :meth:`GMMPrior.eval <gps_agents.dynamics.GMMPrior.eval>` makes
    it) holds Φ as packed mixture moments and unpacks it only when ``Phi`` is read: :func:`fit_dynamics` reads
    the packed form, which saves writing and reading back T full D × D matrices. Both forms fit identically.
    """

    __slots__ = ("_Phi", "_moments", "m", "mu0", "n0")

    def __init__(self, mu0: np.ndarray, Phi: np.ndarray | None, m: float, n0: float) -> None:
        self.mu0, self._Phi, self.m, self.n0 = mu0, Phi, m, n0
        self._moments: tuple[np.ndarray, float] | None = None

    @classmethod
    def from_moments(cls, mu0: np.ndarray, second: np.ndarray, scale: float, m: float, n0: float) -> NIWPrior:
        """Φ = scale · (E[y yᵀ] − μ0 μ0ᵀ) per step, from ``second (K, D (D + 1) / 2)``: E[y yᵀ]'s upper
        triangles packed row by row."""
        prior = cls(mu0, None, m, n0)
        prior._moments = (np.ascontiguousarray(second, dtype=np.float64), float(scale))
        return prior

    @property
    def Phi(self) -> np.ndarray:
        if self._Phi is None:
            second, scale = self._moments
            self._Phi = np.empty(self.mu0.shape + self.mu0.shape[-1:])
            collapse_scatter(second, np.ascontiguousarray(self.mu0, dtype=np.float64), scale, self._Phi)
        return self._Phi

    def __iter__(self):  # unpacks as (mu0, Phi, m, n0), as the NamedTuple it used to be did
        return iter((self.mu0, self.Phi, self.m, self.n0))

    def __repr__(self) -> str:
        return f"NIWPrior(steps={len(self.mu0)}, D={self.mu0.shape[-1]}, m={self.m}, n0={self.n0})"


def niw_map_covariance(Y: np.ndarray, prior: NIWPrior | None) -> tuple[np.ndarray, np.ndarray]:
    """Empirical means and MAP covariances of samples ``Y (N, K, D)`` per index k.

    :param Y: samples ``(N, K, D)``.
    :param prior: NIW prior per index k, or ``None``.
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
    """Linear-Gaussian conditional of the last block on the first ``n_in`` entries, per k (LU solves).

    :param mean: means ``(K, D)``.
    :param cov: covariances ``(K, D, D)``.
    :param n_in: size of the conditioning block.
    :param regularization: added to the diagonal of the conditioning block.
    :return: ``F (K, d_out, n_in)``, ``f (K, d_out)``, ``D (K, d_out, d_out)``.
    """
    S_in = cov[:, :n_in, :n_in] + regularization * np.eye(n_in)
    S_cross = cov[:, :n_in, n_in:]
    G = np.linalg.solve(S_in, S_cross)  # S_in⁻¹ S_cross = Fᵀ
    F = np.swapaxes(G, -1, -2)
    f = mean[:, n_in:] - (F @ mean[:, :n_in, None])[..., 0]
    D = symmetrize(cov[:, n_in:, n_in:] - np.swapaxes(S_cross, -1, -2) @ G)  # F S_in Fᵀ = S_crossᵀ S_in⁻¹ S_cross
    return F, f, D


def _float_array(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: NIWPrior | None = None, regularization: float = 1e-6,
                 x0_prior: NIWPrior | None = None, initial_state_var: float = 1e-6) -> LinearGaussianDynamics:
    """Fit TVLG dynamics to N trajectories of one condition.

    The same math as :func:`niw_map_covariance` followed by :func:`condition_gaussian`, run for all steps in
    one compiled loop (:func:`gps_agents.dynamics.kernels.fit_steps`) with a Cholesky factorisation of the
    regularised xu-xu block; a step whose block is not positive definite falls back on those two functions
    (an LU solve, which raises ``numpy.linalg.LinAlgError`` if the block is singular).

    :param X: states ``(N, T, dX)``.
    :param U: actions ``(N, T, dU)``.
    :param prior: per-step NIW prior over [x_t; u_t; x_{t+1}] for t = 0..T-2 (``None``: plain regression).
    :param regularization: added to the xu-xu block before conditioning.
    :param x0_prior: NIW prior of x_0 (one step).
    :param initial_state_var: floor of the initial-state variance.
    :raises ValueError: without a prior and with fewer than 2 samples, or for arrays of mismatched shapes.
    """
    N, T, dX = X.shape
    dU = U.shape[2]
    dim = 2 * dX + dU
    # the compiled loop does not check bounds: shapes are checked here
    if U.shape[:2] != (N, T):
        raise ValueError(f"X {X.shape} and U {U.shape} must share their first two (sample, time) axes.")
    if prior is not None and prior.mu0.shape != (T - 1, dim):
        raise ValueError(f"The prior's mu0 {prior.mu0.shape} must be (T - 1, 2 dX + dU) = {(T - 1, dim)}.")
    if prior is None and N < 2:
        raise ValueError(f"Plain regression needs at least 2 samples per condition, got {N}; use a prior.")
    if prior is not None and N < 2:
        warnings.warn(f"Only {N} sample for this condition: its dynamics fall back on the prior.", FitWarning,
                      stacklevel=2)
    if prior is None and N <= dX + dU:
        warnings.warn(f"{N} samples cannot pin down {dX + dU}-dimensional regressions without a prior; the fit "
                      "leans on the regularisation only.", FitWarning, stacklevel=2)
    X, U = _float_array(X), _float_array(U)
    F = np.zeros((T, dX, dX + dU))
    f = np.zeros((T, dX))
    D = np.zeros((T, dX, dX))
    failed = np.zeros(max(T - 1, 0), dtype=bool)
    empty2, empty3 = np.zeros((0, 0)), np.zeros((0, 0, 0))
    if prior is None:
        mu0, Phi, second, scale, m, n0 = empty2, empty3, empty2, 0.0, 0.0, 0.0
    else:
        mu0, m, n0 = _float_array(prior.mu0), float(prior.m), float(prior.n0)
        packed = isinstance(prior, NIWPrior) and prior._moments is not None
        Phi = empty3 if packed else _float_array(prior.Phi)
        second, scale = prior._moments if packed else (empty2, 0.0)
        if (second.shape != (T - 1, dim * (dim + 1) // 2)) if packed else (Phi.shape != (T - 1, dim, dim)):
            raise ValueError(f"The prior's scatter does not have T - 1 = {T - 1} steps of {dim} × {dim}.")
    fit_steps(X, U, prior is not None, mu0, Phi, second, scale, m, n0, float(regularization), F, f, D, failed)
    for t in np.flatnonzero(failed):  # rare: the regularised block is not positive definite at t
        Y = np.concatenate([X[:, t:t + 1], U[:, t:t + 1], X[:, t + 1:t + 2]], axis=2)
        step_prior = None if prior is None else NIWPrior(prior.mu0[t:t + 1], prior.Phi[t:t + 1], prior.m, prior.n0)
        mean, cov = niw_map_covariance(Y, step_prior)
        Ft, ft, Dt = condition_gaussian(mean, cov, dX + dU, regularization)
        F[t], f[t], D[t] = Ft[0], ft[0], Dt[0]
    x0_mean, x0_cov = niw_map_covariance(X[:, :1], x0_prior)
    x0_cov = x0_cov[0]
    x0_cov[np.diag_indices(dX)] = np.maximum(np.diag(x0_cov), initial_state_var)
    return LinearGaussianDynamics(F, f, D, x0_mean[0], x0_cov)
