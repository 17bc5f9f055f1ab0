"""SB3 contract tests, parametrized over every agent (SB3's test_save_load / test_callbacks style).

Add each new agent to AGENT_CASES with a small, fast configuration; a case named ``algo:variant`` runs the agent
``ALGOS[algo]`` in another configuration (MDGPS with each of its local updates, GPS with BADMM).
"""

import io
import pathlib

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

import envs  # noqa: F401
from gps_agents import ALGOS, ILQG, LQRFLM, TVLGPolicy
from gps_agents.evaluation import condition_vec_env

MDGPS_POLICY = {"net_arch": [32, 32], "iterations": 100}
# name -> (env id, constructor kwargs, env steps of two iterations)
AGENT_CASES = {
    "gps": ("gps/DoubleIntegrator-v0", {"num_samples": 2, "policy_kwargs": MDGPS_POLICY}, 2 * 4 * 2 * 100),
    "gps:badmm": ("gps/DoubleIntegrator-v0", {"method": "badmm", "num_samples": 2, "policy_kwargs": MDGPS_POLICY},
                  2 * 4 * 2 * 100),
    "ilqg": ("gps/DoubleIntegrator-v0", {"max_iter": 30}, 2 * 4 * 100),
    "lqr_flm": ("gps/DoubleIntegrator-v0", {"num_samples": 2}, 2 * 4 * 2 * 100),
    "mdgps": ("gps/DoubleIntegrator-v0", {"num_samples": 2, "policy_kwargs": MDGPS_POLICY}, 2 * 4 * 2 * 100),
    "mdgps:pi2": ("gps/DoubleIntegrator-v0", {"local": "pi2", "num_samples": 3, "policy_kwargs": MDGPS_POLICY},
                  2 * 4 * 3 * 100),
    "mdgps:pilqr": ("gps/DoubleIntegrator-v0", {"local": "pilqr", "num_samples": 3, "policy_kwargs": MDGPS_POLICY},
                    2 * 4 * 3 * 100),
    "pi2": ("gps/DoubleIntegrator-v0", {"num_samples": 3}, 2 * 4 * 3 * 100),
    "pilqr": ("gps/DoubleIntegrator-v0", {"num_samples": 3}, 2 * 4 * 3 * 100),
}


def algo_name(case_name: str) -> str:
    return case_name.split(":")[0]


@pytest.fixture(params=sorted(AGENT_CASES))
def case(request):
    name = request.param
    env_id, kwargs, steps = AGENT_CASES[name]
    return ALGOS[algo_name(name)], env_id, kwargs, steps


def make_agent(case, seed=0, **extra):
    cls, env_id, kwargs, _ = case
    return cls(env=gym.make(env_id), seed=seed, **{**kwargs, **extra})


def trained(case, seed=0, **extra):
    agent = make_agent(case, seed, **extra)
    agent.learn(case[3])
    return agent


def test_algos_table_names_every_agent():
    assert ALGOS["ilqg"] is ILQG and ALGOS["lqr_flm"] is LQRFLM
    assert {algo_name(name) for name in AGENT_CASES} == set(ALGOS)


def test_default_policy_argument(case):
    cls, env_id, kwargs, _ = case
    agent = cls(env=env_id, **kwargs)  # `policy` has a default, and a string env id works
    assert agent.policy is not None


def test_an_env_in_the_policy_place_is_refused_clearly(case):
    cls, env_id, kwargs, _ = case
    with pytest.raises(TypeError, match=r"first argument is the policy.*env=env") as error:
        cls(gym.make(env_id), **kwargs)
    alias = str(error.value).split(f"{cls.__name__}('")[1].split("'")[0]
    assert cls(alias, gym.make(env_id), **kwargs).policy is not None  # the suggested call works


def observations(env_id, n=6, seed=1):
    env = gym.make(env_id)
    obs = [env.reset(options={"condition": c % env.unwrapped.num_conditions})[0] for c in range(n)]
    rng = np.random.default_rng(seed)
    return np.array(obs) + 0.05 * rng.standard_normal((n, len(obs[0])))


def test_save_load_gives_identical_predictions(case, tmp_path):
    agent = trained(case)
    obs = observations(case[1])
    path = tmp_path / "agent"
    agent.save(path)
    assert (tmp_path / "agent.zip").exists()
    for loaded in (type(agent).load(path), type(agent).load(pathlib.Path(f"{path}.zip"), env=gym.make(case[1]))):
        state_a = state_b = None
        for _ in range(5):  # several steps: the (t, condition) state is carried along
            a, state_a = agent.predict(obs, state=state_a, deterministic=True)
            b, state_b = loaded.predict(obs, state=state_b, deterministic=True)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(state_a, state_b)
        assert loaded.num_timesteps == agent.num_timesteps


