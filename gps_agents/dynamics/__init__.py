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

Modules: :mod:`~gps_agents.dynamics.fit` (the NIW fit), :mod:`~gps_agents.dynamics.gmm_prior` (the prior),
:mod:`~gps_agents.dynamics.kernels` (their compiled per-step loops). A condition's fit (the prior at every step,
then the MAP regression and conditioning at every step) runs as a few whole-array matmuls plus one compiled loop
over time (timings: results/insertion.md, "Dynamics fit, one condition").
"""

from gps_agents.dynamics.fit import (
    FitError,
    FitWarning,
    LinearGaussianDynamics,
    NIWPrior,
    condition_gaussian,
    fit_dynamics,
    niw_map_covariance,
)
from gps_agents.dynamics.gmm_prior import GMMPrior, mixture_fitting

__all__ = ["FitError", "FitWarning", "GMMPrior", "LinearGaussianDynamics", "NIWPrior", "condition_gaussian",
           "fit_dynamics", "mixture_fitting", "niw_map_covariance"]
