"""MDGPS's recall_lost: a condition the network lost is sampled from the controllers it was last solved under."""

import copy
import types

import gymnasium as gym
import numpy as np
import pytest
from helpers_random import random_controller

import envs  # noqa: F401
from gps_agents import MDGPS
from gps_agents.algorithms.mdgps_recall import with_conditions_of
from gps_agents.linear_gaussian import LinearGaussianController

FAST_POLICY = {"net_arch": [16], "iterations": 50}


def recall_agent(**kwargs):
    return MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=3, conditions=[0, 1, 2], seed=3,
                 sample_on_policy=True, recall_lost=True, policy_kwargs=FAST_POLICY, prior_max_samples=6, **kwargs)


def stacked_controllers(rng, M, T, dX, dU):
    """M random controllers as one ``(M, T, ...)`` controller."""
    parts = [random_controller(rng, T, dX, dU) for _ in range(M)]
    return LinearGaussianController.from_covariance(*(np.stack([getattr(c, name) for c in parts])
                                                      for name in ("K", "k", "cov")))


def samples_with(success):
    return types.SimpleNamespace(success=np.asarray(success, dtype=np.float64))


def test_with_conditions_of_takes_the_masked_conditions_and_copies():
    rng = np.random.default_rng(0)
    a, b = stacked_controllers(rng, 3, 4, 2, 1), stacked_controllers(rng, 3, 4, 2, 1)
    mixed = with_conditions_of(a, b, np.array([False, True, False]))
    np.testing.assert_array_equal(mixed.K[1], b.K[1])
    np.testing.assert_array_equal(mixed.chol[[0, 2]], a.chol[[0, 2]])
    mixed.k[0] += 1.0
    assert not np.array_equal(mixed.k[0], a.k[0])  # a copy, not a view of a


def test_the_rule_reads_the_noise_free_sample_remembers_solved_conditions_and_recalls_lost_ones_once():
    agent = recall_agent()
    rng = np.random.default_rng(1)
    T, dX, dU = agent.task.horizon, agent.task.state_dim, agent.task.action_dim
    first, second = stacked_controllers(rng, 3, T, dX, dU), stacked_controllers(rng, 3, T, dX, dU)
    # condition 0's noise-free sample succeeds, 1's fails (its noisy ones succeed), 2 reports no success
    agent._recall_after_update(samples_with([[1, 0, 0], [0, 1, 1], [np.nan] * 3]), first)
    assert agent.recall_known.tolist() == [True, False, False] and not agent.recalling.any()
    np.testing.assert_array_equal(agent.recall_memory.K[0], first.K[0])
    # then every noise-free sample fails: only 0, which has a memory, is recalled next; 2 (NaN) never is
    values = agent._recall_after_update(samples_with([[0, 1, 1], [0, 0, 0], [np.nan] * 3]), second)
    assert agent.recalling.tolist() == [True, False, False] and values["train/recalled"] == 0
    # the recalled iteration's samples (from the memory) neither overwrite it nor recall again
    values = agent._recall_after_update(samples_with([[0, 0, 0], [0, 0, 0], [np.nan] * 3]), second)
    assert not agent.recalling.any() and values["train/recalled"] == 1 and values["train/recalled_total"] == 1
    np.testing.assert_array_equal(agent.recall_memory.K[0], first.K[0])


def test_the_first_sample_of_each_condition_is_the_networks_mean_action():
    agent = recall_agent()
    agent.learn(3 * 3 * 100)
    sampling_network = copy.deepcopy(agent.policy)  # the second iteration samples from it, then refits it
    agent.learn(3 * 3 * 100, reset_num_timesteps=False)
    s = agent.last_samples
    assert np.all(s.noise[:, 0] == 0) and np.all(np.abs(s.noise[:, 1:]).sum(axis=(-1, -2)) > 0)
    np.testing.assert_allclose(s.U[:, 0], sampling_network.mean_actions(s.obs[:, 0]), atol=1e-6)
    assert not np.allclose(s.U[:, 1], sampling_network.mean_actions(s.obs[:, 1]), atol=1e-3)


def test_recalled_conditions_act_with_the_memory_and_the_others_with_the_network():
    agent = recall_agent()
    rng = np.random.default_rng(2)
    T, dX, dU = agent.task.horizon, agent.task.state_dim, agent.task.action_dim
    agent.recall_memory = stacked_controllers(rng, 3, T, dX, dU)
    agent.recall_known[:] = True
    agent.recalling = np.array([False, True, False])

    def network(cond, t, x, obs, eps):
        return np.full((len(cond), dU), 7.0)

    act = agent._recall_actions(network)
    cond, x, eps = np.array([0, 1, 2, 1]), rng.normal(size=(4, dX)), rng.normal(size=(4, dU))
    u = act(cond, 5, x, x, eps)
    np.testing.assert_array_equal(u[[0, 2]], 7.0)
    M = agent.recall_memory
    for row in (1, 3):
        np.testing.assert_allclose(u[row], M.K[1, 5] @ x[row] + M.k[1, 5] + M.chol[1, 5] @ eps[row])
    sampler = agent._recall_sampler(stacked_controllers(rng, 3, T, dX, dU))
    np.testing.assert_array_equal(sampler.cov[1], M.cov[1])


def test_a_recall_run_resumes_exactly(tmp_path):
    steps = 3 * 3 * 100
    reference = recall_agent()
    reference.learn(4 * steps)
    first = recall_agent()
    first.learn(2 * steps)
    first.save_checkpoint(tmp_path / "run.zip")
    resumed = MDGPS.resume(tmp_path / "run.zip", env=gym.make("gps/DoubleIntegrator-v0"))
    resumed.learn(2 * steps, reset_num_timesteps=False)
    np.testing.assert_array_equal(resumed.controllers.K, reference.controllers.K)
    assert resumed.recall_known.tolist() == reference.recall_known.tolist()


def test_a_pending_recall_survives_the_checkpoint_and_is_sampled(tmp_path):
    first = recall_agent()
    first.learn(2 * 3 * 3 * 100)
    first.recalling[1] = first.recall_known[1] = True  # as if condition 1 had just been lost
    if first.recall_memory is None:
        first.recall_memory = first.controllers
    first.save_checkpoint(tmp_path / "run.zip")
    resumed = MDGPS.resume(tmp_path / "run.zip", env=gym.make("gps/DoubleIntegrator-v0"))
    assert resumed.recalling.tolist() == first.recalling.tolist()
    np.testing.assert_array_equal(resumed.recall_memory.K, first.recall_memory.K)
    resumed.learn(3 * 3 * 100, reset_num_timesteps=False)
    assert resumed.recalled_total == 1 and resumed.last_update_info["train/recalled"] == 1


def test_recall_needs_on_policy_sampling():
    with pytest.raises(ValueError, match="recall_lost only applies with sample_on_policy=True"):
        MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), recall_lost=True)
