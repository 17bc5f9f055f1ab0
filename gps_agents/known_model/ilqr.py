"""iLQR, iLQG and DDP on a known model (Li & Todorov 2004; Todorov & Li 2005; Tassa et al. 2012, 2014).

One iteration (Tassa's iLQG.m, read against the papers):

1. linearise the dynamics along the nominal (x̄, ū) and expand the cost to second order;
2. backward pass in deviation coordinates (δx, δu) with Levenberg-Marquardt μ on Q_uu, the action
   limits as a box QP per step (so the plan itself respects them; only the QP's free block of Q_uu + μI
   must be positive definite, Tassa et al. 2014) and, for ``"ddp"``, second-order dynamics terms;
   ``"ilqg"`` adds multiplicative control noise to the backward pass. It runs compiled on the model's own
   derivative blocks (:mod:`gps_agents.known_model.backward`);
3. line search: every step size α is rolled out at once, u = clip(ū + α k + K (x − x̄)); the candidate
   with the lowest cost is accepted if it lowers the cost;
4. Tassa's μ schedule (with its "momentum" dμ); stop when the relative cost change or the gradient
   mean_t max_j |k_tj| / (|ū_tj| + 1) is small, or μ exceeds its maximum.

The time axis follows the GPS convention: T states x_0..x_{T-1} and T actions; planning may start at
an absolute step ``t0`` (MPC replans the remaining horizon), and the cost of step t is the env's cost of
step t.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from gps_agents.known_model.backward import expansion_nonfinite, plan_backward
from gps_agents.known_model.model import KnownModel, ModelError
from gps_agents.known_model.rollout import closed_loop_rollout

METHODS = ("ilqr", "ilqg", "ddp")


@dataclass
class ILQROptions:
    """Solver settings; the defaults are Tassa's iLQG.m where it has one.

    :param method: ``"ilqr"`` (first-order dynamics), ``"ilqg"`` (plus multiplicative control noise in
        the backward pass) or ``"ddp"`` (plus second-order dynamics terms, where the model gives them).
    :param max_iter: iteration limit.
    :param tol_rel_cost: stop when an accepted step lowers the cost by less than this fraction.
    :param tol_grad: stop when mean_t max_j |k_tj|/(|ū_tj|+1) is below this and μ < 1e-5.
    :param alphas: line-search step sizes, evaluated as one batch.
    :param reg_init: initial μ.
    :param reg_factor: Tassa's λ factor.
    :param reg_min: below this μ becomes 0.
    :param reg_max: give up when μ exceeds this.
    :param control_noise: variance of the multiplicative control noise (``"ilqg"`` only).
    """

    method: str = "ilqr"
    max_iter: int = 100
    tol_rel_cost: float = 1e-7
    tol_grad: float = 1e-4
    alphas: np.ndarray = field(default_factory=lambda: 10.0 ** np.linspace(0.0, -3.0, 11))
    reg_init: float = 1.0
    reg_factor: float = 1.6
    reg_min: float = 1e-6
    reg_max: float = 1e10
    control_noise: float = 0.01

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"Unknown method {self.method!r}; choose one of {METHODS}.")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be positive, got {self.max_iter}.")
        self.alphas = np.asarray(self.alphas, dtype=np.float64)


@dataclass
class ILQRResult:
    """A solved plan: nominal trajectory, feedback gains and the controller's precision Q_uu."""

    X: np.ndarray  #: ``(T', dX)``
    U: np.ndarray  #: ``(T', dU)``
    K: np.ndarray  #: ``(T', dU, dX)``
    Quu: np.ndarray  #: ``(T', dU, dU)``
    cost: float
    cost_history: list[float]
    iterations: int
    converged: bool
    reason: str
    reg: float
    time_per_iteration_s: float


class _Regularisation:
    """Tassa's μ schedule with its 'momentum' dμ."""

    def __init__(self, opt: ILQROptions) -> None:
        self.opt = opt
        self.mu = opt.reg_init
        self.dmu = 1.0

    def increase(self) -> None:
        f = self.opt.reg_factor
        self.dmu = max(self.dmu * f, f)
        self.mu = max(self.mu * self.dmu, self.opt.reg_min)

    def decrease(self) -> None:
        f = self.opt.reg_factor
        self.dmu = min(self.dmu / f, 1.0 / f)
        self.mu = self.mu * self.dmu * (self.mu > self.opt.reg_min)

    @property
    def exhausted(self) -> bool:
        return self.mu > self.opt.reg_max


