"""Nothing lost: a run killed between iterations resumes from its checkpoint and ends as an uninterrupted run."""

import os
import signal
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from gps_agents import LQRFLM
from gps_agents.save_util import UnsafeOrCorruptFileError

ENV_ID = "gps/DoubleIntegrator-v0"
KWARGS = {"num_samples": 3, "seed": 7, "prior_max_samples": 6}
STEPS_PER_ITERATION = 4 * 3 * 100

CHILD = textwrap.dedent("""
    import os, signal, sys
    import gymnasium as gym
    import envs
    from stable_baselines3.common.callbacks import BaseCallback
    from gps_agents import LQRFLM

    class CrashAfter(BaseCallback):
        def _on_rollout_start(self):
            if self.model.iteration == int(sys.argv[2]):
                os.kill(os.getpid(), signal.SIGKILL)  # dies like a killed job: no cleanup, no atexit
        def _on_step(self):
            return True

    agent = LQRFLM(env=gym.make("{env}"), **{kwargs})
    agent.enable_checkpoints(sys.argv[1])
    agent.learn(10 * {steps}, callback=CrashAfter())
""")


def test_killed_run_resumes_and_matches_the_uninterrupted_run(tmp_path):
    iterations, crash_at = 5, 3
    reference = LQRFLM(env=gym.make(ENV_ID), **KWARGS)
    reference.learn(iterations * STEPS_PER_ITERATION)

    checkpoint = tmp_path / "run.zip"
    code = CHILD.format(env=ENV_ID, kwargs=KWARGS, steps=STEPS_PER_ITERATION)
    child = subprocess.run([sys.executable, "-c", code, str(checkpoint), str(crash_at)], capture_output=True, text=True,
                           timeout=300)
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert checkpoint.exists() and not (tmp_path / ".run.zip.tmp").exists()

    resumed = LQRFLM.resume(checkpoint, env=gym.make(ENV_ID))
    assert resumed.iteration == crash_at and resumed.num_timesteps == crash_at * STEPS_PER_ITERATION
    resumed.learn((iterations - crash_at) * STEPS_PER_ITERATION, reset_num_timesteps=False)
    assert resumed.iteration == iterations
    for name in ("K", "k", "cov"):
        np.testing.assert_array_equal(getattr(resumed.controllers, name), getattr(reference.controllers, name))
    np.testing.assert_array_equal(resumed.eta, reference.eta)
    np.testing.assert_array_equal(resumed.step_mult, reference.step_mult)
    np.testing.assert_array_equal(resumed.last_samples.X, reference.last_samples.X)


def test_a_plain_save_is_not_a_resume_checkpoint(tmp_path):
    agent = LQRFLM(env=gym.make(ENV_ID), **KWARGS)
    agent.learn(STEPS_PER_ITERATION)
    agent.save(tmp_path / "plain.zip")
    with pytest.raises(UnsafeOrCorruptFileError, match="save_checkpoint"):
        LQRFLM.resume(tmp_path / "plain.zip", env=gym.make(ENV_ID))


def test_a_loaded_agent_continues_from_its_saved_controllers(tmp_path):
    agent = LQRFLM(env=gym.make(ENV_ID), **KWARGS)
    agent.learn(2 * STEPS_PER_ITERATION)
    agent.save(tmp_path / "a.zip")
    loaded = LQRFLM.load(tmp_path / "a.zip", env=gym.make(ENV_ID))
    np.testing.assert_array_equal(loaded.controllers.K, agent.controllers.K)
    np.testing.assert_array_equal(loaded.eta, agent.eta)
    assert os.path.getsize(tmp_path / "a.zip") > 0
