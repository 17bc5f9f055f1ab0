"""Quadratic cost models along samples (reference/gps_codebase.md §2.1).

The env's cost derivatives at each sample point ŷ = [x; u] are re-expressed as one quadratic in
absolute coordinates, l(y) ≈ cc + cvᵀy + ½ yᵀ Cm y, with cc = l − (lᵀŷ) + ½ ŷᵀ Cm ŷ and cv = ∇l − Cm ŷ,
then averaged over the samples of a condition. This is the surrogate every LQR-based update optimises.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class QuadraticCost(NamedTuple):
    """l_t(y) ≈ cc_t + cv_tᵀ y + ½ yᵀ Cm_t y (leading batch axes allowed)."""

    cc: np.ndarray  #: ``(..., T)``
    cv: np.ndarray  #: ``(..., T, n)``
    Cm: np.ndarray  #: ``(..., T, n, n)``


def quadratic_expansion(terms, X: np.ndarray, U: np.ndarray) -> QuadraticCost:
    """Average absolute-coordinate quadratic of the cost around N samples.

    :param terms: ``(l, lx, lu, lxx, luu, lux)`` with leading shape ``(N, T)`` (the env's ``cost(X, U)``).
    :param X: states ``(N, T, dX)``.
    :param U: actions ``(N, T, dU)``.
    """
    l, lx, lu, lxx, luu, lux = terms
    Y = np.concatenate([X, U], axis=-1)
    Cm = np.concatenate([np.concatenate([lxx, np.swapaxes(lux, -1, -2)], -1), np.concatenate([lux, luu], -1)], -2)
    grad = np.concatenate([lx, lu], axis=-1)
    CmY = np.einsum("ntij,ntj->nti", Cm, Y)
    cv = grad - CmY
    cc = l - np.einsum("nti,nti->nt", grad, Y) + 0.5 * np.einsum("nti,nti->nt", Y, CmY)
    return QuadraticCost(cc.mean(0), cv.mean(0), Cm.mean(0))
