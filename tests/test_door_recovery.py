"""scripts/door_recovery.py: what a branch shows, and its report from the branch CSVs."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import bench_mdgps
import door_recovery


def row(episodes, train, held):
    return {"episodes_per_condition": float(episodes), "train_success": train, "heldout_success": held}


def test_summary_counts_open_evaluations_the_first_one_the_final_and_the_repeats():
    rows = [row(2680, 0.75, 8 / 9), row(2720, 1.0, 8 / 9), row(2760, 0.75, 7 / 9), row(2800, 1.0, 8 / 9),
            row(2840, 1.0, 1.0)]
    bench = {2680: row(2680, 0.75, 8 / 9), 2720: row(2720, 0.75, 8 / 9), 2760: row(2760, 0.75, 7 / 9)}
    s = door_recovery.summary(rows, bench)
    assert (s["evaluations"], s["all_open"], s["first_all_open"], s["same"]) == (5, 3, 2720, 2)
    assert s["final_train"] == pytest.approx(11 / 12) and s["final_held_out"] == pytest.approx(24 / 27)
    assert door_recovery.summary(rows[:1], {})["first_all_open"] is None


def test_report_reads_every_branch_csv(tmp_path, monkeypatch):
    monkeypatch.setattr(door_recovery, "RECOVERY_DIR", tmp_path)
    monkeypatch.setattr(door_recovery, "REPORT", tmp_path / "report.md")
    monkeypatch.setattr(door_recovery, "load_runs", lambda env_id, variant: {7: [row(2680, 0.75, 8 / 9)]})
    for branch, train in (("same", 0.75), ("floor05", 1.0)):
        rows = [{**row(e, train, 8 / 9), "iteration": e / 20} for e in (2680, 2720, 2760)]
        bench_mdgps.write_rows(door_recovery.branch_path("v", 7, 2640, branch),
                               [{k: r.get(k, "") for k in bench_mdgps.FIELDS} for r in rows])
    monkeypatch.setattr(door_recovery, "ANGLES_DIR", tmp_path / "angles")
    (tmp_path / "angles").mkdir()
    angles = ["condition,actor,theta,success"] + [f"{m},{actor},{-0.2 if m == 1 and actor != 'controllers' else -1.3},"
                                                  f"{not (m == 1 and actor != 'controllers')}"
                                                  for m in range(4) for actor in ("controllers", "fitted network",
                                                                                  "averaged network")]
    door_recovery.angles_path("v", 7, 2640).write_text("\n".join(angles) + "\n")
    door_recovery.report()
    text = (tmp_path / "report.md").read_text()
    # position 1 lost by the networks only: their cells carry the failure mark, the controllers' does not
    assert "| v | 7 | 2640 | controllers -1.30 / fitted -1.30 / averaged -1.30 | controllers -1.30 / fitted -0.20 ✗ / " \
           "averaged -0.20 ✗ |" in text
    assert "| v | 7 | 2640 | same {} | 0 of 3 | never | 3.00/4 | 8.00/9 | 1 of 3 |" in text
    assert "| v | 7 | 2640 | floor05 {'min_step_mult': [0.5, 0.5]} | 3 of 3 | 2680 | 4.00/4 | 8.00/9 | 0 of 3 |" in text