def _full_horizon(A: np.ndarray, t0: int) -> np.ndarray:
    """Pad a sub-horizon array (t0..T-1) with zeros in front so the env's cost sees absolute times."""
    if t0 == 0:
        return A
    return np.concatenate([np.zeros((*A.shape[:-2], t0, A.shape[-1])), A], axis=-2)


def trajectory_cost(model: KnownModel, X: np.ndarray, U: np.ndarray, t0: int = 0) -> np.ndarray:
    """Total cost of trajectories ``(..., T', ·)`` that start at absolute step t0 → ``(...)``."""
    lead = X.shape[:-2]
    Xf = _full_horizon(X.reshape(-1, *X.shape[-2:]), t0)
    Uf = _full_horizon(U.reshape(-1, *U.shape[-2:]), t0)
    l = model.cost_value(Xf, Uf)[:, t0:]
    return l.sum(-1).reshape(lead)


def rollout_open_loop(model: KnownModel, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States and (clipped) actions of an open-loop action sequence."""
    T, dU = U.shape
    zeros = np.zeros((T, dU, len(x0)))
    X, Uc = closed_loop_rollout(model, x0, np.zeros((T, len(x0))), U, zeros, np.zeros((T, dU)), np.ones(1))
    return X[0], Uc[0]


class _Expansion(NamedTuple):
    """Model and cost derivatives along a nominal trajectory, as the model returns them."""

    fx: np.ndarray  #: ``(T'-1, dX, dX)``
    fu: np.ndarray  #: ``(T'-1, dX, dU)``
    lx: np.ndarray  #: ``(T', dX)``
    lu: np.ndarray  #: ``(T', dU)``
    lxx: np.ndarray  #: ``(T', dX, dX)``
    luu: np.ndarray  #: ``(T', dU, dU)``
    lux: np.ndarray  #: ``(T', dU, dX)``
    hessians: tuple | None  #: ``(fxx, fux, fuu)`` over steps 0 … T'-2 (DDP), or ``None``


_NO_HESSIAN = np.zeros((0, 0, 0, 0))


def _contiguous(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _linearise(model: KnownModel, X: np.ndarray, U: np.ndarray, t0: int, method: str) -> _Expansion:
    """Dynamics Jacobians, cost derivatives and (for DDP, where the model has them) dynamics Hessians."""
    fx, fu = (_contiguous(a) for a in model.derivatives(X[:-1], U[:-1]))
    terms = model.cost(_full_horizon(X[None], t0), _full_horizon(U[None], t0))
    _, lx, lu, lxx, luu, lux = (_contiguous(a[0, t0:]) for a in terms)
    hess = model.hessians(X[:-1], U[:-1]) if method == "ddp" else None
    if hess is not None:
        hess = tuple(_contiguous(a) for a in hess)
    which, bad = expansion_nonfinite(fx, fu, lx, lu, lxx, luu, lux, *(hess or (_NO_HESSIAN,) * 3), hess is not None)
    if which >= 0:
        name = ("dynamics Jacobians", "cost derivatives", "cost gradients", "dynamics Hessians")[which]
        raise ModelError(f"The model returned non-finite {name} at step {t0 + bad}; planning cannot go on. "
                         "Check the model (or the plan's actions) for overflow.")
    return _Expansion(fx, fu, lx, lu, lxx, luu, lux, hess)


def _backward(e: _Expansion, mu: float, lower: np.ndarray, upper: np.ndarray, k_init: np.ndarray, noise: np.ndarray,
              U: np.ndarray):
    """One backward pass at μ → (ok, K, k, Q_uu + μI, expected reduction (Σ kᵀQ_u, ½ Σ kᵀQ_uu k))."""
    T, dU = U.shape
    K = np.zeros((T, dU, e.lx.shape[1]))
    k = k_init.copy()
    Quu = np.empty((T, dU, dU))
    dV = np.empty(2)
    fxx, fux, fuu = e.hessians if e.hessians is not None else (_NO_HESSIAN,) * 3
    status = plan_backward(e.fx, e.fu, e.lx, e.lu, e.lxx, e.luu, e.lux, fxx, fux, fuu, e.hessians is not None, noise, U,
                           lower, upper, True, mu, K, k, Quu, dV)
    return status < 0, K, k, Quu, dV


def _precision(Quu: np.ndarray) -> np.ndarray:
    """Q_uu + μI as a controller precision. Where DDP left it indefinite (possible only at steps where the
    box QP holds some actions at their limits, whose curvature it does not need), its eigenvalues are
    replaced by their absolute values, floored at 1e-8 of the largest, so that N(K x + k, Q_uu⁻¹) exists;
    iLQR's and iLQG's Q_uu + μI are positive definite and returned as they are."""
    w, V = np.linalg.eigh(Quu)
    bad = w.min(axis=-1) <= 0.0
    if not np.any(bad):
        return Quu
    out = Quu.copy()
    a = np.abs(w[bad])
    a = np.maximum(a, 1e-8 * a.max(axis=-1, keepdims=True))
    out[bad] = np.einsum("tij,tj,tkj->tik", V[bad], a, V[bad])
    return out


def ilqr(model: KnownModel, x0: np.ndarray, U_init: np.ndarray, options: ILQROptions | None = None,
         t0: int = 0, callback=None) -> ILQRResult:
    """Optimise an action sequence on a known model from x0.

    :param model: the known model (already set to the condition being planned).
    :param x0: start state ``(dX,)`` at absolute step ``t0``.
    :param U_init: initial actions ``(T − t0, dU)`` (clipped to the limits).
    :param options: :class:`ILQROptions`.
    :param t0: absolute step of x0 (MPC replans start later than 0).
    :param callback: optional ``f(iteration, cost, result_so_far_dict)``; return ``False`` to stop.
    :return: :class:`ILQRResult`; it never contains NaN actions.
    :raises ModelError: if the model's derivatives are not finite along the nominal trajectory.
    """
    opt = options or ILQROptions()
    x0 = np.asarray(x0, dtype=np.float64)
    X, U = rollout_open_loop(model, x0, np.clip(np.asarray(U_init, dtype=np.float64), model.action_low,
                                                 model.action_high))
    J = float(trajectory_cost(model, X, U, t0))
    if not np.isfinite(J):
        raise ModelError(f"The initial rollout from step {t0} has a non-finite cost ({J}); give finite initial "
                         "actions, or check the model.")
    T, dX = X.shape
    dU = U.shape[1]
    reg = _Regularisation(opt)
    noise = np.full(dU, opt.control_noise) if opt.method == "ilqg" else np.zeros(dU)
    K = np.zeros((T, dU, dX))
    k = np.zeros((T, dU))
    Quu = np.tile(np.eye(dU), (T, 1, 1))
    history = [J]
    converged, reason = False, "max_iter"
    started = time.perf_counter()
    it = 0
    expansion = None
    for it in range(1, opt.max_iter + 1):
        if expansion is None:  # after a rejected step the nominal is unchanged, and so is its expansion
            expansion = _linearise(model, X, U, t0, opt.method)
            lower, upper = model.action_low - U, model.action_high - U
        while True:  # backward pass, raising μ until the gains exist (Q_uu + μI positive definite where needed)
            ok, K_new, k_new, Quu_new, _ = _backward(expansion, reg.mu, lower, upper, k, noise, U)
            if ok:
                break
            reg.increase()
            if reg.exhausted:
                break
        if reg.exhausted:
            reason = "regularisation exceeded its maximum in the backward pass"
            break
        K, k, Quu = K_new, k_new, Quu_new
        grad = float(np.mean(np.max(np.abs(k) / (np.abs(U) + 1.0), axis=1)))
        if grad < opt.tol_grad and reg.mu < 1e-5:
            reg.decrease()
            converged, reason = True, "gradient"
            history.append(J)
            break
        Xs, Us = closed_loop_rollout(model, x0, X, U, K, k, opt.alphas)
        Js = trajectory_cost(model, Xs, Us, t0)
        Js = np.where(np.isfinite(Js) & np.all(np.isfinite(Us), axis=(1, 2)), Js, np.inf)
        best = int(np.argmin(Js))
        if Js[best] < J:
            improvement = J - Js[best]
            X, U, J = Xs[best], Us[best], float(Js[best])
            expansion = None
            reg.decrease()
            history.append(J)
            if improvement < opt.tol_rel_cost * abs(J):
                converged, reason = True, "cost"
                break
        else:
            reg.increase()
            history.append(J)
            if reg.exhausted:
                reason = "regularisation exceeded its maximum in the line search"
                break
        if callback is not None and callback(it, J, {"X": X, "U": U}) is False:
            reason = "callback"
            break
    elapsed = time.perf_counter() - started
    return ILQRResult(X=X, U=U, K=K, Quu=_precision(Quu), cost=J, cost_history=history, iterations=it, converged=converged,
                      reason=reason, reg=reg.mu, time_per_iteration_s=elapsed / max(it, 1))
