"""scripts/bench_pilqr.py, pilqr_runs.py and pilqr_report.py: the final rollouts and how the report reads runs."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from gps_agents import LQRFLM
from gps_agents.evaluation import evaluate_conditions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import bench_pilqr
import pilqr_report
import pilqr_runs

ENV = "gps/DoubleIntegrator-v0"


@pytest.fixture(scope="module")
def agent():
    agent = LQRFLM(env=gym.make(ENV), seed=0, num_samples=5)
    agent.learn(3 * agent.task.num_conditions * agent.num_samples * agent.task.horizon)
    return agent


def make_env():
    return gym.make(ENV)


def test_final_rollouts_are_seeded_and_count_every_condition(agent):
    first = bench_pilqr.final_rollouts(agent, seed=3)
    again = bench_pilqr.final_rollouts(agent, seed=3)
    assert first == again
    assert first["rollouts_per_condition"] == pilqr_runs.FINAL_ROLLOUTS
    rates = np.array(first["per_condition_success"])
    assert rates.shape == (agent.task.num_conditions,)
    # each rate is a count over FINAL_ROLLOUTS episodes, and the overall rate is their mean
    assert np.allclose(rates * pilqr_runs.FINAL_ROLLOUTS, np.round(rates * pilqr_runs.FINAL_ROLLOUTS))
    assert first["rollout_success"] == pytest.approx(rates.mean())


def test_final_rollouts_add_the_controllers_noise_as_training_draws_it(agent):
    """Zero covariance gives the noise-free rollouts; the noise is smoothed in time exactly when the agent's is."""
    noisy = bench_pilqr.final_rollouts(agent, seed=0)
    assert noisy["smooth_noise"] is True  # LQR-FLM's default
    saved = agent.controllers.chol.copy()
    try:
        agent.controllers.chol[:] = 0.0
        quiet = bench_pilqr.final_rollouts(agent, seed=0)
    finally:
        agent.controllers.chol[:] = saved
    deterministic = evaluate_conditions(agent, make_env, list(range(agent.task.num_conditions)))
    assert quiet["cost_mean"] == pytest.approx(deterministic["cost_mean"], rel=1e-6)  # its returns are float32
    assert quiet["per_condition_success"] == deterministic["per_condition_success"]
    assert noisy["cost_mean"] != pytest.approx(quiet["cost_mean"], rel=1e-6)
    agent.hyper["smooth_noise"] = False
    try:
        white = bench_pilqr.final_rollouts(agent, seed=0)
    finally:
        agent.hyper["smooth_noise"] = True
    assert white["smooth_noise"] is False and white["cost_mean"] != pytest.approx(noisy["cost_mean"], rel=1e-6)


def test_report_reads_final_rollouts_only_when_every_seed_has_them(tmp_path, monkeypatch):
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)
    folder = tmp_path / ENV.replace("/", "-")
    folder.mkdir()
    for seed in (0, 1):
        (folder / f"pilqr_seed{seed}.csv").write_text("iteration\n1\n")
    pilqr_runs.final_path(ENV, "pilqr", 0).write_text(json.dumps({"rollout_success": 0.5}))
    assert pilqr_runs.final_rollout_success(ENV, "pilqr") is None
    pilqr_runs.final_path(ENV, "pilqr", 1).write_text(json.dumps({"rollout_success": 1.0}))
    assert pilqr_runs.final_rollout_success(ENV, "pilqr").tolist() == [0.5, 1.0]
    assert pilqr_runs.final_rollout_success(ENV, "lqr_flm") is None


def test_cov_trace_is_the_mean_over_conditions_and_steps_of_the_covariance_traces():
    from types import SimpleNamespace

    cov = np.zeros((2, 3, 2, 2))  # 2 conditions, 3 steps, dU 2
    cov[..., 0, 0], cov[..., 1, 1], cov[..., 0, 1] = 1.0, np.arange(6.0).reshape(2, 3), 7.0  # off-diagonal ignored
    agent = SimpleNamespace(controllers=SimpleNamespace(cov=cov))
    assert bench_pilqr.mean_cov_trace(agent) == pytest.approx(1.0 + 2.5)


