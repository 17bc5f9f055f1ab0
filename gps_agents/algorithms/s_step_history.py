"""The states MDGPS's S-step fits the network at: this iteration's samples and, optionally, those of the iterations
before it, relabelled with the new controllers.

The S-step minimises Σ_t E_{x_t}[KL(π_θ(u|o_t) ‖ p(u|x_t))], which the original estimates at the current iteration's
sampled states alone (from the controllers, or from the network with ``sample_on_policy``). With a history of k
iterations the states of the k − 1 iterations before are added, as DAgger aggregates its data (Ross et al. 2011):
every state gets the *new* controllers' mean action and precision, so the loss per state is the same, taken over a
wider and older state distribution that changes less from one iteration to the next. Why it was tried: on Door a
blind network refitted on 80 fresh trajectories per iteration swings between opening the door from all four
training positions and from two. It did not help there (results/mdgps_Door-v0.md, the Reading's first bullet).
"""

from __future__ import annotations

import numpy as np

from gps_agents.algorithms.base import whole_number


class StateHistory:
    """The sampled states ``X (M, N, T, dX)`` and observations ``obs (M, N, T, dO)`` of the iterations before this
    one that the next S-steps still fit at.

    :param iterations: how many iterations' samples an S-step sees, its own included (1: the original's).
    """

    def __init__(self, iterations: int = 1) -> None:
        self.iterations = whole_number(iterations, "s_step_history", 1, "iterations; 1: this iteration's samples only")
        self.kept: list[tuple[np.ndarray, np.ndarray]] = []  #: (X, obs) per earlier iteration, the oldest first

    def with_current(self, X: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This iteration's states after those kept from before, stacked on the sample axis; keeps the last
        ``iterations − 1`` (this one's included) for the next S-step."""
        if self.iterations == 1:
            return X, obs
        pairs = [*self.kept, (np.array(X), np.array(obs))]
        self.kept = self._newest(pairs)
        return np.concatenate([p[0] for p in pairs], axis=1), np.concatenate([p[1] for p in pairs], axis=1)

    def arrays(self, prefix: str = "s_step_history/") -> dict[str, np.ndarray]:
        """What a resume checkpoint keeps: the stored states, oldest first."""
        out = {}
        for i, (X, obs) in enumerate(self.kept):
            out[f"{prefix}X{i}"], out[f"{prefix}obs{i}"] = X, obs
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray], prefix: str = "s_step_history/") -> None:
        """Restore what :meth:`arrays` returned, as many of the newest as this history keeps (a checkpoint made
        with a longer one, or with none, is fine)."""
        count = sum(1 for name in arrays if name.startswith(f"{prefix}X"))
        pairs = [(np.asarray(arrays[f"{prefix}X{i}"]), np.asarray(arrays[f"{prefix}obs{i}"])) for i in range(count)]
        self.kept = self._newest(pairs)

    def _newest(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """The last ``iterations − 1`` of ``pairs``: what the next S-step adds to its own (none for 1)."""
        return pairs[max(0, len(pairs) - (self.iterations - 1)):]
