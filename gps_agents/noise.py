"""Exploration noise of the TVLG agents (reference/gps_codebase.md §2.15).

Standard-normal ε_t, optionally smoothed in time per action dimension with a Gaussian filter of width
``sigma`` steps and renormalised to unit variance, as the original's ``smooth_noise``. The controller
then acts u_t = K_t x_t + k_t + L_t ε_t, and ε is recorded so updates can replay it. Smoothing makes the
noise temporally correlated, which the LQR/KL math does not model (the original says so too); PILQR
configurations turn it off.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d


def exploration_noise(rng: np.random.Generator, shape: tuple[int, ...], smooth: bool = True,
                      sigma: float = 2.0) -> np.ndarray:
    """Noise of shape ``(..., T, dU)``.

    :param rng: the agent's generator.
    :param shape: output shape; time is the second-to-last axis.
    :param smooth: Gaussian-filter each action dimension over time and renormalise.
    :param sigma: filter width in steps.
    """
    eps = rng.standard_normal(shape)
    if not smooth or sigma <= 0:
        return eps
    eps = gaussian_filter1d(eps, sigma, axis=-2, mode="nearest")
    return eps / np.maximum(eps.std(axis=-2, keepdims=True), 1e-12)
