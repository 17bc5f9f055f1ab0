"""A quadratic cost fitted to the rewards of the agent's own samples, for envs without cost derivatives.

The LQR-based agents (LQR-FLM, PILQR, MDGPS, GPS) optimise a quadratic model of the cost around their samples.
A ``gps/*`` env gives it exactly, from its ``cost(X, U)`` derivatives (:func:`gps_agents.cost.quadratic_expansion`).
A foreign Gymnasium env gives only rewards; this module fits the same :class:`~gps_agents.cost.QuadraticCost`
to the per-step costs ℓ = −r_t that the samples recorded (DESIGN.md: "cost learned from rewards").

The model, per condition m, is one quadratic in y = [x; u], the same at every step:

    ℓ_m(y) ≈ c_m + b_mᵀ z + ½ zᵀ H_m z,    z = (y − μ) / σ,

fitted by least squares to the (y, ℓ) pairs of the last ``iterations`` iterations of that condition (every step of
every sample), in the standardised coordinates z (μ, σ over all the points, so the ridge treats every dimension
alike). The per-condition fits are pulled towards the fit pooled over all conditions with weight
``condition_strength`` (a condition's reward may depend on what the state does not show, e.g. a target, so each
condition keeps its own fit; pooling lends it the others' data where its own is thin). Why time-invariant: Gymnasium
rewards are functions of the state and action, and a per-step fit would have M·N·(iterations) points for
(n+1)(n+2)/2 coefficients; a time-varying cost (a final-step weight) is better given as the env's ``cost``.
Why ``convex`` (H clipped to its positive semi-definite part, the default): a least-squares quadratic through
samples of a non-quadratic reward has directions of negative curvature that the samples never reached, in which
the LQR surrogate is unbounded; the KL-bounded step would have to raise η to hide them.

PILQR's PI2 half then corrects what the quadratic misses: its residual is the recorded cost minus this model.
The fit costs O(S·T·P²) per condition for S samples of T steps and P = (n+1)(n+2)/2 coefficients.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gps_agents.cost import QuadraticCost

COST_MODES = ("auto", "env", "learned")


def quadratic_features(Z: np.ndarray) -> np.ndarray:
    """[1, z, z_i z_j for i ≤ j] of points ``(..., n)``: ``(..., 1 + n + n(n+1)/2)``."""
    n = Z.shape[-1]
    i, j = np.triu_indices(n)
    return np.concatenate([np.ones((*Z.shape[:-1], 1)), Z, Z[..., i] * Z[..., j]], axis=-1)


def coefficients_to_quadratic(theta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split coefficients of :func:`quadratic_features` into (c, b, H) with f(z) = c + bᵀz + ½ zᵀHz."""
    i, j = np.triu_indices(n)
    H = np.zeros((*theta.shape[:-1], n, n))
    H[..., i, j] = theta[..., 1 + n:]
    H = H + np.swapaxes(H, -1, -2)  # the diagonal doubles: ½·2θ_ii z_i² = θ_ii z_i²
    return theta[..., 0], theta[..., 1:1 + n], H


def psd_part(H: np.ndarray) -> np.ndarray:
    """The nearest positive semi-definite matrix (eigenvalues clipped at 0) of symmetric ``(..., n, n)``."""
    w, V = np.linalg.eigh(H)
    return np.einsum("...ij,...j,...kj->...ik", V, np.maximum(w, 0.0), V)