def test_tagged_runs_stay_out_of_the_comparison_and_get_their_own_table(tmp_path, monkeypatch):
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)
    rows = "iteration,episodes_per_condition,cost,success\n1,10,-1.0,0.5\n2,20,-2.0,1.0\n"
    for seed in (0, 1):
        pilqr_runs.run_path(ENV, "pilqr", seed).parent.mkdir(parents=True, exist_ok=True)
        pilqr_runs.run_path(ENV, "pilqr", seed).write_text(rows)
        pilqr_runs.run_path(ENV, "pilqr", seed, tag="chamfer1mm").write_text(rows)
        pilqr_runs.final_path(ENV, "pilqr", seed, tag="chamfer1mm").write_text(
            json.dumps({"rollout_success": 0.25 * (seed + 1)}))
    assert pilqr_runs.run_path(ENV, "pilqr", 0, tag="chamfer1mm").name == "pilqr_chamfer1mm_seed0.csv"
    assert len(pilqr_runs.load_runs(ENV, "pilqr")) == 2  # the tagged runs are not the agent's
    assert pilqr_runs.final_rollout_success(ENV, "pilqr") is None
    assert pilqr_report.tagged_groups(ENV) == ["pilqr_chamfer1mm"]
    table = pilqr_report.tagged_runs_table([ENV])
    assert len(table) == 6 and table[-1].startswith(f"| {ENV} | pilqr_chamfer1mm | 2 | 20 |")
    assert "(0.25, 0.50)" in table[-1]


def test_a_changed_run_needs_a_good_tag(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)  # were the checks to fail, nothing lands in results/
    monkeypatch.setattr(pilqr_runs, "ROOT", tmp_path)
    for argv, message in ((["--env-kwargs", "chamfer:0.001"], "give the runs a --tag"),
                          (["--iterations", "3"], "give the runs a --tag"),
                          (["-params", "max_step_mult:1.0"], "give the runs a --tag"),
                          (["-params", "max_step_mul:1.0", "--tag", "m1"], "Did you mean 'max_step_mult'?"),
                          (["-params", "n_timesteps:100", "--tag", "m1"], "use --iterations instead"),
                          (["--iterations", "3", "--tag", "seedfix"], "without 'seed'"),
                          (["--iterations", "3", "--tag", "a/b"], "letters, digits")):
        with pytest.raises(SystemExit):
            bench_pilqr.main(["--env", ENV, *argv])
        assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_runs_are_found_by_their_exact_name(tmp_path, monkeypatch):
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)
    folder = tmp_path / ENV.replace("/", "-")
    folder.mkdir()
    for name in ("pilqr_seed0", "pilqr_seed10", "pilqr_seed2", "pilqr_it160_seed0", "pilqr_seed1_margin"):
        (folder / f"{name}.csv").write_text("iteration\n1\n")
    assert [k for k, _ in pilqr_runs.run_files(ENV, "pilqr")] == [0, 2, 10]  # by seed, not the tagged ones
    assert pilqr_report.tagged_groups(ENV) == ["pilqr_it160"]


def test_params_reach_the_agent_and_the_runs_record(tmp_path, monkeypatch):
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)
    monkeypatch.setattr(pilqr_runs, "ROOT", tmp_path)
    path = bench_pilqr.run(ENV, "lqr_flm", 0, tag="n4", iterations=1, params={"num_samples": 4})
    with open(path) as fh:
        row = next(csv.DictReader(fh))
    conditions = gym.make(ENV).unwrapped.num_conditions
    assert int(row["env_steps"]) == conditions * 4 * gym.make(ENV).unwrapped.horizon  # 4 samples, not the entry's
    assert 0 < float(row["cov_trace"]) < np.inf  # the controllers' exploration after the iteration
    final = json.loads(pilqr_runs.final_path(ENV, "lqr_flm", 0, tag="n4").read_text())
    assert final["params"] == {"num_samples": 4} and final["iterations"] == 1


