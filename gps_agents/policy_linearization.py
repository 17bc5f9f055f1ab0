"""The linearisation π̄ of the global policy around the samples: the anchor of MDGPS's C-step.

Per time step, the network's mean actions π(o_{i,t}) are regressed on the states x_{i,t} (reference/gps_codebase.md
§2.11): the joint Gaussian of y = [x_t; π(o_t)] over the N samples gets the same normal-inverse-Wishart MAP as
the dynamics fit (:func:`~gps_agents.dynamics.niw_map_covariance`), and conditioning it
(:func:`~gps_agents.dynamics.condition_gaussian`) gives

    π̄_t(u | x) = N(K̄_t x + k̄_t, S_t + Σ_π),

with S_t the conditional covariance (how far the network is from linear in x over the samples) and Σ_π the
network's own covariance. The prior comes from a Gaussian mixture over (x_t, π(o_t)) tuples of the last
``max_samples`` trajectories (:class:`PolicyGMMPrior`, the original's ``PolicyPriorGMM``), with the network
re-evaluated on all of them at every update (it changes every S-step). Because the observation may carry less
than the state (a "blind" policy), π̄ is what the policy does *as a function of the state* near the samples.
"""

from __future__ import annotations

import numpy as np

from gps_agents.dynamics import GMMPrior, NIWPrior, condition_gaussian, niw_map_covariance
from gps_agents.linear_gaussian import LinearGaussianController

SAMPLE_MODES = ("add", "replace")


def linearize_policy(X: np.ndarray, policy_mean: np.ndarray, policy_var: np.ndarray, prior: NIWPrior | None = None,
                     regularization: float = 1e-8) -> LinearGaussianController:
    """π̄ from one condition's samples.

    :param X: states ``(N, T, dX)``.
    :param policy_mean: the network's mean actions at those samples ``(N, T, dU)``.
    :param policy_var: the network's diagonal variance σ² ``(dU,)``.
    :param prior: NIW prior per step over [x_t; π(o_t)] (``T`` steps), or ``None`` for plain regression (which needs
        N > dX samples spread in every state direction).
    :param regularization: added to the state block before conditioning (the original's 1e-8 at t = 0, where
        all samples of a condition share x_0; here at every step, for constant state entries such as a target).
    :returns: the linear-Gaussian policy ``(T, ...)``.
    """
    dX = X.shape[-1]
    mean, cov = niw_map_covariance(np.concatenate([X, policy_mean], axis=-1), prior)
    K, k, S = condition_gaussian(mean, cov, dX, regularization)
    return LinearGaussianController.from_covariance(K, k, S + np.diag(np.asarray(policy_var, dtype=np.float64)))


class PolicyGMMPrior(GMMPrior):
    """Sliding-window GMM over (x_t, π(o_t)) tuples of one condition, as a per-step NIW prior for :func:`linearize_policy`.

    :param max_clusters: upper bound on mixture components.
    :param min_samples_per_cluster: components = max(2, min(max_clusters, points // this)).
    :param max_samples: trajectories kept in the window (``"add"`` mode).
    :param strength: pseudo-observations the prior counts as.
    :param seed: seed of the mixture's initialisation.
    :param em_iterations: EM iterations per update (warm-started, as the dynamics prior).
    :param max_points: fit the mixture on at most this many tuples.
    :param mode: ``"add"`` keeps the last ``max_samples`` trajectories, ``"replace"`` only the current ones.
    """

    def __init__(self, max_clusters: int = 20, min_samples_per_cluster: int = 40, max_samples: int = 20,
                 strength: float = 1.0, seed: int | None = None, em_iterations: int = 100,
                 max_points: int | None = None, mode: str = "add") -> None:
        if mode not in SAMPLE_MODES:
            raise ValueError(f"Unknown policy sample mode {mode!r}; choose one of {SAMPLE_MODES}.")
        super().__init__(max_clusters, min_samples_per_cluster, max_samples, strength, seed, em_iterations, max_points)
        self.mode = mode
        self.obs: np.ndarray | None = None

    @staticmethod
    def tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """[x_t; π(o_t)] for every step ``(N, T, dX + dU)``."""
        return np.concatenate([X, U], axis=2)

    @staticmethod
    def _eval_points(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.concatenate([np.ones((*X.shape[:2], 1)), X, U], axis=2)

    def update_policy(self, X: np.ndarray, obs: np.ndarray, mean_actions) -> None:
        """Add trajectories to the window, evaluate the *current* network on all the window's observations and refit.

        :param X: states ``(N, T, dX)``.
        :param obs: observations ``(N, T, dO)``.
        :param mean_actions: the network's mean, ``obs (..., dO) -> (..., dU)``.
        """
        keep = self.max_samples if self.mode == "add" else len(X)
        self.X = X if self.X is None or self.mode == "replace" else np.concatenate([self.X, X])[-keep:]
        self.obs = obs if self.obs is None or self.mode == "replace" else np.concatenate([self.obs, obs])[-keep:]
        self.refresh(mean_actions)

    def refresh(self, mean_actions) -> None:
        """Re-evaluate the network on the window's observations and refit, adding nothing (after a further
        S-step on the same samples: the original's inner iterations of BADMM).

        :param mean_actions: the network's mean, ``obs (..., dO) -> (..., dU)``.
        """
        self.U = mean_actions(self.obs)
        self.refit()

    def state_arrays(self) -> dict[str, np.ndarray]:
        arrays = super().state_arrays()
        return {**arrays, "obs": self.obs} if arrays else arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super().load_state_arrays(arrays)
        if arrays:
            self.obs = arrays["obs"]
