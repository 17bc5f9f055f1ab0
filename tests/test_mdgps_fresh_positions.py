"""scripts/mdgps_fresh_positions.py: the fresh positions are new, and a finished pair is not trained again."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import mdgps_fresh_positions as fresh

from envs.insertion.insertion2d import TEST_OFFSETS, TRAIN_OFFSETS


def test_the_fresh_positions_are_the_inside_grid_without_the_training_and_held_out_ones():
    points = {tuple(p) for p in fresh.FRESH_OFFSETS.round(10)}
    assert len(points) == len(fresh.FRESH_OFFSETS) == 16
    used = {tuple(p) for p in np.vstack([TRAIN_OFFSETS, TEST_OFFSETS[fresh.HELD_OUT]]).round(10)}
    assert not points & used
    assert np.all(np.abs(fresh.FRESH_OFFSETS) <= 0.1 + 1e-12)  # inside the training square


def test_a_pair_on_disk_is_skipped_and_a_new_one_appended(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(fresh, "PATH", tmp_path / "fresh_positions.csv")
    trained = []

    def fake_score(variant, seed, episodes):
        trained.append((variant, seed, episodes))
        return {**dict.fromkeys(fresh.FIELDS, ""), "variant": variant, "seed": seed, "fresh_success": 0.5,
                "heldout_success": 0.8, "csv_heldout_success": 0.8, "same_run": seed == 0, "wall_s": 1.0}

    monkeypatch.setattr(fresh, "score", fake_score)
    variant = "gps_net40_decay_wd05_mult1_dual03"
    fresh.main(["--variants", variant, "--seeds", "0"])
    fresh.main(["--variants", variant, "--seeds", "0", "1", "--episodes", "40"])
    assert trained == [(variant, 0, 300), (variant, 1, 40)]
    out = capsys.readouterr().out
    assert f"skip {variant} seed 0 (done)" in out and f"| {variant} | 2 | 0.5 ± 0 | 0.8 ± 0 | 1 of 2 |" in out