def test_save_and_load_through_file_objects(case):
    agent = trained(case)
    buffer = io.BytesIO()
    agent.save(buffer)
    buffer.seek(0)
    loaded = type(agent).load(buffer)
    obs = observations(case[1])
    np.testing.assert_array_equal(agent.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_evaluate_policy_on_a_loaded_agent(case, tmp_path):
    agent = trained(case)
    agent.save(tmp_path / "a.zip")
    loaded = type(agent).load(tmp_path / "a.zip")
    conditions = list(range(gym.make(case[1]).unwrapped.num_conditions))
    venv = condition_vec_env(lambda: gym.make(case[1]), conditions)
    before = evaluate_policy(agent, venv, n_eval_episodes=len(conditions), deterministic=True)
    after = evaluate_policy(loaded, venv, n_eval_episodes=len(conditions), deterministic=True)
    assert np.isfinite(after[0])
    assert before == pytest.approx(after, rel=1e-12)
    # the trained agent does better than its untrained start
    untrained = evaluate_policy(make_agent(case), venv, n_eval_episodes=len(conditions), deterministic=True)
    assert after[0] > untrained[0]


def test_eval_checkpoint_callbacks_and_progress_bar_inside_learn(case, tmp_path):
    agent = make_agent(case)
    conditions = list(range(gym.make(case[1]).unwrapped.num_conditions))
    eval_cb = EvalCallback(condition_vec_env(lambda: gym.make(case[1]), conditions), eval_freq=200,
                           n_eval_episodes=len(conditions), log_path=str(tmp_path), deterministic=True, verbose=0)
    ckpt_cb = CheckpointCallback(save_freq=400, save_path=str(tmp_path / "ckpt"), name_prefix="agent")
    agent.learn(case[3], callback=[eval_cb, ckpt_cb], progress_bar=True)
    evaluations = np.load(tmp_path / "evaluations.npz")
    assert len(evaluations["timesteps"]) == case[3] // 200
    assert evaluations["results"].shape[1] == len(conditions)
    assert "successes" in evaluations and evaluations["successes"].shape[1] == len(conditions)
    checkpoints = sorted((tmp_path / "ckpt").glob("agent_*_steps.zip"))
    assert len(checkpoints) == case[3] // 400
    type(agent).load(checkpoints[-1])


class CountSteps(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def _on_step(self):
        self.calls += 1
        return True


def test_on_step_once_per_env_step_and_model_queries_not_counted(case):
    agent = make_agent(case)
    counter = CountSteps()
    agent.learn(case[3], callback=counter)
    assert counter.calls == agent.num_timesteps == case[3]
    assert agent.model_steps > 0 or type(agent) is not ILQG


def test_callback_can_stop_training(case):
    class StopAt(BaseCallback):
        def _on_step(self):
            return self.num_timesteps < 150

    agent = make_agent(case)
    agent.learn(case[3], callback=StopAt())
    assert agent.num_timesteps == 150


def test_logger_uses_the_project_vocabulary(case, tmp_path):
    agent = make_agent(case)
    agent.set_logger(configure(str(tmp_path), ["csv"]))
    agent.learn(case[3])
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("train/cost", "rollout/success_rate", "rollout/ep_rew_mean", "time/total_timesteps",
                "time/sample_s", "time/update_s", "time/model_steps"):
        assert key in header, key


def test_same_seed_same_result(case):
    """With exploration noise on, the seed decides the samples; the same seed reproduces them exactly."""
    extra = {"execution_noise": 0.5, "num_samples": 2} if case[0] is ILQG else {}
    runs = [trained(case, seed=3, **extra) for _ in range(2)]
    other = trained(case, seed=4, **extra)
    np.testing.assert_array_equal(runs[0].last_samples.U, runs[1].last_samples.U)
    for a, b in zip(runs[0].policy.state_dict().values(), runs[1].policy.state_dict().values(), strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())  # controllers, or a network and its normaliser
    assert not np.array_equal(runs[0].last_samples.U, other.last_samples.U)


def test_predict_picks_the_nearest_condition_and_restarts_time(case):
    if not case[0].acts_on_state:
        pytest.skip("a network policy acts on the observation alone: it carries no (t, condition) state")
    agent = trained(case)
    assert isinstance(agent.policy, TVLGPolicy)
    x0 = agent.task.x0
    _, state = agent.predict(x0, deterministic=True)
    np.testing.assert_array_equal(state[:, 1], np.arange(len(x0)))
    np.testing.assert_array_equal(state[:, 0], 1)
    _, state = agent.predict(x0, state=state, deterministic=True)
    assert np.all(state[:, 0] == 2)
    restart = np.zeros(len(x0), dtype=bool)
    restart[0] = True
    _, state = agent.predict(x0[::-1], state=state, episode_start=restart, deterministic=True)
    assert state[0, 0] == 1 and state[0, 1] == len(x0) - 1  # restarted at the condition nearest its obs
    assert np.all(state[1:, 0] == 3)
