"""Random SPD matrices and linear-Gaussian controllers for the tests."""

import numpy as np

from gps_agents.linear_gaussian import LinearGaussianController


def random_spd(rng, *shape, scale=1.0):
    A = rng.standard_normal((*shape, shape[-1]))
    return scale * (A @ np.swapaxes(A, -1, -2) / shape[-1] + 0.3 * np.eye(shape[-1]))


def random_controller(rng, T, dX, dU, scale=0.5):
    return LinearGaussianController.from_covariance(scale * rng.standard_normal((T, dU, dX)), rng.standard_normal((T, dU)),
                                                    random_spd(rng, T, dU, scale=0.3))
