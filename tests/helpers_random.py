"""Random SPD matrices and linear-Gaussian controllers for the tests."""

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController


def random_spd(rng, *shape, scale=1.0, jitter=0.3):
    """SPD matrices of ``shape`` (the last entry is n: ``(..., n, n)``), eigenvalues at least ``scale * jitter``."""
    A = rng.standard_normal((*shape, shape[-1]))
    return scale * (A @ np.swapaxes(A, -1, -2) / shape[-1] + jitter * np.eye(shape[-1]))


def random_controller(rng, T, dX, dU, scale=0.5, jitter=0.3):
    """A controller with gains of size ``scale``, unit feedforward and covariances ``random_spd(scale=0.3, jitter)``."""
    return LinearGaussianController.from_covariance(scale * rng.standard_normal((T, dU, dX)), rng.standard_normal((T, dU)),
                                                    random_spd(rng, T, dU, scale=0.3, jitter=jitter))
