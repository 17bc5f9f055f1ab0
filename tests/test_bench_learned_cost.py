"""scripts/bench_learned_cost.py: runs are seeded, resumable and evaluated from the training starts."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import bench_learned_cost as bench

from gps_agents.evaluation import SeededResets


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "OUT", tmp_path / "learned_cost")
    monkeypatch.setattr(bench, "ROOT", tmp_path)
    (tmp_path / "results").mkdir()
    monkeypatch.setattr(bench, "BUDGET_ITERATIONS", 4)
    monkeypatch.setattr(bench, "CONDITIONS", [0, 1])
    return tmp_path


def test_a_run_is_written_whole_skipped_when_on_disk_and_reported(tiny, capsys, monkeypatch):
    path = bench.run("Reacher-v5", "lqr_flm", 0)
    runs = bench.load_runs("Reacher-v5", "lqr_flm")
    assert len(runs) == 1 and list(runs[0]["env_steps"]) == [500, 1000, 1500, 2000]
    assert np.all(np.isfinite(runs[0]["det_cost"])) and np.all(runs[0]["det_distance"] <= runs[0]["det_distance_max"])
    stamp = path.stat().st_mtime_ns
    bench.run("Reacher-v5", "lqr_flm", 0)
    assert path.stat().st_mtime_ns == stamp and "skip" in capsys.readouterr().out
    again = tiny / "again"
    monkeypatch.setattr(bench, "OUT", again)  # a fresh folder: the same seed trains to the same numbers
    bench.run("Reacher-v5", "lqr_flm", 0)
    np.testing.assert_array_equal(bench.load_runs("Reacher-v5", "lqr_flm")[0]["det_cost"], runs[0]["det_cost"])
    bench.run("Reacher-v5", "pilqr", 0)  # 20 samples per condition: one iteration is the whole budget
    assert list(bench.load_runs("Reacher-v5", "pilqr")[0]["env_steps"]) == [2000]
    bench.run("Reacher-v5", "zero", 0)
    bench.report()
    report = (tiny / "results" / "learned_cost.md").read_text()
    assert "| lqr_flm | 1 | 2000 |" in report and "| pilqr | 1 | 2000 |" in report and "| zero | 1 | 0 |" in report


def test_the_evaluation_starts_from_each_conditions_reset_seed(tiny):
    seen = []

    def predict(obs, state):
        if state is None:  # an episode's first step
            seen.append(obs.copy())
        return np.zeros(2), 1

    bench.evaluate(predict, "Reacher-v5")
    env = gym.make("Reacher-v5")
    for condition, first in zip([0, 1], seen, strict=True):
        np.testing.assert_array_equal(first, env.reset(seed=condition)[0])


def test_seeded_resets_draw_among_the_seeds_and_pin_one():
    env = SeededResets(gym.make("Reacher-v5"), [4, 9], rng_seed=0)
    starts = {tuple(env.reset()[0]) for _ in range(20)}
    expected = {tuple(gym.make("Reacher-v5").reset(seed=k)[0]) for k in (4, 9)}
    assert starts == expected
    pinned = SeededResets(gym.make("Reacher-v5"), [4])
    assert {tuple(pinned.reset(seed=123)[0]) for _ in range(3)} == {tuple(gym.make("Reacher-v5").reset(seed=4)[0])}
