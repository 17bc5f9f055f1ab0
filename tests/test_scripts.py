"""Smoke tests of scripts/ (train, evaluate, plot, demo), run as subprocesses the way users run them.

Budgets are tiny: ILQG on gps/DoubleIntegrator-v0, 400 env steps per iteration (4 conditions × 1 episode
× horizon 100). Two training runs are shared by the module; every output goes under pytest's tmp dirs.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
ENV = "gps/DoubleIntegrator-v0"
ENV_DIR = "gps-DoubleIntegrator-v0"
N_COND = 4  # training conditions of the double integrator
N_TEST = 8  # its test conditions


def run_script(name: str, *args: str, cwd: Path, ok: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, str(SCRIPTS / f"{name}.py"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=180)
    if ok:
        assert proc.returncode == 0, f"{name}.py {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """Two runs of ILQG on the double integrator: seed 3 for 800 steps; seed 4 for 1200 with overrides."""
    root = tmp_path_factory.mktemp("scripts")
    folder = root / "logs"
    run_script("train", "--algo", "ilqg", "--env", ENV, "--seed", "3", "-n", "800", "-f", str(folder), "-P",
               cwd=root)
    run_script("train", "--algo", "ilqg", "--env", ENV, "--seed", "4", "-n", "1200", "-f", str(folder), "-v", "0",
               "--hyperparams", "max_iter:50", "--save-freq", "400", "--eval-episodes", "2", cwd=root)
    return folder


def test_train_writes_zoo_run_folder(logs):
    run = logs / "ilqg" / f"{ENV_DIR}_1"
    for name in (f"{ENV_DIR}.zip", "0.monitor.csv", "evaluations.npz", "progress.csv", "config.yml"):
        assert (run / name).is_file(), f"{name} missing from {run}"

    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["seed"] == 3 and config["algo"] == "ilqg" and config["env"] == ENV
    assert config["n_timesteps"] == 800
    assert "--seed 3" in config["command"]
    assert config["hyperparams"]["method"] == "ilqr"  # from scripts/hyperparams/ilqg.yml
    assert config["trained"]["num_timesteps"] == 800
    assert config["versions"]["stable-baselines3"]

    with np.load(run / "evaluations.npz") as data:
        assert {"timesteps", "results", "ep_lengths", "successes"} <= set(data.files)
        # by default: before training, then after every update (one iteration = 400 steps), the last one included
        np.testing.assert_array_equal(data["timesteps"], [0, 400, 800])
        assert data["results"].shape == (3, N_COND)  # one episode per condition
        assert np.all(data["ep_lengths"] == 100)
        assert np.all(np.isfinite(data["results"]))
        assert data["successes"].shape == (3, N_COND)
        assert data["successes"][0].mean() == 0.0  # the initial (zero) controller stays put
        assert data["successes"][-1].mean() == 1.0  # ILQG solves the double integrator after one update

    monitor = (run / "0.monitor.csv").read_text().splitlines()
    assert monitor[1].startswith("r,l,t")
    assert len(monitor) - 2 == 2 * N_COND  # one line per training episode

    progress = (run / "progress.csv").read_text().splitlines()
    header = progress[0].split(",")
    assert {"train/cost", "time/total_timesteps", "rollout/success_rate", "eval/mean_reward"} <= set(header)


def test_train_overrides_next_id_and_checkpoints(logs):
    run = logs / "ilqg" / f"{ENV_DIR}_2"
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["seed"] == 4 and config["n_timesteps"] == 1200
    assert config["hyperparams"]["max_iter"] == 50
    assert sorted(p.name for p in run.glob("rl_model_*_steps.zip")) == [
        "rl_model_1200_steps.zip", "rl_model_400_steps.zip", "rl_model_800_steps.zip"]
    with np.load(run / "evaluations.npz") as data:
        np.testing.assert_array_equal(data["timesteps"], [0, 400, 800, 1200])
        assert data["results"].shape == (4, 2 * N_COND)  # --eval-episodes 2 per condition


def test_evaluate_json_and_gif(logs, tmp_path):
    out, gif = tmp_path / "eval.json", tmp_path / "episodes.gif"
    proc = run_script("evaluate", "--algo", "ilqg", "--env", ENV, "-f", str(logs), "--exp-id", "1",
                      "--conditions", "0,test:1", "-n", "2", "--json", str(out), "--video", str(gif), cwd=tmp_path)
    assert "total" in proc.stdout and "test:1" in proc.stdout
    result = json.loads(out.read_text())
    assert result["model_path"].endswith(f"{ENV_DIR}_1/{ENV_DIR}.zip")
    assert result["conditions"] == [0, "test:1"] and result["episodes"] == 4
    assert 0.0 <= result["success_rate"] <= 1.0
    for key in ("cost_mean", "cost_std", "return_mean", "return_std"):
        assert math.isfinite(result[key])
    assert result["cost_mean"] == pytest.approx(-result["return_mean"])
    assert result["per_condition"][0]["success_rate"] == 1.0
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames > 1 and image.size[0] > 0


def test_evaluate_latest_run_all_conditions(logs, tmp_path):
    out = tmp_path / "latest.json"
    run_script("evaluate", "--algo", "ilqg", "--env", ENV, "-f", str(logs), "--conditions", "all", "--json", str(out),
               cwd=tmp_path)
    result = json.loads(out.read_text())
    assert result["model_path"].endswith(f"{ENV_DIR}_2/{ENV_DIR}.zip")  # the latest run by default
    assert [r["condition"] for r in result["per_condition"]] == [*range(N_COND), *(f"test:{j}" for j in range(N_TEST))]
    assert result["episodes"] == N_COND + N_TEST
    assert all(r["success_rate"] == 1.0 for r in result["per_condition"][:N_COND])
    assert 0.0 <= result["success_rate"] <= 1.0 and math.isfinite(result["cost_mean"])
    # the last point of the learning curve is the saved agent (deterministic policy and env)
    with np.load(logs / "ilqg" / f"{ENV_DIR}_2" / "evaluations.npz") as data:
        last_eval = data["results"][-1].mean()
    assert np.mean([r["return_mean"] for r in result["per_condition"][:N_COND]]) == pytest.approx(last_eval)


@pytest.mark.parametrize(("source", "metric"), [("eval", "cost"), ("train", "success")])
def test_plot_png(logs, tmp_path, source, metric):
    png = tmp_path / f"{source}_{metric}.png"
    proc = run_script("plot", "-f", str(logs), "--env", ENV, "--source", source, "--metric", metric, "-o", str(png),
                      cwd=tmp_path)
    assert "ilqg" in proc.stdout and "(2 runs)" in proc.stdout
    assert png.stat().st_size > 0
    with Image.open(png) as image:
        assert image.format == "PNG" and image.size[0] > 100 and image.size[1] > 100


def test_bad_algo(tmp_path):
    proc = run_script("train", "--algo", "nope", "--env", ENV, "-f", str(tmp_path), cwd=tmp_path, ok=False)
    assert proc.returncode != 0 and "invalid choice: 'nope'" in proc.stderr


def test_bad_hyperparameter_key(tmp_path):
    proc = run_script("train", "--algo", "ilqg", "--env", ENV, "-n", "400", "-f", str(tmp_path / "logs"),
                      "--hyperparams", "max_iters:3", cwd=tmp_path, ok=False)
    assert proc.returncode != 0
    assert "Unknown hyperparameter 'max_iters'" in proc.stderr and "max_iter" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "logs").exists()  # nothing written for a refused configuration


def test_missing_run(tmp_path):
    empty = tmp_path / "empty"
    proc = run_script("evaluate", "--algo", "ilqg", "--env", ENV, "-f", str(empty), cwd=tmp_path, ok=False)
    assert proc.returncode != 0 and "No runs" in proc.stderr and str(empty / "ilqg") in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = run_script("plot", "-f", str(empty), "--env", ENV, cwd=tmp_path, ok=False)
    assert proc.returncode != 0 and "No runs" in proc.stderr and str(empty) in proc.stderr


def test_demo(tmp_path):
    out = tmp_path / "demo"
    proc = run_script("demo", "--algo", "ilqg", "--env", ENV, "-n", "800", "-o", str(out), cwd=tmp_path)
    run = out / "ilqg" / f"{ENV_DIR}_1"
    for name in (f"{ENV_DIR}.zip", "evaluation.json", "episodes.gif", "learning_curve.png", "evaluations.npz"):
        assert (run / name).is_file(), f"{name} missing from {run}"
    result = json.loads((run / "evaluation.json").read_text())
    assert result["success_rate"] == 1.0 and math.isfinite(result["cost_mean"])
    assert "success rate    100%" in proc.stdout and str(run / "learning_curve.png") in proc.stdout


# ---------------------------------------------------------------------------------------------- in-process
@pytest.fixture(scope="module")
def scripts():
    """The script modules, imported as ``python scripts/<name>.py`` sees them; removed again afterwards."""
    import importlib

    before = set(sys.modules)
    sys.path.insert(0, str(SCRIPTS))
    try:
        yield {name: importlib.import_module(name) for name in ("common", "train", "evaluate", "plot", "demo")}
    finally:
        sys.path.remove(str(SCRIPTS))
        for name in ("common", "train", "evaluate", "plot", "demo"):
            if name not in before:
                sys.modules.pop(name, None)


def test_scripts_import_and_help(scripts):
    for name in ("train", "evaluate", "plot", "demo"):
        text = scripts[name].build_parser().format_help()
        assert "--help" in text and "--env" in text
    assert "--hyperparams" in scripts["train"].build_parser().format_help()


def test_mp4_refused_with_gif_hint(scripts):
    with pytest.raises(scripts["common"].ScriptError, match=r"imageio-ffmpeg.*out\.gif"):
        scripts["evaluate"].check_video_path("out.mp4")


def test_pooled_totals_match_concatenated_episodes(scripts):
    rng = np.random.default_rng(0)
    returns = rng.normal(-100, 20, size=(3, 5))
    success = np.array([[1.0] * 5, [0.0] * 5, [1, 0, 1, 0, 1]])
    per = [{"episodes": 5, "return_mean": r.mean(), "return_std": r.std(), "success_rate": s.mean()}
           for r, s in zip(returns, success, strict=True)]
    total = scripts["evaluate"].combine(per)
    assert total["episodes"] == 15
    assert total["return_mean"] == pytest.approx(returns.mean())
    assert total["return_std"] == pytest.approx(returns.std())
    assert total["cost_mean"] == pytest.approx(-returns.mean())
    assert total["success_rate"] == pytest.approx(success.mean())


def test_regenerated_report_keeps_the_hand_written_reading(scripts, tmp_path):
    write_report, heading = scripts["common"].write_report, scripts["common"].NOTES_HEADING
    path = tmp_path / "report.md"
    write_report(path, "# Tables\n\n| a |\n")
    assert path.read_text() == "# Tables\n\n| a |\n"  # nothing to keep yet
    notes = f"{heading}\n\n* what the numbers mean\n"
    path.write_text(path.read_text() + "\n" + notes)
    write_report(path, "# Tables\n\n| b |\n")
    text = path.read_text()
    assert "| a |" not in text and text.startswith("# Tables\n\n| b |\n")
    assert text.endswith(notes) and text.count(heading) == 1


def test_curves_on_different_grids_are_interpolated(scripts):
    a = (np.array([0.0, 10.0, 20.0]), np.array([0.0, 1.0, 2.0]))
    b = (np.array([5.0, 15.0, 25.0]), np.array([1.0, 1.0, 1.0]))
    grid, mean, std = scripts["plot"].aggregate([a, b])
    np.testing.assert_allclose(grid, [5.0, 10.0, 15.0, 20.0])  # the overlap, both runs' points
    np.testing.assert_allclose(mean, [0.75, 1.0, 1.25, 1.5])
    np.testing.assert_allclose(std, [0.25, 0.0, 0.25, 0.5])


def test_mdgps_trains_and_evaluates_its_network_on_train_and_held_out_conditions(tmp_path):
    folder = tmp_path / "logs"
    run_script("train", "--algo", "mdgps", "--env", ENV, "--seed", "0", "-n", "800", "-f", str(folder), "-v", "0",
               "-params", "num_samples:2", "policy_kwargs:{net_arch: [16], iterations: 50}", cwd=tmp_path)
    out = tmp_path / "eval.json"
    run_script("evaluate", "--algo", "mdgps", "--env", ENV, "-f", str(folder), "--conditions", "all", "--json",
               str(out), cwd=tmp_path)
    result = json.loads(out.read_text())
    labels = [r["condition"] for r in result["per_condition"]]
    assert labels == list(range(N_COND)) + [f"test:{j}" for j in range(N_TEST)]
    assert all(math.isfinite(r["cost_mean"]) for r in result["per_condition"])


def test_an_agent_trained_on_a_foreign_env_is_evaluated_on_its_reset_seeds(tmp_path):
    """Gymnasium's Reacher-v5 has no conditions of its own: an agent's are reset seeds, and train.py's learning
    curve and evaluate.py both run from exactly those starts (before, the curve's episodes started anywhere)."""
    import gymnasium as gym

    from gps_agents import LQRFLM

    folder = tmp_path / "logs"
    run_script("train", "--algo", "lqr_flm", "--env", "Reacher-v5", "-n", "1000", "-f", str(folder), "-params",
               "init:zero", "conditions:[3,7]", cwd=tmp_path)
    out = tmp_path / "eval.json"
    run_script("evaluate", "--algo", "lqr_flm", "--env", "Reacher-v5", "-f", str(folder), "--json", str(out),
               cwd=tmp_path)
    result = json.loads(out.read_text())
    assert result["conditions"] == [3, 7]
    agent = LQRFLM.load(result["model_path"])
    env = gym.make("Reacher-v5")
    for row in result["per_condition"]:
        obs, _ = env.reset(seed=row["condition"])
        state, total, done = None, 0.0, False
        while not done:
            action, state = agent.predict(obs, state=state, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + reward, terminated or truncated
        assert row["return_mean"] == pytest.approx(total)
    with np.load(folder / "lqr_flm" / "Reacher-v5_1" / "evaluations.npz") as data:
        assert data["results"][-1].mean() == pytest.approx(result["return_mean"])
    refused = run_script("evaluate", "--algo", "lqr_flm", "--env", "Reacher-v5", "-f", str(folder), "--conditions",
                         "test", cwd=tmp_path, ok=False)
    assert refused.returncode == 2 and "reset seeds" in refused.stderr