def test_cost_targets_of_tagged_runs(tmp_path, monkeypatch):
    """The two cost targets read the runs named for a tag: PI2's mean final cost, the episodes each agent's mean cost
    curve takes to reach it, and PI2's episodes over PILQR's."""
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path)
    monkeypatch.setattr(pilqr_report, "FINAL_WINDOW", 5)
    costs = {"pi2": [-i for i in range(1, 11)],  # final (last 5) -8, reached at the 8th row
             "pilqr": [-1] + [-10] * 9,  # reaches -8 at the 2nd row
             "lqr_flm": [-3] * 10}  # never
    for agent, values in costs.items():
        rows = "iteration,episodes_per_condition,cost,success\n" + "".join(
            f"{i + 1},{10 * (i + 1)},{v},0\n" for i, v in enumerate(values))
        path = pilqr_runs.run_path(ENV, agent, 0, tag="t1")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(rows)
    finals, reach, ratio, target = pilqr_report.cost_targets({a: pilqr_runs.load_runs(ENV, f"{a}_t1")
                                                           for a in pilqr_runs.AGENTS})
    assert target == -8.0 and reach == {"lqr_flm": np.inf, "pilqr": 20.0, "pi2": 80.0} and ratio == 4.0
    assert finals["pilqr"].tolist() == [-10.0] and finals["lqr_flm"].tolist() == [-3.0]


def test_report_scores_a_tag_run_with_all_three_agents_and_lists_tagged_plug_rollouts(tmp_path, monkeypatch):
    """The report's own loop: a tag run with all three agents gets a Targets row; a tag run of PILQR alone does not,
    but its fresh rollouts are listed under the Plug target's row, which is judged on the entry runs only."""
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path / "runs")
    monkeypatch.setattr(pilqr_runs, "ROOT", tmp_path)
    (tmp_path / "results").mkdir()
    plug = pilqr_runs.PLUG

    def write(agent, tag, costs, rollout=None):
        path = pilqr_runs.run_path(plug, agent, 0, tag)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("iteration,episodes_per_condition,cost,success,sample_success\n" + "".join(
            f"{i + 1},{10 * (i + 1)},{c},1.0,1.0\n" for i, c in enumerate(costs)))
        if rollout is not None:
            pilqr_runs.final_path(plug, agent, 0, tag).write_text(json.dumps({"rollout_success": rollout}))

    for tag in (None, "t1"):
        write("pi2", tag, [-1, -2, -3, -4, -5])
        write("pilqr", tag, [-6] * 5, rollout=1.0 if tag else 0.9)
        write("lqr_flm", tag, [-2] * 5, rollout=0.5)
    write("pilqr", "t2", [-6] * 5, rollout=0.8)  # PILQR only: no cost targets for t2
    pilqr_report.report([plug])
    text = (tmp_path / "results" / "pilqr.md").read_text()
    targets = [line for line in text.splitlines() if line.startswith(f"| {plug}") and "**" in line]
    assert [line.split(" | ")[0] for line in targets] == [f"| {plug}", f"| {plug} (`t1` runs)"]
    assert "**not met**: 0.9 ± 0 (per seed 0.90;" in text  # the entry runs are judged
    assert "| `t1` runs: 1 ± 0 (per seed 1.00; 1 of 1 seeds at 100 %) | 0.5 ± 0 (per seed 0.50) |" in text
    assert "| `t2` runs: 0.8 ± 0 (per seed 0.80; 0 of 1 seeds at 100 %) | – |" in text


def test_report_says_which_envs_lack_entry_runs_instead_of_dropping_them(tmp_path, monkeypatch):
    """An env whose runs are all tagged (or whose entry runs of one agent are missing) is named as not compared, and
    the Plug target is not judged on tagged runs."""
    monkeypatch.setattr(pilqr_runs, "OUT", tmp_path / "runs")
    monkeypatch.setattr(pilqr_runs, "ROOT", tmp_path)
    (tmp_path / "results").mkdir()
    path = pilqr_runs.run_path(pilqr_runs.PLUG, "pilqr", 0, "t1")
    path.parent.mkdir(parents=True)
    path.write_text("iteration,episodes_per_condition,cost,success\n1,10,-1.0,1.0\n")
    pilqr_runs.final_path(pilqr_runs.PLUG, "pilqr", 0, "t1").write_text(json.dumps({"rollout_success": 1.0}))
    pilqr_report.report([pilqr_runs.PLUG])
    text = (tmp_path / "results" / "pilqr.md").read_text()
    assert f"Not compared, for want of entry runs (`<agent>_seed<k>.csv`): {pilqr_runs.PLUG} (none of lqr_flm, " \
           "pilqr, pi2)." in text
    assert "**met**" not in text and "| gps/Plug-v0 | pilqr_t1 | 1 |" in text
