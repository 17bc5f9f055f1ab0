"""MDGPS persistence: saving and loading an agent (safely: pickled content is refused), and checkpoints that resume
a run exactly, also under a changed constructor setting."""

import io
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from resume_helpers import reference_and_resumed

import envs  # noqa: F401
from gps_agents import MDGPS
from gps_agents.save_util import UnsafeOrCorruptFileError

FAST_POLICY = {"net_arch": [32, 32], "iterations": 200}

def test_save_load_round_trip_gives_identical_predictions(tmp_path):
    agent = MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=2, seed=1, policy_kwargs=FAST_POLICY)
    agent.learn(2 * 4 * 2 * 100)
    agent.save(tmp_path / "mdgps")
    loaded = MDGPS.load(tmp_path / "mdgps")
    obs = np.random.default_rng(0).standard_normal((7, 4))
    np.testing.assert_array_equal(agent.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    for seed in (0, 1):  # the stochastic policy too: the same noise gives the same actions
        th.manual_seed(seed)
        a = agent.predict(obs)[0]
        th.manual_seed(seed)
        np.testing.assert_array_equal(a, loaded.predict(obs)[0])
    assert loaded.policy.net[0].weight.shape == (32, 4) and loaded.hyper == agent.hyper
    np.testing.assert_array_equal(loaded.controllers.K, agent.controllers.K)


def test_save_load_keeps_the_weight_average_that_predict_acts_with(tmp_path):
    policy_kwargs = {**FAST_POLICY, "average_rate": 0.5}
    agent = MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=2, seed=1, policy_kwargs=policy_kwargs)
    agent.learn(3 * 4 * 2 * 100)
    agent.save(tmp_path / "mdgps")
    loaded = MDGPS.load(tmp_path / "mdgps")
    obs = np.random.default_rng(0).standard_normal((7, 4))
    acted = loaded.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(acted, agent.predict(obs, deterministic=True)[0])
    low, high = agent.action_space.low, agent.action_space.high
    np.testing.assert_allclose(acted, np.clip(agent.policy.mean_actions(obs, averaged=True), low, high), rtol=1e-6)
    assert not np.allclose(acted, np.clip(agent.policy.mean_actions(obs), low, high))  # the average, not the last fit
    assert int(loaded.policy.averaged_fits) == int(agent.policy.averaged_fits) == 3


def test_pickled_content_in_a_saved_mdgps_is_refused(tmp_path):
    agent = MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), num_samples=2, seed=1, policy_kwargs=FAST_POLICY)
    agent.save(tmp_path / "good.zip")
    payload = np.empty(1, dtype=object)
    payload[0] = {"not": "an array"}
    buffer, npz = io.BytesIO(), io.BytesIO()
    np.save(buffer, payload, allow_pickle=True)
    with zipfile.ZipFile(tmp_path / "good.zip") as src, zipfile.ZipFile(npz, "w") as arrays:
        with zipfile.ZipFile(io.BytesIO(src.read("arrays.npz"))) as good:
            for name in good.namelist():
                arrays.writestr(name, buffer.getvalue() if name == "policy/net.0.weight.npy" else good.read(name))
        meta = src.read("meta.json")
    with zipfile.ZipFile(tmp_path / "crafted.zip", "w") as dst:
        dst.writestr("meta.json", meta)
        dst.writestr("arrays.npz", npz.getvalue())
    with pytest.raises(UnsafeOrCorruptFileError, match="pickled"):
        MDGPS.load(tmp_path / "crafted.zip")


@pytest.mark.parametrize("local, rule, history", [("lqr_flm", "laplace", 1), ("lqr_flm", "mc", 1),
                                                  ("pilqr", "res_percent", 1), ("lqr_flm", "laplace", 3)])
def test_checkpoint_resumes_exactly(local, rule, history, tmp_path):
    kwargs = {"local": local, "step_rule": rule, "num_samples": 3, "seed": 5, "prior_max_samples": 6,
              "policy_kwargs": FAST_POLICY, "conditions": [0, 1], "s_step_history": history}
    reference, resumed = reference_and_resumed(MDGPS, lambda: gym.make("gps/DoubleIntegrator-v0"), kwargs,
                                               2 * 3 * 100, tmp_path)
    np.testing.assert_array_equal(resumed.controllers.K, reference.controllers.K)
    np.testing.assert_array_equal(resumed.step_mult, reference.step_mult)
    for (name, a), b in zip(reference.policy.state_dict().items(), resumed.policy.state_dict().values(), strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy(), err_msg=name)


def test_resume_with_a_raised_step_floor_continues_the_checkpoint_under_the_new_floor(tmp_path):
    """scripts/door_recovery.py branches a run this way: the checkpoint's controllers and network are kept, the
    constructor override replaces PILQR's floor schedule, and the next update's multipliers respect it."""
    kwargs = {"local": "pilqr", "step_rule": "res_percent", "num_samples": 3, "seed": 5, "prior_max_samples": 6,
              "policy_kwargs": FAST_POLICY, "conditions": [0, 1]}
    first = MDGPS(env=gym.make("gps/DoubleIntegrator-v0"), **kwargs)
    first.learn(2 * 3 * 100)
    first.save_checkpoint(tmp_path / "run.zip")
    resumed = MDGPS.resume(tmp_path / "run.zip", env=gym.make("gps/DoubleIntegrator-v0"), min_step_mult=[2.0, 3.0])
    np.testing.assert_array_equal(resumed.controllers.K, first.controllers.K)
    np.testing.assert_allclose(resumed.min_mult_schedule[[0, -1]], [2.0, 3.0])
    assert np.any(first.step_mult < 2.0)  # the floor is new to this run
    resumed.learn(2 * 3 * 100, reset_num_timesteps=False)
    assert np.all(resumed.step_mult >= resumed.min_mult_schedule - 1e-12)
