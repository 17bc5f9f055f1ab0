"""scripts/benchmark.py: the quick grid end to end, determinism, resume, Ray, the report's bounds, bad input.

The quick grid (scripts/hyperparams/benchmark_quick.yml) is LQR-FLM, PPO and SAC on the double integrator
with budgets of a few hundred to 2400 env steps; the report is checked on synthetic CSVs whose answers are
worked out by hand below.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import benchmark  # noqa: E402
from bench_grid.baselines import NormalizedPredictor, build_baseline  # noqa: E402
from bench_grid.grid import load_grid  # noqa: E402
from bench_grid.report import write_report  # noqa: E402
from bench_grid.run import FIELDS, is_done  # noqa: E402
from bench_grid.verify import first_difference, stored_rows  # noqa: E402
from common import ScriptError, make_env_fn  # noqa: E402

ENV_DIR = "gps-DoubleIntegrator-v0"
QUICK = {"lqr_flm": [0, 1200, 2400], "ppo": [0, 256, 512], "sac": [0, 256, 300]}  # evaluation points


def run_quick(out: Path, *extra: str) -> dict:
    return benchmark.main(["--quick", "--out", str(out), "--no-progress", *extra])


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "first"
    result = run_quick(out)
    assert len(result["outcome"].written) == 3 and not result["outcome"].failed
    return out


def test_quick_grid_writes_one_csv_per_run_with_every_split(quick):
    for algo, points in QUICK.items():
        path = quick / "benchmark" / ENV_DIR / f"{algo}_seed0.csv"
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            assert reader.fieldnames == FIELDS
            rows = list(reader)
        for split, n in (("train", 4), ("test", 8)):  # the double integrator: 4 training, 8 test conditions
            mine = [r for r in rows if r["split"] == split]
            assert [int(r["env_steps"]) for r in mine] == points, (algo, split)
            assert all(int(r["conditions"]) == n for r in mine)
            for r in mine:
                assert 0.0 <= float(r["success_rate"]) <= 1.0
                assert float(r["cost_mean"]) == pytest.approx(-float(r["return_mean"]))
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["num_timesteps"] == points[-1] and meta["seed"] == 0 and meta["family"] in ("trajectory", "baseline")
        assert f"--algos {algo} --seeds 0" in meta["command"] and "benchmark_quick.yml" in meta["command"]
    # the trajectory agent learned something on the linear system; the untrained evaluation at step 0 did not succeed
    lqr = [r for r in stored_rows(quick / "benchmark" / ENV_DIR / "lqr_flm_seed0.csv") if r["split"] == "train"]
    assert float(lqr[0]["cost_mean"]) > 10 * float(lqr[-1]["cost_mean"])
    with open(quick / "benchmark.csv", newline="") as fh:
        table = {r["algo"]: r for r in csv.DictReader(fh)}
    assert set(table) == set(QUICK) and table["ppo"]["ratio_vs_sac"] != ""
    assert "### gps/DoubleIntegrator-v0" in (quick / "README.md").read_text()
    assert (quick / f"benchmark_{ENV_DIR}.png").stat().st_size > 10_000


def test_same_grid_twice_gives_identical_csvs_also_through_the_process_pool(quick, tmp_path):
    result = run_quick(tmp_path, "--workers", "2", "--no-report")
    assert len(result["outcome"].written) == 3
    for algo in QUICK:
        name = Path("benchmark") / ENV_DIR / f"{algo}_seed0.csv"
        assert stored_rows(tmp_path / name) == stored_rows(quick / name), algo


def test_verify_reruns_finished_runs_and_finds_a_changed_cell(quick, tmp_path):
    out = tmp_path / "verify"
    shutil.copytree(quick, out)
    result = run_quick(out, "--verify", "--algos", "lqr_flm", "ppo")
    assert [(c.algo, c.identical) for c in result["checks"]] == [("lqr_flm", True), ("ppo", True)]
    assert "**2 of 2 reruns identical.**" in (out / "benchmark_reproducibility.md").read_text()
    # a stored result that no rerun gives: the check says where
    path = out / "benchmark" / ENV_DIR / "ppo_seed0.csv"
    rows = list(csv.DictReader(open(path, newline="")))
    rows[3]["cost_mean"] = str(float(rows[3]["cost_mean"]) + 1e-9)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    check, = run_quick(out, "--verify", "--algos", "ppo")["checks"]
    assert not check.identical and check.first_difference.startswith("row 3 (") and "cost_mean" in check.first_difference
    record = (out / "benchmark_reproducibility.md").read_text()  # ppo's row replaced, lqr_flm's kept
    assert "**1 of 2 reruns identical.**" in record and record.count("| ppo |") == 1
    with pytest.raises(ScriptError, match="finished runs only"):
        run_quick(tmp_path / "empty", "--verify", "--algos", "sac")


def test_first_difference_names_the_row_the_cell_or_the_length():
    a = [{"split": "train", "env_steps": "0", "cost_mean": "1.5"}, {"split": "test", "env_steps": "0", "cost_mean": "2"}]
    assert first_difference(a, [dict(r) for r in a]) == ""
    assert first_difference(a, a[:1]) == "2 rows stored vs 1 rerun"
    b = [a[0], {**a[1], "cost_mean": "2.0000001"}]
    assert first_difference(a, b) == "row 1 (test at 0 env steps): cost_mean 2 vs 2.0000001"


def test_rerun_skips_finished_runs_and_restarts_a_partial_one(quick, tmp_path):
    out = tmp_path / "resume"
    shutil.copytree(quick, out)
    folder = out / "benchmark" / ENV_DIR
    (folder / "sac_seed0.csv").unlink()  # killed before its CSV was renamed into place:
    (folder / "sac_seed0.csv.tmp").write_text("env_steps,model_steps\n0,0\n")  # a half-written file is left
    stamps = {a: (folder / f"{a}_seed0.csv").stat().st_mtime_ns for a in ("lqr_flm", "ppo")}
    result = run_quick(out, "--no-report")
    assert {s.algo for s in result["outcome"].skipped} == {"lqr_flm", "ppo"}
    assert [p.name for p in result["outcome"].written] == ["sac_seed0.csv"]
    assert not (folder / "sac_seed0.csv.tmp").exists()
    assert stored_rows(folder / "sac_seed0.csv") == stored_rows(quick / "benchmark" / ENV_DIR / "sac_seed0.csv")
    assert {a: (folder / f"{a}_seed0.csv").stat().st_mtime_ns for a in stamps} == stamps


def test_a_stored_run_with_other_settings_is_refused(quick, tmp_path):
    out = tmp_path / "changed"
    shutil.copytree(quick, out)
    meta_path = out / "benchmark" / ENV_DIR / "ppo_seed0.json"
    meta = json.loads(meta_path.read_text())
    meta["budget"] = 1024
    meta_path.write_text(json.dumps(meta))
    spec = next(s for s in load_grid(benchmark.QUICK_GRID).runs if s.algo == "ppo")
    with pytest.raises(ScriptError, match="other settings"):
        is_done(spec, out)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'distributed')")
def test_ray_local_instance_gives_the_same_csvs(quick, tmp_path):
    result = run_quick(tmp_path, "--ray-address", "local", "--workers", "2", "--algos", "lqr_flm", "ppo", "--no-report")
    assert len(result["outcome"].written) == 2 and not result["outcome"].failed
    for algo in ("lqr_flm", "ppo"):
        name = Path("benchmark") / ENV_DIR / f"{algo}_seed0.csv"
        assert stored_rows(tmp_path / name) == stored_rows(quick / name), algo


# ---------------------------------------------------------------------------------------------- report
def write_synthetic(out: Path, algo: str, seed: int, train_success: list[float], steps: list[int]) -> None:
    folder = out / "benchmark" / ENV_DIR
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"{algo}_seed{seed}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        for x, s in zip(steps, train_success, strict=True):
            for split, rate, cost in (("train", s, 10.0 - 5 * s), ("test", s / 2, 20.0 - 5 * s)):
                writer.writerow({"env_steps": x, "model_steps": 0, "split": split, "conditions": 4, "success_rate": rate,
                                 "return_mean": -cost, "return_std": 0.0, "cost_mean": cost, "train_s": 0, "eval_s": 0})


def test_report_steps_to_threshold_bounds_and_ratios(tmp_path):
    grid_file = tmp_path / "grid.yml"
    grid_file.write_text("seeds: [0, 1, 2]\nalgos: [lqr_flm, sac, ppo]\nenvs:\n  gps/DoubleIntegrator-v0:\n"
                         "    success_threshold: 0.75\n    budget: {lqr_flm: 6000, sac: 50000, ppo: 300000}\n"
                         "    eval_freq: {trajectory: 2000, sac: 10000, ppo: 100000}\n")
    grid = load_grid(grid_file)
    # lqr_flm reaches 0.75 at 2000 / 4000 / 6000 steps (seed 0 then drops: the first crossing counts) -> 4000 ± 1633
    write_synthetic(tmp_path, "lqr_flm", 0, [0, 1.0, 0.5, 0.75], [0, 2000, 4000, 6000])
    write_synthetic(tmp_path, "lqr_flm", 1, [0, 0.5, 0.75, 1.0], [0, 2000, 4000, 6000])
    write_synthetic(tmp_path, "lqr_flm", 2, [0, 0.25, 0.5, 0.75], [0, 2000, 4000, 6000])
    # sac: 20000, 40000, never within 50000 -> "> 50000", mean at least (20000 + 40000 + 50000) / 3
    sac_steps = [0, 10000, 20000, 30000, 40000, 50000]
    write_synthetic(tmp_path, "sac", 0, [0, 0, 0.75, 0.75, 1, 1], sac_steps)
    write_synthetic(tmp_path, "sac", 1, [0, 0, 0, 0.5, 0.75, 1], sac_steps)
    write_synthetic(tmp_path, "sac", 2, [0, 0, 0, 0.5, 0.5, 0.5], sac_steps)
    # ppo: 100000, 200000, 300000 -> 200000 ± 81650
    for seed in range(3):
        write_synthetic(tmp_path, "ppo", seed, [0] + [0.0] * seed + [1.0] * (3 - seed), [0, 100000, 200000, 300000])
    paths = write_report(grid, tmp_path)
    with open(paths["csv"], newline="") as fh:
        table = {r["algo"]: r for r in csv.DictReader(fh)}
    lqr, sac, ppo = table["lqr_flm"], table["sac"], table["ppo"]
    assert (lqr["steps_to_threshold"], lqr["seeds_reached"], lqr["steps_is_lower_bound"]) == ("4000 ± 1633", "3", "False")
    assert sac["steps_to_threshold"] == "> 50000 (2/3 seeds reached)" and sac["steps_is_lower_bound"] == "True"
    assert float(sac["steps_mean"]) == pytest.approx(110000 / 3)
    assert float(ppo["steps_mean"]) == 200000 and float(ppo["steps_std"]) == pytest.approx(np.std([1e5, 2e5, 3e5]))
    assert lqr["ratio_vs_ppo"] == "50×"  # exact: both always reach
    assert lqr["ratio_vs_sac"] == "> 9.17×"  # sac's mean is a lower bound -> so is the ratio
    assert sac["ratio_vs_ppo"] == "< 5.45×"  # the method's mean is a lower bound -> the ratio an upper bound
    assert sac["ratio_vs_sac"] == "n/a"
    assert float(lqr["final_success_train"]) == pytest.approx((0.75 + 1.0 + 0.75) / 3)
    assert float(sac["final_success_test"]) == pytest.approx((0.5 + 0.5 + 0.25) / 3)
    assert float(ppo["final_cost_train"]) == pytest.approx(5.0)
    readme = paths["readme"].read_text()
    assert "| sac | 3 | > 50000 (2/3 seeds reached) |" in readme and "< 5.45×" in readme
    assert "25× fewer samples than DDPG" in readme and "python scripts/benchmark.py --grid" in readme
    # the README block is replaced, not appended again, and text around it is kept
    paths["readme"].write_text("# Results index\n\n" + readme + "\nafter\n")
    write_report(grid, tmp_path)
    again = paths["readme"].read_text()
    assert again.count("## Benchmark against Stable-Baselines3") == 1
    assert again.startswith("# Results index") and again.rstrip().endswith("after")


def test_report_lower_thresholds_and_success_at_equal_env_steps(tmp_path):
    grid_file = tmp_path / "grid.yml"
    grid_file.write_text("seeds: [0, 1]\nalgos: [ilqg, lqr_flm, sac]\nknown_model: [ilqg]\nenvs:\n"
                         "  gps/DoubleIntegrator-v0:\n    success_threshold: 1.0\n    report_thresholds: [0.5]\n"
                         "    budget: {ilqg: 1000, lqr_flm: 6000, sac: 30000}\n"
                         "    eval_freq: {trajectory: 2000, sac: 10000}\n")
    grid = load_grid(grid_file)
    assert grid.report_thresholds("gps/DoubleIntegrator-v0") == [0.5]
    for seed in range(2):  # the known-model reference stops at 1000 steps: it must not set the equal budget
        write_synthetic(tmp_path, "ilqg", seed, [0, 1.0], [0, 1000])
    # lqr_flm: half the conditions at 2000 / 4000, all never (its budget, 6000, is the equal budget)
    write_synthetic(tmp_path, "lqr_flm", 0, [0, 0.5, 0.75, 0.75], [0, 2000, 4000, 6000])
    write_synthetic(tmp_path, "lqr_flm", 1, [0, 0.25, 0.5, 0.5], [0, 2000, 4000, 6000])
    # sac: evaluated every 10000, so at 6000 env steps its last evaluation is the first one
    write_synthetic(tmp_path, "sac", 0, [0.25, 0.5, 1.0, 1.0], [0, 10000, 20000, 30000])
    write_synthetic(tmp_path, "sac", 1, [0.0, 0.5, 0.5, 1.0], [0, 10000, 20000, 30000])
    paths = write_report(grid, tmp_path)
    with open(paths["csv"], newline="") as fh:
        table = {(float(r["threshold"]), r["algo"]): r for r in csv.DictReader(fh)}
    assert len(table) == 6  # 3 methods x (the threshold, one lower)
    lqr, lqr_low, sac, sac_low = (table[1.0, "lqr_flm"], table[0.5, "lqr_flm"], table[1.0, "sac"],
                                  table[0.5, "sac"])
    assert lqr["steps_to_threshold"] == "> 6000 (0/2 seeds reached)" and lqr["ratio_vs_sac"] == "< 4.17×"
    assert lqr_low["steps_to_threshold"] == "3000 ± 1000" and sac_low["steps_to_threshold"] == "10000 ± 0"
    assert lqr_low["ratio_vs_sac"] == "3.33×" and sac["steps_to_threshold"] == "25000 ± 5000"
    assert {r["equal_steps"] for r in table.values()} == {"6000"}
    assert float(lqr["success_train_at_equal_steps"]) == pytest.approx(0.625)
    assert float(sac["success_train_at_equal_steps"]) == pytest.approx(0.125)
    readme = paths["readme"].read_text()
    assert "train success at 6000 steps" in readme and "Lower threshold: train success rate ≥ 0.5." in readme
    assert "| lqr_flm | 2 | 3000 ± 1000 | 3.33× |" in readme
    assert "| ilqg † | 2 | 1000 ± 0 | 1 ± 0 |" in readme  # identical seeds: "± 0", no roundoff


# ---------------------------------------------------------------------------------------------- grid and baselines
def test_default_grid_has_every_method_on_the_three_tasks():
    from gps_agents import ALGOS

    grid = load_grid(benchmark.DEFAULT_GRID)
    assert set(grid.envs) == {"gps/Insertion2D-v0", "gps/Reacher-v0", "gps/Pusher-v0"} and grid.seeds == [0, 1, 2]
    # every trajectory agent that exists, every baseline, and PILQR-MDGPS (a variant of mdgps)
    methods = set(ALGOS) | {"trpo", "ddpg", "td3", "sac", "ppo", "mdgps_pilqr"}
    assert set(grid.algos) == methods
    assert grid.known_model == ["ilqg"] and len(grid.runs) == 3 * len(methods) * 3
    pilqr_mdgps = next(r for r in grid.runs if r.algo == "mdgps_pilqr" and r.env == "gps/Reacher-v0")
    assert pilqr_mdgps.agent == "mdgps" and pilqr_mdgps.overrides["local"] == "pilqr"
    assert pilqr_mdgps.budget == 160000 and pilqr_mdgps.family == "trajectory"
    budgets = {(r.env, r.algo): r.budget for r in grid.runs}
    assert budgets["gps/Pusher-v0", "lqr_flm"] == 40000  # its hyperparameter file's n_timesteps
    assert budgets["gps/Reacher-v0", "lqr_flm"] == 100000
    assert budgets["gps/Reacher-v0", "sac"] == 50000 and budgets["gps/Reacher-v0", "ppo"] == 300000


def test_a_variant_runs_as_its_base_algo_with_its_own_settings(tmp_path):
    grid = tmp_path / "grid.yml"
    grid.write_text("seeds: [0]\nalgos: [lqr_flm_n2]\n"
                    "variants: {lqr_flm_n2: {algo: lqr_flm, hyperparams: {num_samples: 2}}}\n"
                    "envs: {gps/DoubleIntegrator-v0: {success_threshold: 1.0, budget: 1600, eval_freq: 800}}\n")
    result = benchmark.main(["--grid", str(grid), "--out", str(tmp_path / "out"), "--no-progress", "--no-report"])
    assert len(result["outcome"].written) == 1 and not result["outcome"].failed
    folder = tmp_path / "out" / "benchmark" / ENV_DIR
    meta = json.loads((folder / "lqr_flm_n2_seed0.json").read_text())
    assert meta["algo"] == "lqr_flm_n2" and meta["agent"] == "lqr_flm" and meta["hyperparams"]["num_samples"] == 2
    assert meta["num_timesteps"] == 1600  # 2 iterations of 2 samples x 4 conditions x 100 steps
    with open(folder / "lqr_flm_n2_seed0.csv", newline="") as fh:
        steps = sorted({int(r["env_steps"]) for r in csv.DictReader(fh)})
    assert steps == [0, 800, 1600]


def test_baselines_build_from_their_zoo_files():
    make_env = make_env_fn("gps/Reacher-v0")
    built = {name: build_baseline(name, "gps/Reacher-v0", make_env, seed=0) for name in ("trpo", "ddpg", "td3", "sac", "ppo")}
    assert built["trpo"].model.n_envs == 2 and built["trpo"].model.cg_max_steps == 25
    assert built["ppo"].model.gamma == 0.9 and built["ppo"].model.n_steps == 512  # the zoo's Reacher-v2 entry
    for name in ("ddpg", "td3"):
        noise = built[name].model.action_noise
        assert np.allclose(noise._sigma, 0.1) and built[name].model.learning_starts == 10000
    assert built["td3"].model.policy.actor.mu[0].out_features == 400
    for name in ("trpo", "ppo"):  # VecNormalize: evaluation normalises with the statistics, never updates them
        predictor = built[name].predictor
        assert isinstance(predictor, NormalizedPredictor)
        norm = predictor.vec_normalize
        norm.obs_rms.mean[:] = 1.0
        obs = np.ones((1, norm.observation_space.shape[0]))
        action, _ = predictor.predict(obs, deterministic=True)
        assert np.array_equal(action, built[name].model.predict(np.zeros_like(obs), deterministic=True)[0])
        assert np.all(norm.obs_rms.mean == 1.0)
    assert built["sac"].predictor is built["sac"].model
    for b in built.values():
        b.model.get_env().close()


@pytest.mark.parametrize("text, message", [
    ("seed: [0]\nalgos: [sac]\nenvs: {}\n", "Did you mean 'seeds'"),
    ("seeds: [0]\nalgos: [sca]\nenvs: {gps/Reacher-v0: {}}\n", "Did you mean 'sac'"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v9: {}}\n", "Did you mean 'gps/Reacher-v0'"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {budgets: 5}}\n", "Did you mean 'budget'"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {success_threshold: 1.5, budget: 9, eval_freq: 9}}\n",
     "success_threshold"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {success_threshold: 1, eval_freq: 9}}\n", "no budget for sac"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {success_threshold: 1, report_thresholds: 0.5}}\n",
     "report_thresholds must be a list"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {success_threshold: 0.5, report_thresholds: [0.5]}}\n",
     "repeat"),
    ("seeds: [0]\nalgos: [sac]\nenvs: {gps/Reacher-v0: {success_threshold: 1, budget: -5, eval_freq: 9}}\n",
     "positive whole number"),
    ("seeds: [0]\nalgos: [sac]\nhyperparams: {sac: {learning_start: 5}}\n"
     "envs: {gps/Reacher-v0: {success_threshold: 1, budget: 9, eval_freq: 9}}\n", "Did you mean 'learning_starts'"),
    ("seeds: [0]\nalgos: [lqr_flm]\nenvs: {gps/Reacher-v0: {success_threshold: 1, eval_freq: 9, "
     "hyperparams: {lqr_flm: {num_sample: 5}}}}\n", "Did you mean 'num_samples'"),
    ("seeds: [0]\nalgos: [sac]\nvariants: {sac: {algo: td3}}\nenvs: {gps/Reacher-v0: {}}\n", "name of its own"),
    ("seeds: [0]\nalgos: [v]\nvariants: {v: {hyperparams: {}}}\nenvs: {gps/Reacher-v0: {}}\n", "needs an 'algo'"),
    ("seeds: [0]\nalgos: [v]\nvariants: {v: {algo: sca}}\nenvs: {gps/Reacher-v0: {}}\n", "Did you mean 'sac'"),
    ("seeds: [0]\nalgos: [v]\nvariants: {v: {algo: sac, hyperparam: {}}}\nenvs: {gps/Reacher-v0: {}}\n",
     "Did you mean 'hyperparams'"),
    ("seeds: [0]\nalgos: [v]\nvariants: {v: {algo: lqr_flm, hyperparams: {num_sample: 2}}}\n"
     "envs: {gps/Reacher-v0: {success_threshold: 1, eval_freq: 9}}\n", "Did you mean 'num_samples'"),
])
def test_bad_grids_are_refused_with_a_hint(tmp_path, text, message):
    path = tmp_path / "grid.yml"
    path.write_text(text)
    with pytest.raises(ScriptError, match=message):
        load_grid(path)


def test_cli_reports_user_errors_on_stderr_with_status_2(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPTS / "benchmark.py"), "--quick", "--algos", "td3", "--dry-run",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--algos 'td3' is not in the grid" in proc.stderr


def test_ray_address_without_ray_says_how_to_install_it(quick, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ScriptError, match=r"distributed"):
        run_quick(quick / "none", "--ray-address", "local", "--no-report")