def fit_quadratic_cost(Y: np.ndarray, cost: np.ndarray, condition_strength: float = 1.0, ridge: float = 1e-3,
                       convex: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares quadratic of the cost per condition, in absolute coordinates.

    :param Y: points [x; u] ``(M, K, n)`` (K points per condition).
    :param cost: their costs ``(M, K)``.
    :param condition_strength: weight of the pooled fit as each condition's prior, per point (0: independent fits).
    :param ridge: ridge on every coefficient but the constant, per point, in standardised coordinates (> 0).
    :param convex: keep only the positive semi-definite part of each Hessian (clipped in the standardised
        coordinates, where every dimension has unit spread, over the dimensions that vary within the condition).
    :returns: ``(cc, cv, Cm)`` of shapes ``(M,)``, ``(M, n)``, ``(M, n, n)``: ℓ(y) ≈ cc + cvᵀy + ½ yᵀ Cm y.
    """
    M, K, n = Y.shape
    mu, sigma = Y.reshape(-1, n).mean(0), Y.reshape(-1, n).std(0)
    sigma = np.where(sigma > 1e-12 * max(1.0, float(np.abs(mu).max())), sigma, 1.0)  # constant dimensions
    scale = float(cost.std()) or 1.0
    offset = float(cost.mean())
    Z = (Y - mu) / sigma
    Phi = quadratic_features(Z)  # (M, K, P)
    target = (cost - offset) / scale
    P = Phi.shape[-1]
    penalty = np.eye(P)
    penalty[0, 0] = 0.0  # the constant is free
    gram = np.einsum("mkp,mkq->mpq", Phi, Phi)
    moment = np.einsum("mkp,mk->mp", Phi, target)
    pooled = np.linalg.solve(gram.sum(0) + ridge * M * K * penalty, moment.sum(0))
    prior = condition_strength * K
    theta = np.linalg.solve(gram + (prior + ridge * K) * penalty,
                            (moment + prior * penalty @ pooled)[..., None])[..., 0]
    c, b, H = coefficients_to_quadratic(theta, n)
    # A dimension constant within a condition (a target in the state) is collinear with the constant there: only its
    # ridge sets H_tt while its cross terms H_ti carry the cost, so H is indefinite and clipping it would move the
    # minimum. Fold such dimensions into b and c at their value, and clip what varies.
    fixed = Z.std(axis=1) < 1e-9  # (M, n)
    for m in np.flatnonzero(fixed.any(axis=1)):
        f, v = fixed[m], ~fixed[m]
        kappa = Z[m, 0, f]
        c[m] += b[m, f] @ kappa + 0.5 * kappa @ H[m][np.ix_(f, f)] @ kappa
        b[m, v] += H[m][np.ix_(v, f)] @ kappa
        b[m, f] = 0.0
        H[m][f, :] = 0.0
        H[m][:, f] = 0.0
    if convex:
        H = psd_part(H)
    c, b, H = c * scale + offset, b * scale, H * scale
    # back from z = (y − μ)/σ: Cm = S⁻¹HS⁻¹, cv = S⁻¹b − Cm μ, cc = c − bᵀS⁻¹μ + ½ μᵀCm μ
    Cm = H / sigma[:, None] / sigma[None, :]
    cv = b / sigma - Cm @ mu
    cc = c - b @ (mu / sigma) + 0.5 * np.einsum("i,mij,j->m", mu, Cm, mu)
    return cc, cv, Cm


class LearnedQuadraticCost:
    """The agent's quadratic cost model learned from its samples' rewards (see the module docstring).

    :param num_conditions: M.
    :param iterations: how many of the latest iterations' samples the fit uses (older ones are dropped: the model
        is a local one, and the controllers move).
    :param condition_strength: weight of the fit pooled over conditions in each condition's fit, per point.
    :param ridge: ridge on the coefficients, per point, in standardised coordinates (> 0). Why 1e-3: in probes with a
        throwaway script, before constant dimensions were folded in, LQR-FLM on Gymnasium's Reacher-v5 (3 seeds, 25
        iterations) ended at episode costs 6.3–10.2 with 1e-4, 6.5–7.4 with 1e-3 and 6.6–7.4 with 1e-2; on
        Pusher-v5 (1 seed, 30 iterations) 36.5 with 1e-4 and 40.7 with 1e-2. Not retuned since.
    :param convex: keep only the positive semi-definite part of each Hessian.
    """

    def __init__(self, num_conditions: int, iterations: int = 3, condition_strength: float = 1.0,
                 ridge: float = 1e-3, convex: bool = True) -> None:
        self.num_conditions = int(num_conditions)
        self.iterations = int(iterations)
        self.condition_strength = float(condition_strength)
        self.ridge = float(ridge)
        self.convex = bool(convex)
        self._points: list[tuple[np.ndarray, np.ndarray]] = []  # per iteration: Y (M, N, T, n), cost (M, N, T)

    @staticmethod
    def check_kwargs(kwargs: dict[str, Any] | None) -> dict[str, Any]:
        """Validated ``cost_kwargs`` of an agent (the arguments of this class but ``num_conditions``)."""
        kwargs = dict(kwargs or {})
        allowed = {"iterations", "condition_strength", "ridge", "convex"}
        unknown = set(kwargs) - allowed
        if unknown:
            raise ValueError(f"Unknown cost_kwargs {sorted(unknown)}; the learned cost takes {sorted(allowed)}.")
        iterations = kwargs.get("iterations", 1)
        if not isinstance(iterations, int | np.integer) or isinstance(iterations, bool) or iterations < 1:
            raise ValueError(f"cost_kwargs['iterations'] must be a whole number ≥ 1, got {iterations!r}.")
        if "condition_strength" in kwargs and not float(kwargs["condition_strength"]) >= 0:
            raise ValueError(f"cost_kwargs['condition_strength'] must be ≥ 0, got {kwargs['condition_strength']}.")
        if "ridge" in kwargs and not float(kwargs["ridge"]) > 0:
            raise ValueError(f"cost_kwargs['ridge'] must be > 0, got {kwargs['ridge']}: without it the fit is singular "
                             "wherever the samples do not span every quadratic term (a constant state dimension).")
        if not isinstance(kwargs.get("convex", True), bool):
            raise ValueError(f"cost_kwargs['convex'] must be True or False, got {kwargs['convex']!r}.")
        return kwargs

    def add(self, X: np.ndarray, U: np.ndarray, cost: np.ndarray) -> None:
        """Add one iteration's samples: states ``(M, N, T, dX)``, actions ``(M, N, T, dU)``, costs ``(M, N, T)``."""
        if X.shape[0] != self.num_conditions:
            raise ValueError(f"Expected samples of {self.num_conditions} conditions, got {X.shape[0]}.")
        self._points.append((np.concatenate([X, U], axis=-1), np.asarray(cost, dtype=np.float64)))
        del self._points[:-self.iterations]

    def fit(self) -> QuadraticCost:
        """The quadratic of every condition, repeated over the steps: ``(M, T, ...)``."""
        if not self._points:
            raise RuntimeError("The learned cost has no samples yet: call add() first.")
        Y = np.concatenate([p[0] for p in self._points], axis=1)  # (M, S, T, n)
        cost = np.concatenate([p[1] for p in self._points], axis=1)
        M, S, T, n = Y.shape
        cc, cv, Cm = fit_quadratic_cost(Y.reshape(M, S * T, n), cost.reshape(M, S * T), self.condition_strength,
                                        self.ridge, self.convex)
        return QuadraticCost(np.repeat(cc[:, None], T, 1), np.repeat(cv[:, None], T, 1),
                             np.repeat(Cm[:, None], T, 1))

    # ------------------------------------------------------------------ persistence (resume checkpoints)
    def state_arrays(self) -> dict[str, np.ndarray]:
        arrays = {}
        for k, (Y, cost) in enumerate(self._points):
            arrays[f"Y{k}"], arrays[f"cost{k}"] = Y, cost
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        count = sum(1 for name in arrays if name.startswith("Y"))
        self._points = [(np.array(arrays[f"Y{k}"]), np.array(arrays[f"cost{k}"])) for k in range(count)]
