"""Recall, an option of on-policy ``MDGPS`` (``recall_lost=True``): a training condition the network has lost is
sampled, every other iteration, from the last controllers under which the network had solved it.

Why: on Door (PILQR-MDGPS sampling from the network, results/mdgps_Door-v0_recovery.md) a training position lost
late in a run stays lost. At the iteration it is lost, the controllers' mean fails it as the network does: each
C-step is bounded to the network's linearisation around the network's own failing samples, so the teacher follows
the network off the handle. A larger step or sampling from those controllers did not bring it back. Off-policy
samples from controllers that still solve the condition put the C-step and the S-step back on states where it is
solved, as in the off-policy MDGPS of the original, for that condition only.

The rule, per condition and on-policy iteration, reads the first of its N samples, which is drawn without noise:
the mean action of the fitted network, the one that samples on-policy (so the memory costs no episodes beyond
training's, and exploration noise that fails a noisy sample is not taken for a lost condition):

* the noise-free sample succeeds: remember the controllers that iteration's C-step made for the condition (within
  ε of a network that solves it);
* it fails and the condition has a memory: the next iteration samples it from the remembered controllers (with
  their noise, the first sample again without), and their samples are what its C-step and the S-step use; the
  iteration after that samples it from the network again, to see whether it is back.

Why the first sample is noise-free: a first version read the share of noisy samples that succeed (lost: none of 20;
solved: half), and on Door seed 7 it recalled a position whose noisy samples all failed while the network itself
still opened the door; the recalled samples then cost that run two training positions (a run stopped at 2600
episodes per condition and not kept).

An env without ``info["is_success"]`` gives the rule nothing to go on: nothing is recalled.

Measured, and not a fix (Door, the deep variant's seeds 7 and 10, whose bench runs lost position 1 late; variant
``door_pilqr_decay_onpolicy1000_avg_deep_recall``, results/mdgps_Door-v0.md): recalls began at 1440 and 1080 episodes
per condition, 71 and 43 in all, and the evaluations after 2000 that open all 4 training positions fell from 15 to 2
and from 11 to 4 of 25. The probe reads the fitted network, while ``predict`` acts with the running average of its
weights where ``average_rate`` is set, and the two differ (at seed 7's branch point the fitted network failed
position 3, which the averaged one opened), so the rule can recall where the evaluated network still succeeds.
"""

from __future__ import annotations

import numpy as np

from gps_agents.linear_gaussian import (
    CONTROLLER_FIELDS,
    LinearGaussianController,
    controller_arrays,
    controller_from_arrays,
)
from gps_agents.sampling import ControllerFn, TrajectorySamples, linear_gaussian_actions

PROBE = 0  #: the sample of each condition drawn without noise, whose success the rule reads


def with_conditions_of(base: LinearGaussianController, other: LinearGaussianController,
                       conditions: np.ndarray) -> LinearGaussianController:
    """``base`` with the ``(M,)`` boolean mask's conditions taken from ``other`` (both ``(M, T, ...)``)."""
    fields = []
    for name in CONTROLLER_FIELDS:
        a = np.array(getattr(base, name))
        a[conditions] = getattr(other, name)[conditions]
        fields.append(a)
    return LinearGaussianController(*fields)


class MDGPSRecall:
    """The recall rule's state and its three hooks into an MDGPS iteration (see the module docstring)."""

    def _setup_recall(self) -> None:
        M = self.task.num_conditions
        self.recall_memory: LinearGaussianController | None = None  # (M, ...); valid where recall_known
        self.recall_known = np.zeros(M, dtype=bool)
        self.recalling = np.zeros(M, dtype=bool)  # the conditions the coming iteration samples from the memory
        self.recalled_total = 0  # (condition, iteration) pairs sampled from the memory so far

    @property
    def _recall_on(self) -> bool:
        """Whether the rule runs: ``recall_lost`` (GPS, an MDGPS subclass with hyperparameters of its own, has none)."""
        return bool(self.hyper.get("recall_lost"))

    def _recall_noise(self, noise: np.ndarray) -> np.ndarray:
        """The iteration's standard-normal noise ``(M, N, T, dU)`` with the probe sample's set to zero."""
        noise = np.array(noise)
        noise[:, PROBE] = 0.0
        return noise

    def _recall_actions(self, act: ControllerFn) -> ControllerFn:
        """The iteration's action function: ``act`` (the network's) except on the recalled conditions."""
        if not self.recalling.any():
            return act
        recalled, remembered = self.recalling.copy(), linear_gaussian_actions(self.recall_memory)

        def act_recalling(cond: np.ndarray, t: int, x: np.ndarray, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
            u = np.array(act(cond, t, x, obs, eps))
            rows = recalled[cond]
            if rows.any():
                u[rows] = remembered(cond[rows], t, x[rows], obs[rows], eps[rows])
            return u

        return act_recalling

    def _recall_sampler(self, sampler: LinearGaussianController) -> LinearGaussianController:
        """The controllers that drew this iteration's samples: ``sampler`` with the recalled conditions' memory."""
        if not self.recalling.any():
            return sampler
        return with_conditions_of(sampler, self.recall_memory, self.recalling)

    def _recall_after_update(self, samples: TrajectorySamples, new: LinearGaussianController) -> dict[str, float]:
        """Remember the conditions the network solved, and pick the ones the next iteration recalls."""
        recalled = self.recalling.copy()
        success = np.asarray(samples.success, dtype=np.float64)  # (M, N); NaN without is_success: never 0 nor solved
        from_network = ~recalled
        solved = from_network & (success[:, PROBE] == 1.0)
        if solved.any():
            self.recall_memory = with_conditions_of(new if self.recall_memory is None else self.recall_memory, new,
                                                    solved)
            self.recall_known |= solved
        lost = from_network & self.recall_known & (success[:, PROBE] == 0.0)
        self.recalling = lost  # a recalled condition goes back to the network the iteration after
        self.recalled_total += int(recalled.sum())
        return {"train/recalled": float(recalled.sum()), "train/recalled_total": float(self.recalled_total)}

    def _recall_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"recall/known": self.recall_known.copy(), "recall/recalling": self.recalling.copy(),
                  "recall/total": np.array(self.recalled_total)}
        if self.recall_memory is not None:
            arrays.update(controller_arrays(self.recall_memory, "recall/memory/"))
        return arrays

    def _load_recall_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if "recall/known" not in arrays:
            return
        self.recall_known = np.asarray(arrays["recall/known"], dtype=bool)
        self.recalling = np.asarray(arrays["recall/recalling"], dtype=bool)
        self.recalled_total = int(arrays["recall/total"])
        if "recall/memory/K" in arrays:
            self.recall_memory = controller_from_arrays(arrays, "recall/memory/")
